"""Contacts implied by a reference: which demonstration keypoints touch the object, where, which way.

For every frame and every tracked fingertip of the hand (its retargeted fingertips, which follow
the human or reference-robot keypoints), the closest point of the object's visual mesh (to within
the sample spacing, see ``SURFACE_SAMPLES``), the distance to it and the mesh normal there, in the
OBJECT frame — so they hold under any rigid
re-placement of the episode (augmentation). A keypoint closer than ``CONTACT_THRESHOLD`` (or
inside the mesh: the DexYCB-derived references penetrate by 6–20 mm) is a reference contact at
that closest point, with the inward normal. Results are cached on disk per (reference
keypoints, object pose track, object asset).
"""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np

from dexbench.geometry import to_frame

CONTACT_THRESHOLD = 0.015  # m, keypoint–surface distance counted as contact (*choice*)
#: Closest points are the nearest of this many fixed surface samples (spacing ≈ 2–3 mm on a YCB
#: object), normals those of the sampled faces: a nearest-sample approximation of the closest
#: point on the mesh (*choice*; no spatial-index dependency).
SURFACE_SAMPLES = 8000
VERSION = 1


def surface_queries(keypoints: np.ndarray, obj_pos: np.ndarray, obj_quat: np.ndarray, asset
                    ) -> dict[str, np.ndarray]:
    """Per frame and keypoint (N, M): ``distance`` (m, unsigned), ``point`` (N, M, 3) closest
    surface point and ``normal`` (N, M, 3) inward unit normal, both in the object frame."""
    from dexbench.assets.cache import build_once

    local = to_frame(np.asarray(keypoints, float), obj_pos, obj_quat)
    digest = hashlib.sha256(np.ascontiguousarray(local).tobytes()).hexdigest()[:32]
    key = {"kind": "ref_contacts", "version": VERSION, "points": digest, "asset": asset.cache_key}

    def build(folder: Path) -> dict:
        import trimesh
        from scipy.spatial import cKDTree

        mesh = trimesh.load(str(asset.visual_mesh), force="mesh")
        samples, faces = trimesh.sample.sample_surface(mesh, SURFACE_SAMPLES, seed=0)
        flat = local.reshape(-1, 3)
        distance, nearest = cKDTree(samples).query(flat)
        point = np.asarray(samples)[nearest]
        normal = -np.asarray(mesh.face_normals)[np.asarray(faces)[nearest]]
        np.savez(folder / "surface.npz", distance=distance.reshape(local.shape[:2]),
                 point=np.asarray(point).reshape(local.shape),
                 normal=normal.reshape(local.shape))
        return {"frames": int(local.shape[0])}

    entry, _ = build_once("ref_contacts", key, build)
    with np.load(entry / "surface.npz", allow_pickle=False) as z:
        return {k: z[k] for k in ("distance", "point", "normal")}
