"""Relocate (ViViDex): grasp the object and bring it to the final reference position.

Success: ``SR10_contact`` (the headline, SPEC §4) — at the end the object is within 10 cm of the
goal and the thumb and one other finger touch it; SR10/SR3 (10 cm / 3 cm without the contact
condition) and SR3_contact are reported beside it. ``info["is_success"]`` every step: the same
test on the current frame (`dexbench.metrics.relocate.relocate_success_now`). Horizon: the
reference, with at least 60 manipulation steps. Default reward: ``position``.
"""

from __future__ import annotations

from dexbench.metrics.relocate import relocate_metrics, relocate_success_now
from dexbench.tasks.family import EpisodeRecord, Family

MIN_MANIPULATION_STEPS = 60


def relocate_episode_metrics(rec: EpisodeRecord) -> dict[str, float]:
    """SPEC §6 relocate metrics of an episode (full horizon) plus the object's peak lift (cm)."""
    out = relocate_metrics(
        rec.object_pos[:, 0], rec.ref_object_pos[:, 0], rec.keypoints[:, 1:],
        rec.ref_keypoints[:, 1:], rec.manipulation(), rec.goal[0], rec.finger_contact[-1],
        rec.failed,
    )
    out["max_lift_cm"] = float(100.0 * (rec.object_pos[:, 0, 2].max() - rec.start_object_pos[0, 2]))
    return out


def relocate_step_success(rec: EpisodeRecord) -> bool:
    """``SR10_contact`` of the latest frame (`relocate_success_now`)."""
    return relocate_success_now(rec.object_pos[-1, 0], rec.goal[0], rec.finger_contact[-1],
                                rec.failed)


RELOCATE = Family(
    name="Relocate",
    goal_text="move the object to the final reference position",
    success_text="SR10_contact: final object-goal distance < 10 cm with thumb + one other finger "
    "touching the object at the end; SR10/SR3 (< 10 cm / < 3 cm, no contact condition) and "
    "SR3_contact reported beside it",
    default_reward="position",
    metrics=relocate_episode_metrics,
    success_key="SR10_contact",
    min_manipulation_steps=MIN_MANIPULATION_STEPS,
    step_success=relocate_step_success,
)
