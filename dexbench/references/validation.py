"""The SPEC §3 invariants of a `dexbench.references.Reference` (`validate`, which
``Reference.validate`` and ``Reference.load`` run), and the format constants they check.

Each failure is one line, ``<source>: <field> <problem>; <fix>``. The checks run in a fixed order
(format and rate, objects, human hands, robot hands, object joints, pre-grasp step, meta, times,
contacts), so a reference with several problems always reports the same first one.
"""

from __future__ import annotations

import json
import math
import re
from typing import Any

import numpy as np

from dexbench.references._io import Fail, failer

FORMAT_VERSION = 1
SUPPORTED_FORMAT_VERSIONS = (1,)
HAND_SIDES = ("right", "left")
QUAT_NORM_TOL = 1e-3
#: The largest |coordinate| (m) of a position or keypoint: a scene is a table top, so a
#: reference beyond this is in other units or corrupt (positions x 1e30 would score E_o ~1e31 cm).
MAX_COORD_M = 10.0
N_HUMAN_KEYPOINTS = 21
CONTACT_KEYS = ("frame", "object", "point", "normal")
_HAND_NAME = re.compile(r"^[A-Za-z0-9_]+$")
_JOINT_NAME = re.compile(r"^[A-Za-z0-9_.-]+$")
#: The per-hand robot arrays: field, expected shape (text) and the fix for a wrong shape.
_PER_HAND = (
    ("robot_qpos", "(T, nq)",
     "store one joint vector per frame (resample the retargeting to the reference)"),
    ("robot_keypoints", "(T, M, 3)", "store palm + fingertip positions per frame"),
    ("robot_ctrl", "(T, nu)", "store one control vector per frame"),
)


def validate(ref: Any, source: str = "<memory>") -> Any:
    """Check the SPEC §3 invariants of ``ref`` (a `Reference`); raise ReferenceFormatError naming
    ``source`` and the field. Returns ``ref``."""
    fail = failer(source)
    _check_version_and_rate(ref, fail)
    T, K = _check_objects(ref, fail)
    _check_human_hands(ref, T, fail)
    _check_robot_hands(ref, T, fail)
    _check_object_joints(ref, T, fail)
    _check_pregrasp_and_meta(ref, T, fail)
    if ref.frame_times is not None:
        _check_times(ref.frame_times, T, fail)
    if ref.contacts is not None:
        _check_contacts(ref.contacts, T, K, fail)
    return ref


def _check_version_and_rate(ref: Any, fail: Fail) -> None:
    v = ref.format_version
    if not isinstance(v, (int, np.integer)) or isinstance(v, bool) \
            or int(v) not in SUPPORTED_FORMAT_VERSIONS:
        fail("format_version", f"is {v!r}, not one of "
             f"{SUPPORTED_FORMAT_VERSIONS}", "upgrade dexbench or re-import the reference")
    try:
        fps = float(ref.fps)
    except (TypeError, ValueError):
        fps = float("nan")
    if not (math.isfinite(fps) and fps > 0):
        fail("fps", f"is {ref.fps!r}, must be a finite number > 0",
             "set the control rate in Hz (DexBench default 40)")


def _check_objects(ref: Any, fail: Fail) -> tuple[int, int]:
    """Object ids, poses and unit quaternions; returns (T, K)."""
    pos, quat = ref.object_pos, ref.object_quat
    if pos.ndim != 3 or pos.shape[2] != 3:
        fail("object_pos", f"has shape {pos.shape}, expected (T, K, 3)",
             "store one xyz position per frame and object")
    T, K = pos.shape[0], len(ref.object_ids)
    if T < 1:
        fail("object_pos", "has 0 frames", "a reference needs at least one frame")
    if K < 1:
        fail("object_ids", "is empty", "name at least one object, e.g. ycb/006_mustard_bottle")
    for i, oid in enumerate(ref.object_ids):
        if not oid or any(c.isspace() for c in oid):
            fail("object_ids", f"entry {i} ({oid!r}) is empty or has white space",
                 "use canonical ids such as ycb/006_mustard_bottle")
    if pos.shape[1] != K:
        fail("object_pos", f"has K={pos.shape[1]} objects but object_ids has {K}",
             "give one id per object column")
    if quat.shape != (T, K, 4):
        fail("object_quat", f"has shape {quat.shape}, expected (T, K, 4) = {(T, K, 4)}",
             "store one wxyz quaternion per frame and object, same T and K as object_pos")
    for name, arr in (("object_pos", pos), ("object_quat", quat)):
        bad = ~np.isfinite(arr)
        if bad.any():
            frame = int(np.argwhere(bad)[0][0])
            fail(name, f"has NaN/inf (first at frame {frame})",
                 "fill or trim the missing frames before import")
    _check_bound("object_pos", pos, fail)
    norms = np.linalg.norm(quat, axis=-1)
    err = np.abs(norms - 1.0)
    if (err > QUAT_NORM_TOL).any():
        t, k = (int(x) for x in np.unravel_index(int(np.argmax(err)), err.shape))
        fail("object_quat", f"is not unit (norm {norms[t, k]:.6g} at frame {t}, object {k}; "
             f"tolerance {QUAT_NORM_TOL:g})",
             "call Reference.normalize_quats() in the importer")
    return T, K


