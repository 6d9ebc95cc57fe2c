"""Importer for the DexYCB-derived Adroit references of ViViDex / object_sim (``dexycb_vividex``):
the reference library's ``dexycb`` source (`dexbench.references.library`; ``meta["source"]`` is
``"dexycb_vividex"``). The raw DexYCB layout is `dexbench.references.dexycb_raw`.

Files: ``<data_root>/dexycb_vividex/trajectories/ycb-<object>-<date>-subject-<NN>-<sequence>.npz``
with ``<sequence>`` the DexYCB sequence folder ``<date>_<time>`` (e.g. ``20200709_141754``).
Each frame is one control step of ``SIM_SUBSTEPS`` × 0.0025 s / ``DATA_SUBSTEPS`` (10 × 0.0025 s =
40 Hz); positions are metres in DexBench's world frame (the Adroit relocate frame, table top z = 0),
``object_orientation`` is wxyz.

Reference names (the ``<reference>`` part of a task id) are ``s<NN>_<date>_<time>``, e.g.
``s01_20200709_141754``: subject plus the full DexYCB sequence name. Only ``[a-z0-9_]`` is used so a
name never contains the ``-`` that separates task-id parts. The full sequence name is unique by
construction in DexYCB (the time alone, ``s01_141754``, happens to be unique over the 310 files too,
but would not be guaranteed for other subsets), and it lets one find the raw DexYCB sequence.
"""

from __future__ import annotations

import functools
import os
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dexbench.errors import ReferenceFormatError
from dexbench.references._io import (
    Fail,
    check_numbers,
    failer,
    npz_names,
    quat_norms,
    read_int,
    read_npz,
    read_substeps,
    source_dir,
)
from dexbench.references.reference import Reference

SOURCE = "dexycb_vividex"
SUBDIR = ("dexycb_vividex", "trajectories")
LICENSE = "MIT (object_sim); DexYCB CC BY-NC 4.0"
HAND = "adroit"
SIM_TIMESTEP = 0.0025  # s, the source project's physics timestep
ADROIT_NQ = 30
ADROIT_KEYPOINTS = ("palm", "thumb", "index", "middle", "ring", "little")

_NAME_RE = re.compile(
    r"^ycb-(?P<object>\d{3}_[a-z0-9_]+)-(?P<date>\d{8})-subject-(?P<subject>\d{2})-"
    r"(?P<sequence>\d{8}_\d{6})\.npz$"
)
_REQUIRED = ("object_name", "robot_qpos", "robot_jpos", "object_translation",
             "object_orientation", "pregrasp_step", "SIM_SUBSTEPS", "DATA_SUBSTEPS")


@dataclass(frozen=True)
class VividexEntry:
    """One ``dexycb_vividex`` file, as described by its name (nothing read from it)."""

    path: Path
    object_name: str  # e.g. "006_mustard_bottle"
    date: str  # DexYCB subject capture date, "YYYYMMDD"
    subject: int  # DexYCB subject number, 1..10
    sequence: str  # DexYCB sequence folder, "YYYYMMDD_HHMMSS"

    @property
    def object_id(self) -> str:
        """Canonical object id, ``ycb/<object_name>``."""
        return f"ycb/{self.object_name}"

    @property
    def name(self) -> str:
        """The reference name (see :func:`reference_name`)."""
        return reference_name(self)


def parse_name(filename: str | os.PathLike[str]) -> VividexEntry:
    """Parse ``ycb-<object>-<date>-subject-<NN>-<date>_<time>.npz``; ReferenceFormatError if not."""
    path = Path(filename)
    m = _NAME_RE.match(path.name)
    if m is None:
        raise ReferenceFormatError(
            f"{path}: file name does not match ycb-<object>-<date>-subject-<NN>-<date>_<time>.npz; "
            "keep the dexycb_vividex file names as distributed"
        )
    return VividexEntry(
        path=path,
        object_name=m["object"],
        date=m["date"],
        subject=int(m["subject"]),
        sequence=m["sequence"],
    )


def reference_name(entry: VividexEntry) -> str:
    """Short id-safe reference name ``s<NN>_<date>_<time>``, e.g. ``s01_20200709_141754``."""
    return f"s{entry.subject:02d}_{entry.sequence}"


def trajectories_dir(data_root: Path | None = None) -> Path | None:
    """``<data_root>/dexycb_vividex/trajectories``; None when there is no data root."""
    return source_dir(data_root, SUBDIR)


def discover_vividex(data_root: Path | None = None) -> list[VividexEntry]:
    """All ``dexycb_vividex`` files under ``data_root`` (default: ``paths.data_root()``), sorted.

    Reads file names only (fast enough for registration); returns [] when the root or folder is
    absent. Names that do not parse are skipped.
    """
    folder = trajectories_dir(data_root)
    out = []
    for name in npz_names(folder):
        m = _NAME_RE.match(name)
        if m is not None:
            out.append(VividexEntry(folder / name, m["object"], m["date"], int(m["subject"]),
                                    m["sequence"]))
    return out


