"""Load an object asset by name and mesh kind: ``procedural`` (DexBench's own meshes, shipped
with the package), ``ycb`` (the real scans under the data root) or ``auto`` (the scan when present).

The mesh is part of a task: built-in tasks use ``procedural`` unless asked otherwise, and
DexYCB-derived tasks use ``ycb``, for which a missing scan is an error, never a fallback.
"""

from __future__ import annotations

import functools
import time
from pathlib import Path
from typing import Literal

import trimesh

from dexbench.assets import shipped
from dexbench.assets.cache import build_once, read_manifest
from dexbench.assets.objects import procedural
from dexbench.assets.objects.asset import ObjectAsset, asset_from_entry, write_entry
from dexbench.assets.objects.catalogue import ObjectInfo, lookup
from dexbench.assets.objects.decompose import COACD_SETTINGS, coacd_pieces, convex_hull_piece
from dexbench.assets.objects.mesh_import import import_ycb_mesh
from dexbench.errors import AssetError
from dexbench.paths import cache_dir
from dexbench.paths import data_root as default_data_root


def procedural_key(info: ObjectInfo) -> dict:
    """Cache key parts of a procedural object: generator version and the object's parameters."""
    return {
        "kind": "procedural",
        "generator": procedural.GENERATOR_VERSION,
        "object": info.ycb_name,
        "bounds": info.bounds_m,
        "mass": info.mass_kg,
        "coacd": COACD_SETTINGS,
    }


def _build_procedural_entry(info: ObjectInfo, tmp: Path) -> dict:
    t0 = time.perf_counter()
    parts = procedural.object_parts(info)
    pieces: list[trimesh.Trimesh] = []
    for part in parts:
        if part.decomposition == "hull":
            pieces.append(convex_hull_piece(part.mesh))
        elif part.decomposition == "pieces":
            pieces.extend(part.pieces)
        else:
            pieces.extend(coacd_pieces(part.mesh))
    visual = trimesh.util.concatenate([p.mesh for p in parts])
    return write_entry(
        tmp,
        source="procedural",
        visual=visual,
        pieces=pieces,
        mass=info.mass_kg,
        extra={"object": info.id, "build_seconds": time.perf_counter() - t0},
    )


def build_procedural(info: ObjectInfo) -> ObjectAsset:
    """The procedural asset of ``info``: the shipped one (`dexbench.assets.shipped`), else built
    once into the cache (mass = catalogue mass)."""
    key = procedural_key(info)
    shipped_dir = shipped.lookup_dir(f"objects/{info.ycb_name}", key)
    if shipped_dir is not None:
        return asset_from_entry(info, shipped_dir, read_manifest(shipped_dir))
    entry, manifest = build_once(
        "objects", procedural_key(info), lambda tmp: _build_procedural_entry(info, tmp)
    )
    return asset_from_entry(info, entry, manifest)


MESH_KINDS = ("procedural", "ycb", "grab", "auto")


@functools.lru_cache(maxsize=256)
def _load(ycb_name: str, real_dir: str | None, cache: str) -> ObjectAsset:
    info = lookup(ycb_name)
    if real_dir is not None:
        return import_ycb_mesh(Path(real_dir), info, density=None)  # published mass
    return build_procedural(info)


def load_object(
    name: str,
    data_root: Path | str | None | Literal["auto"] = "auto",
    prefer_real: bool = True,
    mesh: str = "auto",
) -> ObjectAsset:
    """The asset of object ``name`` (short name, YCB name or ``ycb/...`` id).

    ``mesh``: ``procedural`` (DexBench's meshes, shipped), ``grab`` (GRAB objects only), ``ycb`` (the scan
    ``<data_root>/ycb/<ycb_name>/textured.obj``, required: `AssetError` when absent) or ``auto``
    (the scan when present and ``prefer_real``, else procedural). ``data_root="auto"`` uses
    :func:`dexbench.paths.data_root`; ``None`` means no data. Results are cached on disk and in
    process. GRAB objects (``grab/<name>``, ``grab_<name>``) always load the GRAB mesh
    (:func:`dexbench.assets.objects.grab.load_grab_object`, from ``<data_root>/tcdm_grab``), and
    TCDM's articulated objects (``tcdm/<name>``, ``tcdm_<name>``: the door) their own MJCF
    (:func:`dexbench.assets.objects.articulated.load_articulated`, an ``ArticulatedAsset``).
    """
    from dexbench.assets.objects.articulated import load_articulated, parse_tcdm_name
    from dexbench.assets.objects.grab import load_grab_object, parse_grab_name

    if mesh not in MESH_KINDS:
        raise AssetError(f"object_mesh={mesh!r}: use one of {', '.join(MESH_KINDS)}")
    grab = parse_grab_name(name)
    if grab is not None:  # a GRAB object has one mesh, whatever kind is asked for
        return load_grab_object(grab, data_root)
    tcdm = parse_tcdm_name(name)
    if tcdm is not None:  # so has a TCDM model: its MJCF
        return load_articulated(tcdm, data_root)  # type: ignore[return-value]
    if mesh == "grab":
        raise AssetError(f"object {name!r} is not a GRAB object: object_mesh='grab' is for "
                         "grab/<name> objects; use procedural or ycb")
    info = lookup(name)
    if mesh == "procedural" or (mesh == "auto" and not prefer_real):
        return _load(info.ycb_name, None, str(cache_dir()))
    root = default_data_root() if data_root == "auto" else data_root
    candidate = None if root is None else Path(root) / "ycb" / info.ycb_name
    if candidate is not None and (candidate / "textured.obj").is_file():
        return _load(info.ycb_name, str(candidate.resolve()), str(cache_dir()))
    if mesh == "ycb":
        where = "no data root" if candidate is None else f"{candidate / 'textured.obj'} is missing"
        raise AssetError(
            f"object {info.short} needs its YCB scan ({where}): set DEXBENCH_DATA to a folder with "
            f"ycb/{info.ycb_name}/textured.obj (shared/data layout), or use object_mesh='procedural'"
            " for a built-in task")
    return _load(info.ycb_name, None, str(cache_dir()))


def clear_memory_cache() -> None:
    """Forget in-process results of :func:`load_object` (the disk cache is kept)."""
    _load.cache_clear()
