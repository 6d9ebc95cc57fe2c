"""Importer for the TCDM object trajectories of GRAB motions (``<data_root>/tcdm_grab/trajectories``).

Files: ``<task>.npz`` with ``<task>`` = ``<object>_<motion>`` (``hammer_use1``, ``alarmclock_lift``,
``door_open``); the object is the part before the first ``_`` and names a folder of
``tcdm_grab/objects`` (all 35 GRAB tasks) or, for ``door``, TCDM's articulated door. Keys:
``object_translation`` (T, 3), ``object_orientation`` (T, 4, wxyz), ``length``, ``SIM_SUBSTEPS``,
``DATA_SUBSTEPS`` and ``s_0``, a pickled dict of pregrasp states (``initialized``,
``motion_planned``, sometimes ``learned``), each with ``position``/``velocity`` of the 30 Adroit joints
then the object dofs (6 slide/hinge dofs of TCDM's object, 2 hinges for the door).

What the importer does (each checked on the 36 shared files, see ``tests/test_tcdm.py``):

- Frames. TCDM's scene is DexBench's: table top z = 0 (TCDM ``environments/table.xml``), Adroit
  forearm at (0, −0.7, 0.2) euler (−1.57, 0, 3.14) with gymnasium-robotics' joint order and
  kinematics (TCDM ``robots/adroit/base.xml``). No world transform is applied.
- Object position. TCDM compares ``object_translation`` with MuJoCo ``xipos`` (the body's centre of
  mass, TCDM ``envs/rewards.py``) and ``object_orientation`` with ``xquat`` (the body frame). DexBench's
  ``object_pos`` is the body frame origin, so ``object_pos = object_translation − R(q)·com`` with
  ``com`` the centre of mass of the contact pieces in the body frame (:func:`object_com`). With this,
  the lowest collision point at frame 0 is at z = −1.8..+2.4 mm (median 0.3 mm) over the 35 GRAB
  files; taking ``object_translation`` as the origin instead puts it −17.5..+14.4 mm off the table.
  The FK fingertips of the ``motion_planned`` pose are then 0.3–4.5 cm (median 1.1 cm) from the
  object surface for the closest tip: a pregrasp, not yet touching.
- Time. TCDM steps ``SIM_SUBSTEPS`` physics steps of ``SOURCE_TIMESTEP`` = 0.004 s (TCDM's table
  scene) per control step and advances ``DATA_SUBSTEPS`` frames per step: 10 × 0.004 s / 1 = 25 Hz,
  not DexBench's 40 Hz. References are resampled to ``fps`` (default 40 Hz; linear positions,
  slerp rotations) over the same time span, so objects move at their TCDM speed.
- ``length``: TCDM ends an episode at frame ``length``; three files hold more frames than that
  (``alarmclock_lift``, ``duck_lift``, ``waterbottle_lift``) and are cut to ``length`` first.
- Hand. There is no hand trajectory, only the pregrasp state: ``robot_qpos["adroit"]`` (T, 30) is
  the ``motion_planned`` pregrasp joint vector at every frame (the hand is held there; a policy must
  do the rest) and ``robot_keypoints["adroit"]`` (T, 6, 3) its forward kinematics (palm, thumb,
  index, middle, ring, little tip) through DexBench's Adroit scene. ``meta["hand_reference"]`` is
  ``"pregrasp_only"``. The source's ``motion_planned["velocity"]`` repeats the positions (a bug in the
  TCDM files) and is not used. The object pose in ``s_0`` (``meta["s0_object_pos"/"_quat"]``) is
  where TCDM's planner left it: 0.1–9.4 cm (median 0.6 cm) and 0–21° from reference frame 0
  (``eyeglasses_pass1`` 9.4 cm, ``flute_pass1`` 21°); DexBench starts the object at frame 0.
- ``pregrasp_step``: TCDM trajectories start in the pregrasp; it is the last frame before the object
  leaves its frame-0 pose by more than ``MOVE_POS_TOL`` (5 mm) or ``MOVE_ROT_TOL`` (3°), *choice*.
  On the shared files it is frame 0–9 at 40 Hz (≤ 0.23 s): the human motion starts right away.
- ``s_0`` is read by :func:`dexbench.references.pickle_data.read_npy_data`, which parses the pickle
  opcodes itself and rebuilds only plain data (dicts, lists, numbers, numeric numpy arrays): nothing
  from the file is unpickled or run, and anything else is a one-line ReferenceFormatError.
- ``door_open``: the door is articulated (frame + ``door_hinge`` + ``latch``, ``object_mjcf/door.xml``)
  and ``objects/`` has no door, so it cannot be a free rigid object. The trajectory still imports: the
  handle point (TCDM's massless ``door/object`` body, world position and orientation) as object
  ``tcdm/door_handle`` with ``meta["articulated"] = True`` and the door dofs of ``s_0``; there is no
  asset for it, so no DexBench task can simulate it yet.
"""

