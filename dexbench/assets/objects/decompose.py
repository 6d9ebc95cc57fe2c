"""Convex decomposition of meshes with coacd (object frame preserved, metres)."""

from __future__ import annotations

import numpy as np
import trimesh

from dexbench.errors import AssetError

COACD_THRESHOLD = 0.06
"""coacd concavity threshold (fraction of the bounding-box diagonal); a *choice*: 0.05–0.08."""
COACD_MAX_HULLS = 16
"""At most this many convex pieces per decomposed mesh."""

COACD_SETTINGS: dict[str, object] = {
    "threshold": COACD_THRESHOLD,
    "max_convex_hull": COACD_MAX_HULLS,
    "preprocess_mode": "off",
    "resolution": 1000,
    "mcts_iterations": 60,
    "mcts_nodes": 12,
    "mcts_max_depth": 2,
    "seed": 0,
}
"""Fast, deterministic coacd settings; part of every cache key that uses coacd."""


def convex_hull_piece(mesh: trimesh.Trimesh) -> trimesh.Trimesh:
    """The convex hull of ``mesh`` as one collision piece."""
    return trimesh.convex.convex_hull(mesh.vertices)


def coacd_pieces(mesh: trimesh.Trimesh, **overrides: object) -> list[trimesh.Trimesh]:
    """Convex pieces of ``mesh`` from coacd (``COACD_SETTINGS`` unless overridden); each a hull."""
    import coacd

    coacd.set_log_level("error")
    settings = {**COACD_SETTINGS, **overrides}
    try:
        parts = coacd.run_coacd(coacd.Mesh(np.asarray(mesh.vertices), np.asarray(mesh.faces)), **settings)
    except Exception as exc:  # coacd raises plain RuntimeErrors
        raise AssetError(f"coacd failed on a {len(mesh.faces)}-face mesh ({exc}): clean the mesh") from exc
    pieces = [trimesh.convex.convex_hull(np.asarray(v)) for v, _ in parts if len(v) >= 4]
    if not pieces:
        raise AssetError("coacd returned no convex pieces: check that the mesh has volume")
    return pieces
