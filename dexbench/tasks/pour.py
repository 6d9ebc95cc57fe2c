"""Pour (ViViDex): carry the grasped container over a target and tilt it as the reference does.

The reference keeps the demonstration up to its lift, then carries the object (the container) to
``POUR_HEIGHT`` above a target ``TARGET_OFFSET`` beside its start and tilts it by ``POUR_TILT``
about the world y axis, then holds. Success (SPEC §4, *choice*): at the end the container is within
3 cm of the target and its tilt (body z vs world z) is within 15° of the reference's. Horizon: at
least 100 manipulation steps. ``info["tilt_deg"]`` gives the tilt every step; ``info["is_success"]``
the success test on the current frame (the final reference tilt, no failure so far). Default:
``position``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from dexbench.geometry import axis_angle_quat, quat_mul
from dexbench.metrics.pour import POUR_POS_TOL, POUR_TILT_TOL_DEG, pour_metrics, tilt_deg
from dexbench.references.segments import append_object_motion, lift_frame, moves
from dexbench.tasks.family import EpisodeRecord, Family, FamilyHooks

TARGET_OFFSET = (0.20, 0.05)  # m, target xy relative to the object's start, *choice*
POUR_HEIGHT = 0.22  # m, container origin above the table at the target, *choice*
POUR_TILT = math.radians(100.0)  # *choice*: ViViDex pours past horizontal
CARRY, TILT, HOLD = 40, 30, 20  # frames
HORIZON = 100  # manipulation steps (ViViDex)


def pour_reference(base, objects, hand):
    cut = lift_frame(base)
    start = base.object_pos[0, 0]
    target = np.array([start[0] + TARGET_OFFSET[0], start[1] + TARGET_OFFSET[1], POUR_HEIGHT])
    q = base.object_quat[cut, 0]
    tilted = quat_mul(axis_angle_quat([0.0, 1.0, 0.0], POUR_TILT), q)
    pos, quat = moves(base.object_pos[cut, 0], q,
                      [(target, q, CARRY), (target, tilted, TILT), (target, tilted, HOLD)])
    return append_object_motion(base, cut, pos, quat, "pour: carry and tilt")


@dataclass(frozen=True)
class PourConfig:
    """The constants that define a Pour task (hashed into its fingerprint)."""

    target_offset_m: tuple[float, float] = TARGET_OFFSET
    pour_height_m: float = POUR_HEIGHT
    pour_tilt_rad: float = POUR_TILT
    frames: tuple[int, int, int] = (CARRY, TILT, HOLD)
    horizon: int = HORIZON
    success_pos_tol_m: float = POUR_POS_TOL
    success_tilt_tol_deg: float = POUR_TILT_TOL_DEG


class PourHooks(FamilyHooks):
    """``info["tilt_deg"]``: the container's tilt now (body z vs world z, degrees)."""

    def step_info(self, state) -> dict:
        return {"tilt_deg": float(tilt_deg(state.object_quat))}


def pour_episode_metrics(rec: EpisodeRecord) -> dict[str, float]:
    return pour_metrics(rec.object_pos[:, 0], rec.object_quat[:, 0], rec.goal[0],
                        float(tilt_deg(rec.final_goal_quat()[0])), failed=rec.failed)


POUR = Family(
    name="Pour",
    goal_text="carry the container over the target and tilt it as the reference does",
    success_text="container within 3 cm of the target and tilt within 15 deg of the reference "
    "tilt at the end",
    default_reward="position",
    metrics=pour_episode_metrics,
    success_key="pour_success",
    min_manipulation_steps=HORIZON,
    make_reference=pour_reference,
    hooks=PourHooks,
    config=PourConfig(),
)