from __future__ import annotations

import functools
import math
import os
import re
import zipfile
import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np

from dexbench.assets.cache import sha256_file
from dexbench.errors import AssetError, ReferenceFormatError
from dexbench.geometry import quat_angle, quat_angles
from dexbench.references._io import (
    Fail,
    check_numbers,
    failer,
    npz_names,
    quat_norms,
    read_int,
    read_substeps,
    source_dir,
)
from dexbench.references.pickle_data import read_npy_array, read_npy_data
from dexbench.references.reference import DEFAULT_FPS, Reference

SOURCE = "tcdm_grab"
SUBDIR = ("tcdm_grab", "trajectories")
LICENSE = "GRAB: research only; TCDM MIT"
HAND = "adroit"
ADROIT_NQ = 30
IMPORTER_VERSION = 1
"""Bump when the conversion changes: it is part of :func:`load_tcdm_cached`'s cache key."""
SOURCE_TIMESTEP = 0.004
"""s: TCDM's physics timestep (``tcdm/envs/assets/environments/table.xml``, ``<option timestep>``)."""
PREGRASP_KEY = "motion_planned"
"""The ``s_0`` state used as the pregrasp (PGDM's choice; TCDM's default is ``initialized``)."""
MOVE_POS_TOL = 0.005
"""m, *choice*: the object "starts moving" once its origin is this far from frame 0."""
MOVE_ROT_TOL = math.radians(3.0)
"""rad, *choice*: ... or once it has turned this far from frame 0."""
TCDM_OBJECT_BASE = (0.0, 0.0, 0.2)
"""m: TCDM places its object body here (``object_generator`` default); the object's slide dofs in
``s_0`` are offsets from it (world = base + slides, rotation = Rx·Ry·Rz of the hinge dofs)."""
ARTICULATED = {
    "door": {
        "object_id": "tcdm/door_handle",
        "dofs": ("door_hinge", "latch"),
        "frame_pos": (-0.149568, 0.243598, 0.381253),  # TCDM suite/tcdm.py sets door/frame here
        "note": "TCDM's articulated door (object_mjcf/door.xml: frame, door_hinge, latch); the "
                "trajectory is the handle point door/object; no DexBench asset exists for it",
    },
}
S0_FIX = "re-download the TCDM file, or re-export the trajectory with numeric arrays only"
"""The fix named by an ``s_0`` that is corrupt or not plain data."""
REQUIRED_KEYS = ("object_translation", "object_orientation", "SIM_SUBSTEPS", "DATA_SUBSTEPS", "s_0")

_STEM_RE = re.compile(r"^(?P<object>[a-z0-9]+)_(?P<motion>[a-z0-9_]+)$")


# ---------------------------------------------------------------------- discovery
@dataclass(frozen=True)
class TcdmEntry:
    """One TCDM trajectory file, as described by its name (nothing read from it)."""

    path: Path
    task: str  # file stem, e.g. "hammer_use1"
    object: str  # part before the first "_", e.g. "hammer"
    motion: str  # the rest, e.g. "use1"

    @property
    def articulated(self) -> bool:
        """True for objects that are not free rigid bodies (``door``)."""
        return self.object in ARTICULATED

    @property
    def object_id(self) -> str:
        """``grab/<object>``, or ``tcdm/door_handle`` for the door."""
        if self.object in ARTICULATED:
            return str(ARTICULATED[self.object]["object_id"])
        return f"grab/{self.object}"

    @property
    def name(self) -> str:
        """The reference name (the task, ``[a-z0-9_]`` only)."""
        return self.task


def parse_name(filename: str | os.PathLike[str]) -> TcdmEntry:
    """Parse ``<object>_<motion>.npz``; ReferenceFormatError if the name does not fit."""
    path = Path(filename)
    m = _STEM_RE.match(path.stem) if path.suffix == ".npz" else None
    if m is None:
        raise ReferenceFormatError(
            f"{path}: file name is not <object>_<motion>.npz ([a-z0-9_]); keep the TCDM file names"
        )
    return TcdmEntry(path, path.stem, m["object"], m["motion"])


