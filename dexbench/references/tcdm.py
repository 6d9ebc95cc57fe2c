"""Importer for the TCDM object trajectories of GRAB motions (``<data_root>/tcdm_grab/trajectories``).

Files: ``<task>.npz`` with ``<task>`` = ``<object>_<motion>`` (``hammer_use1``, ``alarmclock_lift``,
``door_open``); the object is the part before the first ``_`` and names a folder of
``tcdm_grab/objects`` (all 35 GRAB tasks) or, for ``door``, TCDM's articulated door; its MJCF
and meshes are read under the trajectory's own data root (`auto_root`). Keys:
``object_translation`` (T, 3), ``object_orientation`` (T, 4, wxyz), ``length``, ``SIM_SUBSTEPS``,
``DATA_SUBSTEPS`` and ``s_0``, a pickled dict of pregrasp states (``initialized``,
``motion_planned``, sometimes ``learned``), each with ``position``/``velocity``: MuJoCo ``qpos`` of
TCDM's scene, the 30 Adroit joints then the object's own joints.

- Object joints. Their number, names and types are read from the object's own MJCF,
  ``<data_root>/tcdm_grab/object_mjcf/<object>.xml`` (`dexbench.assets.objects.articulated.mjcf_joints`:
  qpos order, a hinge or slide 1 value, a ball 4, a free joint 7); without that file, TCDM's
  standard six (``OBJTx`` .. ``OBJRz``). Every shared GRAB object has those six (36 values); the
  door has ``door_hinge`` and ``latch`` (32); an object with a seventh joint gives 37, and imports.
  A length that disagrees with the layout is a one-line error naming the field, the shape found,
  the shape expected and why (30 Adroit joints + N object dofs from that MJCF): the trajectory was
  recorded with another object model, so the fix is the model, not a new download. Joints beyond a
  free object's six pose dofs are kept in ``meta["object_dofs"]`` (their ``s_0`` values) and not
  simulated: DexBench's GRAB asset is the rigid ``object`` body.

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
- Articulated objects (``door_open``): an object whose ``object`` body has no pose dofs of its own
  is fixed at its base and moved by the joints above it (``object_mjcf/door.xml``: frame,
  ``door_hinge``, ``latch``; the tracked ``object`` body is the handle point). It imports as object
  ``tcdm/<object>`` (`dexbench.assets.objects.articulated.ArticulatedAsset`, its own MJCF placed
  as TCDM's suite places it): ``object_pos``/``object_quat`` the tracked body's frame
  (``object_translation`` − R·ipos; the massless handle: ``object_translation`` itself, its
  origin), and ``object_joints`` the joint angles that put the body there, solved frame by frame
  on the object's own model (`fit_object_joints`, damped least squares from the previous frame,
  within the joint ranges). On ``door_open`` the fit leaves at most 0.16 mm / 0.06° (median
  0.0006 mm: the 40 Hz resampling interpolates poses, not joints; ``meta["object_joint_fit"]``); a
  fit worse than ``FIT_POS_TOL`` / ``FIT_ROT_TOL`` means the file and the model disagree: a
  one-line error. The hand is the pregrasp, held, as for every TCDM file.
  ``meta["articulated"] = True`` and ``meta["object_dofs"]`` holds the ``s_0`` joint values.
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

from dexbench import paths
from dexbench.assets.cache import sha256_file
from dexbench.assets.objects.articulated import TRACKED_BODY, JointLayout, joint_layout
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
FIT_POS_TOL = 0.005
"""m, *choice*: an articulated object's joints must put its tracked body this close to the file's
position at every frame (the door's fit leaves at most 1.6e-4 m)."""
FIT_ROT_TOL = math.radians(3.0)
"""rad, *choice*: ... and this close to its orientation."""
FIT_ITERATIONS = 100
"""Damped least-squares iterations per frame at most (the door converges in < 10)."""
S0_FIX = "re-download the TCDM file, or re-export the trajectory with numeric arrays only"
"""The fix named by an ``s_0`` that is corrupt or not plain data."""
REQUIRED_KEYS = ("object_translation", "object_orientation", "SIM_SUBSTEPS", "DATA_SUBSTEPS", "s_0")

_STEM_RE = re.compile(r"^(?P<object>[a-z0-9]+)_(?P<motion>[a-z0-9_]+)$")


# ---------------------------------------------------------------------- discovery
def auto_root(path: Path) -> Path | None:
    """The data root of a trajectory: ``<root>`` for ``<root>/tcdm_grab/trajectories/<f>.npz``
    (its objects and MJCFs lie beside it), else `dexbench.paths.data_root`."""
    path = Path(path)
    if path.parent.name == SUBDIR[1] and path.parent.parent.name == SUBDIR[0]:
        return path.parent.parent.parent
    return paths.data_root()


@dataclass(frozen=True)
class TcdmEntry:
    """One TCDM trajectory file, as described by its name; its object's joint layout is read
    (small, memoised) from the MJCF under its data root (`auto_root`) when asked for."""

    path: Path
    task: str  # file stem, e.g. "hammer_use1"
    object: str  # part before the first "_", e.g. "hammer"
    motion: str  # the rest, e.g. "use1"

    def layout(self, data_root: Path | str | None | Literal["auto"] = "auto") -> JointLayout:
        """The object's joints (`dexbench.assets.objects.articulated.joint_layout`)."""
        return joint_layout(self.object, auto_root(self.path) if data_root == "auto" else data_root)

    @property
    def articulated(self) -> bool:
        """True for objects that are not free rigid bodies (the door): see the module doc."""
        return self.layout().articulated

    @property
    def object_id(self) -> str:
        """``grab/<object>``, or ``tcdm/<object>`` for an articulated one (``tcdm/door``)."""
        return f"tcdm/{self.object}" if self.articulated else f"grab/{self.object}"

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


def _state(s0: Any, key: str, layout: JointLayout, src: str) -> np.ndarray:
    """``s_0[key]["position"]`` as float64, checked to hold the 30 Adroit joints + the object's
    ``layout.nq`` joint values (its MJCF's, see the module doc)."""
    fail = f"{src}: s_0"
    if not isinstance(s0, dict):
        raise ReferenceFormatError(f"{fail} is a {type(s0).__name__}, not a dict of states; re-download")
    if key not in s0 or not isinstance(s0[key], dict) or "position" not in s0[key]:
        raise ReferenceFormatError(f"{fail} has no {key!r} state with a 'position' (has "
                                   f"{sorted(map(str, s0))}); pick another pregrasp_key or re-download")
    pos = np.asarray(s0[key]["position"])
    field_ = f"{fail}[{key!r}]['position']"
    if pos.dtype.kind not in "fiu" or pos.ndim != 1:
        raise ReferenceFormatError(f"{field_} has shape {pos.shape} dtype {pos.dtype}, expected a "
                                   "vector of numbers (MuJoCo qpos); re-download the file")
    want, extra = ADROIT_NQ + layout.nq, pos.shape[0] - ADROIT_NQ
    if pos.shape != (want,):
        why = (f"its {extra} object values belong to another object model: give "
               "tcdm_grab/object_mjcf/ the MJCF the trajectory was recorded with (or name the file "
               "after that object)") if extra >= 0 else \
            f"it holds fewer values than the {ADROIT_NQ} Adroit joints; re-download the file"
        raise ReferenceFormatError(f"{field_} has shape {pos.shape}, expected ({want},): "
                                   f"{ADROIT_NQ} Adroit joints + {layout.describe()}; {why}")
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
    ``robot_keypoints["adroit"]`` (T, 6, 3) its forward kinematics. An articulated object also gets
    ``object_joints`` (T,) per joint (rad / m). ``data_root`` locates the object's MJCF and meshes
    (``tcdm_grab/object_mjcf``, ``tcdm_grab/objects``; "auto": `auto_root`). Errors:
    ReferenceFormatError (file) or AssetError (object model), one line naming the path and the fix.
    """
    path = Path(path)
    src = str(path)
    fail = failer(src, "re-download the TCDM file")
    entry = parse_name(path)
    root = auto_root(path) if data_root == "auto" else data_root
    data, s0 = _read_file(path)
    sim_substeps, data_substeps = read_substeps(data, fail)
    source_fps = data_substeps / (sim_substeps * SOURCE_TIMESTEP)
    trans, quat, T, length = _object_track(data, fail)
    try:
        layout = entry.layout(root)
    except AssetError as exc:
        raise AssetError(f"{src}: its object {entry.object!r}: {exc}") from exc
    state = _state(s0, pregrasp_key, layout, src)
    meta = _meta(entry, path, s0, pregrasp_key, source_fps, T, length)
    notes = ["TCDM object trajectory of a GRAB motion; the hand is only the pregrasp pose, held"]
    if length < T:
        notes.append(f"cut to TCDM's length={length} of {T} stored frames")
    origin = _articulated_origin if layout.articulated else _body_origin
    pos, obj_id, more = origin(entry, trans, quat, state, layout, root, src)
    note = more.pop("note")
    if note:
        notes.append(note)
    meta.update(more)
    notes.append("motion_planned velocity in the source repeats its positions; not used")
    meta["notes"] = "; ".join(notes)
    ref = _reference(state[:ADROIT_NQ], pos, quat, obj_id, source_fps, fps, meta, src)
    return _with_joints(ref, entry, root, src) if layout.articulated else ref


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


def _object_values(layout: JointLayout, state: np.ndarray) -> dict[str, Any]:
    """The object's ``s_0`` values by joint name (a number, or a list for a ball / free joint)."""
    out, a = {}, ADROIT_NQ
    for j in layout.joints:
        v = state[a:a + j.width].tolist()
        out[j.name] = v[0] if j.width == 1 else v
        a += j.width
    return out


def _articulated_origin(entry: TcdmEntry, trans: np.ndarray, quat: np.ndarray, state: np.ndarray,
                        layout: JointLayout, data_root: Path | str | None, src: str
                        ) -> tuple[np.ndarray, str, dict[str, Any]]:
    """An articulated object: its tracked body's origins (TCDM's xipos moved by R(q)·ipos), id and
    meta entries (the ``s_0`` joint values, where its base is)."""
    asset = _articulated_asset(entry, data_root, src)
    model, body = _fit_model(asset)
    # A massless body (the door's handle point) has no centre of mass: TCDM's trajectory is its
    # origin (on the source frames the exact joint angles put the origin there to < 1e-6 m;
    # MuJoCo's ipos of a massless body is not 0).
    pos = trans - _quat_mat(quat) @ model.body_ipos[body] if model.body_mass[body] > 0 else trans
    return pos, asset.id, {
        "articulated": True, "object_dofs": _object_values(layout, state),
        "object_base_pos": list(asset.base_pos), "object_mjcf": asset.mjcf.name,
        "note": f"TCDM's articulated {entry.object} ({asset.mjcf.name}: "
                f"{', '.join(j.name for j in layout.joints)}); the trajectory is its "
                f"'{asset.tracked_body}' body; object_joints solved from it"}


def _body_origin(entry: TcdmEntry, trans: np.ndarray, quat: np.ndarray, state: np.ndarray,
                 layout: JointLayout, data_root: Path | str | None, src: str
                 ) -> tuple[np.ndarray, str, dict[str, Any]]:
    """A rigid GRAB object: its body origins (TCDM's centre of mass moved by R(q)·com), id and
    meta entries (the centre of mass, where ``s_0`` puts the object, and any joints beyond its
    pose dofs, which are not simulated)."""
    try:
        com = object_com(entry.object, data_root)
    except AssetError as exc:
        raise AssetError(f"{src}: its object {entry.object!r}: {exc}") from exc
    pos = trans - _quat_mat(quat) @ com
    s0_pos, s0_quat = _s0_pose(layout, state)
    more: dict[str, Any] = {
        "articulated": False,
        "com_m": com.tolist(),
        "position_note": "object_pos = object_translation (TCDM COM, xipos) - R(q) com",
        "s0_object_pos": s0_pos.tolist(),
        "s0_object_quat": s0_quat.tolist(),
        "s0_object_offset_m": float(np.linalg.norm(s0_pos - pos[0])),
        "s0_object_angle_deg": float(np.degrees(quat_angle(s0_quat, quat[0]))),
        "note": "",
    }
    if not layout.standard:  # a seventh joint, a lid...: read, kept, not simulated
        values = _object_values(layout, state)
        more["object_dofs"] = {j.name: values[j.name] for j in layout.extra}
        more["object_layout"] = layout.describe()
        more["note"] = (f"object joints beyond the pose dofs ({', '.join(more['object_dofs'])}) "
                        "are not simulated: the asset is the rigid 'object' body")
    return pos, entry.object_id, more


def _s0_pose(layout: JointLayout, state: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Where ``s_0`` puts a free object's body (world pos, wxyz quat): its six TCDM pose dofs
    (`tcdm_object_pose`) or its free joint's absolute pose."""
    offsets = np.cumsum([0] + [j.width for j in layout.joints])
    first = ADROIT_NQ + int(offsets[layout.pose[0]])
    if layout.joints[layout.pose[0]].type == "free":
        q = state[first:first + 7]
        return q[:3].copy(), q[3:] / np.linalg.norm(q[3:])
    idx = [ADROIT_NQ + int(offsets[i]) for i in layout.pose]
    return tcdm_object_pose(state[idx])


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


# ---------------------------------------------------------------------- articulated objects
def _articulated_asset(entry: TcdmEntry, data_root: Path | str | None, src: str) -> Any:
    from dexbench.assets.objects.articulated import load_articulated

    try:
        return load_articulated(entry.object, data_root)
    except AssetError as exc:
        raise AssetError(f"{src}: its object {entry.object!r}: {exc}") from exc


@functools.lru_cache(maxsize=8)
def _fit_model_cached(xml: str) -> tuple[Any, int]:
    import mujoco

    model = mujoco.MjSpec.from_string(xml).compile()
    return model, int(model.body(TRACKED_BODY).id)


def _fit_model(asset: Any) -> tuple[Any, int]:
    """The articulated object's own compiled model (nothing else in it) and its tracked body."""
    return _fit_model_cached(asset.xml)


def fit_object_joints(model: Any, body: int, pos: np.ndarray, quat: np.ndarray
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Joint positions (T, nq) of ``model`` (hinges and slides only) that put ``body``'s frame at
    ``pos`` (T, 3; m, world) / ``quat`` (T, 4; wxyz), frame by frame: damped least squares on the
    position and rotation errors (rotation weighted by 0.1 m/rad), started from ``qpos0`` then
    from the previous frame, clipped to the joint ranges. Also the residual position (m) and
    rotation (rad) errors per frame."""
    import mujoco

    d = mujoco.MjData(model)
    lo = np.where(model.jnt_limited, model.jnt_range[:, 0], -np.inf)
    hi = np.where(model.jnt_limited, model.jnt_range[:, 1], np.inf)
    q = model.qpos0.copy()
    out, e_pos, e_rot = np.zeros((len(pos), model.nq)), np.zeros(len(pos)), np.zeros(len(pos))
    jac = np.zeros((6, model.nv))
    err, dq = np.zeros(6), np.zeros(3)
    for t in range(len(pos)):
        for _ in range(FIT_ITERATIONS):
            d.qpos[:] = q
            mujoco.mj_kinematics(model, d)
            mujoco.mj_comPos(model, d)
            err[:3] = pos[t] - d.xpos[body]
            mujoco.mju_subQuat(dq, quat[t], d.xquat[body])  # body frame
            err[3:] = d.xmat[body].reshape(3, 3) @ dq
            mujoco.mj_jacBody(model, d, jac[:3], jac[3:], body)
            w = np.array([1.0, 1.0, 1.0, 0.1, 0.1, 0.1])[:, None]
            J, e = w * jac, w[:, 0] * err
            step = np.linalg.solve(J.T @ J + 1e-9 * np.eye(model.nv), J.T @ e)
            q = np.clip(q + step, lo, hi)
            if np.abs(step).max() < 1e-12:
                break
        out[t], e_pos[t], e_rot[t] = q, np.linalg.norm(err[:3]), np.linalg.norm(err[3:])
    return out, e_pos, e_rot


def _with_joints(ref: Reference, entry: TcdmEntry, data_root: Path | str | None, src: str
                 ) -> Reference:
    """``ref`` with ``object_joints`` fitted to its object poses (`fit_object_joints`), the fit's
    residuals in ``meta["object_joint_fit"]``; ReferenceFormatError when the model cannot put its
    tracked body where the file says (`FIT_POS_TOL`, `FIT_ROT_TOL`)."""
    asset = _articulated_asset(entry, data_root, src)
    model, body = _fit_model(asset)
    kinds = {int(t) for t in model.jnt_type}
    if not kinds <= {int(mjt) for mjt in _hinge_slide()}:
        raise AssetError(f"{src}: {asset.mjcf} has ball or free joints in its chain; only hinge "
                         "and slide joints can be fitted to the trajectory")
    q, e_pos, e_rot = fit_object_joints(model, body, ref.object_pos[:, 0], ref.object_quat[:, 0])
    t = int(np.argmax(np.maximum(e_pos / FIT_POS_TOL, e_rot / FIT_ROT_TOL)))
    if e_pos[t] > FIT_POS_TOL or e_rot[t] > FIT_ROT_TOL:
        raise ReferenceFormatError(
            f"{src}: object_translation/object_orientation at frame {t} is {e_pos[t] * 1000:.1f} mm / "
            f"{math.degrees(e_rot[t]):.1f} deg from any pose of {asset.mjcf}'s '{TRACKED_BODY}' body "
            f"(expected within {FIT_POS_TOL * 1000:g} mm / {math.degrees(FIT_ROT_TOL):g} deg: the "
            "trajectory moves it by those joints); give object_mjcf/ the model it was recorded with")
    out = ref.copy()
    out.object_joints = {model.joint(j).name: q[:, model.jnt_qposadr[j]] for j in range(model.njnt)}
    out.meta["object_joint_fit"] = {
        "method": "damped least squares per frame on the object's own model, within joint ranges",
        "pos_mm_max": float(e_pos.max() * 1000), "pos_mm_median": float(np.median(e_pos) * 1000),
        "rot_deg_max": float(np.degrees(e_rot.max()))}
    return out.validate(source=src)


def _hinge_slide() -> tuple[Any, Any]:
    import mujoco

    return mujoco.mjtJoint.mjJNT_HINGE, mujoco.mjtJoint.mjJNT_SLIDE


# ---------------------------------------------------------------------- cached import
def load_tcdm_cached(
    path: str | os.PathLike[str],
    data_root: Path | str | None | Literal["auto"] = "auto",
    fps: float | None = DEFAULT_FPS,
) -> Reference:
    """:func:`load_tcdm`, converted once into the disk cache and read from there afterwards.

    Key: sha256 of the file's content, :data:`IMPORTER_VERSION`, ``fps``, the pregrasp key, the
    object asset's cache key (so new meshes or a changed door model re-convert), and for a
    non-standard joint layout the layout and the fit's settings. Returns a fresh copy.
    """
    from dexbench.assets.cache import build_once

    p = Path(path).resolve()
    if not p.is_file():
        return load_tcdm(p, data_root, fps)  # raises the usual "no such file" error
    entry = parse_name(p)
    root = auto_root(p) if data_root == "auto" else data_root
    try:
        asset_key, layout = _asset_key(entry, root)
    except AssetError:
        return load_tcdm(p, data_root, fps)  # raises the error naming the file and the fix
    key = {"kind": "tcdm", "importer": IMPORTER_VERSION, "sha256": sha256_file(p), "fps": fps,
           "pregrasp_key": PREGRASP_KEY, "asset": asset_key, "name": p.name}
    if not layout.standard:
        key["layout"] = layout.describe()
        key["fit"] = [FIT_POS_TOL, FIT_ROT_TOL, FIT_ITERATIONS]

    def build(tmp: Path) -> dict:
        load_tcdm(p, data_root, fps).save(tmp / "reference.npz")
        return {"file": "reference.npz", "source": str(p)}

    folder, manifest = build_once("references", key, build)
    return Reference.load(folder / str(manifest["file"]))


def _asset_key(entry: TcdmEntry, data_root: Path | str | None) -> tuple[str, JointLayout]:
    """The cache key of the entry's object asset (GRAB mesh, or articulated MJCF) and its layout."""
    layout = entry.layout(data_root)
    if layout.articulated:
        from dexbench.assets.objects.articulated import load_articulated

        return load_articulated(entry.object, data_root).cache_key, layout
    from dexbench.assets.objects.grab import load_grab_object

    return load_grab_object(entry.object, data_root).cache_key, layout



# ---------------------------------------------------------------------- the articulated door
def door_scene(data_root: Path | str | None = None):
    """A `build_scene` ``extras`` hook that adds TCDM's articulated door (``object_mjcf/door.xml``:
    frame, ``door_hinge``, ``latch``) where TCDM places it, prefixed ``door/``
    (`dexbench.assets.objects.articulated.ArticulatedAsset`; materials dropped: the door's
    textures are not part of the shared data). Tasks add it as their object instead
    (``tcdm/door``, names ``object0/...``)."""
    from dexbench.assets.objects.articulated import load_articulated

    if trajectories_dir(data_root) is None:
        raise AssetError("the door model needs the TCDM data: set DEXBENCH_DATA to a folder with "
                         "tcdm_grab/")
    door = load_articulated("door", paths.data_root() if data_root is None else data_root)

    def extras(spec) -> None:
        door.attach(spec, prefix="door/")

    return extras
