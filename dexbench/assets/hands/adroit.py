"""The Adroit hand on its 6-DoF arm, read from the installed gymnasium-robotics package.

Frame (SPEC §2): arm base ``forearm`` at (0, −0.7, 0.2), euler (−1.57, 0, 3.14); the palm faces
−z at the zero pose. The DexYCB-derived references use this frame and this joint order.

Actuation (*choice*, SPEC §2 and shared/README "measured facts"):
- the 6 arm joints are virtual: their ranges are widened to cover every DexYCB-derived
  reference, and they are driven by stiff position servos (slides kp 5000 N/m, hinges kp
  1500 N·m/rad) with gravity compensation on the whole robot, so ``ctrl`` is the joint target;
- the arm servos' forces are limited to ±300 N (slides, as DexBench's virtual mount) and
  ±150 N·m (hinges: they pivot about the forearm base, 0.43 m behind the palm, so 300 N at the
  palm is about 130 N·m). Unlimited, a random target jump of the full range (±3.2 rad) gave
  torques of thousands of N·m that flung the hand at up to ~200 m/s and the object spinning fast
  enough (≳ 100 rad/s) for MuJoCo's explicit Euler step of its gyroscopic term to diverge
  ("Nan, Inf or huge value in QACC"). Replaying the built-in references stays under both limits
  (peaks 80 N, 123 N·m);
- the 24 hand joints are position servos with kp = 10 (stock Adroit: 1, too weak to hold the
  heavier YCB objects), force limit ±5;
- WRJ1's upper limit is widened from 0.175 to 0.44 rad (the references reach 0.436).

The left hand ``adroit_left`` (`ADROIT_LEFT`) is DexBench's own construction: the same installed
XML, read with MjSpec and reflected element by element through the world plane x = 0 (nothing is
copied into the repository). With S = diag(−1, 1, 1), every position p (bodies, inertial frames,
joints, geoms incl. ``fromto``, sites, cameras, lights, frames) becomes S p; every orientation R
becomes S R S, i.e. the quaternion (w, x, y, z) → (w, x, −y, −z) (euler / axisangle / xyaxes /
zaxis are resolved to quaternions first with the model's compiler settings); a full inertia
tensor I becomes S I S; slide axes a → S a and hinge axes a → −S a (a reflection reverses the
sense of rotation: S R(a, θ) S = R(−S a, θ)), so the same joint values give the mirror-image pose
and joint ranges, limits, servos, tendons and contact pairs stay as they are. Mesh geoms are
mirrored with a negative x mesh scale (MuJoCo accepts it: it mirrors the vertices and flips the
face winding, so the normals still point out). Body and joint names and the keypoint bodies are
the right hand's; keypoint offsets become S p. The forearm base stays at (0, −0.7, 0.2) — its own
mirror image — so the two arms share a base point. FK(adroit_left, q) = S · FK(adroit, q) holds
to rounding (tests/test_hands.py), which `dexbench.references.retarget.for_hand` uses: the mirror
of a reference's Adroit joint trajectory is that same trajectory on ``adroit_left``
(`MIRROR_OF`).
"""

from __future__ import annotations

import functools
from dataclasses import replace

import mujoco
import numpy as np

from dexbench.assets.hands.spec import HandSpec, Keypoint, drop_sensors_and_actuators, package_file
from dexbench.errors import AssetError

JOINTS = (
    "ARTx ARTy ARTz ARRx ARRy ARRz WRJ1 WRJ0 FFJ3 FFJ2 FFJ1 FFJ0 MFJ3 MFJ2 MFJ1 MFJ0 "
    "RFJ3 RFJ2 RFJ1 RFJ0 LFJ4 LFJ3 LFJ2 LFJ1 LFJ0 THJ4 THJ3 THJ2 THJ1 THJ0"
).split()
ARM_SLIDES = ("ARTx", "ARTy", "ARTz")
ARM_HINGES = ("ARRx", "ARRy", "ARRz")

