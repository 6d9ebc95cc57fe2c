"""``tracking`` (ManipTrans stage 2, weights from its code, PAPERS.md §C2): follow the whole reference.

r = 0.1·exp(−40·e_wrist) + Σ_f w_f·exp(−k_f·e_f) + 5·exp(−80·e_obj) + 1·exp(−3·θ_obj)

with e in metres: e_wrist the palm/wrist keypoint error, e_f each fingertip's error (weights and
rates by MANO finger order: thumb 0.9/100, index 0.8/90, middle 0.75/80, ring 0.6/60, little
0.6/60; a hand with fewer tips uses the first ones, a gripper's second pad the index pair), e_obj the
object position error and θ_obj (rad) its rotation error. ManipTrans' velocity, power and contact
terms need per-step dynamics that are out of this module (*choice*; ``contact_force`` composes).
"""

from __future__ import annotations

import math

import numpy as np

from dexbench.geometry import quat_angle
from dexbench.metrics.layout import KeypointLayout
from dexbench.rewards.base import RewardModule, StepState, register_reward

WRIST = (0.1, 40.0)
FINGERS = ((0.9, 100.0), (0.8, 90.0), (0.75, 80.0), (0.6, 60.0), (0.6, 60.0))
OBJECT_POS = (5.0, 80.0)
OBJECT_ROT = (1.0, 3.0)


def tracking_reward(keypoints: np.ndarray, ref_keypoints: np.ndarray, object_pos: np.ndarray,
                    object_quat: np.ndarray, ref_object_pos: np.ndarray,
                    ref_object_quat: np.ndarray, n_hands: int = 1,
                    layout: KeypointLayout | None = None) -> dict[str, float]:
    """The named terms of the tracking reward (their sum is the reward); keypoints (M, 3) as
    ``layout`` says (default: ``n_hands`` equal hands, each its wrist then its fingertips)."""
    layout = layout or KeypointLayout.stacked(len(keypoints), n_hands)
    diff = keypoints - ref_keypoints
    err = np.sqrt((diff * diff).sum(axis=1))
    terms = {"wrist": 0.0, "fingers": 0.0}
    for h in range(layout.n_hands):
        hand = err[layout.of_hand(h)].tolist()
        terms["wrist"] += WRIST[0] * math.exp(-WRIST[1] * hand[0])
        terms["fingers"] += sum(w * math.exp(-k * e) for (w, k), e in zip(FINGERS, hand[1:], strict=False))
    dx = object_pos - ref_object_pos
    terms["object_pos"] = OBJECT_POS[0] * math.exp(-OBJECT_POS[1] * math.sqrt(float(dx @ dx)))
    terms["object_rot"] = OBJECT_ROT[0] * math.exp(-OBJECT_ROT[1] * quat_angle(object_quat,
                                                                                ref_object_quat))
    return terms


@register_reward("tracking")
class TrackingReward(RewardModule):
    """`tracking_reward` on the step context (first object)."""

    def __call__(self, ctx: StepState) -> tuple[float, dict[str, float]]:
        terms = tracking_reward(ctx.keypoints, ctx.ref_keypoints, ctx.object_pos, ctx.object_quat,
                                ctx.ref_object_pos, ctx.ref_object_quat,
                                layout=ctx.keypoint_layout())
        return sum(terms.values()), terms