def trajectories_dir(data_root: Path | str | None = None) -> Path | None:
    """``<data_root>/tcdm_grab/trajectories``; None when there is no data root."""
    return source_dir(data_root, SUBDIR)


def discover_tcdm(data_root: Path | str | None = None) -> list[TcdmEntry]:
    """All TCDM trajectory files under ``data_root`` (default: ``paths.data_root()``), sorted.

    Reads file names only; [] when the root or folder is absent; names that do not parse are skipped.
    """
    folder = trajectories_dir(data_root)
    out = []
    for name in npz_names(folder):
        try:
            out.append(parse_name(folder / name))
        except ReferenceFormatError:
            continue
    return out


# ---------------------------------------------------------------------- file reading
#: The largest .npz member DexBench reads (bytes, uncompressed): a real TCDM member is under 1 MB;
#: the cap keeps a zip bomb from exhausting memory (zipfile stops at the declared size).
MAX_MEMBER_BYTES = 256 << 20


def _read_member(zf: zipfile.ZipFile, name: str, src: str) -> bytes:
    size = zf.getinfo(name).file_size
    if size > MAX_MEMBER_BYTES:
        raise ReferenceFormatError(f"{src}: member {name} would unpack to {size} bytes (more than "
                                   f"{MAX_MEMBER_BYTES}); re-download the TCDM file")
    return zf.read(name)


def _read_file(path: Path) -> tuple[dict[str, np.ndarray], Any]:
    """Numeric arrays (no pickle) and the plain data of ``s_0`` (parsed, never unpickled) of a TCDM
    ``.npz``."""
    src = str(path)
    if not path.is_file():
        raise ReferenceFormatError(f"{src}: no such TCDM trajectory; check the path or set "
                                   "DEXBENCH_DATA to a folder with tcdm_grab/trajectories/")
    arrays: dict[str, np.ndarray] = {}
    try:
        with zipfile.ZipFile(path) as zf:
            members = {n[:-4]: n for n in zf.namelist() if n.endswith(".npy")}
            for key in REQUIRED_KEYS:
                if key not in members:
                    raise ReferenceFormatError(f"{src}: {key} is missing (required TCDM key); "
                                               "re-download the file")
            s0_raw = _read_member(zf, members["s_0"], src)
            for key, member in members.items():
                if key == "s_0":
                    continue
                arrays[key] = read_npy_array(_read_member(zf, member, src), f"{src}: {key}")
    except ReferenceFormatError:
        raise
    except (OSError, ValueError, EOFError, zipfile.BadZipFile, zlib.error, KeyError) as exc:
        cause = f"{type(exc).__name__}: {exc}".splitlines()[0]
        raise ReferenceFormatError(f"{src}: not a readable TCDM .npz ({cause}); re-download it") from exc
    return arrays, read_npy_data(s0_raw, f"{src}: s_0", S0_FIX)


def _state(s0: Any, key: str, n_dof: int, src: str) -> np.ndarray:
    """``s_0[key]["position"]`` as float64, checked to hold 30 Adroit joints + ``n_dof`` object dofs."""
    fail = f"{src}: s_0"
    if not isinstance(s0, dict):
        raise ReferenceFormatError(f"{fail} is a {type(s0).__name__}, not a dict of states; re-download")
    if key not in s0 or not isinstance(s0[key], dict) or "position" not in s0[key]:
        raise ReferenceFormatError(f"{fail} has no {key!r} state with a 'position' (has "
                                   f"{sorted(map(str, s0))}); pick another pregrasp_key or re-download")
    pos = np.asarray(s0[key]["position"])
    if pos.dtype.kind not in "fiu" or pos.shape != (ADROIT_NQ + n_dof,):
        raise ReferenceFormatError(f"{fail}[{key!r}]['position'] has shape {pos.shape} dtype {pos.dtype}, "
                                   f"expected ({ADROIT_NQ + n_dof},) numbers; re-download the file")
    pos = pos.astype(np.float64)
    if not np.isfinite(pos).all():
        raise ReferenceFormatError(f"{fail}[{key!r}]['position'] has NaN/inf; re-download the file")
    return pos


