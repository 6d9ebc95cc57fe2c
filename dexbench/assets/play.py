"""Playing joint targets in a compiled scene (`dexbench.assets.scene`): the start and the control
step that `dexbench.tasks.env.DexEnv` and the built-in demonstrator
(`dexbench.references.synthetic`) both run, so that what the demonstrator records is what the
env's ``replay`` reproduces.

The start: the robot at its start pose (joint ranges applied, `clip_to_ranges`), held there by its
servos while the objects settle for `SETTLE_STEPS` physics steps (`settle`; an object sunk into
the table is raised out of it first), then put back exactly at that pose, at rest, at time 0. A
control step: the actuator controls, then ``N_SUBSTEPS`` physics steps; a change of MuJoCo's
bad-state warning counters (`BAD_STATE`) means the physics blew up (MuJoCo has reset the data).
"""

from __future__ import annotations

import logging

import mujoco
import numpy as np

SETTLE_STEPS = 40  # physics steps (0.1 s) that let the object settle at reset, hand held
#: The version of this play (start, settling, control steps): the built-in references are keyed
#: by it (under ``"env"``, `dexbench.references.synthetic.reference_key`), so changing how a
#: joint trajectory is played means bumping it (and rebuilding the shipped data).
PLAY_VERSION = 2
_BAD = sorted(int(w) for w in (mujoco.mjtWarning.mjWARN_BADQPOS, mujoco.mjtWarning.mjWARN_BADQVEL,
                                mujoco.mjtWarning.mjWARN_BADQACC))
assert _BAD == list(range(_BAD[0], _BAD[0] + 3)), "MuJoCo's bad-state warnings are contiguous"
#: ``data.warning.number[BAD_STATE]``: MuJoCo's counters of bad positions, velocities and
#: accelerations (it resets the data itself when one occurs).
BAD_STATE = slice(_BAD[0], _BAD[0] + 3)

_physics_log = logging.getLogger("dexbench.physics")


def route_mujoco_warnings() -> None:
    """Send MuJoCo's warnings to the ``dexbench.physics`` logger instead of stdout and a
    ``MUJOCO_LOG.TXT`` file in the working directory (only if no handler is installed)."""
    if mujoco.get_mju_user_warning() is None:
        mujoco.set_mju_user_warning(lambda msg: _physics_log.warning("MuJoCo: %s", msg))


def unstable(step: int) -> str:
    """The one-line message of a physics blow-up at control step ``step``."""
    return (f"physics became unstable at step {step} (non-finite or bad accelerations); the "
            "episode ended — check the action magnitudes or the model")


def clip_to_ranges(model: mujoco.MjModel, dof_adr: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Joint positions ``q`` (of the joints of dofs ``dof_adr``) clipped to the ranges of the
    limited ones."""
    jnt = model.dof_jntid[dof_adr]
    limited = model.jnt_limited[jnt].astype(bool)
    lo = np.where(limited, model.jnt_range[jnt, 0], -np.inf)
    hi = np.where(limited, model.jnt_range[jnt, 1], np.inf)
    return np.clip(q, lo, hi)


def lift_out_of_table(model: mujoco.MjModel, data: mujoco.MjData, index) -> None:
    """Raise objects that start sunk into the table (some references do, shared/README):
    each object's lowest collision vertex is put at z = 0 (``index``: the `SceneIndex`)."""
    m, d = model, data
    mujoco.mj_kinematics(m, d)
    for k, body in enumerate(index.object_body):
        if index.object_qpos[k] < 0:  # articulated: fixed at its base, nothing to raise
            continue
        lowest = np.inf
        for g in range(m.body_geomadr[body], m.body_geomadr[body] + m.body_geomnum[body]):
            if m.geom_contype[g] == 0 and m.geom_conaffinity[g] == 0:
                continue
            mesh = m.geom_dataid[g]
            verts = m.mesh_vert[m.mesh_vertadr[mesh] : m.mesh_vertadr[mesh] + m.mesh_vertnum[mesh]]
            z = d.geom_xpos[g, 2] + verts @ d.geom_xmat[g].reshape(3, 3)[2]
            lowest = min(lowest, float(z.min()))
        if lowest < 0.0:
            d.qpos[index.object_qpos[k] + 2] -= lowest


def settle(model: mujoco.MjModel, data: mujoco.MjData, index, start_qpos: np.ndarray) -> None:
    """Let the placed objects settle for `SETTLE_STEPS` with the robot held by the controls already
    in ``data`` (objects sunk into the table raised first), then put the robot back exactly at
    ``start_qpos``, at rest, at time 0."""
    lift_out_of_table(model, data, index)
    mujoco.mj_step(model, data, nstep=SETTLE_STEPS)
    # Only the object settles: the robot starts exactly at the reference start pose.
    data.qpos[index.robot_qpos] = start_qpos
    data.qvel[index.robot_dof] = 0.0
    data.time = 0.0