#: Widened virtual-arm ranges (m, rad): the DexYCB-derived references span
#: ARTx −0.59..0.31, ARTy −0.18..0.50, ARTz −0.39..0.86, ARR* up to 3.07 rad.
ARM_RANGES = {
    "ARTx": (-0.75, 0.5),
    "ARTy": (-0.35, 0.7),
    "ARTz": (-0.55, 1.0),
    "ARRx": (-3.2, 3.2),
    "ARRy": (-3.2, 3.2),
    "ARRz": (-3.2, 3.2),
    "WRJ1": (-0.524, 0.44),
}
SLIDE_KP, HINGE_KP, FINGER_KP = 5000.0, 1500.0, 10.0
FINGER_FORCE_LIMIT = 5.0
#: Arm servo force limits (N on the slides, N·m on the hinges), *choice*: see the module doc.
ARM_FORCE_LIMITS = {"slide": 300.0, "hinge": 150.0}

#: The data's fingertip points lie 2 mm (fingers) / 3.5 mm (thumb) below the model's tip sites:
#: both sit at z = 0.024 m in the distal body frame.
_TIP_Z = 0.024


def _model() -> mujoco.MjSpec:
    """A fresh copy of the robot-only spec (callers edit it): the stock file is read and pruned
    once per process (50 ms: each ``MjSpec.delete`` is slow), then copied (0.3 ms)."""
    return _pruned_model().copy()


@functools.cache
def _pruned_model() -> mujoco.MjSpec:
    xml = package_file(
        "gymnasium_robotics",
        "envs/assets/adroit_hand/adroit_relocate.xml",
        "install it with `pip install gymnasium-robotics`",
    )
    spec = mujoco.MjSpec.from_file(str(xml))
    # Keep only the robot: drop the stock scene (table, ball, target, mocap, cameras, lights).
    for name in ("Object", "vive_tracker", "table"):
        spec.delete(spec.body(name))
    spec.delete(spec.site("target"))
    spec.delete(spec.geom("ground"))
    for cam in list(spec.cameras):
        spec.delete(cam)
    for light in list(spec.lights):
        spec.delete(light)
    drop_sensors_and_actuators(spec)  # DexBench adds its own actuators (see module doc)
    return spec


ADROIT = HandSpec(
    name="adroit",
    side="right",
    model=_model,
    joints=tuple(JOINTS),
    kp={
        j: (SLIDE_KP if j in ARM_SLIDES else HINGE_KP if j in ARM_HINGES else FINGER_KP)
        for j in JOINTS
    },
    joint_ranges=ARM_RANGES,
    force_limits={**{j: ARM_FORCE_LIMITS["slide"] for j in ARM_SLIDES},
                  **{j: ARM_FORCE_LIMITS["hinge"] for j in ARM_HINGES},
                  **{j: FINGER_FORCE_LIMIT for j in JOINTS[6:]}},
    source="gymnasium-robotics adroit_hand/adroit_relocate.xml (stock scene removed)",
    keypoints=(Keypoint("palm", mano=(0,)),)
    + tuple(Keypoint(f"{f}distal", (0.0, 0.0, _TIP_Z), (m,))
            for f, m in (("th", 4), ("ff", 8), ("mf", 12), ("rf", 16), ("lf", 20))),
    aux_keypoints=tuple(Keypoint(f"{f}middle", mano=(m,))
                        for f, m in (("th", 3), ("ff", 6), ("mf", 10), ("rf", 14), ("lf", 18))),
    link_groups={"palm": 0, "wrist": 0, "lfmetacarpal": 0, "th": 1, "ff": 2, "mf": 3, "rf": 4,
                 "lf": 5},
    home_qpos=tuple(0.0 for _ in JOINTS),
    root_body="forearm",
    version=1,
)


# ---------------------------------------------------------------------------- the left hand
#: The reflection through the world plane x = 0.
FLIP = np.array([-1.0, 1.0, 1.0])
_QUAT = mujoco.mjtOrientation.mjORIENTATION_QUAT


def _flip_quat(spec: mujoco.MjSpec, element, quat: str = "quat", alt: str = "alt") -> None:
    """Orientation R → S R S, resolving an alternative orientation to a quaternion first."""
    orientation = getattr(element, alt)
    q = np.asarray(getattr(element, quat), float)
    if orientation.type != _QUAT:
        compiler = element.compiler or spec.compiler
        q = np.asarray(spec.resolve_orientation(compiler.degree, compiler.eulerseq, orientation))
        orientation.type = _QUAT
    setattr(element, quat, (q * np.array([1.0, 1.0, -1.0, -1.0])).tolist())


