"""The built object asset and its cache entry layout.

An entry folder holds ``visual.obj`` (visual mesh), ``collision_XX.stl`` (convex pieces),
``surface_points.npy`` and ``manifest.json``; all geometry in metres in the object frame.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import trimesh

from dexbench.assets.objects.catalogue import ObjectInfo
from dexbench.errors import AssetError

SURFACE_POINTS = 500
"""Number of fixed surface samples (used by ADD-AUC)."""
SURFACE_SEED = 0
"""Seed of the surface sampling: the samples are part of the asset, identical on every machine."""


@dataclass(frozen=True, eq=False)
class ObjectAsset:
    """A ready-to-use object: files in the cache plus the numbers tasks and metrics need.

    Geometry is in the object frame, metres. ``bounding_radius``: max distance of visual-mesh
    vertices from the object-frame origin (m). ``rest_height``: z of the origin when the object
    rests upright on z = 0, i.e. −min z of the visual mesh (m). ``mass`` in kg.
    """

    info: ObjectInfo
    source: str
    visual_mesh: Path
    collision_meshes: tuple[Path, ...]
    mass: float
    surface_points: np.ndarray
    bounding_radius: float
    rest_height: float
    cache_key: str
    #: ``{"com": (3,), "fullinertia": (6,)}`` (m, kg·m², object frame; MuJoCo's fullinertia
    #: order xx yy zz xy xz yz), computed once when the asset is built; None for old cache entries.
    inertia: Mapping[str, Any] | None = None

    @property
    def id(self) -> str:
        """Canonical object id (``ycb/<ycb_name>``)."""
        return self.info.id

    @property
    def mesh_kind(self) -> str:
        """``procedural``, ``ycb`` or ``grab`` (``source`` without its qualifier)."""
        return self.source.split(":", 1)[0]


def mass_properties(pieces: Sequence[trimesh.Trimesh], mass: float) -> dict[str, list[float]]:
    """Centre of mass and inertia of the union of convex ``pieces`` (treated as the sum of the
    pieces) at uniform density with total ``mass`` (kg): ``{"com", "fullinertia"}``."""
    volume = sum(abs(p.volume) for p in pieces)
    mesh = trimesh.util.concatenate(list(pieces))
    mesh.density = mass / max(volume, 1e-9)
    props = mesh.mass_properties
    inertia = np.asarray(props.inertia, dtype=float) * mass / max(props.mass, 1e-12)
    return {"com": [float(v) for v in props.center_mass],
            "fullinertia": [float(inertia[i, j]) for i, j in ((0, 0), (1, 1), (2, 2), (0, 1),
                                                               (0, 2), (1, 2))]}


def write_entry(
    folder: Path,
    *,
    source: str,
    visual: trimesh.Trimesh,
    pieces: Sequence[trimesh.Trimesh],
    mass: float,
    extra: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """Write the files of an asset into ``folder``; return the manifest metadata."""
    if not pieces:
        raise AssetError("an object needs at least one convex collision piece: check the mesh")
    visual.export(folder / "visual.obj")
    names = []
    for i, piece in enumerate(pieces):
        name = f"collision_{i:02d}.stl"
        piece.export(folder / name)
        names.append(name)
    points, _ = trimesh.sample.sample_surface(visual, SURFACE_POINTS, seed=SURFACE_SEED)
    np.save(folder / "surface_points.npy", np.asarray(points, dtype=np.float64))
    verts = np.asarray(visual.vertices)
    return {
        "source": source,
        "visual": "visual.obj",
        "collision": names,
        "surface_points": "surface_points.npy",
        "mass": float(mass),
        "bounding_radius": float(np.linalg.norm(verts, axis=1).max()),
        "rest_height": float(-verts[:, 2].min()),
        "bounds": np.asarray(visual.bounds).tolist(),
        "n_faces": len(visual.faces),
        "inertia": mass_properties(pieces, float(mass)),
        **(dict(extra) if extra else {}),
    }


def asset_from_entry(info: ObjectInfo, entry: Path, manifest: Mapping[str, Any]) -> ObjectAsset:
    """The asset described by a complete cache entry (reads only the small points file)."""
    try:
        points = np.load(entry / manifest["surface_points"], allow_pickle=False)
        return ObjectAsset(
            info=info,
            source=str(manifest["source"]),
            visual_mesh=entry / manifest["visual"],
            collision_meshes=tuple(entry / n for n in manifest["collision"]),
            mass=float(manifest["mass"]),
            surface_points=points,
            bounding_radius=float(manifest["bounding_radius"]),
            rest_height=float(manifest["rest_height"]),
            cache_key=str(manifest["key"]),
            inertia=manifest.get("inertia"),
        )
    except (OSError, KeyError, ValueError) as exc:
        raise AssetError(
            f"cache entry {entry} is damaged ({exc}): delete that folder and load again"
        ) from exc
