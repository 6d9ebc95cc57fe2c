"""`HandSpec`: a robot hand described as data.

A hand is a model source plus the names DexBench needs: the joints in reference order, the
actuator gains, the keypoints (palm, then thumb, index, middle, ring, little fingertips) and which
collision geoms belong to which finger. `build(spec)` puts the hand into a scene being composed.
"""

from __future__ import annotations

import importlib.util
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import mujoco

from dexbench.errors import AssetError

#: Link groups used for contact bookkeeping, in keypoint order after the palm.
LINK_GROUPS = ("palm", "thumb", "index", "middle", "ring", "little")


@dataclass(frozen=True)
class Keypoint:
    """A point rigidly attached to a body: ``pos`` (m) in that body's frame."""

    body: str
    pos: tuple[float, float, float] = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class HandSpec:
    """A robot hand (or gripper) with its mount.

    Attributes:
        name: registry name (``adroit``).
        side: ``right`` or ``left``.
        model: callable returning a fresh ``mujoco.MjSpec`` of the hand alone (mount included).
        joints: joint names in the order of ``Reference.robot_qpos[name]`` columns.
        joint_ranges: overrides of joint limits (rad or m), e.g. widened virtual arm joints.
        kp, kv: position-servo gains per joint (N/m or N·m/rad; N·s/m or N·m·s/rad).
        force_limits: symmetric actuator force limit per joint (absent = unlimited).
        keypoints: palm then fingertips (MANO order thumb, index, middle, ring, little).
        geom_groups: geom-name prefix → index into ``LINK_GROUPS``.
        home_qpos: a neutral pose, joint order as ``joints``.
    """

    name: str
    side: str
    model: Callable[[], mujoco.MjSpec]
    joints: tuple[str, ...]
    kp: dict[str, float]
    kv: dict[str, float] = field(default_factory=dict)
    joint_ranges: dict[str, tuple[float, float]] = field(default_factory=dict)
    force_limits: dict[str, float] = field(default_factory=dict)
    keypoints: tuple[Keypoint, ...] = ()
    geom_groups: dict[str, int] = field(default_factory=dict)
    home_qpos: tuple[float, ...] = ()
    root_body: str = ""
    version: int = 0

    @property
    def nq(self) -> int:
        return len(self.joints)


def package_file(package: str, relative: str, hint: str) -> Path:
    """Path of a data file shipped inside an installed package, without importing it."""
    found = importlib.util.find_spec(package)
    if found is None or not found.submodule_search_locations:
        raise AssetError(f"package {package!r} is not installed: {hint}")
    path = Path(list(found.submodule_search_locations)[0]) / relative
    if not path.is_file():
        raise AssetError(f"{path} is missing from the installed {package}: {hint}")
    return path