def _check_human_hands(ref: Any, T: int, fail: Fail) -> None:
    for i, side in enumerate(ref.hand_sides):
        if side not in HAND_SIDES:
            fail("hand_sides", f"entry {i} is {side!r}, not one of {HAND_SIDES}",
                 "name each human hand 'right' or 'left'")
    if len(set(ref.hand_sides)) != len(ref.hand_sides):
        fail("hand_sides", f"repeats a side {ref.hand_sides}", "list each hand once")
    H = len(ref.hand_sides)
    kp = ref.human_keypoints
    if kp.shape != (T, H, N_HUMAN_KEYPOINTS, 3):
        fail("human_keypoints", f"has shape {kp.shape}, expected (T, H, 21, 3) = "
             f"{(T, H, N_HUMAN_KEYPOINTS, 3)}", "one MANO 21-joint set per frame and hand "
             "(use shape (T, 0, 21, 3) when there are no human hands)")
    if np.isinf(kp).any():
        fail("human_keypoints", "has inf", "use NaN for unknown keypoints")
    _check_bound("human_keypoints", kp, fail)


def _check_robot_hands(ref: Any, T: int, fail: Fail) -> None:
    """``robot_qpos``, ``robot_keypoints`` and ``robot_ctrl``, every hand of each in turn: the hand
    name, the shape (one row per frame), then the values."""
    for kind, shape, shape_fix in _PER_HAND:
        for hand, a in getattr(ref, kind).items():
            fld = f"{kind}/{hand}"
            if not _HAND_NAME.match(hand):
                fail(fld, "has a hand name outside [A-Za-z0-9_]", "rename the hand, e.g. 'adroit'")
            if kind == "robot_keypoints":
                bad_shape = a.ndim != 3 or a.shape[0] != T or a.shape[2] != 3
            else:
                bad_shape = a.ndim != 2 or a.shape[0] != T or a.shape[1] < 1
            if bad_shape:
                fail(fld, f"has shape {a.shape}, expected {shape} with T={T}", shape_fix)
            _check_hand_values(kind, fld, a, fail)


def _check_hand_values(kind: str, fld: str, a: np.ndarray, fail: Fail) -> None:
    """Joint positions and controls are finite; keypoints may be NaN (unknown), not inf."""
    if kind == "robot_qpos":
        bad = ~np.isfinite(a)
        if bad.any():
            fail(fld, f"has NaN/inf (first at frame {int(np.argwhere(bad)[0][0])})",
                 "re-run the retargeting or drop this hand's entry")
    elif kind == "robot_keypoints":
        if np.isinf(a).any():
            fail(fld, "has inf", "use NaN for unknown keypoints")
        _check_bound(fld, a, fail)
    elif not np.isfinite(a).all():
        fail(fld, "has NaN/inf", "re-certify the reference or drop this hand's entry")


def _check_object_joints(ref: Any, T: int, fail: Fail) -> None:
    """``object_joints``: joint names of the MJCF kind, one finite value per frame."""
    for name, a in ref.object_joints.items():
        fld = f"object_joints/{name}"
        if not name or not _JOINT_NAME.match(name):
            fail(fld, "has a joint name outside [A-Za-z0-9_.-]", "use the joint's MJCF name")
        if a.shape != (T,):
            fail(fld, f"has shape {a.shape}, expected (T,) = ({T},)", "store one value per frame")
        if not np.isfinite(a).all():
            fail(fld, f"has NaN/inf (first at frame {int(np.argwhere(~np.isfinite(a))[0][0])})",
                 "re-import the reference")


