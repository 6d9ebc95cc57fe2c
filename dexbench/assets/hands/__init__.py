"""Robot hands as data (`HandSpec`) and the registry of supported hands."""

from __future__ import annotations

from dexbench.assets.hands.spec import LINK_GROUPS, HandSpec, Keypoint
from dexbench.errors import AssetError

__all__ = ["HandSpec", "Keypoint", "LINK_GROUPS", "get_hand", "HAND_NAMES"]

HAND_NAMES = ("adroit",)


def get_hand(name: str) -> HandSpec:
    """The `HandSpec` called ``name`` (raises `AssetError` naming the valid hands)."""
    if name == "adroit":
        from dexbench.assets.hands.adroit import ADROIT

        return ADROIT
    raise AssetError(f"unknown hand {name!r}: choose one of {', '.join(HAND_NAMES)}")
