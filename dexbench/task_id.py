"""Task ids (SPEC §7): ``DexBench/<Family>-<object>[-<reference>][-<hand>]-v<N>``.

Parts are separated by ``-`` and use only ``[A-Za-z0-9_]``. Omitting the reference means the
object's canonical built-in reference (``builtin``); omitting the hand means ``adroit``. This
module is import-light: it is used while registering thousands of ids.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from dexbench.errors import UnknownTaskError

NAMESPACE = "DexBench"
DEFAULT_REFERENCE = "builtin"
DEFAULT_HAND = "adroit"
KNOWN_HANDS = ("adroit", "adroit_left", "shadow", "shadow_left", "allegro", "allegro_left", "leap",
               "robotiq", "panda")
#: Multi-finger hands (every family); the arm-and-gripper robots join only where listed.
DEXTEROUS_HANDS = tuple(h for h in KNOWN_HANDS if h != "panda")
#: Families whose ids always name the hand, default included: there it names a two-hand model
#: (``Bimanual-mustard-carry-adroit-v2`` is the Adroit pair, ``adroit`` + ``adroit_left``).
HAND_NAMED_FAMILIES = ("Bimanual",)
_PART = re.compile(r"^[A-Za-z0-9_]+$")
_VERSION = re.compile(r"^v(\d+)$")


@dataclass(frozen=True)
class TaskId:
    """The parts of a task id."""

    family: str
    object: str
    reference: str = DEFAULT_REFERENCE
    hand: str = DEFAULT_HAND
    version: int = 0

    def __str__(self) -> str:
        parts = [self.family, self.object]
        if self.reference != DEFAULT_REFERENCE:
            parts.append(self.reference)
        if self.hand != DEFAULT_HAND or self.family in HAND_NAMED_FAMILIES:
            parts.append(self.hand)
        return f"{NAMESPACE}/{'-'.join(parts)}-v{self.version}"

    @property
    def name(self) -> str:
        """The id without the namespace."""
        return str(self).split("/", 1)[1]


def parse_task_id(task_id: str, hands: tuple[str, ...] = KNOWN_HANDS) -> TaskId:
    """Parse a task id (with or without the ``DexBench/`` namespace)."""
    name = task_id.split("/", 1)[1] if task_id.startswith(NAMESPACE + "/") else task_id
    parts = name.split("-")
    bad = UnknownTaskError(
        f"{task_id!r} is not a DexBench task id: write "
        "DexBench/<Family>-<object>[-<reference>][-<hand>]-v<N>, e.g. DexBench/Relocate-mustard-v2 "
        "(`dexbench list` prints them all)"
    )
    if len(parts) < 3 or not all(_PART.match(p) for p in parts[:-1]):
        raise bad
    version = _VERSION.match(parts[-1])
    if version is None:
        raise bad
    family, obj, rest = parts[0], parts[1], parts[2:-1]
    hand = DEFAULT_HAND
    if rest and rest[-1] in hands:
        hand = rest.pop()
    if len(rest) > 1:
        raise UnknownTaskError(
            f"{task_id!r}: unknown hand {rest[-1]!r}: choose one of {', '.join(hands)} "
            "(or drop it for adroit)"
        ) if len(rest) == 2 else bad
    reference = rest[0] if rest else DEFAULT_REFERENCE
    return TaskId(family, obj, reference, hand, int(version.group(1)))
