"""Pour family metrics (SPEC §4 Pour): container over the target at the reference tilt.

``container_pos`` (N, 3) is the container's frame origin in the world (m, z up), ``container_quat``
(N, 4) its orientation (wxyz). Tilt is the angle (deg) between the container's body +z axis and
world +z: 0 upright, 90 on its side. ``target_pos`` (3,) is the goal position of the container origin
(the final reference position); ``ref_tilt_deg`` the tilt of the final reference frame (ViViDex's
synthetic pour segment rotates up to 2π/3 about y, PAPERS.md A4).

Success (*choice*: ViViDex reports pour success but not its criterion, PAPERS.md A3): at the final frame
the 3-D distance of the container origin to the target is ≤ 3 cm and |tilt − ref_tilt| ≤ 15°, and
the episode did not end early.
"""

from __future__ import annotations

import numpy as np

from dexbench.geometry import quat_to_mat

POUR_POS_TOL = 0.03  # m, *choice* (SPEC §4)
POUR_TILT_TOL_DEG = 15.0  # deg, *choice* (SPEC §4)


def tilt_deg(quat: np.ndarray) -> float | np.ndarray:
    """Angle (deg, in [0, 180]) between the body +z axis and world +z; (4,) → float, (..., 4) → (...)."""
    z_axis = quat_to_mat(quat)[..., :, 2]
    t = np.degrees(np.arctan2(np.linalg.norm(z_axis[..., :2], axis=-1), z_axis[..., 2]))
    return float(t) if np.ndim(t) == 0 else t


def pour_metrics(
    container_pos: np.ndarray,
    container_quat: np.ndarray,
    target_pos: np.ndarray,
    ref_tilt_deg: float,
    failed: bool = False,
    pos_tol: float = POUR_POS_TOL,
    tilt_tol_deg: float = POUR_TILT_TOL_DEG,
) -> dict[str, float]:
    """``pour_success``, ``final_tilt_deg``, ``tilt_error_deg`` (|final − reference|) and
    ``target_distance_cm`` (3-D, final container origin to the target)."""
    final_pos = np.asarray(container_pos, dtype=float).reshape(-1, 3)[-1]
    final_tilt = float(tilt_deg(np.asarray(container_quat, dtype=float).reshape(-1, 4)[-1]))
    distance = float(np.linalg.norm(final_pos - np.asarray(target_pos, dtype=float)))
    tilt_error = abs(final_tilt - float(ref_tilt_deg))
    ok = not failed and distance <= pos_tol and tilt_error <= tilt_tol_deg
    return {
        "pour_success": float(ok),
        "final_tilt_deg": final_tilt,
        "tilt_error_deg": tilt_error,
        "target_distance_cm": 100.0 * distance,
    }
