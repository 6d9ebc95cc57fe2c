"""Robot hands as data (`HandSpec`) and the registry of supported hands.

Adding a hand: write a `HandSpec` in a new module of this package and add one line to
``_HANDS`` (and its name to ``dexbench.task_id.KNOWN_HANDS``, which registration reads without
importing MuJoCo).
"""

from __future__ import annotations

import importlib

from dexbench.assets.hands.spec import LINK_GROUPS, HandSpec, Keypoint
from dexbench.errors import AssetError
from dexbench.task_id import KNOWN_HANDS

__all__ = ["HandSpec", "Keypoint", "LINK_GROUPS", "get_hand", "HAND_NAMES"]

#: hand name → "module:attribute" of its `HandSpec` (imported on first use).
_HANDS = {
    "adroit": "adroit:ADROIT",
    "adroit_left": "adroit:ADROIT_LEFT",
    "shadow": "shadow:SHADOW",
    "shadow_left": "shadow:SHADOW_LEFT",
    "allegro": "allegro:ALLEGRO",
    "allegro_left": "allegro:ALLEGRO_LEFT",
    "leap": "leap:LEAP",
    "robotiq": "robotiq:ROBOTIQ",
    "panda": "panda:PANDA",
}
HAND_NAMES = tuple(_HANDS)
assert HAND_NAMES == KNOWN_HANDS, "dexbench.task_id.KNOWN_HANDS must list the same hands"


def get_hand(name: str) -> HandSpec:
    """The `HandSpec` called ``name`` (raises `AssetError` naming the valid hands)."""
    target = _HANDS.get(name)
    if target is None:
        raise AssetError(f"unknown hand {name!r}: choose one of {', '.join(HAND_NAMES)}")
    module, attr = target.split(":")
    return getattr(importlib.import_module(f"dexbench.assets.hands.{module}"), attr)