def load_vividex(path: str | os.PathLike[str]) -> Reference:
    """Convert one ``dexycb_vividex`` file to a validated :class:`Reference` (K = 1, H = 0).

    ``robot_qpos["adroit"]`` (T, 30) in the joint order of gymnasium-robotics' Adroit;
    ``robot_keypoints["adroit"]`` (T, 6, 3) world positions of palm, thumb, index, middle, ring,
    little fingertips; quaternions normalised.
    """
    path = Path(path)
    fail = failer(str(path), "re-download the dexycb_vividex file")
    data = read_npz(path)
    for key in _REQUIRED:
        if key not in data:
            fail(key, "is missing (required dexycb_vividex key)")
    try:
        entry: VividexEntry | None = parse_name(path)
    except ReferenceFormatError:
        entry = None
    object_name = _object_name(data, entry, fail)
    sim_substeps, data_substeps = read_substeps(data, fail)
    fps = data_substeps / (sim_substeps * SIM_TIMESTEP)
    _check_arrays(data, fail)
    pregrasp = read_int(data, "pregrasp_step", fail)
    return _reference(path, data, entry, object_name, fps, pregrasp)


def _object_name(data: dict[str, np.ndarray], entry: VividexEntry | None, fail: Fail) -> str:
    """The file's ``object_name``: a non-empty string, the one its file name says."""
    obj = data["object_name"]
    if obj.shape != () or obj.dtype.kind != "U" or not obj.item():
        fail("object_name", f"is {obj!r}, expected a non-empty string scalar")
    object_name = str(obj.item())
    if entry is not None and entry.object_name != object_name:
        fail("object_name", f"is {object_name!r} but the file name says {entry.object_name!r}",
             "restore the distributed file name")
    return object_name


def _check_arrays(data: dict[str, np.ndarray], fail: Fail) -> None:
    """The per-frame arrays: T frames of 30 joints, 6 keypoints and an object pose, finite, unit
    quaternions possible (none zero), ``length`` (if any) = T."""
    qpos = data["robot_qpos"]
    if qpos.ndim != 2 or qpos.shape[1] != ADROIT_NQ or qpos.shape[0] < 1:
        fail("robot_qpos", f"has shape {qpos.shape}, expected (T, {ADROIT_NQ})")
    T = qpos.shape[0]
    for key, shape in (("robot_jpos", (T, len(ADROIT_KEYPOINTS), 3)),
                       ("object_translation", (T, 3)), ("object_orientation", (T, 4))):
        a = data[key]
        if a.shape != shape:
            fail(key, f"has shape {a.shape}, expected {shape} (T={T} from robot_qpos)")
        check_numbers(key, a, fail)
    quat_norms("object_orientation", np.asarray(data["object_orientation"], dtype=np.float64), fail)
    if "length" in data:
        length = read_int(data, "length", fail)
        if length != T:
            fail("length", f"is {length} but the arrays have T={T} frames")


def _reference(path: Path, data: dict[str, np.ndarray], entry: VividexEntry | None,
               object_name: str, fps: float, pregrasp: int) -> Reference:
    """The checked arrays as a validated reference (world frame already; quaternions normalised)."""
    meta = {
        "source": SOURCE,
        "subject": entry.subject if entry else None,
        "sequence": entry.sequence if entry else None,
        "date": entry.date if entry else None,
        "license": LICENSE,
        "original_fps": fps,
        "file": path.name,
        "notes": "Adroit retargeting of DexYCB (ViViDex/object_sim); kinematic, not physical",
    }
    quat = np.asarray(data["object_orientation"], dtype=np.float64)
    ref = Reference(
        object_ids=(f"ycb/{object_name}",),
        object_pos=np.asarray(data["object_translation"], dtype=np.float64)[:, None, :],
        object_quat=quat[:, None, :],
        fps=fps,
        hand_sides=(),
        robot_qpos={HAND: np.asarray(data["robot_qpos"], dtype=np.float64)},
        robot_keypoints={HAND: np.asarray(data["robot_jpos"], dtype=np.float64)},
        pregrasp_step=pregrasp,
        meta=meta,
    )
    src = str(path)
    return ref.normalize_quats(source=src).validate(source=src)


@functools.lru_cache(maxsize=1024)
def _load_cached(path: str, mtime_ns: int, size: int) -> Reference:
    return load_vividex(path)


def load_vividex_cached(path: str | os.PathLike[str]) -> Reference:
    """:func:`load_vividex`, converted once per (path, mtime, size) in this process.

    Returns a fresh copy each call, so callers may modify it.
    """
    p = Path(path).resolve()
    try:
        st = p.stat()
    except OSError:
        return load_vividex(p)  # raises the usual "no such reference file" error
    return _load_cached(str(p), st.st_mtime_ns, st.st_size).copy()
