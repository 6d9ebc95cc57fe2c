"""Articulate: move an articulated object's joints along the reference (TCDM's ``door_open``).

Scene: the Adroit and TCDM's door (`dexbench.assets.objects.articulated.ArticulatedAsset`,
``object_mjcf/door.xml``: the frame fixed where TCDM's suite puts it, ``door_hinge``, ``latch``).
The env's object is the door's tracked ``object`` body, the handle point (its pose is read from
the body, `dexbench.tasks.env.DexEnv`). Reference: the door's joint angles along TCDM's
``door_open`` handle trajectory (fitted by `dexbench.references.tcdm`, ``object_joints``) and,
as in every TCDM task, the hand only at its pregrasp, held. Start: one, fixed (TCDM's door does
not move and the hand starts at the pregrasp): the hooks own it, seeds change nothing.

Metrics and success (`dexbench.metrics.articulate`): the joint-angle error of each door joint
against the reference over the whole horizon; ``articulate_success`` when every joint's mean error
is ≤ 0.1 rad (*choice*, the handle within ~3 cm) and the episode did not fail early. Beside it,
TCDM's own score of the task: ``tcdm_obj_success``, the fraction of frames with the handle point
within 1 cm of the reference (TCDM ``envs/rewards.py`` ``ObjectMimic`` on ``door/object``,
``_ErrorTracker(thresh=0.01).success``). Failure: the off-track rule on the handle (0.25 m, TCDM's
``obj_com_term``). Default reward ``position``: its manipulation term 10·exp(−50·(d + 0.1·θ/π)) is
TCDM's ``ObjectMimic`` object reward (``obj_err_scale`` 50, ``object_reward_scale`` 10).
Horizon: the reference length.

Per step the hooks record each joint's position and its reference (``EpisodeRecord.extra``:
``q_rad/<joint>``, ``ref_q_rad/<joint>``; ``q_m`` / ``ref_q_m`` for slides), which the metrics read.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from dexbench.metrics.articulate import (
    HINGE_CAP,
    HINGE_TOL,
    SLIDE_TOL,
    TCDM_OBJ_THRESH,
    joint_metrics,
    tracked_point_metrics,
)
from dexbench.tasks.family import EpisodeRecord, Family, FamilyHooks

_UNITS = ("rad", "m")  # hinge, slide: the unit in the recorded names


@dataclass(frozen=True)
class ArticulateConfig:
    """The constants that define an Articulate task (hashed into its fingerprint)."""

    hinge_tol_rad: float = HINGE_TOL
    slide_tol_m: float = SLIDE_TOL
    hinge_cap_rad: float = HINGE_CAP
    tcdm_obj_thresh_m: float = TCDM_OBJ_THRESH
    start: str = "fixed: TCDM's door and pregrasp"


def recorded_joints(rec: EpisodeRecord) -> tuple[tuple[str, ...], np.ndarray, np.ndarray, np.ndarray]:
    """The object joints recorded by `ArticulateHooks`: names, hinge flags (n,), positions and
    reference positions (N, n)."""
    names, hinge, q, ref = [], [], [], []
    for key, values in rec.extra.items():
        unit, _, name = key.partition("/")
        if unit in ("q_rad", "q_m"):
            names.append(name)
            hinge.append(unit == "q_rad")
            q.append(values)
            ref.append(rec.extra[f"ref_{unit}/{name}"])
    if not names:
        raise ValueError("the record has no object joints (q_rad/<joint> extras): not an "
                         "Articulate episode")
    return tuple(names), np.array(hinge), np.stack(q, axis=1), np.stack(ref, axis=1)


def articulate_metrics(rec: EpisodeRecord) -> dict[str, float]:
    """Joint-angle errors and success, and TCDM's handle score (`dexbench.metrics.articulate`)
    over the whole horizon."""
    names, hinge, q, ref = recorded_joints(rec)
    out = joint_metrics(q, ref, hinge, names, rec.horizon_frames, rec.failed)
    out.update(tracked_point_metrics(rec.object_pos[:, 0], rec.ref_object_pos[:, 0],
                                     rec.horizon_frames))
    return out


def articulate_step_success(rec: EpisodeRecord) -> bool:
    """The joint gate on the frames recorded so far."""
    names, hinge, q, ref = recorded_joints(rec)
    return joint_metrics(q, ref, hinge, names, None, rec.failed)["articulate_success"] == 1.0


class ArticulateHooks(FamilyHooks):
    """Records the object joints and their reference every frame (`extra_state`); the success so
    far from running sums of the joint errors (equal to `articulate_step_success` on the record,
    up to summation order); one fixed start."""

    own_start = "nothing: TCDM's door is fixed and the hand starts at its pregrasp (one start)"

    def __init__(self, env) -> None:
        super().__init__(env)
        m, names = env.model, env.object_joint_names
        if not names:
            raise ValueError(f"{env.task_id}: an Articulate task needs a reference with object "
                             "joints (an articulated object)")
        jid = [m.joint(f"object0/{n}").id for n in names]
        self._qadr = m.jnt_qposadr[jid]
        hinge = m.jnt_type[jid] == mujoco.mjtJoint.mjJNT_HINGE
        self._tol = np.where(hinge, HINGE_TOL, SLIDE_TOL)
        self._keys = [(f"q_{_UNITS[0 if h else 1]}/{n}", f"ref_q_{_UNITS[0 if h else 1]}/{n}")
                      for n, h in zip(names, hinge, strict=True)]
        self._ref = env.ref_object_joints
        self._sums, self._frames = np.zeros(len(names)), 0

    def extra_state(self) -> dict[str, float]:
        f = min(self.env.step_count, self.env.horizon)
        q = self.env.data.qpos[self._qadr]
        out = {}
        for j, (key, ref_key) in enumerate(self._keys):
            out[key], out[ref_key] = float(q[j]), float(self._ref[f, j])
        return out

    def success(self, state) -> bool:
        if state.step == 0:
            self._sums[:], self._frames = 0.0, 0
        q = np.array([state.extra[k] for k, _ in self._keys])
        ref = np.array([state.extra[r] for _, r in self._keys])
        self._sums += np.abs(q - ref)
        self._frames += 1
        return bool(np.all(self._sums / self._frames <= self._tol))

    def step_info(self, state) -> dict[str, float]:
        return {"object_joint_error": float(np.max(np.abs(
            [state.extra[k] - state.extra[r] for k, r in self._keys])))}


ARTICULATE = Family(
    name="Articulate",
    goal_text="move the articulated object's joints along the reference (TCDM door_open: turn the "
    "latch, swing the door open), the hand starting at its pregrasp",
    success_text="every object joint's mean |q - q_ref| <= 0.1 rad (1 cm for slides) over the whole "
    "horizon, no early failure; TCDM's own score (handle within 1 cm, fraction of frames) reported",
    default_reward="position",
    metrics=articulate_metrics,
    success_key="articulate_success",
    step_success=articulate_step_success,
    hooks=ArticulateHooks,
    config=ArticulateConfig(),
)
