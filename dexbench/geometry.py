"""Quaternions and frames: the one home of DexBench's rotation maths.

Conventions. Quaternions are Hamilton, scalar first (w, x, y, z: MuJoCo's order), shape (..., 4),
broadcast over leading axes. A rotation matrix R (..., 3, 3) maps body to world: a body point p is
at R p + x in the world for the pose (x, q). Angles are radians, except in names ending in
``_deg``. This module is the bottom layer: it imports numpy, MuJoCo and the standard library only
(MuJoCo on first use of `mj_quat_to_mat`, so that registering the task ids stays import-light).

Some operations come in two forms that agree in exact arithmetic but not bit for bit. Each keeps the
floating-point operations of the code it replaced, so scores, rewards and task fingerprints are
unchanged by its use (tests/test_geometry.py):

- matrices: `quat_to_mat` (numpy, normalises q first: the metrics) and `mj_quat_to_mat` (MuJoCo's
  ``mju_quat2Mat``, q used as given: reference building, frames, contacts);
- angles: `quat_angle` (one pair, a float: the per-step rewards), `quat_angles` (vectorised, the
  same 2·acos(|q₁·q₂|) formula) and `quat_angles_deg` (degrees, 2·atan2(‖v‖, |w|) of the relative
  quaternion: accurate near 0, where acos loses half the digits; the Track metrics).
"""

from __future__ import annotations

import math

import numpy as np

_CONJ = np.array([1.0, -1.0, -1.0, -1.0])


def quat_normalize(q: np.ndarray) -> np.ndarray:
    """q / ‖q‖ over the last axis, (..., 4) → (..., 4) float."""
    q = np.asarray(q, dtype=float)
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def quat_conj(q: np.ndarray) -> np.ndarray:
    """Conjugate (w, −x, −y, −z), (..., 4): the inverse of a unit quaternion."""
    return np.asarray(q, dtype=float) * _CONJ


def quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product a ⊗ b (rotate by b, then by a), (..., 4) × (..., 4) broadcast → (..., 4)."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    aw, ax, ay, az = np.moveaxis(a, -1, 0)
    bw, bx, by, bz = np.moveaxis(b, -1, 0)
    return np.stack(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ],
        axis=-1,
    )


def quat_to_mat(q: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) of quaternions (..., 4), normalised first (numpy formula)."""
    w, x, y, z = np.moveaxis(quat_normalize(q), -1, 0)
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        axis=-2,
    )


def mj_quat_to_mat(q: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) of quaternions (..., 4) by MuJoCo's ``mju_quat2Mat`` (q as
    given, not normalised: the matrix MuJoCo itself would use), one call per quaternion."""
    import mujoco

    q = np.asarray(q, dtype=float)
    out = np.empty((*q.shape[:-1], 9))
    flat_q, flat = q.reshape(-1, 4), out.reshape(-1, 9)
    for i in range(len(flat)):
        mujoco.mju_quat2Mat(flat[i], flat_q[i])
    return out.reshape(*q.shape[:-1], 3, 3)


def to_frame(points: np.ndarray, pos: np.ndarray, quat: np.ndarray) -> np.ndarray:
    """World points (N, ..., 3) expressed in the body frames of N poses, positions (N, 3) and
    quaternions (N, 4): Rᵀ (p − x) per frame (``mj_quat_to_mat`` matrices). Returns (N, ..., 3)."""
    R = mj_quat_to_mat(quat)
    out = np.empty_like(points)
    for f in range(len(points)):
        out[f] = (points[f] - pos[f]) @ R[f]
    return out


def quat_angle(q1: np.ndarray, q2: np.ndarray) -> float:
    """Angle (rad, in [0, π]) between the orientations of two quaternions (4,), (4,), unit:
    2·acos(min(|q₁·q₂|, 1)) (q and −q are the same rotation), as a float. The one-pair form (a
    BLAS dot and ``math.acos``), for per-step code; `quat_angles` is the vectorised one."""
    dot = abs(float(q1 @ q2))
    return 2.0 * math.acos(min(1.0, dot))


def quat_angles(q1: np.ndarray, q2: np.ndarray) -> np.ndarray:
    """Angles (rad, in [0, π]) between the orientations of unit quaternions, (..., 4) × (..., 4)
    broadcast → (...): 2·acos(min(|q₁·q₂|, 1)), q and −q the same rotation."""
    dot = np.abs(np.sum(q1 * q2, axis=-1))
    return 2.0 * np.arccos(np.minimum(dot, 1.0))


def quat_angles_deg(q: np.ndarray, q_ref: np.ndarray) -> np.ndarray:
    """Angles (deg, in [0, 180]) of q_ref ⊗ q⁻¹, quaternions (..., 4) (normalised first) → (...).

    q and −q are the same rotation: the angle is 2·atan2(‖v‖, |w|) of the relative quaternion
    (w, v), i.e. 2·acos(|q_ref · q|), written with atan2 for accuracy near 0.
    """
    rel = quat_mul(quat_normalize(q_ref), quat_conj(quat_normalize(q)))
    return np.degrees(2.0 * np.arctan2(np.linalg.norm(rel[..., 1:], axis=-1), np.abs(rel[..., 0])))


def axis_angle_quat(axis: np.ndarray, angle: float) -> np.ndarray:
    """Quaternion (4,) of a rotation by ``angle`` (rad) about ``axis`` (3,), normalised here."""
    a = np.asarray(axis, float) / np.linalg.norm(axis)
    return np.array([math.cos(angle / 2), *(math.sin(angle / 2) * a)])


def yaw_quat(yaw: float) -> np.ndarray:
    """Quaternion (4,) of a rotation by ``yaw`` (rad) about the world +z axis."""
    return np.array([math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)])


def slerp(q0: np.ndarray, q1: np.ndarray, s: float) -> np.ndarray:
    """Spherical interpolation (4,) from unit q0 (s = 0) to unit q1 (s = 1, in [0, 1]) along the
    shorter arc (q1's sign flipped if q0·q1 < 0); normalised linear interpolation when q0·q1 > 0.9995."""
    dot = float(q0 @ q1)
    if dot < 0:
        q1, dot = -q1, -dot
    if dot > 0.9995:
        q = q0 + s * (q1 - q0)
        return q / np.linalg.norm(q)
    th = math.acos(dot)
    return (math.sin((1 - s) * th) * q0 + math.sin(s * th) * q1) / math.sin(th)
