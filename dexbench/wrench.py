"""Grasp analysis (SPEC §5 wrench_support / force_closure, §6 Grasp): friction cones, wrench
matrices, CHORD's support function, the GenHand net wrench residual and the Ferrari–Canny Q1.

Pure numpy/scipy functions over arrays; nothing here touches the simulator.

Inputs and frames
    ``points`` (C, 3): contact positions, world frame, m. ``normals`` (C, 3): contact normals
    pointing INTO the object (the direction a finger pushes); normalised here, so any positive
    length works. ``center`` (3,): the object's COM, world frame, m; torques are taken about it.

Contact model (*choice*, documented because CHORD and GenHand give no values, PAPERS.md A.8/B.12)
    Point contact with Coulomb friction, coefficient ``mu`` (MU = 0.5). The cone
    {f : ‖f_t‖ ≤ μ f_n} is linearised by ``d`` (N_EDGES = 8) evenly spread edge forces

        e_k = n + μ (cos θ_k t1 + sin θ_k t2),   θ_k = 2πk/d,  k = 0 … d−1,

    each with normal component exactly 1 (NOT unit length: ‖e_k‖ = √(1 + μ²)). The tangent basis
    (t1, t2) is t1 = n × a / ‖n × a‖ with a the coordinate axis least aligned with n (first on
    ties), t2 = n × t1, so (t1, t2, n) is right-handed and deterministic.
    Optional soft finger: ``torsional`` = γ > 0 (N·m of spin torque per N of normal force, i.e. m)
    adds, per contact, two generators with force n and spin torque ±γ·n. The hull of the d edges
    (zero spin) and these two is the linearised coupled limit ‖f_t‖_P/μ + |τ_n|/γ ≤ f_n (‖·‖_P the
    polygon gauge): a conservative inner approximation of the soft-finger cone. With γ = 0 a
    contact cannot resist any spin torque about its normal, so e.g. an antipodal two-finger pinch
    is never force closure (PAPERS.md A.2 item 7, D.2).

Wrench space
    A primitive wrench is the row [f, (p − c) × f / L] ∈ R⁶ (force N, torque N·m divided by the
    characteristic length L = ``torque_scale``, m), so both halves are in N and comparable
    (PAPERS.md D.1: unscaled torque rows are ~100× smaller at finger-size lever arms). SPEC §5 uses
    the object's bounding radius for L; when ``torque_scale`` is None the default is the largest
    distance of the contact points from ``center`` (1 when that is 0).
    Because every generator has normal component 1, a convex combination (w ≥ 0, Σ w = 1) of the
    primitive wrenches is exactly a wrench the contacts apply with a TOTAL normal force of 1 N
    (the L1, "sum of normal forces" model of Ferrari & Canny). Hence:

    * net wrench residual (GenHand) = min_{w ≥ 0, Σw = 1} ‖Wᵀ w‖ = distance from the origin to the
      convex hull of the primitive wrenches; 0 iff the origin is in the hull (the contacts can
      balance themselves, e.g. any force-closure grasp or an antipodal pinch). Solved exactly (to
      round-off) by Wolfe's minimum-norm-point active-set algorithm.
    * Q1 (Ferrari–Canny ε) = radius of the largest origin-centred 6-D ball inside the hull: the
      smallest disturbance wrench (per unit total normal force) the grasp cannot resist in its
      weakest direction. 0 when the origin is not strictly inside, including every rank-deficient
      set (its hull has no 6-D interior). Dimensionless (N per N).
    * support σ(b) = max_rows ⟨b, w⟩ (CHORD): how far the contacts can push along direction b.
"""

from __future__ import annotations

import functools

import numpy as np
from scipy.spatial import ConvexHull, QhullError

MU = 0.5  # Coulomb friction coefficient, *choice* (SPEC §5)
N_EDGES = 8  # friction-cone edges d, *choice* (SPEC §5)
N_DIRECTIONS = 64  # random support directions b, *choice* (SPEC §5); the 12 ±axes are added
DIRECTION_SEED = 0  # seed of the fixed support basis
FORCE_CLOSURE_EPS = 1e-6  # Q1 above which a grasp counts as force closure, *choice*
WRENCH_DIM = 6

