"""ViViDex's position reward (SPEC §5 ``position``).

Pre-grasp: r = 10·exp(−10·d̄) with d̄ the mean distance (m) of palm + fingertips to their
reference. Manipulation: r = 0.5·n_contact + 10·exp(−50·(‖x_o − x̂_o‖ + 0.1·θ/π))
+ 2.5·1[lift > 0.02 m] + 4·exp(−10·d̄)·1[‖x_o − x̂_o‖ < 0.01 m].
Distances are unsquared as in the authors' code; ``squared=True`` gives the paper's form.
"""

from __future__ import annotations

import math

import numpy as np

from dexbench.geometry import quat_angle  # also the public name dexbench.rewards.position.quat_angle
from dexbench.rewards.base import RewardModule, StepState, register_reward

LIFT_THRESHOLD = 0.02  # m
HAND_GATE = 0.01  # m


def position_reward(
    pregrasp: bool,
    object_pos: np.ndarray,
    object_quat: np.ndarray,
    ref_object_pos: np.ndarray,
    ref_object_quat: np.ndarray,
    keypoints: np.ndarray,
    ref_keypoints: np.ndarray,
    n_contact: int,
    lift: float,
    squared: bool = False,
) -> dict[str, float]:
    """The named terms of the position reward; their sum is the reward."""
    diff = keypoints - ref_keypoints
    sq = (diff * diff).sum(axis=1)
    d_hand = float((sq if squared else np.sqrt(sq)).sum()) / len(sq)  # mean (np.mean is slow here)
    if pregrasp:
        return {"hand_approach": 10.0 * math.exp(-10.0 * d_hand)}
    dx = object_pos - ref_object_pos
    d_obj = math.sqrt(float(dx @ dx))
    theta = quat_angle(object_quat, ref_object_quat)
    obj_err = (d_obj**2 if squared else d_obj) + 0.1 * theta / math.pi
    return {
        "contact": 0.5 * n_contact,
        "object": 10.0 * math.exp(-50.0 * obj_err),
        "lift": 2.5 if lift > LIFT_THRESHOLD else 0.0,
        "hand": 4.0 * math.exp(-10.0 * d_hand) if d_obj < HAND_GATE else 0.0,
    }


@register_reward("position")
class PositionReward(RewardModule):
    """`position_reward` on the step context; n_contact counts fingers (not the palm)."""

    def __init__(self, squared: bool = False) -> None:
        self.squared = squared

    def __call__(self, ctx: StepState) -> tuple[float, dict[str, float]]:
        terms = position_reward(
            ctx.pregrasp, ctx.object_pos, ctx.object_quat, ctx.ref_object_pos,
            ctx.ref_object_quat, ctx.keypoints, ctx.ref_keypoints,
            int(np.count_nonzero(ctx.finger_contact[1:])), ctx.object_lift, self.squared,
        )
        return sum(terms.values()), terms
