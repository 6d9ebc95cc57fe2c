"""`HandSpec`: a robot hand described as data.

A hand is a model source plus the names DexBench needs: the joints in reference order, which of them
DexBench drives with its own position servos (the rest keep the model's own actuators), the
keypoints (palm/wrist then fingertips) with their MANO correspondence, and which bodies belong to
which finger for contact bookkeeping. `dexbench.assets.scene.build_scene` composes it into a scene.

Keypoints (SPEC §3): ``keypoints`` are the points an environment tracks — the palm/wrist point
first, then one point per fingertip the hand has, in MANO finger order (thumb, index, middle, ring,
little). ``Keypoint.mano`` lists the MANO joint indices (0 = wrist, 4/8/12/16/20 = thumb/index/
middle/ring/little tips) whose mean the point corresponds to: a parallel gripper's second pad is
the mean of the four non-thumb fingertips. ``aux_keypoints`` are intermediate joints used only
when retargeting from full human hands.
"""

from __future__ import annotations

import importlib.util
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import mujoco

from dexbench.errors import AssetError
from dexbench.metrics.layout import LINK_GROUPS, KeypointLayout

#: MANO joint index of the wrist and of each fingertip (thumb, index, middle, ring, little).
MANO_WRIST = 0
MANO_TIPS = (4, 8, 12, 16, 20)


@dataclass(frozen=True)
class Keypoint:
    """A point rigidly attached to a body: ``pos`` (m) in that body's frame.

    ``mano``: MANO joint indices whose mean this point corresponds to (retargeting targets).
    """

    body: str
    pos: tuple[float, float, float] = (0.0, 0.0, 0.0)
    mano: tuple[int, ...] = ()


@dataclass(frozen=True)
class HandSpec:
    """A robot hand (or gripper) with its mount.

    Attributes:
        name: registry name (``adroit``, ``shadow_left``, ...); the id's ``<hand>`` part.
        side: ``right`` or ``left``.
        model: callable returning a fresh ``mujoco.MjSpec`` of the hand alone, mount included.
        source: where the model comes from (for task cards and error messages).
        joints: every robot joint, in the order of ``Reference.robot_qpos[name]`` columns; the
            first six are the arm/mount (3 translations, then 3 rotations).
        servo_joints: joints DexBench drives with its own position servos (``A_<joint>``, gains
            ``kp``/``kv``); ``None`` means all of ``joints``. Other joints keep the model's
            actuators, which come after the servos in the action vector.
        joint_ranges: overrides of joint limits (rad or m), e.g. widened virtual arm joints.
        kp, kv: servo gains per servo joint (N/m or N·m/rad; N·s/m or N·m·s/rad).
        force_limits: symmetric servo force limit per joint (absent = unlimited).
        keypoints: tracked points: palm/wrist, then fingertips in MANO finger order.
        aux_keypoints: extra points (intermediate joints) used only by retargeting.
        link_groups: body-name prefix → index into ``LINK_GROUPS`` (longest prefix wins).
        couplings: joint → (driver joint, ratio): kinematically coupled joints (q = ratio ·
            q_driver) that retargeting does not optimise.
        home_qpos: a neutral pose, joint order as ``joints``.
        root_body: the body whose subtree is the robot (gravity compensation applies to it).
        version: bump when anything that changes the physics or the keypoints changes.
        extra_roots: further robot root bodies (a second hand).
        parts: for a two-hand robot, its (right, left) single-hand specs (see ``bimanual.py``).
    """

    name: str
    side: str
    model: Callable[[], mujoco.MjSpec]
    joints: tuple[str, ...]
    kp: dict[str, float]
    source: str = ""
    servo_joints: tuple[str, ...] | None = None
    kv: dict[str, float] = field(default_factory=dict)
    joint_ranges: dict[str, tuple[float, float]] = field(default_factory=dict)
    force_limits: dict[str, float] = field(default_factory=dict)
    keypoints: tuple[Keypoint, ...] = ()
    aux_keypoints: tuple[Keypoint, ...] = ()
    link_groups: dict[str, int] = field(default_factory=dict)
    couplings: dict[str, tuple[str, float]] = field(default_factory=dict)
    home_qpos: tuple[float, ...] = ()
    root_body: str = ""
    version: int = 0
    extra_roots: tuple[str, ...] = ()
    parts: tuple[HandSpec, ...] = ()

    @property
    def nq(self) -> int:
        return len(self.joints)

    @property
    def servos(self) -> tuple[str, ...]:
        """Joints with a DexBench servo, in action order."""
        return self.joints if self.servo_joints is None else self.servo_joints

    @property
    def fingers(self) -> tuple[str, ...]:
        """Link-group names of the tracked fingertips (``thumb``, ``index``, ...)."""
        names = []
        for kp in self.keypoints[1:]:
            tips = [MANO_TIPS.index(i) for i in kp.mano if i in MANO_TIPS]
            names.append("+".join(LINK_GROUPS[1 + t] for t in tips))
        return tuple(names)

    def keypoint_layout(self) -> KeypointLayout:
        """Which keypoint is which (`dexbench.metrics.layout`): the hands in ``parts`` order
        (one block each, wrist first), each fingertip's link group from its first MANO joint."""
        n_hands = max(1, len(self.parts))
        groups = tuple(1 + MANO_TIPS.index(kp.mano[0]) if kp.mano and kp.mano[0] in MANO_TIPS
                       else 0 for kp in self.keypoints)
        per = len(groups) // n_hands
        layout = KeypointLayout.stacked(len(groups), n_hands, groups[:per])
        if layout.group != groups:
            raise AssetError(f"hand {self.name!r}: its hands' keypoints differ in layout")
        return layout

    def link_group(self, body: str) -> int:
        """Link group of a body (-1 when it belongs to no finger or palm)."""
        best, group = -1, -1
        for prefix, g in self.link_groups.items():
            if body.startswith(prefix) and len(prefix) > best:
                best, group = len(prefix), g
        return group


def package_file(package: str, relative: str, hint: str) -> Path:
    """Path of a data file shipped inside an installed package, without importing it."""
    found = importlib.util.find_spec(package)
    if found is None or not found.submodule_search_locations:
        raise AssetError(f"package {package!r} is not installed: {hint}")
    path = Path(list(found.submodule_search_locations)[0]) / relative
    if not path.is_file():
        raise AssetError(f"{path} is missing from the installed {package}: {hint}")
    return path


def drop_sensors_and_actuators(spec: mujoco.MjSpec) -> None:
    """Delete the model's own sensors and actuators: DexBench adds its own position servos and
    reads contacts itself (Adroit, Panda)."""
    for element in list(spec.sensors) + list(spec.actuators):
        spec.delete(element)
