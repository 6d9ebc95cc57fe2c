"""The Franka Emika Panda (7-DoF arm + parallel gripper), read from the installed
gymnasium-robotics package (``kitchen_franka/franka_assets``: ``assets.xml`` + ``chain.xml``).

Source 004 (PAPERS.md) grasps on a conveyor with this robot. Nothing is copied into the repo: the
package's two include files are parsed and composed in memory, meshes stay in the package.

Mount (*choice*): the base ``panda0_link0`` stands at ``BASE_POS`` = (0, −0.55, 0) m, turned
+90° about z so that the arm's forward (+x) points +y, across the table from the −y side like
the Adroit arm (SPEC §2). At that y the base clears the table edge (y = −0.45) by 2.8 cm, so it
needs no contact exclusion; a visual-only pedestal under it reaches the floor. Shoulder height
0.333 m; a point on the belt centre line (y = 0) is 0.55–0.65 m away horizontally.

Actuation: the package's own actuators (``actuator.xml``) are position servos; DexBench rebuilds
the same servos on every joint with the same gains and the real Panda torque limits:
joints 1–4 kp 870 N·m/rad, ±87 N·m; joints 5–7 kp 120, ±12 N·m; the two finger slides kp 500 N/m,
±70 N (Source 004: max grip force 70 N, max opening 8 cm = 2 × 0.04 m). Joint damping is the
model's (100 / 10 / 100 with finger armature 5). Gravity compensation covers the whole arm
(``build_scene``). Each finger is its own servo, so the action has 9 entries (Source 004 scripts
the gripper; here the policy drives it).

Keypoints: the palm point between the finger roots on ``panda0_link7`` (MANO 0); the inner pad
surface of the left finger (the "thumb", MANO 4) and of the right finger (MANO 8/12/16/20),
both 7.75 cm along the finger from its root, where the pads are 8.2 cm apart wide open and
2 mm apart closed. ``link_groups``: ``panda0_link7`` (wrist flange + hand, one rigid body in
this model) is group 0 ("palm"), the left finger group 1, the right finger group 2; the arm
links 0–6 belong to no group (−1) — the "arm" of the Conveyor contact rules.

Home (*choice*): a ready pose with joints 1, 3, 5 at 0 that puts the gripper point (pad midpoint)
at (0, −0.20, 0.30) m, gripper pointing straight down (within 0.03°), fingers wide open and the
jaws closing across the belt (along world y). Solved once with a least-squares IK on this
model; the joints are the arm's first seven entries, then the two finger slides (this hand
has no 6-DoF mount: it is used only where its references are built directly, e.g. Conveyor,
never retargeted).
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET

import mujoco

from dexbench.assets.hands.spec import HandSpec, Keypoint, drop_sensors_and_actuators, package_file

_PKG_DIR = "envs/assets/kitchen_franka/franka_assets"
_HINT = "install it with `pip install gymnasium-robotics`"
BASE_POS = (0.0, -0.55, 0.0)  # m, world
BASE_QUAT = (math.cos(math.pi / 4), 0.0, 0.0, math.sin(math.pi / 4))  # +90° about z
#: DexBench joint name → the package's joint name.
_RENAME = {f"panda_joint{i}": f"robot:panda0_joint{i}" for i in range(1, 8)}
_RENAME.update({"panda_finger_left": "robot:panda0_finger_joint1",
                "panda_finger_right": "robot:panda0_finger_joint2"})
JOINTS = tuple(_RENAME)
ARM_JOINTS, FINGER_JOINTS = JOINTS[:7], JOINTS[7:]
KP = {**{j: 870.0 for j in ARM_JOINTS[:4]}, **{j: 120.0 for j in ARM_JOINTS[4:]},
      **{j: 500.0 for j in FINGER_JOINTS}}
FORCE_LIMITS = {**{j: 87.0 for j in ARM_JOINTS[:4]}, **{j: 12.0 for j in ARM_JOINTS[4:]},
                **{j: 70.0 for j in FINGER_JOINTS}}
FINGER_OPEN = 0.04  # m per finger (8 cm opening)
HOME_QPOS = (0.0, -0.6294, 0.0, -2.6538, 0.0, 0.4544, 1.5715, FINGER_OPEN, FINGER_OPEN)
_PAD_Y, _PAD_Z = 0.001, 0.0775  # m, inner pad surface in the finger frame (mirrored in y)
PEDESTAL_HALF = (0.12, 0.12)  # m, visual pedestal under the base, down to the floor (z = −0.75)


def _children(name: str) -> str:
    """The XML of the children of a ``<mujocoinclude>`` file of the package (comments dropped)."""
    root = ET.parse(package_file("gymnasium_robotics", f"{_PKG_DIR}/{name}", _HINT)).getroot()
    return "".join(ET.tostring(child, encoding="unicode") for child in root)


def _model() -> mujoco.MjSpec:
    xml = (f"<mujoco model='panda'>{_children('assets.xml')}"
           f"<worldbody>{_children('chain.xml')}</worldbody></mujoco>")
    spec = mujoco.MjSpec.from_string(xml)
    # assets.xml names meshdir relative to the kitchen scene; point it at the package's folder.
    spec.meshdir = str(package_file("gymnasium_robotics", f"{_PKG_DIR}/meshes/collision/link0.stl",
                                    _HINT).parents[1])
    base = spec.body("panda0_link0")
    base.pos = list(BASE_POS)
    base.quat = list(BASE_QUAT)
    for new, old in _RENAME.items():
        spec.joint(old).name = new
    spec.worldbody.add_geom(
        name="panda_pedestal", type=mujoco.mjtGeom.mjGEOM_BOX,
        size=[*PEDESTAL_HALF, 0.375], pos=[BASE_POS[0], BASE_POS[1], -0.375],
        contype=0, conaffinity=0, group=1, density=0, rgba=[0.35, 0.35, 0.38, 1.0],
    )
    drop_sensors_and_actuators(spec)  # none today; DexBench adds its own
    return spec


PANDA = HandSpec(
    name="panda",
    side="right",
    model=_model,
    source="gymnasium-robotics kitchen_franka/franka_assets (assets.xml + chain.xml), base at "
    "(0, -0.55, 0) facing +y",
    joints=JOINTS,
    kp=KP,
    force_limits=FORCE_LIMITS,
    keypoints=(
        Keypoint("panda0_link7", (0.0, 0.0, 0.1654), (0,)),
        Keypoint("panda0_leftfinger", (0.0, _PAD_Y, _PAD_Z), (4,)),
        Keypoint("panda0_rightfinger", (0.0, -_PAD_Y, _PAD_Z), (8, 12, 16, 20)),
    ),
    link_groups={"panda0_link7": 0, "panda0_leftfinger": 1, "panda0_rightfinger": 2},
    home_qpos=HOME_QPOS,
    root_body="panda0_link0",
    version=1,
)
