"""Reward modules: `StepState` (what a reward may read) and the `RewardModule` protocol.

A module is a small object with ``reset(ctx)`` and ``__call__(ctx) -> (value, terms)``; ``terms``
maps term names to their (already weighted) contributions, which sum to ``value``. Modules are
registered by name with `register_reward` and composed with `dexbench.rewards.compose`.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from dexbench.metrics.layout import KeypointLayout


@dataclass(frozen=True, slots=True)
class StepState:
    """The state of one control step, computed once by the environment and read-only: what
    rewards, metrics, family rules (`dexbench.tasks.family.FamilyHooks`), ``info`` and the
    episode record read (SPEC §5: the one seam between the environment and a family).

    Positions are world-frame metres, quaternions wxyz, velocities world-frame (m/s, rad/s).
    Keypoints stack one or two hands as ``layout`` says (`dexbench.metrics.layout`): each its
    palm/wrist point, then its fingertips. ``finger_contact`` is per link group (palm, thumb,
    index, middle, ring, little): in contact with the first object. The ``object_*`` fields
    are the first object, ``objects_*`` every object (K). ``extra`` holds a family's own per-step
    quantities (`FamilyHooks.extra_state`, e.g. Conveyor's belt contacts), scalars by name.

    Batch axes: a state may stack B environments; then every array field carries a leading
    (B,) axis and the scalar fields (``step``, ``frame``, ``pregrasp``, ``object_lift``, ...) are
    (B,) arrays. Family rules (``FamilyHooks.failure``) are written for either form; the reward
    modules read one environment's state.
    """

    step: int  # control steps since reset; the reference frame compared is ``frame``
    frame: int
    pregrasp: bool
    object_pos: np.ndarray  # (3,)
    object_quat: np.ndarray  # (4,)
    ref_object_pos: np.ndarray  # (3,)
    ref_object_quat: np.ndarray  # (4,)
    keypoints: np.ndarray  # (M, 3)
    ref_keypoints: np.ndarray  # (M, 3)
    finger_contact: np.ndarray  # (6,) bool
    object_lift: float  # m, object height above its start height
    ref_object_lift: float  # m, reference object height above its start height
    object_table_contact: bool
    layout: KeypointLayout | None = None  # which keypoint is which; None: one hand, wrist first
    objects_pos: np.ndarray | None = None  # (K, 3) every object
    objects_quat: np.ndarray | None = None  # (K, 4)
    objects_vel: np.ndarray | None = None  # (K, 6) linear then angular velocity
    ref_objects_pos: np.ndarray | None = None  # (K, 3) every object's reference at ``frame``
    ref_objects_quat: np.ndarray | None = None  # (K, 4)
    extra: Mapping[str, Any] = field(default_factory=dict)  # the family's own (see above)
    # Filled only when a reward module asks for them (``RewardModule.needs``):
    contacts: Any = None  # dexbench.contacts.Contacts of this step ("contacts")
    ref_contacts: Any = None  # reference contacts at this frame, same type ("ref_contacts")
    ref_tip_distance: Any = None  # (M−1,) reference fingertip–object surface distance, m
    tip_links: Any = None  # (M−1,) link group of each fingertip keypoint
    object_com: Any = None  # (3,) object centre of mass, world, m
    object_scale: float = 0.1  # m, the object's bounding radius (torque scale)

    @property
    def n_hands(self) -> int:
        """Hands stacked in ``keypoints``."""
        return 1 if self.layout is None else self.layout.n_hands

    def keypoint_layout(self) -> KeypointLayout:
        """``layout``, or one hand (wrist first) when the state has none."""
        return self.layout or KeypointLayout.stacked(self.keypoints.shape[-2])


def stack_states(states: list[StepState]) -> StepState:
    """B states as one batch `StepState` (every field gains a leading (B,) axis; ``extra``
    stacked per key; ``layout`` of the first, which all must share)."""
    first = states[0]
    if any(s.layout != first.layout for s in states):
        raise ValueError("states with different keypoint layouts cannot be stacked")
    out = {}
    for name in first.__dataclass_fields__:
        values = [getattr(s, name) for s in states]
        if name == "layout":
            out[name] = first.layout
        elif name == "extra":
            out[name] = {k: np.stack([np.asarray(v[k]) for v in values]) for k in first.extra}
        elif any(v is None for v in values):
            out[name] = None
        elif name in ("contacts", "ref_contacts"):
            out[name] = values  # per-state contact lists (variable length)
        else:
            out[name] = np.stack([np.asarray(v) for v in values])
    return StepState(**out)


#: The old name of `StepState` (reward modules written before the seam).
StepContext = StepState


class RewardModule:
    """Base class: subclasses set ``name`` and implement ``__call__``. ``needs`` lists the optional
    context the environment must compute for it: ``"contacts"``, ``"ref_contacts"``."""

    name: str = ""
    needs: frozenset = frozenset()

    def reset(self, ctx: StepState) -> None:  # noqa: B027 - optional hook
        """Called at the start of an episode with the initial context."""

    def __call__(self, ctx: StepState) -> tuple[float, dict[str, float]]:
        raise NotImplementedError


REWARDS: dict[str, Callable[..., RewardModule]] = {}


def register_reward(name: str) -> Callable[[type], type]:
    """Class decorator: make a reward module available under ``name`` in reward specs."""

    def wrap(cls: type) -> type:
        cls.name = name
        REWARDS[name] = cls
        return cls

    return wrap