# ---------------------------------------------------------------------- kinematics
def _quat_mat(q: np.ndarray) -> np.ndarray:
    """Rotation matrices of wxyz quaternions (..., 4) → (..., 3, 3), by SciPy: its rounding is not
    that of either `dexbench.geometry` matrix (the imported object positions depend on it, and the
    geometry module imports no SciPy), so this importer keeps it."""
    from scipy.spatial.transform import Rotation

    return Rotation.from_quat(np.asarray(q).reshape(-1, 4), scalar_first=True).as_matrix().reshape(
        (*np.shape(q)[:-1], 3, 3))


def tcdm_object_pose(dofs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World (pos, wxyz quat) of TCDM's object body from its 6 dofs (3 slides, 3 hinges x, y, z)."""
    from scipy.spatial.transform import Rotation

    pos = np.asarray(TCDM_OBJECT_BASE) + dofs[:3]
    quat = Rotation.from_euler("XYZ", dofs[3:6]).as_quat(scalar_first=True)
    return pos, quat


@functools.lru_cache(maxsize=4)
def _fk_scene(hand_name: str) -> tuple[Any, Any, Any]:
    import mujoco

    from dexbench.assets.hands import get_hand
    from dexbench.assets.scene import build_scene

    model, index = build_scene(get_hand(hand_name), [])
    return model, mujoco.MjData(model), index


def adroit_keypoints(qpos: np.ndarray) -> np.ndarray:
    """Forward kinematics through DexBench's Adroit scene: (6, 3) world positions (m) of the palm
    and the thumb, index, middle, ring, little tips (sites ``dexbench_kp0..5``) for ``qpos`` (30,)."""
    import mujoco

    model, data, index = _fk_scene(HAND)
    data.qpos[:] = model.qpos0
    data.qpos[index.robot_qpos] = qpos
    mujoco.mj_kinematics(model, data)
    return data.site_xpos[index.keypoint_site].copy()


def object_com(object_name: str, data_root: Path | str | None | Literal["auto"] = "auto") -> np.ndarray:
    """Centre of mass (m, object body frame) of GRAB object ``object_name``: the point whose world
    position TCDM's ``object_translation`` gives."""
    from dexbench.assets.objects.grab import load_grab_object
    from dexbench.assets.objects.grab import object_com as asset_com

    return asset_com(load_grab_object(object_name, data_root))


def _pregrasp_step(pos: np.ndarray, quat: np.ndarray) -> int:
    """Last frame before the object leaves frame 0 by > MOVE_POS_TOL or > MOVE_ROT_TOL."""
    d = np.linalg.norm(pos - pos[0], axis=-1)
    ang = quat_angles(quat, quat[0])
    moved = np.nonzero((d > MOVE_POS_TOL) | (ang > MOVE_ROT_TOL))[0]
    if moved.size == 0:
        return len(pos) - 1
    return max(int(moved[0]) - 1, 0)


# ---------------------------------------------------------------------- import
def load_tcdm(
    path: str | os.PathLike[str],
    data_root: Path | str | None | Literal["auto"] = "auto",
    fps: float | None = DEFAULT_FPS,
    pregrasp_key: str = PREGRASP_KEY,
) -> Reference:
    """Convert one TCDM trajectory to a validated :class:`Reference` (K = 1, H = 0).

    ``object_pos`` (m, world) is the object body origin (TCDM's COM converted, see the module doc),
    ``object_quat`` wxyz; resampled from TCDM's 25 Hz to ``fps`` (None keeps 25 Hz).
    ``robot_qpos["adroit"]`` (T, 30) holds the ``pregrasp_key`` pregrasp joint vector at every frame,
    ``robot_keypoints["adroit"]`` (T, 6, 3) its forward kinematics. ``data_root`` locates the object
    meshes (``tcdm_grab/objects``) for the centre-of-mass conversion. Errors:
    ReferenceFormatError (file) or AssetError (object meshes), one line naming the path and the fix.
    """
    path = Path(path)
    src = str(path)
    fail = failer(src, "re-download the TCDM file")
    entry = parse_name(path)
    data, s0 = _read_file(path)
    sim_substeps, data_substeps = read_substeps(data, fail)
    source_fps = data_substeps / (sim_substeps * SOURCE_TIMESTEP)
    trans, quat, T, length = _object_track(data, fail)
    articulated = ARTICULATED.get(entry.object)
    state = _state(s0, pregrasp_key, len(articulated["dofs"]) if articulated else 6, src)
    meta = _meta(entry, path, s0, pregrasp_key, source_fps, T, length)
    notes = ["TCDM object trajectory of a GRAB motion; the hand is only the pregrasp pose, held"]
    if length < T:
        notes.append(f"cut to TCDM's length={length} of {T} stored frames")
    if articulated:
        pos, obj_id, more = _handle_origin(articulated, trans, state)
        meta.update(more)
        notes.append(str(articulated["note"]))
    else:
        pos, obj_id, more = _body_origin(entry, trans, quat, state, data_root, src)
        meta.update(more)
    notes.append("motion_planned velocity in the source repeats its positions; not used")
    meta["notes"] = "; ".join(notes)
    return _reference(state[:ADROIT_NQ], pos, quat, obj_id, source_fps, fps, meta, src)


def _object_track(data: dict[str, np.ndarray], fail: Fail) -> tuple[np.ndarray, np.ndarray, int, int]:
    """The object's (T', 3) ``object_translation`` and unit (T', 4) quaternions, cut to TCDM's
    ``length`` T' (checked: finite numbers, no zero quaternion), the stored T and T'."""
    trans, orient = data["object_translation"], data["object_orientation"]
    if trans.ndim != 2 or trans.shape[1] != 3 or trans.shape[0] < 1:
        fail("object_translation", f"has shape {trans.shape}, expected (T, 3)")
    T = trans.shape[0]
    if orient.shape != (T, 4):
        fail("object_orientation", f"has shape {orient.shape}, expected {(T, 4)} (T from "
             "object_translation)")
    for key, a in (("object_translation", trans), ("object_orientation", orient)):
        check_numbers(key, a, fail)
    length = T
    if "length" in data:
        length = read_int(data, "length", fail)
        if not 1 <= length <= T:
            fail("length", f"is {length} but the arrays have T={T} frames")
    trans = np.asarray(trans[:length], dtype=np.float64)
    quat = np.asarray(orient[:length], dtype=np.float64)
    return trans, quat / quat_norms("object_orientation", quat, fail), T, length


def _meta(entry: TcdmEntry, path: Path, s0: Any, pregrasp_key: str, source_fps: float, T: int,
          length: int) -> dict[str, Any]:
    """What the reference records of its source (the object's own entries and notes follow)."""
    return {
        "source": SOURCE,
        "task": entry.task,
        "object": entry.object,
        "motion": entry.motion,
        "license": LICENSE,
        "original_fps": source_fps,
        "file": path.name,
        "hand_reference": "pregrasp_only",
        "pregrasp_key": pregrasp_key,
        "s0_keys": sorted(str(k) for k in s0),
        "source_frames": int(T),
        "length": int(length),
        "importer_version": IMPORTER_VERSION,
        "pregrasp_rule": f"last frame before the object moves > {MOVE_POS_TOL * 1000:g} mm or "
                         f"> {math.degrees(MOVE_ROT_TOL):g} deg from frame 0",
    }


def _handle_origin(articulated: dict[str, Any], trans: np.ndarray, state: np.ndarray
                   ) -> tuple[np.ndarray, str, dict[str, Any]]:
    """The door: object positions (the handle's), id and meta entries (the door dofs of ``s_0``)."""
    dofs = dict(zip(articulated["dofs"], state[ADROIT_NQ:].tolist(), strict=True))
    # the handle body is massless: TCDM's xipos is its origin
    return trans, str(articulated["object_id"]), {
        "articulated": True, "object_dofs": dofs, "door_frame_pos": list(articulated["frame_pos"])}


def _body_origin(entry: TcdmEntry, trans: np.ndarray, quat: np.ndarray, state: np.ndarray,
                 data_root: Path | str | None | Literal["auto"], src: str
                 ) -> tuple[np.ndarray, str, dict[str, Any]]:
    """A rigid GRAB object: its body origins (TCDM's centre of mass moved by R(q)·com), id and
    meta entries (the centre of mass, and where ``s_0`` puts the object)."""
    try:
        com = object_com(entry.object, data_root)
    except AssetError as exc:
        raise AssetError(f"{src}: its object {entry.object!r}: {exc}") from exc
    pos = trans - _quat_mat(quat) @ com
    s0_pos, s0_quat = tcdm_object_pose(state[ADROIT_NQ:])
    s0_origin = s0_pos  # s_0 dofs place the body origin
    return pos, entry.object_id, {
        "articulated": False,
        "com_m": com.tolist(),
        "position_note": "object_pos = object_translation (TCDM COM, xipos) - R(q) com",
        "s0_object_pos": s0_origin.tolist(),
        "s0_object_quat": s0_quat.tolist(),
        "s0_object_offset_m": float(np.linalg.norm(s0_origin - pos[0])),
        "s0_object_angle_deg": float(np.degrees(quat_angle(s0_quat, quat[0]))),
    }


def _reference(qpos: np.ndarray, pos: np.ndarray, quat: np.ndarray, obj_id: str, source_fps: float,
               fps: float | None, meta: dict[str, Any], src: str) -> Reference:
    """The reference at the source rate, resampled to ``fps`` with the pregrasp pose ``qpos`` held
    (and its keypoints), its pre-grasp step found; validated."""
    kp = adroit_keypoints(qpos)
    n = len(pos)
    ref = Reference(
        object_ids=(obj_id,),
        object_pos=pos[:, None, :],
        object_quat=quat[:, None, :],
        fps=source_fps,
        hand_sides=(),
        robot_qpos={HAND: np.repeat(qpos[None], n, axis=0)},
        robot_keypoints={HAND: np.repeat(kp[None], n, axis=0)},
        pregrasp_step=0,
        meta=meta,
    ).validate(source=src)
    if fps is not None and not math.isclose(float(fps), source_fps):
        ref = ref.resample(float(fps))
        # keep the held pose exact (interpolating a constant is exact, but be explicit)
        ref.robot_qpos = {HAND: np.repeat(qpos[None], ref.T, axis=0)}
        ref.robot_keypoints = {HAND: np.repeat(kp[None], ref.T, axis=0)}
    ref.pregrasp_step = _pregrasp_step(ref.object_pos[:, 0], ref.object_quat[:, 0])
    return ref.normalize_quats(source=src).validate(source=src)


# ---------------------------------------------------------------------- cached import
def load_tcdm_cached(
    path: str | os.PathLike[str],
    data_root: Path | str | None | Literal["auto"] = "auto",
    fps: float | None = DEFAULT_FPS,
) -> Reference:
    """:func:`load_tcdm`, converted once into the disk cache and read from there afterwards.

    Key: sha256 of the file's content, :data:`IMPORTER_VERSION`, ``fps``, the pregrasp key, and for
    GRAB objects the object asset's cache key (so new meshes re-convert). Returns a fresh copy.
    """
    from dexbench.assets.cache import build_once

    p = Path(path).resolve()
    if not p.is_file():
        return load_tcdm(p, data_root, fps)  # raises the usual "no such file" error
    entry = parse_name(p)
    asset_key = None
    if not entry.articulated:
        from dexbench.assets.objects.grab import load_grab_object

        asset_key = load_grab_object(entry.object, data_root).cache_key
    key = {"kind": "tcdm", "importer": IMPORTER_VERSION, "sha256": sha256_file(p), "fps": fps,
           "pregrasp_key": PREGRASP_KEY, "asset": asset_key, "name": p.name}

    def build(tmp: Path) -> dict:
        load_tcdm(p, data_root, fps).save(tmp / "reference.npz")
        return {"file": "reference.npz", "source": str(p)}

    folder, manifest = build_once("references", key, build)
    return Reference.load(folder / str(manifest["file"]))



# ---------------------------------------------------------------------- the articulated door
def door_scene(data_root: Path | str | None = None):
    """A `build_scene` ``extras`` hook that adds TCDM's articulated door (``object_mjcf/door.xml``:
    frame, ``door_hinge``, ``latch``) where TCDM places it, prefixed ``door/``.

    The door's textures are not part of the shared data, so its materials are dropped (plain
    colours). This lets the ``door_open`` reference's object be compiled and stepped with the
    Adroit; DexBench has no articulated-object task yet, so no id is registered for it.
    """
    import xml.etree.ElementTree as ET

    import mujoco

    folder = trajectories_dir(data_root)
    if folder is None:
        raise AssetError("the door model needs the TCDM data: set DEXBENCH_DATA to a folder with "
                         "tcdm_grab/")
    xml = folder.parent / "object_mjcf" / "door.xml"
    if not xml.is_file():
        raise AssetError(f"{xml} is missing: the TCDM door model comes with tcdm_grab/object_mjcf")
    root = ET.parse(xml).getroot()
    for parent in list(root.iter()):
        for child in list(parent):
            if child.tag in ("include", "asset"):
                parent.remove(child)
    for elem in root.iter():
        elem.attrib.pop("material", None)
    door = mujoco.MjSpec.from_string(ET.tostring(root, encoding="unicode"))
    door.body("frame").pos = list(ARTICULATED["door"]["frame_pos"])

    def extras(spec) -> None:
        spec.attach(door, prefix="door/", frame=spec.worldbody.add_frame())

    return extras
