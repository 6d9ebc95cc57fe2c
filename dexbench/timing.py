"""The simulation and control rates, in one place (SPEC §2): MuJoCo steps of ``TIMESTEP`` s,
``N_SUBSTEPS`` of them per control step, so the policy acts at ``CONTROL_HZ`` and references are
resampled to that rate. (``TIMESTEP * N_SUBSTEPS == 0.025`` and ``1 / CONTROL_DT == 40.0``
exactly in float64.)"""

TIMESTEP = 0.0025  # s, one MuJoCo step
N_SUBSTEPS = 10  # MuJoCo steps per control step
CONTROL_DT = TIMESTEP * N_SUBSTEPS  # s, one control step (0.025)
CONTROL_HZ = 40  # control steps per second
FPS = float(CONTROL_HZ)  # frames per second of a reference at the control rate
