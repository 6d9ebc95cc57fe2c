"""Relocate (ViViDex): grasp the object and bring it to where the demonstration has lifted it.

Goal (ViViDex's relocate cut, SPEC §4): the reference is cut at ``cut`` = the first frame after
the pre-grasp phase at which object 0 is more than ``RISE`` (0.1 m) above its position at the
pre-grasp step; the reference ends there, holding the cut frame for ``HOLD_STEPS`` more frames
(0.25 s), and the goal is the object's position at the cut. The horizon is the reference, padded
(holding the same frame) so that at least ``MIN_MANIPULATION_STEPS`` (60, ViViDex) follow the
pre-grasp phase: horizon = max(cut + 10, pregrasp_step + 60). The cut is applied to the retargeted reference
(`Family.cut_reference`), so every hand's shipped joint trajectory of the whole clip stays valid.
A reference whose object never rises 0.1 m keeps the whole clip and its last frame as the goal;
its ``meta["relocate_cut"]["frame"]`` is None, its task card says so, and it is left out of the
Relocate suites. A certified reference (one recorded episode of a cut task) is not cut again.
``make_env(id, reference_cut=False)`` keeps the whole clip and its last frame as the goal (the
``-v0`` Relocate goal, with v1's hold and starts): a named variant, not a suite task.

What ViViDex's public code does (``zerchen/vividex_mujoco`` @9790140,
``hand_imitation/env/models/reference.py`` ``HandReferenceMotion.reset`` and
``hand_imitation/env/models/control.py`` ``ReferenceMotionTask.initialize_episode``):

- the reference starts at the pre-grasp frame (frames before ``pregrasp_step`` only drive the
  pre-grasp hand reward), so the rise is measured from the object's height there;
- relocate runs with ``random_episode: True`` (``tools/experiments/env/dexycb_relocate.yaml``):
  ``keyframe = np.where(z - z[0] > 0.1)[0][0] + 1`` and the object, orientation and hand
  keypoint tracks are truncated to ``[:keyframe]`` — the same cut as here (frames up to and
  including the first one more than 0.1 m up; a reference that never rises 0.1 m raises an
  IndexError there, here it is flagged);
- the target is *not* the cut position: ``final_goal`` is drawn per episode,
  x ~ U(−0.3, 0.1), y ~ U(−0.15, 0.15), z ~ U(0.15, 0.25) m (world), and a synthetic straight
  segment in 2 cm steps (orientation held, hand keypoints translated with the object) joins the
  cut position to it; the visual target and the success test (``‖x_o − final_goal‖ < 0.1``) use
  ``final_goal``. With ``random_episode: False`` the whole clip is kept and its last frame is the
  goal (DexBench's ``-v0`` rule);
- the episode runs 60 manipulation steps in evaluation (``ObjectMimic.manipulation_steps``).

DexBench's differences: the goal is the cut position itself (one fixed goal per task, so a task
id means one goal and the reference needs no synthetic segment); the hold and the 60-step rule
make the horizon; the start distribution is DexBench's (`dexbench.tasks.starts`).

Success: ``SR10_contact`` (the headline, SPEC §4) — at the end the object is within 10 cm of the
goal and the thumb and one other finger touch it; SR10/SR3 (10 cm / 3 cm without the contact
condition) and SR3_contact are reported beside it. A cut goal is more than 10 cm above the
object's start, so leaving the object where it is never passes SR10. ``info["is_success"]`` every
step: the same test on the current frame (`dexbench.metrics.relocate.relocate_success_now`).
Default reward: ``position``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dexbench.metrics.relocate import (
    SR3_THRESHOLD,
    SR10_THRESHOLD,
    SR_H_THRESHOLD,
    SR_O_THRESHOLD,
    relocate_metrics,
    relocate_success_now,
)
from dexbench.references.reference import Reference
from dexbench.tasks.family import EpisodeRecord, Family, FamilyHooks

MIN_MANIPULATION_STEPS = 60
RISE = 0.10  # m: ViViDex's relocate cut
HOLD_STEPS = 10  # control steps (0.25 s) the horizon holds the cut frame, *choice*


@dataclass(frozen=True)
class RelocateConfig:
    """The constants that define a Relocate task (hashed into its fingerprint)."""

    rise_m: float = RISE
    hold_steps: int = HOLD_STEPS
    min_manipulation_steps: int = MIN_MANIPULATION_STEPS
    sr10_m: float = SR10_THRESHOLD
    sr3_m: float = SR3_THRESHOLD
    sr_o_m: float = SR_O_THRESHOLD
    sr_h_m: float = SR_H_THRESHOLD
    contact: str = "thumb + one other finger at the last frame"


def rise_frame(ref: Reference, height: float = RISE) -> int | None:
    """First frame after the pre-grasp phase at which object 0 is more than ``height`` (m) above
    its position at ``pregrasp_step`` (ViViDex's keyframe); None if it never is."""
    z = ref.object_pos[:, 0, 2]
    p = int(ref.pregrasp_step)
    above = np.nonzero(z[p + 1:] - z[p] > height)[0]
    return int(p + 1 + above[0]) if above.size else None


def hold_last(ref: Reference, n: int) -> Reference:
    """``ref`` with its last frame repeated ``n`` more times (every per-frame array)."""
    def rep(a: np.ndarray) -> np.ndarray:
        return np.concatenate([a, np.repeat(a[-1:], n, axis=0)])

    out = ref.copy()
    out.object_pos, out.object_quat = rep(ref.object_pos), rep(ref.object_quat)
    out.human_keypoints = rep(ref.human_keypoints)
    out.robot_qpos = {h: rep(v) for h, v in ref.robot_qpos.items()}
    out.robot_keypoints = {h: rep(v) for h, v in ref.robot_keypoints.items()}
    out.robot_ctrl = {h: rep(v) for h, v in ref.robot_ctrl.items()}
    if ref.frame_times is not None:
        out.frame_times = np.concatenate([ref.frame_times,
                                          ref.frame_times[-1] + np.arange(1, n + 1) / ref.fps])
    return out


def relocate_cut(ref: Reference) -> Reference:
    """The reference up to and including its `rise_frame`, then that frame held ``HOLD_STEPS``
    frames (the goal is then its last frame);
    ``meta["relocate_cut"]`` records the cut frame (None: never rises ``RISE``, whole clip kept),
    the clip's length, the object's largest rise and how far the cut moved the goal (m)."""
    if ref.meta.get("source") == "certified" or "relocate_cut" in ref.meta:
        return ref
    p = int(ref.pregrasp_step)
    z = ref.object_pos[:, 0, 2]
    cut = rise_frame(ref)
    out = ref.copy() if cut is None else hold_last(ref.slice(0, cut + 1), HOLD_STEPS)
    out.meta["relocate_cut"] = {
        "frame": cut, "clip_frames": int(ref.T), "rise_m": RISE,
        "max_rise_m": float(max(0.0, (z[p:] - z[p]).max())),
        "goal_shift_m": 0.0 if cut is None
        else float(np.linalg.norm(ref.object_pos[-1, 0] - ref.object_pos[cut, 0])),
    }
    return out


def cut_text(ref: Reference) -> str:
    """One line on a Relocate reference's cut (for the task card)."""
    info = ref.meta.get("relocate_cut")
    if info is None:
        if "human_goal" in ref.meta:
            return ("not cut: a certified episode (the oracle's motion is the reference; the goal "
                    "is the certified task's, from the human demonstration)")
        return "not cut (a certified episode, or the whole-clip variant reference_cut=False)"
    if info["frame"] is None:
        return (f"FLAGGED: the object never rises {100 * RISE:.0f} cm (at most "
                f"{100 * info['max_rise_m']:.1f} cm): the whole clip is kept, its last frame is "
                "the goal; left out of the Relocate suites")
    return (f"frame {info['frame']} of {info['clip_frames']}: the object has risen "
            f"{100 * RISE:.0f} cm (ViViDex's cut); the goal is {100 * info['goal_shift_m']:.1f} cm "
            f"from the clip's last frame; the reference holds it {HOLD_STEPS} frames")


def relocate_episode_metrics(rec: EpisodeRecord) -> dict[str, float]:
    """SPEC §6 relocate metrics of an episode (full horizon) plus the object's peak lift (cm)."""
    tips = rec.layout.tips
    out = relocate_metrics(
        rec.object_pos[:, 0], rec.ref_object_pos[:, 0], rec.keypoints[:, tips],
        rec.ref_keypoints[:, tips], rec.manipulation(), rec.goal[0], rec.finger_contact[-1],
        rec.failed,
    )
    out["max_lift_cm"] = float(100.0 * (rec.object_pos[:, 0, 2].max() - rec.start_object_pos[0, 2]))
    return out


def relocate_step_success(rec: EpisodeRecord) -> bool:
    """``SR10_contact`` of the latest frame (`relocate_success_now`)."""
    return relocate_success_now(rec.object_pos[-1, 0], rec.goal[0], rec.finger_contact[-1],
                                rec.failed)


class RelocateHooks(FamilyHooks):
    """``info["is_success"]`` in O(1) per step: `relocate_success_now` on the step's own state
    (the same rule as `relocate_step_success` on the record so far, without building it)."""

    def success(self, state) -> bool:
        return relocate_success_now(state.object_pos, self.env.episode_goal[0], state.finger_contact)


RELOCATE = Family(
    name="Relocate",
    goal_text="move the object to where the reference has lifted it 10 cm (ViViDex's relocate "
    "cut) and hold it there",
    success_text="SR10_contact: final object-goal distance < 10 cm with thumb + one other finger "
    "touching the object at the end; SR10/SR3 (< 10 cm / < 3 cm, no contact condition) and "
    "SR3_contact reported beside it",
    default_reward="position",
    metrics=relocate_episode_metrics,
    success_key="SR10_contact",
    min_manipulation_steps=MIN_MANIPULATION_STEPS,
    cut_reference=relocate_cut,
    step_success=relocate_step_success,
    hooks=RelocateHooks,
    config=RelocateConfig(),
)
