"""Menagerie hand models on DexBench's 6-DoF virtual mount (SPEC §2).

The mount is one body with three slide joints (``mount_x/y/z``, world axes, m) and three hinge
joints (``mount_rx/ry/rz``, applied in that order about the moving axes, rad). The hand is attached
so that, with all mount joints at 0, its wrist keypoint sits at ``HOME_WRIST`` — where the Adroit
palm is at its zero pose — with the fingers pointing +y and the palm facing the table (−z), like
Adroit. The mount's rotations pivot about the wrist keypoint, so mount joints are the wrist pose.

Models come from the ``mujoco-menagerie`` package. Offline, point ``MENAGERIE_ROOT`` at a
Menagerie checkout; when unset and ``../shared/menagerie`` exists beside the checkout, that is used.
"""

from __future__ import annotations

import os
from pathlib import Path

import mujoco
import numpy as np

from dexbench.errors import MenagerieUnavailable
from dexbench.geometry import mj_quat_to_mat

MOUNT_JOINTS = ("mount_x", "mount_y", "mount_z", "mount_rx", "mount_ry", "mount_rz")
HOME_WRIST = (0.0, -0.27, 0.2)  # m, world: the Adroit palm keypoint at its zero pose
#: Mount joint ranges (m, rad) — virtual joints, wide enough for every DexYCB-derived reference.
MOUNT_RANGES = {
    "mount_x": (-0.8, 0.8), "mount_y": (-0.6, 0.9), "mount_z": (-0.25, 0.9),
    "mount_rx": (-3.3, 3.3), "mount_ry": (-3.3, 3.3), "mount_rz": (-3.3, 3.3),
}
MOUNT_KP = {"slide": 5000.0, "hinge": 1500.0}  # as the Adroit arm (N/m, N·m/rad)
#: Servo force limits (N, N·m), *choice*: a strong arm, but one that cannot fling a light hand.
MOUNT_FORCE = {"slide": 300.0, "hinge": 40.0}
MOUNT_DAMPING = 20.0  # N·s/m, N·m·s/rad (Adroit arm joints)
#: Virtual inertia of the mount (kg on the slides, kg·m² on the hinges), *choice*: about what the
#: Adroit arm puts behind its hand. Without it the stiff servos make a light hand (LEAP, Allegro,
#: the gripper) unstable at the 0.0025 s timestep.
MOUNT_ARMATURE = {"slide": 2.0, "hinge": 0.1}
#: Rotation taking a Menagerie hand's own frame (fingers +x, palm normal +z for every supported
#: hand) to DexBench's (fingers +y, palm −z): 180° about (1, 1, 0)/√2.
HAND_TO_MOUNT = (0.0, 0.7071067811865476, 0.7071067811865476, 0.0)
_HINT = (
    "set MENAGERIE_ROOT to a MuJoCo Menagerie checkout (git clone https://github.com/"
    "google-deepmind/mujoco_menagerie), or allow the mujoco-menagerie package to download it "
    "(unset DEXBENCH_OFFLINE, network to github.com); Adroit tasks need neither"
)


def mount_servos() -> dict:
    """``HandSpec`` fields for DexBench's servos on the six mount joints (gains, force limits)."""
    kind = {j: "slide" if i < 3 else "hinge" for i, j in enumerate(MOUNT_JOINTS)}
    return {"servo_joints": MOUNT_JOINTS, "kp": {j: MOUNT_KP[k] for j, k in kind.items()},
            "force_limits": {j: MOUNT_FORCE[k] for j, k in kind.items()}}


def menagerie_root() -> Path | None:
    """``$MENAGERIE_ROOT``, else ``../shared/menagerie`` beside the checkout when present."""
    env = os.environ.get("MENAGERIE_ROOT")
    if env:
        return Path(env).expanduser()
    repo = Path(__file__).resolve().parents[3]
    for base in (repo, Path.cwd()):
        default = base.parent / "shared" / "menagerie"
        if default.is_dir():
            return default
    return None


def offline() -> bool:
    """``DEXBENCH_OFFLINE=1``: never download anything (Menagerie models fail at once)."""
    return os.environ.get("DEXBENCH_OFFLINE", "").strip().lower() in ("1", "true", "yes", "on")


#: Models whose download already failed in this process → the one-line reason. The
#: ``mujoco-menagerie`` downloader retries by itself (about 7 s), so DexBench tries once per process.
_DOWNLOAD_FAILED: dict[str, str] = {}