_RESIDUAL_RTOL = 1e-14  # Wolfe stopping gap, relative to the largest squared wrench norm
_RANK_RTOL = 1e-9  # singular value (relative) below which a wrench set is rank deficient
_MAX_ITERS = 10_000  # guard on Wolfe's major+minor iterations (never reached in practice)


def _as_points(points: np.ndarray) -> np.ndarray:
    return np.asarray(points, dtype=float).reshape(-1, 3)


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a × b over the last axis (broadcast); several times faster than np.cross on small arrays."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return np.stack((a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0), axis=-1)


def _unit_normals(normals: np.ndarray) -> np.ndarray:
    n = np.asarray(normals, dtype=float).reshape(-1, 3)
    norm = np.sqrt((n * n).sum(axis=1, keepdims=True))
    if (norm <= 0.0).any():
        raise ValueError("contact normals must have positive length")
    return n / norm


def tangent_basis(normals: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit tangents (t1, t2), each (C, 3), with (t1, t2, n) right-handed (see module docstring)."""
    return _tangents(_unit_normals(normals))


_EYE3 = np.eye(3)


def _tangents(n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """`tangent_basis` for normals already of unit length."""
    axis = _EYE3[np.argmin(np.abs(n), axis=1)]
    t1 = _cross(n, axis)
    t1 /= np.sqrt((t1 * t1).sum(axis=1, keepdims=True))
    return t1, _cross(n, t1)


def friction_cone_edges(normals: np.ndarray, mu: float = MU, d: int = N_EDGES) -> np.ndarray:
    """(C, d, 3) edge forces n + μ(cos θ_k t1 + sin θ_k t2), θ_k = 2πk/d; normal component 1."""
    if d < 3:
        raise ValueError(f"a friction cone needs at least 3 edges, got d={d}")
    return _edges(_unit_normals(normals), mu, d)


@functools.lru_cache(maxsize=8)
def _cos_sin(d: int) -> tuple[np.ndarray, np.ndarray]:
    theta = 2.0 * np.pi * np.arange(d) / d
    return np.cos(theta)[None, :, None], np.sin(theta)[None, :, None]


def _edges(n: np.ndarray, mu: float, d: int) -> np.ndarray:
    """`friction_cone_edges` for normals already of unit length."""
    t1, t2 = _tangents(n)
    c, s = _cos_sin(d)
    return n[:, None, :] + mu * (c * t1[:, None] + s * t2[:, None])


def default_torque_scale(points: np.ndarray, center: np.ndarray) -> float:
    """Largest distance (m) of the contact points from ``center``; 1 when there is none or it is 0."""
    p = _as_points(points)
    if len(p) == 0:
        return 1.0
    r = float(np.linalg.norm(p - np.asarray(center, dtype=float), axis=1).max())
    return r if r > 0.0 else 1.0


def _scale(points: np.ndarray, center: np.ndarray, torque_scale: float | None) -> float:
    if torque_scale is None:
        return default_torque_scale(points, center)
    if torque_scale <= 0.0:
        raise ValueError(f"torque_scale must be positive, got {torque_scale}")
    return float(torque_scale)


def grasp_matrix(points: np.ndarray, center: np.ndarray, torque_scale: float | None = None) -> np.ndarray:
    """(6, 3C) G = [I₃ … I₃; S(p_i − c)/L …]: maps stacked contact forces (3C,) to the object wrench."""
    p = _as_points(points)
    r = (p - np.asarray(center, dtype=float)) / _scale(p, center, torque_scale)
    skew = np.zeros((len(p), 3, 3))
    skew[:, 0, 1], skew[:, 0, 2] = -r[:, 2], r[:, 1]
    skew[:, 1, 0], skew[:, 1, 2] = r[:, 2], -r[:, 0]
    skew[:, 2, 0], skew[:, 2, 1] = -r[:, 1], r[:, 0]
    top = np.tile(np.eye(3), (1, len(p)))
    bottom = np.concatenate(list(skew), axis=1) if len(p) else np.zeros((3, 0))
    return np.vstack([top, bottom])


def primitive_wrenches(
    points: np.ndarray,
    normals: np.ndarray,
    center: np.ndarray,
    mu: float = MU,
    d: int = N_EDGES,
    torque_scale: float | None = None,
    torsional: float = 0.0,
) -> np.ndarray:
    """Contact wrench matrix as rows: (C·d [+ 2C], 6), row [f, (p − c) × f / L].

    Rows i·d + k are edge k of contact i; with ``torsional`` > 0 rows C·d + 2i and C·d + 2i + 1
    are contact i's soft-finger generators [n, ((p − c) × n ± γ n) / L]. (CHORD's W is the
    transpose, 6 × (C·d).)
    """
    p = _as_points(points)
    n = _unit_normals(normals)
    if len(p) != len(n):
        raise ValueError(f"{len(p)} points but {len(n)} normals")
    if torsional < 0.0:
        raise ValueError(f"torsional must be non-negative, got {torsional}")
    if len(p) == 0:
        return np.zeros((0, WRENCH_DIM))
    scale = _scale(p, center, torque_scale)
    r = p - np.asarray(center, dtype=float)
    if d < 3:
        raise ValueError(f"a friction cone needs at least 3 edges, got d={d}")
    edges = _edges(n, mu, d)  # (C, d, 3)
    torques = _cross(r[:, None, :], edges) / scale
    rows = np.concatenate([edges, torques], axis=2).reshape(-1, WRENCH_DIM)
    if torsional > 0.0:
        base = _cross(r, n)
        spin = torsional * n
        soft = np.stack([np.hstack([n, (base + spin) / scale]),
                         np.hstack([n, (base - spin) / scale])], axis=1).reshape(-1, WRENCH_DIM)
        rows = np.vstack([rows, soft])
    return rows


def min_norm_point(W: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Closest point x of conv(rows of W) to the origin and convex weights w (x = Wᵀ w).

    Wolfe's (1976) minimum-norm-point algorithm: an active-set method that is exact up to round-off
    and deterministic. Raises ValueError for an empty W.
    """
    P = np.asarray(W, dtype=float)
    if P.ndim != 2 or len(P) == 0:
        raise ValueError("min_norm_point needs a non-empty (N, k) array")
    sq = np.einsum("ij,ij->i", P, P)
    tol = _RESIDUAL_RTOL * max(float(sq.max()), 1e-300)
    active = [int(np.argmin(sq))]
    lam = np.array([1.0])
    x = P[active[0]].copy()
    for _ in range(_MAX_ITERS):
        # Major step: the point most opposed to x; stop when no point improves on x.
        dots = P @ x
        j = int(np.argmin(dots))
        xx = float(x @ x)
        if xx <= tol or xx - dots[j] <= tol or j in active:
            break
        active.append(j)
        lam = np.append(lam, 0.0)
        while True:
            # Minor step: affine min-norm point of the active set, then walk back into the simplex.
            S = P[active]
            k = len(active)
            A = np.zeros((k + 1, k + 1))
            A[:k, :k] = S @ S.T
            A[:k, k] = A[k, :k] = 1.0
            rhs = np.zeros(k + 1)
            rhs[k] = 1.0
            alpha = np.linalg.lstsq(A, rhs, rcond=None)[0][:k]
            if np.all(alpha > 1e-12):
                lam = alpha
                break
            neg = alpha <= 1e-12
            ratio = lam[neg] / np.maximum(lam[neg] - alpha[neg], 1e-300)
            theta = float(np.clip(ratio.min(), 0.0, 1.0))
            lam = lam + theta * (alpha - lam)
            keep = lam > 1e-12
            if not keep.any():  # numerically impossible; keep the best vertex
                keep[int(np.argmax(lam))] = True
            active = [a for a, kk in zip(active, keep, strict=True) if kk]
            lam = lam[keep] / lam[keep].sum()
        x = lam @ P[active]
    w = np.zeros(len(P))
    w[active] = lam
    return x, w


