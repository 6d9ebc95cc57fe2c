"""Importer for raw DexYCB sequences (SPEC §3, "DexYCB raw layout") into :class:`Reference`: the
reference library's ``dexycb_raw`` source once imported (``dexbench data import dexycb``;
``meta["source"]`` is ``"dexycb"``). The DexYCB-derived ViViDex files are `dexbench.references.dexycb`.

Reads ``<root>/<subject>/<sequence>/meta.yml``, the per-frame ``<serial>/labels_<frame:06d>.npz``
(``pose_y`` (n_obj, 3, 4) object [R | t] and ``joint_3d`` (H, 21, 3) hand joints, metres, in that
camera's frame) and ``<root>/calibration/extrinsics_<id>/extrinsics.yml``. MANO model files and
``pose.npz`` are not needed.

Frames. ``extrinsics[serial]`` and ``extrinsics["apriltag"]`` are row-major 3 × 4 [R | t] mapping
that frame into the master-camera frame, so a camera point goes to the world (AprilTag) frame as
``p_world = T_tag⁻¹ · T_serial · p_cam``; the table top is z = 0 there. Labels come from the master
camera (``extrinsics.yml`` ``master``); an entry (object or hand) that the master does not annotate
in a frame, or a frame whose master labels file is missing, is taken from the other serials in
``meta.yml`` order. An entry is "not annotated" when it is all zeros (SPEC) or all −1 (the sentinel
the released ``joint_3d`` uses).

Output. Objects: the grasped one (``ycb_ids[ycb_grasp_ind]``) first, then the others in ``meta.yml``
order (``meta["object_order"]`` gives the original indices); ids ``ycb/<name>`` from the catalogue.
Object frames not annotated by any camera are filled by linear (position) / slerp (rotation)
interpolation between annotated frames, held at the ends; ``object_quat`` is wxyz with a continuous
sign (first frame w ≥ 0). Hand keypoints that no camera annotates are NaN (MANO order = DexYCB's
``joint_3d`` order). With ``recenter`` the x, y of everything are shifted so that the grasped
object's first annotated position is at (0, 0) (z untouched); the shift is ``meta["world_offset_m"]``.
The 30 fps source is resampled to ``fps`` with :meth:`Reference.resample` (linear / slerp; an output
frame interpolated from a NaN keypoint sample is NaN, one that hits a sample exactly keeps it).

Pre-grasp rule (*choice*, no meshes needed), evaluated at the output rate: the onset is the first
frame where either (a) some hand keypoint lies inside the grasped object's catalogue bounding box
(object frame, ``bounds_m``) grown by ``CONTACT_MARGIN_M`` on every side, or (b) the grasped object
is more than ``MOTION_ONSET_M`` from its first-frame position; ``pregrasp_step = max(onset − 1, 0)``.
The box (not the circumscribed sphere) keeps (a) from firing several cm early on long objects; the
margin covers the ~1 cm between a joint centre and the skin. With no onset at all, ``pregrasp_step``
is the last frame and ``meta["pregrasp_rule"]`` says "none".

Every problem with the files raises :class:`ReferenceFormatError` with one line naming the file,
what is wrong and the fix.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from dexbench.errors import AssetError, ReferenceFormatError
from dexbench.references._io import NPZ_ERRORS, fail_at, read_yaml
from dexbench.references.reference import N_HUMAN_KEYPOINTS, Reference
from dexbench.timing import FPS

log = logging.getLogger(__name__)

SOURCE = "dexycb"
LICENSE = "CC BY-NC 4.0 (DexYCB)"
ORIGINAL_FPS = 30.0  # Hz, DexYCB capture rate
DEFAULT_FPS = FPS  # Hz, DexBench control rate
CONTACT_MARGIN_M = 0.01  # *choice*: keypoint within 1 cm of the grasped object's bounding box
MOTION_ONSET_M = 0.005  # *choice*: grasped object moved more than 5 mm from its start
ROTATION_TOL = 1e-2  # max |RᵀR − I| entry accepted for a rotation block
NOT_ANNOTATED = (0.0, -1.0)  # an entry filled with one of these values is "not annotated"
META_FILE = "meta.yml"
LABELS_FILE = "labels_{frame:06d}.npz"
_META_KEYS = ("serials", "num_frames", "ycb_ids", "ycb_grasp_ind", "mano_sides", "extrinsics")


class ImportedPaths(list):
    """The paths written by :func:`import_dexycb` (a ``list[Path]``).

    ``failures``: ``[(sequence_dir, error message)]`` for the sequences that did not import.
    """

    def __init__(self, paths: Sequence[Path] = (), failures: Sequence[tuple[Path, str]] = ()) -> None:
        super().__init__(paths)
        self.failures: list[tuple[Path, str]] = list(failures)


# ---------------------------------------------------------------------- discovery
def discover_dexycb(root: Path) -> list[Path]:
    """Sequence folders ``<root>/<subject>/<sequence>`` that hold a ``meta.yml``, sorted ([] if none)."""
    root = Path(root)
    if not root.is_dir():
        return []
    return sorted(p.parent for p in root.glob(f"*/*/{META_FILE}") if p.is_file())


# ---------------------------------------------------------------------- calibration / labels readers
def _is_rotation(r: np.ndarray) -> bool:
    """Whether the 3 × 3 block ``r`` is a proper rotation (within `ROTATION_TOL`)."""
    return not (np.abs(r.T @ r - np.eye(3)).max() > ROTATION_TOL or np.linalg.det(r) < 0)


def _rigid(path: Path, name: str, value: Any) -> np.ndarray:
    """A 4 × 4 homogeneous transform from 12 row-major [R | t] numbers."""
    try:
        a = np.asarray(value, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        a = np.zeros(0)
    if a.shape != (12,) or not np.isfinite(a).all():
        fail_at(path, f"extrinsics[{name!r}] is not 12 finite numbers (row-major 3x4 [R|t])",
                 "re-extract extrinsics.yml from the DexYCB calibration archive")
    m = np.eye(4)
    m[:3] = a.reshape(3, 4)
    if not _is_rotation(m[:3, :3]):
        fail_at(path, f"extrinsics[{name!r}] rotation is not orthonormal",
                 "re-extract extrinsics.yml from the DexYCB calibration archive")
    return m


class _Labels:
    """``pose_y`` and ``joint_3d`` of one labels file (read lazily, only those two keys)."""

    def __init__(self, path: Path, n_obj: int, n_hands: int) -> None:
        self.path = path
        try:
            with open(path, "rb") as f:
                magic = f.read(4)
            if magic[:2] != b"PK":
                raise ValueError("not a zip archive" if magic else "empty file")
            with np.load(path, allow_pickle=False) as data:
                missing = [k for k in ("pose_y", "joint_3d") if k not in data.files]
                if missing:
                    fail_at(path, f"has no {missing[0]!r} array", "re-extract the labels file")
                pose_y = np.asarray(data["pose_y"])
                joint = np.asarray(data["joint_3d"])
        except NPZ_ERRORS as exc:
            fail_at(path, f"is not a readable labels .npz ({type(exc).__name__}: "
                     f"{str(exc).splitlines()[0] if str(exc) else ''})",
                     "re-extract the labels file from the DexYCB archive")
        for key, arr, shape in (("pose_y", pose_y, (n_obj, 3, 4)),
                                ("joint_3d", joint, (n_hands, N_HUMAN_KEYPOINTS, 3))):
            if arr.dtype.kind not in "fiu" or arr.shape != shape:
                fail_at(path, f"{key} has shape {arr.shape} dtype {arr.dtype}, expected {shape} numbers "
                         f"(from meta.yml: {n_obj} ycb_ids, {n_hands} mano_sides)",
                         "check meta.yml against the labels or re-extract the sequence")
            if not np.isfinite(arr).all():
                fail_at(path, f"{key} has NaN/inf", "re-extract the labels file")
        self.pose_y = pose_y.astype(np.float64)
        self.joint = joint.astype(np.float64)
        self.obj_ok = ~_unannotated(self.pose_y)
        self.hand_ok = ~_unannotated(self.joint)
        for o in np.flatnonzero(self.obj_ok):
            r = self.pose_y[o, :, :3]
            if not _is_rotation(r):
                fail_at(path, f"pose_y[{o}] rotation is not orthonormal",
                         "re-extract the labels file from the DexYCB archive")


def _unannotated(arr: np.ndarray) -> np.ndarray:
    """Per leading index: True where the entry is all 0 or all -1."""
    flat = arr.reshape(arr.shape[0], -1)
    return np.any([np.all(flat == v, axis=1) for v in NOT_ANNOTATED], axis=0)


# ---------------------------------------------------------------------- meta
def _read_meta(seq_dir: Path) -> dict[str, Any]:
    path = seq_dir / META_FILE
    meta = read_yaml(path, "DexYCB sequence meta")
    for key in _META_KEYS:
        if key not in meta:
            fail_at(path, f"has no {key!r} entry", "re-extract meta.yml from the DexYCB archive")
    fix = "re-extract meta.yml from the DexYCB archive"
    serials = meta["serials"]
    if not isinstance(serials, list) or not serials:
        fail_at(path, f"serials is {serials!r}, expected a non-empty list of camera serials", fix)
    nf = meta["num_frames"]
    if isinstance(nf, bool) or not isinstance(nf, int) or nf < 1:
        fail_at(path, f"num_frames is {nf!r}, expected an integer >= 1", fix)
    ids = meta["ycb_ids"]
    if (not isinstance(ids, list) or not ids
            or any(isinstance(i, bool) or not isinstance(i, int) for i in ids)):
        fail_at(path, f"ycb_ids is {ids!r}, expected a non-empty list of DexYCB object indices", fix)
    g = meta["ycb_grasp_ind"]
    if isinstance(g, bool) or not isinstance(g, int) or not 0 <= g < len(ids):
        fail_at(path, f"ycb_grasp_ind is {g!r}, expected an index into ycb_ids (0..{len(ids) - 1})", fix)
    sides = meta["mano_sides"]
    sides = [sides] if isinstance(sides, str) else sides
    if (not isinstance(sides, list) or any(s not in ("right", "left") for s in sides)
            or len(set(sides)) != len(sides)):
        fail_at(path, f"mano_sides is {meta['mano_sides']!r}, expected a list of distinct "
                 "'right'/'left'", fix)
    if meta["extrinsics"] is None or isinstance(meta["extrinsics"], (list, dict)):
        fail_at(path, f"extrinsics is {meta['extrinsics']!r}, expected a calibration id", fix)
    return {**meta, "serials": [str(s) for s in serials], "mano_sides": list(sides),
            "extrinsics": str(meta["extrinsics"])}


def _object_infos(path: Path, ycb_ids: list[int]) -> list[Any]:
    from dexbench.assets.objects.catalogue import by_dexycb_index

    out = []
    for i in ycb_ids:
        try:
            out.append(by_dexycb_index(i))
        except AssetError as exc:
            fail_at(path, f"ycb_ids has {i}, not a DexYCB object index ({exc})",
                     "use indices 1..21 as in the DexYCB release")
    return out


# ---------------------------------------------------------------------- main loader
def load_dexycb_sequence(
    seq_dir: Path,
    calibration_root: Path | None = None,
    fps: float = DEFAULT_FPS,
    recenter: bool = True,
) -> Reference:
    """One DexYCB sequence folder → a validated :class:`Reference` at ``fps`` Hz (see module doc).

    ``calibration_root`` defaults to ``<seq_dir>/../../calibration``. Positions in metres in the
    AprilTag world frame (table top z = 0), x, y shifted by ``meta["world_offset_m"]`` when
    ``recenter``; quaternions wxyz; ``human_keypoints`` (T, H, 21, 3), NaN where not annotated.
    """
    seq_dir = Path(seq_dir)
    meta = _read_meta(seq_dir)
    master, order, to_world = _read_extrinsics(seq_dir, meta, calibration_root)
    infos = _object_infos(seq_dir / META_FILE, list(meta["ycb_ids"]))
    tracks = _read_labels(seq_dir, meta, order, to_world)
    pos, quat, interpolated = _fill_objects(seq_dir / order[0], tracks, meta, infos)
    g = int(meta["ycb_grasp_ind"])
    first = int(np.flatnonzero(tracks.obj_ok[:, g])[0])
    offset = np.zeros(3)
    if recenter:
        offset[:2] = -tracks.obj_t[first, g, :2]
    pos += offset
    tracks.kp += offset
    ref = _source_reference(seq_dir, meta, master, infos, tracks, pos, quat, offset, interpolated)
    fps = float(fps)
    if not (math.isfinite(fps) and fps > 0):
        fail_at(seq_dir, f"fps={fps!r} was asked for", "give an output rate > 0 in Hz (default 40)")
    if fps != ORIGINAL_FPS:
        ref = ref.resample(fps)
    ref.pregrasp_step, rule = _pregrasp(ref, infos[g].bounds_m)
    ref.meta["pregrasp_rule"] = rule
    return ref.validate(source=str(seq_dir))


def _read_extrinsics(seq_dir: Path, meta: dict[str, Any], calibration_root: Path | None
                     ) -> tuple[str, list[str], dict[str, np.ndarray]]:
    """The master camera, the cameras in label order (master first, then ``meta.yml``'s) and
    each camera's camera → world (AprilTag) transform, 4 × 4."""
    if calibration_root is None:
        calibration_root = seq_dir.resolve().parent.parent / "calibration"
    ext_path = Path(calibration_root) / f"extrinsics_{meta['extrinsics']}" / "extrinsics.yml"
    ext = read_yaml(ext_path, f"camera extrinsics {meta['extrinsics']!r} named by {seq_dir / META_FILE}")
    fix_ext = "re-extract extrinsics.yml from the DexYCB calibration archive"
    if "master" not in ext or not isinstance(ext.get("extrinsics"), dict):
        fail_at(ext_path, "needs 'master' and an 'extrinsics' mapping", fix_ext)
    transforms = {str(k): v for k, v in ext["extrinsics"].items()}
    master = str(ext["master"])
    order = [master] + [s for s in meta["serials"] if s != master]
    for name in ("apriltag", *order):
        if name not in transforms:
            fail_at(ext_path, f"extrinsics has no entry for {name!r}", fix_ext)
    tag_inv = np.linalg.inv(_rigid(ext_path, "apriltag", transforms["apriltag"]))
    return master, order, {s: tag_inv @ _rigid(ext_path, s, transforms[s]) for s in order}


@dataclass
class _Tracks:
    """Per source frame, in the world frame: which objects are annotated (F, n_obj), their
    rotations (F, n_obj, 3, 3) and positions (F, n_obj, 3), the hand keypoints (F, H, 21, 3; NaN
    where no camera annotates them), and how many frames each fallback camera supplied."""

    obj_ok: np.ndarray
    obj_R: np.ndarray  # noqa: N815 - a rotation
    obj_t: np.ndarray
    kp: np.ndarray
    fallback: dict[str, int]


def _read_labels(seq_dir: Path, meta: dict[str, Any], order: list[str],
                 to_world: dict[str, np.ndarray]) -> _Tracks:
    """Every frame's labels: the master camera's, an entry it does not annotate (or a missing
    file) taken from the next camera in ``order``; mapped into the world frame."""
    F, n_obj, H = meta["num_frames"], len(meta["ycb_ids"]), len(meta["mano_sides"])
    out = _Tracks(np.zeros((F, n_obj), dtype=bool), np.tile(np.eye(3), (F, n_obj, 1, 1)),
                  np.zeros((F, n_obj, 3)), np.full((F, H, N_HUMAN_KEYPOINTS, 3), np.nan), {})
    for f in range(F):
        need_obj = np.ones(n_obj, dtype=bool)
        need_hand = np.ones(H, dtype=bool)
        found_file = False
        for s in order:
            if not (need_obj.any() or need_hand.any()):
                break
            path = seq_dir / s / LABELS_FILE.format(frame=f)
            if not path.is_file():
                continue
            found_file = True
            lab = _Labels(path, n_obj, H)
            m = to_world[s]
            take_o = need_obj & lab.obj_ok
            take_h = need_hand & lab.hand_ok
            if take_o.any():
                p = lab.pose_y[take_o]
                out.obj_R[f, take_o] = m[:3, :3] @ p[:, :, :3]
                out.obj_t[f, take_o] = p[:, :, 3] @ m[:3, :3].T + m[:3, 3]
                out.obj_ok[f, take_o] = True
            if take_h.any():
                out.kp[f, take_h] = lab.joint[take_h] @ m[:3, :3].T + m[:3, 3]
            if s != order[0] and (take_o.any() or take_h.any()):
                out.fallback[s] = out.fallback.get(s, 0) + 1
            need_obj &= ~take_o
            need_hand &= ~take_h
        if not found_file:
            fail_at(seq_dir / order[0] / LABELS_FILE.format(frame=f),
                    f"is missing and no other serial ({', '.join(order[1:]) or 'none'}) has labels for "
                    f"frame {f} of num_frames={F}", "re-extract the sequence or fix num_frames in meta.yml")
    return out


def _fill_objects(master_dir: Path, tracks: _Tracks, meta: dict[str, Any], infos: list[Any]
                  ) -> tuple[np.ndarray, np.ndarray, dict[str, int]]:
    """Object positions (F, n_obj, 3) and continuous wxyz quaternions (F, n_obj, 4) at every
    frame: unannotated frames filled by linear positions and slerp rotations, held at the ends;
    and how many frames of each object were filled."""
    from scipy.spatial.transform import Rotation, Slerp

    F, ycb_ids = meta["num_frames"], list(meta["ycb_ids"])
    frames = np.arange(F, dtype=np.float64)
    pos = np.empty((F, len(ycb_ids), 3))
    quat = np.empty((F, len(ycb_ids), 4))
    interpolated: dict[str, int] = {}
    for o in range(len(ycb_ids)):
        idx = np.flatnonzero(tracks.obj_ok[:, o])
        if idx.size == 0:
            fail_at(master_dir / "labels_*.npz", f"object {o} of ycb_ids (DexYCB index "
                    f"{ycb_ids[o]}, {infos[o].id}) is never annotated in any camera",
                    "drop this sequence or re-extract its labels")
        interpolated[infos[o].id] = int(F - idx.size)
        for c in range(3):
            pos[:, o, c] = np.interp(frames, idx, tracks.obj_t[idx, o, c])
        rots = Rotation.from_matrix(tracks.obj_R[idx, o])
        if idx.size == 1:
            q = np.repeat(rots.as_quat(scalar_first=True), F, axis=0)
        else:
            q = Slerp(idx.astype(np.float64), rots)(np.clip(frames, idx[0], idx[-1])).as_quat(
                scalar_first=True)
        quat[:, o] = _continuous(q)
    return pos, quat, interpolated


def _source_reference(seq_dir: Path, meta: dict[str, Any], master: str, infos: list[Any],
                      tracks: _Tracks, pos: np.ndarray, quat: np.ndarray, offset: np.ndarray,
                      interpolated: dict[str, int]) -> Reference:
    """The sequence at the source rate (grasped object first), quaternions normalised."""
    ycb_ids, g, sides = list(meta["ycb_ids"]), int(meta["ycb_grasp_ind"]), meta["mano_sides"]
    out_order = [g] + [o for o in range(len(ycb_ids)) if o != g]
    note = ("DexYCB raw labels (master camera, others as fallback) in the AprilTag frame; objects "
            "interpolated where unannotated, hand keypoints NaN there")
    ref_meta = {
        "source": SOURCE,
        "subject": seq_dir.resolve().parent.name,
        "sequence": seq_dir.resolve().name,
        "license": LICENSE,
        "original_fps": ORIGINAL_FPS,
        "num_frames": meta["num_frames"],
        "serial": master,
        "fallback_serials": dict(sorted(tracks.fallback.items())),
        "extrinsics": meta["extrinsics"],
        "ycb_ids": ycb_ids,
        "ycb_grasp_ind": g,
        "object_order": out_order,
        "mano_sides": list(sides),
        "world_offset_m": [float(x) for x in offset],
        "interpolated_object_frames": interpolated,
        "notes": note,
    }
    return Reference(
        object_ids=tuple(infos[o].id for o in out_order),
        object_pos=pos[:, out_order],
        object_quat=quat[:, out_order],
        fps=ORIGINAL_FPS,
        hand_sides=tuple(sides),
        human_keypoints=tracks.kp,
        meta=ref_meta,
    ).normalize_quats(source=str(seq_dir))


def _continuous(q: np.ndarray) -> np.ndarray:
    """(T, 4) quaternions with the sign flipped so that consecutive ones have q·q' ≥ 0, q[0].w ≥ 0."""
    q = q.copy()
    if q[0, 0] < 0:
        q[0] = -q[0]
    if len(q) > 1:
        dots = np.sum(q[1:] * q[:-1], axis=-1)
        q[1:] *= np.cumprod(np.where(dots < 0, -1.0, 1.0))[:, None]
    return q


def _pregrasp(ref: Reference, bounds: Any) -> tuple[int, str]:
    """Pre-grasp step and which rule fired ("contact", "motion" or "none"); see the module doc."""
    from scipy.spatial.transform import Rotation

    T = ref.T
    pos, quat = ref.object_pos[:, 0], ref.object_quat[:, 0]
    moved = np.linalg.norm(pos - pos[0], axis=-1) > MOTION_ONSET_M
    touch = np.zeros(T, dtype=bool)
    if ref.H:
        rot = Rotation.from_quat(quat, scalar_first=True).as_matrix()  # (T, 3, 3) object → world
        pts = ref.human_keypoints.reshape(T, -1, 3) - pos[:, None, :]
        local = np.einsum("tji,tnj->tni", rot, pts)  # Rᵀ (p − t)
        lo = np.asarray(bounds[0]) - CONTACT_MARGIN_M
        hi = np.asarray(bounds[1]) + CONTACT_MARGIN_M
        with np.errstate(invalid="ignore"):
            inside = np.all((local >= lo) & (local <= hi), axis=-1)  # NaN → False
        touch = inside.any(axis=-1)
    onset = touch | moved
    if not onset.any():
        return T - 1, "none"
    t0 = int(np.argmax(onset))
    return max(t0 - 1, 0), "contact" if touch[t0] else "motion"


# ---------------------------------------------------------------------- batch import
def import_dexycb_report(
    root: Path, out_dir: Path, **kwargs: Any
) -> tuple[list[Path], list[tuple[Path, str]]]:
    """Import every sequence under ``root``; never raises for a failing sequence.

    Writes ``<out_dir>/<subject>__<sequence>.npz``; ``kwargs`` go to :func:`load_dexycb_sequence`.
    Returns (written paths, [(sequence dir, error message)] of the failures), both sorted by sequence.
    """
    out_dir = Path(out_dir)
    paths: list[Path] = []
    failures: list[tuple[Path, str]] = []
    for seq in discover_dexycb(Path(root)):
        try:
            ref = load_dexycb_sequence(seq, **kwargs)
            paths.append(ref.save(out_dir / f"{seq.parent.name}__{seq.name}.npz"))
        except ReferenceFormatError as exc:
            log.warning("DexYCB sequence %s not imported: %s", seq, exc)
            failures.append((seq, str(exc)))
    return paths, failures


def import_dexycb(root: Path, out_dir: Path, **kwargs: Any) -> ImportedPaths:
    """Import every sequence under ``root`` to ``<out_dir>/<subject>__<sequence>.npz``.

    Returns the written paths as an :class:`ImportedPaths` list whose ``failures`` attribute lists
    ``(sequence dir, message)`` for the sequences that failed (each also logged as a warning).
    Raises ReferenceFormatError only when nothing imported (no sequence found, or all failed).
    """
    paths, failures = import_dexycb_report(root, out_dir, **kwargs)
    if not paths:
        if not failures:
            fail_at(root, f"has no DexYCB sequences (<subject>/<sequence>/{META_FILE})",
                     "point at the extracted DexYCB root that holds the subject folders")
        listing = " | ".join(msg for _, msg in failures)
        fail_at(root, f"no DexYCB sequence imported, {len(failures)} failed: {listing}",
                 "fix the files named above")
    return ImportedPaths(paths, failures)
