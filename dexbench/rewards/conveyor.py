"""The ``conveyor`` reward: Source 004's shaping (PAPERS.md Source 004 §2, eq. 9) for grasping an
object riding a belt.

Source 004 names four terms; its formula block is garbled, so the exact signs and arrangement are
lost. What DexBench follows, term by term (terms are reported under these names):

- ``approach`` = ``APPROACH_WEIGHT`` · (d_{t−1} − d_t), d = ‖x_o − gripper point‖ (m).
  Source: Reward_distance = ‖target − gripper‖ × 1000 [U]; PAPERS.md reads it as a progress
  term, since failing policies still earn ≈ 600 (a per-step −1000·d would give huge negative
  returns) [INF]. The progress form is potential-based: it sums to 1000·(d_0 − d_T).
- ``grasp`` = ``GRASP_BONUS`` (1000) once, at the first held step. Source: Reward_add = 1000 on
  success [D]. *choice*: Source 004's episode ends at success; here the episode goes on (success
  is judged at the end), so the bonus is paid when the grasp first forms.
- ``time`` = ``TIME_WEIGHT`` (0.5) · control steps left, once, at the first held step. Source:
  Reward_time = 0.5 × time left if success [U]; *choice*: the unit (steps at 40 Hz).
- ``hold`` = ``HOLD_WEIGHT`` per held step. *choice*, not in Source 004 (whose episode stops at
  the grasp): success needs the grasp to last until the end.
- ``belt_collision`` = −``COLLISION_PENALTY`` per step with arm/hand–belt contact and
  ``arm_collision`` = −``COLLISION_PENALTY`` per step with arm-link–object contact. Source:
  Reward_collision, "penalty for collisions", constant not recoverable [V]; *choice*: 100.

"Held" and the gripper point are those of `dexbench.metrics.conveyor` (2 cm, lifted ≥ 1 cm,
thumb + another finger in contact). The contact flags come from the Conveyor family's
per-step state (``StepState.extra["arm_belt_contact"]``, ``["arm_object_contact"]``); on another
family's state they read as False, so the module also runs (without collision terms) on any task.
"""

from __future__ import annotations

import math

from dexbench.metrics.conveyor import HOLD_RADIUS, LIFT_MIN
from dexbench.metrics.layout import grasp_contact
from dexbench.rewards.base import RewardModule, StepState, register_reward

APPROACH_WEIGHT = 1000.0  # per m of progress, Source 004 [U]
GRASP_BONUS = 1000.0  # Source 004 [D]
TIME_WEIGHT = 0.5  # per control step left at the grasp, Source 004 [U]
HOLD_WEIGHT = 2.0  # per held step, *choice*
COLLISION_PENALTY = 100.0  # per step, *choice*
EPISODE_STEPS = 560  # 14 s at 40 Hz (Source 004's T)


def _gripper_distance(ctx: StepState) -> float:
    tips = ctx.keypoints[1:]
    g = tips[0] if len(tips) < 2 else 0.5 * (tips[0] + tips[1:].mean(axis=0))
    dx = ctx.object_pos - g
    return math.sqrt(float(dx @ dx))


def conveyor_terms(d_prev: float, d: float, is_held: bool, first_hold: bool, step: int,
                   arm_belt: bool, arm_object: bool) -> dict[str, float]:
    """The named terms (their sum is the reward) from per-step quantities (see module doc)."""
    return {
        "approach": APPROACH_WEIGHT * (d_prev - d),
        "grasp": GRASP_BONUS if first_hold else 0.0,
        "time": TIME_WEIGHT * max(EPISODE_STEPS - step, 0) if first_hold else 0.0,
        "hold": HOLD_WEIGHT if is_held else 0.0,
        "belt_collision": -COLLISION_PENALTY if arm_belt else 0.0,
        "arm_collision": -COLLISION_PENALTY if arm_object else 0.0,
    }


@register_reward("conveyor")
class ConveyorReward(RewardModule):
    """Source 004 shaping on the step context (stateful: previous distance, grasp seen)."""

    def __init__(self) -> None:
        self._d_prev = 0.0
        self._grasped = False

    def reset(self, ctx: StepState) -> None:
        self._d_prev = _gripper_distance(ctx)
        self._grasped = False

    def __call__(self, ctx: StepState) -> tuple[float, dict[str, float]]:
        d = _gripper_distance(ctx)
        is_held = bool(d <= HOLD_RADIUS and ctx.object_lift >= LIFT_MIN
                       and grasp_contact(ctx.finger_contact))
        first = is_held and not self._grasped
        self._grasped = self._grasped or is_held
        terms = conveyor_terms(self._d_prev, d, is_held, first, ctx.step,
                               bool(ctx.extra.get("arm_belt_contact", False)),
                               bool(ctx.extra.get("arm_object_contact", False)))
        self._d_prev = d
        return sum(terms.values()), terms