def residual_from_wrenches(W: np.ndarray) -> float:
    """Distance from the origin to conv(rows of W); +inf for an empty W (no wrench is applicable)."""
    P = np.asarray(W, dtype=float).reshape(-1, WRENCH_DIM)
    if len(P) == 0:
        return float("inf")
    return float(np.linalg.norm(min_norm_point(P)[0]))


def q1_from_wrenches(W: np.ndarray) -> float:
    """Radius of the largest origin-centred ball inside conv(rows of W) (6-D); 0 if not strictly inside.

    Rank-deficient sets (affine rank < 6, checked by SVD before qhull) return 0: their hull has no
    6-D interior. Otherwise qhull (scipy ConvexHull, default options) gives the facets a·x + b ≤ 0
    with unit outward a, and Q1 = min(−b) when every −b > 0. If qhull still reports a precision
    error it is retried once with "QJ" (joggled input, perturbation ~1e-11 of the coordinates).
    """
    P = np.asarray(W, dtype=float).reshape(-1, WRENCH_DIM)
    if len(P) <= WRENCH_DIM:
        return 0.0
    scale = float(np.abs(P).max())
    if scale == 0.0:
        return 0.0
    sv = np.linalg.svd(P - P.mean(axis=0), compute_uv=False)
    if sv[-1] <= _RANK_RTOL * max(sv[0], scale):
        return 0.0
    try:
        hull = ConvexHull(P)
    except QhullError:
        try:
            hull = ConvexHull(P, qhull_options="QJ")
        except QhullError:
            return 0.0
    offsets = -hull.equations[:, -1]
    q1 = float(offsets.min())
    return q1 if q1 > _RANK_RTOL * scale else 0.0


