"""Which keypoint is which: the one description of a task's keypoint layout.

A task's keypoints stack one or two hands (right, then left), each hand its wrist/palm point first
and then its fingertips in MANO finger order (thumb, index, middle, ring, little; a hand with
fewer fingers has fewer). Rewards, metrics, the environment and the oracle all split keypoints
through a `KeypointLayout` instead of recomputing the split.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: Link groups, the ``group`` codes of `KeypointLayout`: 0 = palm/wrist, then the fingers.
LINK_GROUPS = ("palm", "thumb", "index", "middle", "ring", "little")


@dataclass(frozen=True)
class KeypointLayout:
    """Per keypoint: its ``hand`` (0 = the right or only hand, 1 = the left) and its link
    ``group`` (index into `LINK_GROUPS`; 0 for the wrist/palm point)."""

    hand: tuple[int, ...]
    group: tuple[int, ...]

    @classmethod
    def stacked(cls, n_keypoints: int, n_hands: int = 1,
                groups: tuple[int, ...] | None = None) -> KeypointLayout:
        """``n_hands`` equal blocks of ``n_keypoints`` keypoints, each wrist first; ``groups``
        are one block's link groups (default: wrist 0, then 1, 2, ... for its fingertips)."""
        if n_hands < 1 or n_keypoints % n_hands:
            raise ValueError(f"{n_keypoints} keypoints do not split into {n_hands} equal hands")
        per = n_keypoints // n_hands
        block = tuple(groups) if groups is not None else tuple(range(per))
        if len(block) != per:
            raise ValueError(f"groups has {len(block)} entries for {per} keypoints per hand")
        return cls(hand=tuple(h for h in range(n_hands) for _ in range(per)), group=block * n_hands)

    def __len__(self) -> int:
        return len(self.hand)

    @property
    def n_hands(self) -> int:
        return max(self.hand) + 1 if self.hand else 1

    @property
    def wrists(self) -> np.ndarray:
        """Indices of the wrist/palm keypoints, one per hand (first of each hand's block)."""
        first = [i for i, h in enumerate(self.hand) if i == 0 or self.hand[i - 1] != h]
        return np.array(first, dtype=int)

    @property
    def tips(self) -> np.ndarray:
        """Indices of the fingertip keypoints (every keypoint but the wrists), in order."""
        return np.setdiff1d(np.arange(len(self.hand)), self.wrists)

    @property
    def tip_groups(self) -> np.ndarray:
        """The link group of each fingertip keypoint (`tips` order)."""
        return np.asarray(self.group, dtype=int)[self.tips]

    def of_hand(self, h: int) -> np.ndarray:
        """Indices of hand ``h``'s keypoints (its wrist first)."""
        return np.flatnonzero(np.asarray(self.hand) == h)


def grasp_contact(finger_contact: np.ndarray) -> np.ndarray:
    """(...,) bool: the thumb and at least one other finger touch the object, from per-link-group
    contact flags (..., 6) in `LINK_GROUPS` order (palm, thumb, index, ...). The one copy of the
    rule (ViViDex's contact condition, SPEC §4) that the metrics, rewards and rules share."""
    fc = np.asarray(finger_contact, dtype=bool)
    return fc[..., 1] & fc[..., 2:].any(axis=-1)
