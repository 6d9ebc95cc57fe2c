"""Joint-angle metrics of an articulated object against its reference (the Articulate family).

Per episode frame k and object joint j: e_j(k) = |q_j(k) − q_ref,j(k)|, rad for a hinge, m for a
slide. Over the whole horizon (an early end pads its missing frames with max(last error, cap),
`dexbench.metrics.horizon`; caps π rad and 0.25 m):

- ``E_q_deg`` (hinges) and ``E_q_cm`` (slides): the mean over frames and joints; NaN without
  joints of that kind. ``E_q_final_deg`` / ``E_q_final_cm``: at the last frame of the horizon.
- ``E_<joint>_deg`` / ``E_<joint>_cm``: each joint's own mean.
- ``articulate_success``: 1 when every joint's mean error is within its tolerance (`HINGE_TOL`,
  `SLIDE_TOL`) and the episode did not fail early (0 otherwise).
- ``tcdm_obj_success``: TCDM's own score of its door task, the fraction of frames whose tracked
  body (the door's handle point) is within `TCDM_OBJ_THRESH` (1 cm) of the reference — TCDM
  ``envs/rewards.py``: ``ObjectMimic`` tracks ``door/object``'s ``xipos`` with
  ``_ErrorTracker(thresh=0.01)``, whose ``success`` is that fraction (over the frames after the
  first). Here over every frame of the horizon, padded frames missing. ``E_t_cm``: the tracked
  body's mean position error (cm).

Why joints: TCDM scores the door by its handle point; the handle's place is a function of the
two joint angles (``door_hinge``, ``latch``), so the joint errors say the same thing in the door's
own coordinates, and separate turning the latch from swinging the door.
"""

from __future__ import annotations

import math

import numpy as np

from dexbench.metrics.horizon import POSITION_CAP, pad_to_horizon

HINGE_TOL = 0.1
"""rad, *choice* (5.7°): a hinge's mean error for success. The door's handle is 0.34 m from its
hinge axis and 0.15 m from the latch's, so 0.1 rad moves it 3.4 / 1.5 cm: ManipTrans' 3 cm
object gate (`dexbench.metrics.track.E_T_THRESHOLD`) in the door's own coordinates."""
SLIDE_TOL = 0.01
"""m, *choice*: a slide's mean error for success."""
TCDM_OBJ_THRESH = 0.01
"""m: TCDM's per-frame object threshold (``_ErrorTracker(thresh=0.01)``, ``envs/rewards.py``)."""
HINGE_CAP = math.pi  # rad: the error of a frame not reached (a hinge's worst)


def joint_metrics(q: np.ndarray, q_ref: np.ndarray, hinge: np.ndarray, names: tuple[str, ...],
                  n_frames: int | None = None, failed: bool = False) -> dict[str, float]:
    """The joint metrics (module doc) of joint positions ``q`` (N, n) against ``q_ref`` (N, n);
    ``hinge`` (n,) bool says which joints are hinges (rad), the others slides (m)."""
    hinge = np.asarray(hinge, dtype=bool)
    err = np.abs(np.asarray(q, float) - np.asarray(q_ref, float))
    err = pad_to_horizon(err, n_frames, np.where(hinge, HINGE_CAP, POSITION_CAP))  # type: ignore[arg-type]
    mean = err.mean(axis=0)
    out: dict[str, float] = {}
    for kind, sel, scale in (("deg", hinge, math.degrees(1.0)), ("cm", ~hinge, 100.0)):
        out[f"E_q_{kind}"] = float(mean[sel].mean() * scale) if sel.any() else float("nan")
        out[f"E_q_final_{kind}"] = float(err[-1, sel].mean() * scale) if sel.any() else float("nan")
    for j, name in enumerate(names):
        out[f"E_{name}_{'deg' if hinge[j] else 'cm'}"] = float(
            mean[j] * (math.degrees(1.0) if hinge[j] else 100.0))
    ok = bool(np.all(mean <= np.where(hinge, HINGE_TOL, SLIDE_TOL))) and not failed
    out["articulate_success"] = float(ok)
    return out


def tracked_point_metrics(pos: np.ndarray, ref_pos: np.ndarray, n_frames: int | None = None
                          ) -> dict[str, float]:
    """``E_t_cm`` and TCDM's ``tcdm_obj_success`` (module doc) of the tracked body's positions
    ``pos`` (N, 3) against ``ref_pos`` (N, 3) (m, world)."""
    d = np.linalg.norm(np.asarray(pos, float) - np.asarray(ref_pos, float), axis=-1)
    d = pad_to_horizon(d, n_frames, POSITION_CAP)
    return {"E_t_cm": 100.0 * float(d.mean()),
            "tcdm_obj_success": float(np.mean(d <= TCDM_OBJ_THRESH))}