def wrench_residual(
    points: np.ndarray,
    normals: np.ndarray,
    center: np.ndarray,
    mu: float = MU,
    d: int = N_EDGES,
    torque_scale: float | None = None,
    torsional: float = 0.0,
) -> float:
    """GenHand net wrench residual min_{w ≥ 0, Σw = 1} ‖Wᵀ w‖ (per unit total normal force).

    0 iff the origin is in the hull of the primitive wrenches; +inf with no contacts.
    """
    return residual_from_wrenches(
        primitive_wrenches(points, normals, center, mu, d, torque_scale, torsional))


def ferrari_canny(
    points: np.ndarray,
    normals: np.ndarray,
    center: np.ndarray,
    mu: float = MU,
    d: int = N_EDGES,
    torque_scale: float | None = None,
    torsional: float = 0.0,
) -> float:
    """Ferrari–Canny Q1 of the grasp (L1 / unit total normal force model); 0 unless force closure."""
    return q1_from_wrenches(primitive_wrenches(points, normals, center, mu, d, torque_scale, torsional))


def force_closure(
    points: np.ndarray,
    normals: np.ndarray,
    center: np.ndarray,
    mu: float = MU,
    d: int = N_EDGES,
    torque_scale: float | None = None,
    torsional: float = 0.0,
    eps: float = FORCE_CLOSURE_EPS,
) -> bool:
    """Force closure of the linearised model: Q1 > ``eps``."""
    return ferrari_canny(points, normals, center, mu, d, torque_scale, torsional) > eps


def support_directions(b: int = N_DIRECTIONS, seed: int = DIRECTION_SEED) -> np.ndarray:
    """(b + 12, 6) unit directions: b normalised Gaussian samples (numpy default_rng(seed)), then the
    12 ±axes in the order +e₀, −e₀, +e₁, −e₁, … (they expose the degenerate directions a finite
    random basis misses, PAPERS.md A.2 item 7)."""
    rng = np.random.default_rng(seed)
    g = rng.standard_normal((b, WRENCH_DIM))
    g /= np.linalg.norm(g, axis=1, keepdims=True)
    axes = np.repeat(np.eye(WRENCH_DIM), 2, axis=0) * np.tile([1.0, -1.0], WRENCH_DIM)[:, None]
    return np.vstack([g, axes])


def support(W: np.ndarray, B: np.ndarray) -> np.ndarray:
    """CHORD support σ_k = max over rows w of W of ⟨B_k, w⟩, shape (b,); zeros when W is empty
    (no contact: CHORD's r_unintend / r_miss test σ = 0)."""
    P = np.asarray(W, dtype=float).reshape(-1, WRENCH_DIM)
    D = np.asarray(B, dtype=float).reshape(-1, WRENCH_DIM)
    if len(P) == 0:
        return np.zeros(len(D))
    return (D @ P.T).max(axis=1)