def _check_pregrasp_and_meta(ref: Any, T: int, fail: Fail) -> None:
    p = ref.pregrasp_step
    if isinstance(p, bool) or not isinstance(p, (int, np.integer)):
        fail("pregrasp_step", f"is {p!r}, not an integer", "give a frame index")
    if not 0 <= int(p) <= T - 1:
        fail("pregrasp_step", f"is {p}, outside [0, T-1] = [0, {T - 1}]",
             "clip it to the reference or re-import")
    if not isinstance(ref.meta, dict):
        fail("meta", f"is a {type(ref.meta).__name__}, not a dict", "store a JSON object")
    try:
        json.dumps(ref.meta, allow_nan=False)
    except (TypeError, ValueError) as exc:
        fail("meta", f"is not JSON-serialisable ({exc})",
             "keep only str/int/float/bool/None/list/dict values")


def _check_times(t: np.ndarray, T: int, fail: Fail) -> None:
    if t.shape != (T,):
        fail("times", f"has shape {t.shape}, expected (T,) = ({T},)", "one time per frame")
    if not np.isfinite(t).all():
        fail("times", "has NaN/inf", "drop the times array or fill it")
    if T > 1 and not (np.diff(t) > 0).all():
        i = int(np.argmax(~(np.diff(t) > 0)))
        fail("times", f"is not strictly increasing (frame {i + 1})",
             "sort or de-duplicate frames, or resample to a uniform rate")


def _check_contacts(contacts: dict[str, np.ndarray], T: int, K: int, fail: Fail) -> None:
    c = contacts or {}
    for key in CONTACT_KEYS:
        if key not in c:
            fail(f"contacts_{key}", "is missing", "give all of contacts_frame, "
                 "contacts_object, contacts_point, contacts_normal or none")
    extra = sorted(set(c) - set(CONTACT_KEYS))
    if extra:
        fail(f"contacts_{extra[0]}", "is not a contacts field",
             f"use only {', '.join('contacts_' + k for k in CONTACT_KEYS)}")
    frame, obj, point, normal = (c[k] for k in CONTACT_KEYS)
    n = frame.shape[0] if frame.ndim == 1 else -1
    for key, arr, shape in (("frame", frame, (n,)), ("object", obj, (n,)),
                            ("point", point, (n, 3)), ("normal", normal, (n, 3))):
        if n < 0 or arr.shape != shape:
            want = shape if n >= 0 else "(N,)"
            fail(f"contacts_{key}", f"has shape {arr.shape}, expected {want}",
                 "store one row per contact (N rows in all four arrays)")
    for key, arr, hi in (("frame", frame, T), ("object", obj, K)):
        if n and (arr.dtype.kind not in "iu"):
            fail(f"contacts_{key}", f"has dtype {arr.dtype}, expected integers",
                 "store indices")
        if n and ((arr < 0).any() or (arr >= hi).any()):
            fail(f"contacts_{key}", f"has an index outside [0, {hi - 1}]",
                 "drop contacts outside the reference")
    for key, arr in (("point", point), ("normal", normal)):
        if not np.isfinite(arr).all():
            fail(f"contacts_{key}", "has NaN/inf", "drop those contacts")
    _check_bound("contacts_point", point, fail)


def _check_bound(fld: str, arr: np.ndarray, fail: Fail) -> None:
    """``fail`` when a (non-NaN) coordinate of ``arr`` is beyond `MAX_COORD_M`."""
    if arr.size == 0:
        return
    with np.errstate(invalid="ignore"):
        far = np.abs(arr) > MAX_COORD_M  # NaN compares False: unknown keypoints pass
    if far.any():
        where = tuple(int(i) for i in np.argwhere(far)[0])
        fail(fld, f"has a coordinate {float(arr[where]):.3g} m beyond +-{MAX_COORD_M:g} m (first at "
             f"index {list(where)})", "store metres in the world frame (table top z = 0)")