def _unavailable(robot: str, why: str) -> MenagerieUnavailable:
    return MenagerieUnavailable(f"Menagerie model {robot} unavailable ({why}): {_HINT}")


def menagerie_xml(robot: str, entry: str) -> Path:
    """Path of a Menagerie model's XML (`MenagerieUnavailable` with the fix when it cannot be had).

    Order: ``MENAGERIE_ROOT`` (or ``../shared/menagerie``); the package's cache; one download
    attempt per process unless ``DEXBENCH_OFFLINE=1``.
    """
    try:
        import mujoco_menagerie
    except ImportError:
        raise _unavailable(robot, "the mujoco-menagerie package is not installed") from None
    root = menagerie_root()
    if root is not None:
        try:
            path = mujoco_menagerie.get(robot).xml(entry, mujoco_menagerie.Cache(root=root))
        except Exception as exc:  # the package's MenagerieError / OSError subclasses
            raise _unavailable(robot, f"not under MENAGERIE_ROOT={root}: {_first_line(exc)}") from None
    else:
        path = _from_package_cache(mujoco_menagerie, robot, entry)
    if not Path(path).is_file():
        raise _unavailable(robot, f"{path} is missing")
    return Path(path)


def _from_package_cache(package, robot: str, entry: str) -> Path:
    """The model from the package's cache, downloading it (once per process) when allowed."""
    if robot in _DOWNLOAD_FAILED:
        raise _unavailable(robot, _DOWNLOAD_FAILED[robot])
    info, cache = package.get(robot), package.Cache()
    if not cache.is_cached(info) and offline():
        raise _unavailable(robot, "DEXBENCH_OFFLINE=1 and not in the mujoco-menagerie cache")
    try:
        return info.xml(entry, cache)
    except Exception as exc:
        _DOWNLOAD_FAILED[robot] = f"download failed: {_first_line(exc)}"
        raise _unavailable(robot, _DOWNLOAD_FAILED[robot]) from None


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__


def mounted(xml: Path, root: str, wrist: tuple[str, tuple[float, float, float]],
            hand_to_mount: tuple[float, float, float, float] = HAND_TO_MOUNT) -> mujoco.MjSpec:
    """The hand of ``xml`` with the virtual mount joints added to its root body ``root``.

    ``wrist`` = (body, point in that body's frame, m): the point the mount pivots about, placed at
    ``HOME_WRIST``. ``hand_to_mount``: quaternion (wxyz) from the model's own world frame to the
    mount's. The joints are added to the root body itself (slides along world axes, hinges through
    the wrist point), so the model keeps its own names, defaults and assets.
    """
    spec = mujoco.MjSpec.from_file(str(xml))
    probe = spec.compile()
    data = mujoco.MjData(probe)
    mujoco.mj_kinematics(probe, data)
    body = probe.body(wrist[0]).id
    wrist_w = data.xpos[body] + data.xmat[body].reshape(3, 3) @ np.asarray(wrist[1], float)
    rid = probe.body(root).id
    root_pos, root_mat = data.xpos[rid].copy(), data.xmat[rid].reshape(3, 3).copy()

    to_mount = mj_quat_to_mat(hand_to_mount)
    new_mat = to_mount @ root_mat
    quat = np.empty(4)
    mujoco.mju_mat2Quat(quat, new_mat.ravel())
    root_body = spec.body(root)
    root_body.quat = quat.tolist()
    root_body.pos = (np.asarray(HOME_WRIST) + to_mount @ (root_pos - wrist_w)).tolist()
    pivot = root_mat.T @ (wrist_w - root_pos)  # wrist point in the root body frame
    for i, name in enumerate(MOUNT_JOINTS):
        axis = new_mat.T @ np.eye(3)[i % 3]  # world axis expressed in the root frame
        slide = i < 3
        root_body.add_joint(
            name=name, type=mujoco.mjtJoint.mjJNT_SLIDE if slide else mujoco.mjtJoint.mjJNT_HINGE,
            axis=axis.tolist(), pos=[0.0, 0.0, 0.0] if slide else pivot.tolist(),
            range=list(MOUNT_RANGES[name]), limited=mujoco.mjtLimited.mjLIMITED_TRUE,
            damping=MOUNT_DAMPING, armature=MOUNT_ARMATURE["slide" if slide else "hinge"],
            frictionloss=0.0, stiffness=0.0,
        )
    return spec