def _flip_pos(element, attr: str = "pos") -> None:
    setattr(element, attr, (np.asarray(getattr(element, attr), float) * FLIP).tolist())


def _flip_fromto(element) -> None:
    ft = np.asarray(element.fromto, float)
    if np.isfinite(ft[0]):  # NaN: not given
        element.fromto = (ft * np.tile(FLIP, 2)).tolist()


def mirror_spec(spec: mujoco.MjSpec) -> mujoco.MjSpec:
    """Reflect a robot spec in place through the world plane x = 0 (see the module docstring).

    Raises `AssetError` for elements this reflection does not handle (ball/free joints, height
    fields, equality constraints, flexes, skins, actuators, sensors).
    """
    unsupported = [kind for kind, items in (
        ("equality constraints", spec.equalities), ("flexes", spec.flexes), ("skins", spec.skins),
        ("actuators", spec.actuators), ("sensors", spec.sensors),
        ("height fields", spec.hfields)) if len(items)]
    unsupported += [f"{j.type.name} joint {j.name}" for j in spec.joints
                    if j.type not in (mujoco.mjtJoint.mjJNT_HINGE, mujoco.mjtJoint.mjJNT_SLIDE)]
    if unsupported:
        raise AssetError(f"cannot mirror {spec.modelname}: {', '.join(unsupported)}")
    for body in spec.bodies:
        _flip_pos(body)
        _flip_quat(spec, body)
        _flip_pos(body, "ipos")
        _flip_quat(spec, body, "iquat", "ialt")
        inertia = np.asarray(body.fullinertia, float)  # (xx, yy, zz, xy, xz, yz)
        if np.isfinite(inertia[0]):
            body.fullinertia = (inertia * np.array([1, 1, 1, -1, -1, 1.0])).tolist()
    for frame in spec.frames:
        _flip_pos(frame)
        _flip_quat(spec, frame)
    for joint in spec.joints:
        _flip_pos(joint)
        axis = np.asarray(joint.axis, float) * FLIP
        joint.axis = (-axis if joint.type == mujoco.mjtJoint.mjJNT_HINGE else axis).tolist()
    for element in list(spec.geoms) + list(spec.sites):
        _flip_pos(element)
        _flip_quat(spec, element)
        _flip_fromto(element)
    for camera in spec.cameras:
        _flip_pos(camera)
        _flip_quat(spec, camera)
    for light in spec.lights:
        _flip_pos(light)
        _flip_pos(light, "dir")
    for mesh in spec.meshes:  # a mesh's vertices are in its geom's frame: mirror them there
        if np.any(np.asarray(mesh.refpos)) or np.any(np.asarray(mesh.refquat) != [1, 0, 0, 0]):
            raise AssetError(f"cannot mirror mesh {mesh.name}: it has a reference frame")
        _flip_pos(mesh, "scale")
    return spec


def _flip_keypoint(k: Keypoint) -> Keypoint:
    return replace(k, pos=tuple(float(v) for v in np.asarray(k.pos) * FLIP))


def _left_model() -> mujoco.MjSpec:
    """A fresh copy of the mirrored spec (mirrored once per process)."""
    return _mirrored_model().copy()


@functools.cache
def _mirrored_model() -> mujoco.MjSpec:
    return mirror_spec(_model())


ADROIT_LEFT = replace(
    ADROIT,
    name="adroit_left",
    side="left",
    model=_left_model,
    source="gymnasium-robotics adroit_hand/adroit_relocate.xml mirrored through x = 0 by DexBench",
    keypoints=tuple(_flip_keypoint(k) for k in ADROIT.keypoints),
    aux_keypoints=tuple(_flip_keypoint(k) for k in ADROIT.aux_keypoints),
)
#: Hands built as the exact mirror image of another: same joints, FK(left, q) = S · FK(right, q).
MIRROR_OF = {"adroit_left": "adroit"}
