"""Import real YCB meshes (``<data_root>/ycb/<ycb_name>/textured.obj``) as object assets.

Pipeline: load ``textured.obj`` (metres, object frame), clean (merge vertices ignoring texture
seams, drop degenerate and duplicate faces), decimate with quadric decimation to
``VISUAL_FACES`` faces for the visual mesh, and take collision pieces from the folder's
``contact*.stl`` (already convex, already in metres: used as is, never rescaled) or, when asked or
when there are none, from coacd on the decimated mesh. Mass = density × mesh volume.

Cache key (a *choice*): importer version, resolved source path, and size + mtime of every source
file, plus density, collision mode and decimation/coacd settings. Editing or replacing a source file
rebuilds the entry; content is not hashed so that a cached load reads no mesh bytes.
"""

from __future__ import annotations

import re
import time
from pathlib import Path

import numpy as np
import trimesh

from dexbench.assets.cache import build_once
from dexbench.assets.objects.asset import ObjectAsset, asset_from_entry, write_entry
from dexbench.assets.objects.catalogue import ObjectInfo
from dexbench.assets.objects.decompose import COACD_SETTINGS, coacd_pieces
from dexbench.errors import AssetError

IMPORTER_VERSION = 1
"""Bump when the import pipeline changes: it is part of the cache key."""
DEFAULT_DENSITY = 1250.0
"""kg/m³. A *choice*: the object density of the project that produced the DexYCB-derived
references in ``shared/data/dexycb_vividex`` (so masses match those references' physics)."""
VISUAL_FACES = 4000
"""Face count of the decimated visual mesh (also the mesh coacd sees)."""
COLLISION_MODES = ("auto", "contact", "coacd")


def contact_piece_files(src_dir: Path) -> list[Path]:
    """The ``contact<N>.stl`` files in ``src_dir``, in numeric order."""

    def index(p: Path) -> int:
        m = re.fullmatch(r"contact(\d+)\.stl", p.name)
        return int(m.group(1)) if m else -1

    return sorted((p for p in src_dir.glob("contact*.stl") if index(p) >= 0), key=index)


def read_textured_obj(path: Path) -> trimesh.Trimesh:
    """Load and clean a YCB ``textured.obj`` (geometry only); ``AssetError`` if missing/corrupt."""
    if not path.is_file():
        raise AssetError(
            f"missing mesh {path}: put the YCB textured.obj there, or use the procedural object "
            "(load_object(..., prefer_real=False))"
        )
    try:
        mesh = trimesh.load(path, force="mesh", process=False, skip_materials=True)
    except Exception as exc:
        raise AssetError(f"cannot read mesh {path} ({exc}): replace it with a valid OBJ") from exc
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) < 4:
        raise AssetError(f"mesh {path} has no usable triangles: replace it with a valid OBJ")
    return clean_mesh(mesh)


def clean_mesh(mesh: trimesh.Trimesh) -> trimesh.Trimesh:
    """Merge coincident vertices (ignoring UVs/normals), drop degenerate and duplicate faces."""
    out = trimesh.Trimesh(np.asarray(mesh.vertices, float), np.asarray(mesh.faces), process=True)
    out.update_faces(out.nondegenerate_faces())
    out.update_faces(out.unique_faces())
    out.remove_unreferenced_vertices()
    return out


def decimate(mesh: trimesh.Trimesh, faces: int = VISUAL_FACES) -> trimesh.Trimesh:
    """Quadric-decimate ``mesh`` to about ``faces`` faces (unchanged if already smaller)."""
    if len(mesh.faces) <= faces:
        return mesh
    try:
        out = mesh.simplify_quadric_decimation(face_count=faces)
    except ImportError as exc:
        raise AssetError(
            "mesh decimation needs the fast-simplification package: pip install fast-simplification"
        ) from exc
    return clean_mesh(out)


def mesh_volume(mesh: trimesh.Trimesh) -> float:
    """Enclosed volume (m³) by the divergence theorem; YCB scans have small holes, which this
    tolerates (the error is about the area of the holes)."""
    vol = abs(float(mesh.volume))
    if not vol > 0:
        raise AssetError("mesh encloses no volume: check that it is a closed surface")
    return vol


def _source_stamp(files: list[Path]) -> list[tuple[str, int, int]]:
    stamps = []
    for f in files:
        st = f.stat()
        stamps.append((f.name, st.st_size, st.st_mtime_ns))
    return stamps


def _collision_mode(src_dir: Path, collision: str) -> tuple[str, list[Path]]:
    """The collision source (``"contact"`` pieces or ``"coacd"``) and the pieces to use
    (``collision`` already checked)."""
    contacts = contact_piece_files(src_dir)
    if collision == "contact" and not contacts:
        raise AssetError(f"no contact*.stl pieces in {src_dir}: use collision='coacd' or 'auto'")
    mode = "contact" if collision == "contact" or (collision == "auto" and contacts) else "coacd"
    return mode, contacts if mode == "contact" else []


def _convex_pieces(files: list[Path]) -> list[trimesh.Trimesh]:
    """The convex hull of each ``contact*.stl`` piece (`AssetError` naming an unreadable one)."""
    pieces = []
    for f in files:
        try:
            piece = trimesh.load(f, force="mesh")
        except Exception as exc:
            raise AssetError(f"cannot read {f} ({exc}): replace or delete it") from exc
        pieces.append(trimesh.convex.convex_hull(piece.vertices))
    return pieces


def import_ycb_mesh(
    src_dir: Path,
    info: ObjectInfo,
    density: float | None = DEFAULT_DENSITY,
    collision: str = "auto",
) -> ObjectAsset:
    """Import ``src_dir/textured.obj`` as an asset (cached).

    ``density`` in kg/m³; ``None`` means "the catalogue's published mass" (what `load_object`
    uses: at 1250 kg/m³ the scanned cracker box would weigh 2.7 kg
    and the pitcher 3.2 kg). ``collision``: ``"auto"`` (``contact*.stl`` when present, else coacd),
    ``"contact"`` (require the pieces) or ``"coacd"`` (decompose the decimated mesh).
    """
    if collision not in COLLISION_MODES:
        raise AssetError(f"collision={collision!r}: use one of {', '.join(COLLISION_MODES)}")
    src_dir = Path(src_dir).resolve()
    obj = src_dir / "textured.obj"
    if not obj.is_file():
        read_textured_obj(obj)  # raises the AssetError
    mode, contacts = _collision_mode(src_dir, collision)
    key = {
        "kind": "ycb",
        "importer": IMPORTER_VERSION,
        "object": info.ycb_name,
        "path": str(src_dir),
        "files": _source_stamp([obj, *contacts]),
        "density": None if density is None else float(density),
        "collision": mode,
        "visual_faces": VISUAL_FACES,
        "coacd": COACD_SETTINGS if mode == "coacd" else None,
    }

    def build(tmp: Path) -> dict:
        t0 = time.perf_counter()
        full = read_textured_obj(obj)
        volume = mesh_volume(full)
        visual = decimate(full)
        pieces = _convex_pieces(contacts) if mode == "contact" else coacd_pieces(visual)
        extra = {"object": info.id, "volume": volume,
                 "density": None if density is None else float(density),
                 "build_seconds": time.perf_counter() - t0}
        return write_entry(tmp, source="ycb", visual=visual, pieces=pieces,
                           mass=info.mass_kg if density is None else density * volume, extra=extra)

    entry, manifest = build_once("objects", key, build)
    return asset_from_entry(info, entry, manifest)
