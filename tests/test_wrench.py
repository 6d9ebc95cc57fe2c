"""Grasp analysis (dexbench.wrench) against hand-computed cases.

Model under test: point contacts, linearised Coulomb cone (μ = 0.5, d = 8 edges with normal
component 1), torques about the COM divided by L, optional soft-finger spin generators.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from dexbench import wrench as g

ORIGIN = np.zeros(3)
# Antipodal pinch on the unit sphere: contacts at ±x, inward normals ∓x.
PINCH_P = np.array([[1.0, 0.0, 0.0], [-1.0, 0.0, 0.0]])
PINCH_N = -PINCH_P
# Three contacts 120° apart on the unit sphere's equator, inward normals.
_A = np.deg2rad([0.0, 120.0, 240.0])
TRI_P = np.c_[np.cos(_A), np.sin(_A), np.zeros(3)]
TRI_N = -TRI_P


def _axes() -> np.ndarray:
    """The 12 ±axes of R⁶ in the module's order +e0, −e0, +e1, …"""
    return np.repeat(np.eye(6), 2, axis=0) * np.tile([1.0, -1.0], 6)[:, None]


# --- friction cone -------------------------------------------------------------------------------

@pytest.mark.parametrize("normal", [[0, 0, 1], [1, 0, 0], [0.3, -0.5, 0.8], [0, 0, -2.0]])
def test_cone_edges_angle_normal_component_and_spread(normal):
    n = np.asarray(normal, float) / np.linalg.norm(normal)
    E = g.friction_cone_edges(np.asarray(normal, float)[None], mu=0.5, d=8)[0]
    assert E.shape == (8, 3)
    # Normal component exactly 1, tangential part μ: each edge is atan(μ) off the normal.
    np.testing.assert_allclose(E @ n, 1.0, atol=1e-12)
    tang = E - np.outer(E @ n, n)
    np.testing.assert_allclose(np.linalg.norm(tang, axis=1), 0.5, atol=1e-12)
    angle = np.arccos(E @ n / np.linalg.norm(E, axis=1))
    np.testing.assert_allclose(angle, math.atan(0.5), atol=1e-12)
    # Evenly spread: consecutive tangential parts are 360°/8 = 45° apart, and they cancel.
    u = tang / 0.5
    np.testing.assert_allclose(np.einsum("ij,ij->i", u, np.roll(u, -1, axis=0)),
                               math.cos(math.pi / 4), atol=1e-12)
    np.testing.assert_allclose(tang.sum(axis=0), 0.0, atol=1e-12)


def test_cone_edges_count_follows_d_and_rejects_degenerate_cones():
    assert g.friction_cone_edges(np.array([[0.0, 0.0, 1.0]]), d=5).shape == (1, 5, 3)
    with pytest.raises(ValueError):
        g.friction_cone_edges(np.array([[0.0, 0.0, 1.0]]), d=2)
    with pytest.raises(ValueError):
        g.friction_cone_edges(np.zeros((1, 3)))


# --- wrench / grasp matrix -----------------------------------------------------------------------

def test_primitive_wrenches_hand_computed_and_consistent_with_grasp_matrix():
    p, n, L = np.array([[0.0, 1.0, 0.0]]), np.array([[0.0, 0.0, 1.0]]), 2.0
    W = g.primitive_wrenches(p, n, ORIGIN, torque_scale=L)
    assert W.shape == (8, 6)
    E = g.friction_cone_edges(n)[0]
    # y × (ex, ey, 1) = (1, 0, −ex), divided by L = 2.
    np.testing.assert_allclose(W[:, :3], E)
    np.testing.assert_allclose(W[:, 3:], np.c_[np.full(8, 0.5), np.zeros(8), -E[:, 0] / 2])
    G = g.grasp_matrix(p, ORIGIN, torque_scale=L)
    assert G.shape == (6, 3)
    np.testing.assert_allclose(G @ np.array([0.0, 0.0, 1.0]), [0, 0, 1, 0.5, 0, 0])
    np.testing.assert_allclose((G @ E.T).T, W)
    # Two contacts: G is (6, 6) and maps stacked edge forces to the same rows.
    W2 = g.primitive_wrenches(TRI_P[:2], TRI_N[:2], ORIGIN)
    G2 = g.grasp_matrix(TRI_P[:2], ORIGIN)
    E2 = g.friction_cone_edges(TRI_N[:2])
    np.testing.assert_allclose((G2[:, :3] @ E2[0].T).T, W2[:8], atol=1e-12)
    np.testing.assert_allclose((G2[:, 3:] @ E2[1].T).T, W2[8:], atol=1e-12)


def test_soft_finger_rows_add_spin_torque():
    W = g.primitive_wrenches(PINCH_P, PINCH_N, ORIGIN, torsional=0.1)
    assert W.shape == (2 * 8 + 2 * 2, 6)
    # Contact 0 at +x, normal −x: p × n = 0, spin ±0.1·(−x); L = 1.
    np.testing.assert_allclose(W[16], [-1, 0, 0, -0.1, 0, 0], atol=1e-15)
    np.testing.assert_allclose(W[17], [-1, 0, 0, 0.1, 0, 0], atol=1e-15)


# --- residual and Q1 cores (hand-computed polytopes) ---------------------------------------------

def test_q1_of_the_cross_polytope_and_the_cube():
    # conv(±e_i): facets Σ ±x_i = 1, at distance 1/√6 from the origin.
    assert g.q1_from_wrenches(_axes()) == pytest.approx(1 / math.sqrt(6), abs=1e-12)
    cube = np.array(np.meshgrid(*[[-1.0, 1.0]] * 6)).reshape(6, -1).T  # 64 vertices, facets x_i = ±1
    assert g.q1_from_wrenches(cube) == pytest.approx(1.0, abs=1e-12)
    # Shifted off-centre by 0.25 along e0: nearest facet 1 − 0.25 away.
    assert g.q1_from_wrenches(cube + [0.25, 0, 0, 0, 0, 0]) == pytest.approx(0.75, abs=1e-12)
    # Shifted past the facet: the origin is outside, Q1 = 0.
    assert g.q1_from_wrenches(cube + [1.5, 0, 0, 0, 0, 0]) == 0.0
    # Rank deficient (no ±e5): no 6-D interior.
    assert g.q1_from_wrenches(_axes()[:10]) == 0.0


def test_residual_of_hand_computed_hulls():
    e = np.eye(6)
    assert g.residual_from_wrenches(e[:2]) == pytest.approx(1 / math.sqrt(2), abs=1e-12)
    assert g.residual_from_wrenches(e) == pytest.approx(1 / math.sqrt(6), abs=1e-12)
    assert g.residual_from_wrenches(3 * e[:1]) == pytest.approx(3.0, abs=1e-12)
    # Segment from (2, −1) to (2, 1): closest point (2, 0), weights ½, ½.
    seg = np.array([[2.0, -1, 0, 0, 0, 0], [2.0, 1, 0, 0, 0, 0]])
    x, w = g.min_norm_point(seg)
    np.testing.assert_allclose(x, [2, 0, 0, 0, 0, 0], atol=1e-12)
    np.testing.assert_allclose(w, [0.5, 0.5], atol=1e-12)
    assert g.residual_from_wrenches(_axes()) == pytest.approx(0.0, abs=1e-12)
    assert g.residual_from_wrenches(np.zeros((0, 6))) == math.inf


# --- grasps --------------------------------------------------------------------------------------

def test_antipodal_point_pinch_balances_but_is_not_force_closure():
    # The two opposing normal forces cancel: the origin is in the hull, residual 0.
    assert g.wrench_residual(PINCH_P, PINCH_N, ORIGIN) == pytest.approx(0.0, abs=1e-12)
    # No point contact on the x axis can make a torque about x: the τ_x column is 0, the set is
    # rank 5, the origin is on the boundary of the hull, so Q1 = 0.
    W = g.primitive_wrenches(PINCH_P, PINCH_N, ORIGIN)
    np.testing.assert_allclose(W[:, 3], 0.0, atol=1e-15)
    assert g.ferrari_canny(PINCH_P, PINCH_N, ORIGIN) == 0.0
    assert not g.force_closure(PINCH_P, PINCH_N, ORIGIN)


@pytest.mark.parametrize("gamma", [0.01, 0.1])
def test_soft_finger_pinch_is_force_closure(gamma):
    q1 = g.ferrari_canny(PINCH_P, PINCH_N, ORIGIN, torsional=gamma)
    # Positive, and no larger than the support along ±τ_x, which is γ/L = γ (L = 1).
    assert 0.0 < q1 <= gamma + 1e-12
    assert q1 > 0.9 * gamma  # spin is the weak direction, but only just
    assert g.force_closure(PINCH_P, PINCH_N, ORIGIN, torsional=gamma)
    assert g.wrench_residual(PINCH_P, PINCH_N, ORIGIN, torsional=gamma) == pytest.approx(0.0, abs=1e-12)


def test_three_finger_equator_grasp_is_force_closure():
    q1 = g.ferrari_canny(TRI_P, TRI_N, ORIGIN)
    # Bounded by the support along +f_z, at most μ (friction alone lifts, per unit normal force).
    assert 0.0 < q1 <= 0.5
    assert g.force_closure(TRI_P, TRI_N, ORIGIN)
    assert g.wrench_residual(TRI_P, TRI_N, ORIGIN) == pytest.approx(0.0, abs=1e-12)
    # Frictionless, the same three contacts cannot resist any torque or vertical force.
    assert g.ferrari_canny(TRI_P, TRI_N, ORIGIN, mu=0.0) == 0.0


def test_single_contact_residual_is_hand_computed():
    # Through the centre (p = −z, n = +z): every wrench has f_z = 1; the cone average (0,0,1,0,0,0)
    # attains it, so the residual is exactly 1.
    assert g.wrench_residual([[0, 0, -1.0]], [[0, 0, 1.0]], ORIGIN) == pytest.approx(1.0, abs=1e-12)
    # Off-centre (p = +y, n = +z, L): wrench (tx, ty, 1, 1/L, 0, −tx/L), minimal at t = 0:
    # residual √(1 + 1/L²).
    for L in (1.0, 2.0):
        r = g.wrench_residual([[0, 1.0, 0]], [[0, 0, 1.0]], ORIGIN, torque_scale=L)
        assert r == pytest.approx(math.sqrt(1 + 1 / L**2), abs=1e-12)
    assert g.ferrari_canny([[0, 1.0, 0]], [[0, 0, 1.0]], ORIGIN) == 0.0


def test_one_sided_contacts_are_not_closure():
    # Four contacts under a box, all pushing +z: f_z = 1 in every convex combination, and the
    # symmetric normal forces cancel each other's torque, so the residual is exactly 1.
    P = np.array([[1, 1, -1], [1, -1, -1], [-1, 1, -1], [-1, -1, -1.0]])
    N = np.tile([0.0, 0.0, 1.0], (4, 1))
    assert g.wrench_residual(P, N, ORIGIN) == pytest.approx(1.0, abs=1e-12)
    assert g.ferrari_canny(P, N, ORIGIN) == 0.0
    assert not g.force_closure(P, N, ORIGIN)


def test_no_contacts():
    empty = np.zeros((0, 3))
    assert g.primitive_wrenches(empty, empty, ORIGIN).shape == (0, 6)
    assert g.wrench_residual(empty, empty, ORIGIN) == math.inf
    assert g.ferrari_canny(empty, empty, ORIGIN) == 0.0
    np.testing.assert_array_equal(g.support(np.zeros((0, 6)), _axes()), 0.0)


# --- invariances ---------------------------------------------------------------------------------

def _grasps():
    rng = np.random.default_rng(3)
    P = rng.standard_normal((4, 3))
    P /= np.linalg.norm(P, axis=1, keepdims=True)
    closure = (P, -P)  # four inward contacts on a sphere
    side = (P, -P + np.array([0.0, 0.0, 3.0]))  # normals tilted up: unbalanced
    return closure, side


def test_permuting_and_duplicating_contacts_changes_nothing():
    (Pc, Nc), (Ps, Ns) = _grasps()
    c = np.array([0.05, -0.02, 0.01])
    q1 = g.ferrari_canny(Pc, Nc, c)
    res = g.wrench_residual(Ps, Ns, c)
    assert q1 > 0.01 and res > 0.01  # both cases are non-trivial
    perm = [2, 0, 3, 1]
    dup = [0, 1, 2, 3, 1, 3, 3]
    for idx in (perm, dup):
        assert g.ferrari_canny(Pc[idx], Nc[idx], c) == pytest.approx(q1, abs=1e-9)
        assert g.wrench_residual(Ps[idx], Ns[idx], c) == pytest.approx(res, abs=1e-9)
        assert g.wrench_residual(Pc[idx], Nc[idx], c) == pytest.approx(0.0, abs=1e-12)


def test_scaling_the_geometry_with_the_torque_scale_changes_nothing():
    (Pc, Nc), (Ps, Ns) = _grasps()
    c = np.array([0.05, -0.02, 0.01])
    for P, N in ((Pc, Nc), (Ps, Ns)):
        for L in (None, 0.7):
            L2 = None if L is None else 2 * L
            assert g.ferrari_canny(2 * P, N, 2 * c, torque_scale=L2) == pytest.approx(
                g.ferrari_canny(P, N, c, torque_scale=L), abs=1e-9)
            assert g.wrench_residual(2 * P, N, 2 * c, torque_scale=L2) == pytest.approx(
                g.wrench_residual(P, N, c, torque_scale=L), abs=1e-9)
    # Without rescaling L, the torque rows double and Q1 changes.
    assert g.ferrari_canny(2 * Pc, Nc, 2 * c, torque_scale=1.0) != pytest.approx(
        g.ferrari_canny(Pc, Nc, c, torque_scale=1.0), abs=1e-6)


# --- support -------------------------------------------------------------------------------------

def test_support_against_axes_is_the_max_coordinate():
    W = np.array([[1.0, 2, 0, 0, 0, -1], [3.0, -1, 0, 0, 0, 0]])
    # +e0: 3, −e0: −1, +e1: 2, −e1: 1, e2..e4: 0, +e5: 0, −e5: 1.
    expected = [3, -1, 2, 1, 0, 0, 0, 0, 0, 0, 0, 1]
    np.testing.assert_allclose(g.support(W, _axes()), expected)
    np.testing.assert_allclose(g.support(W, [[0.6, 0.8, 0, 0, 0, 0]]), [max(0.6 + 1.6, 1.8 - 0.8)])


def test_support_directions_are_fixed_unit_vectors_plus_the_axes():
    B = g.support_directions()
    assert B.shape == (g.N_DIRECTIONS + 12, 6)
    np.testing.assert_allclose(np.linalg.norm(B, axis=1), 1.0, atol=1e-12)
    np.testing.assert_array_equal(B[-12:], _axes())
    np.testing.assert_array_equal(B, g.support_directions())  # deterministic
    assert not np.allclose(B[:64], g.support_directions(seed=1)[:64])
    assert g.support_directions(b=10).shape == (22, 6)


def test_pinch_support_is_zero_along_spin_axes_only():
    # CHORD's r_fc gap (PAPERS.md A.2 item 7): random directions all see positive support, the
    # ±τ_x axes see exactly 0.
    sigma = g.support(g.primitive_wrenches(PINCH_P, PINCH_N, ORIGIN), g.support_directions())
    assert np.all(sigma[:64] > 1e-6)
    axes = sigma[64:]
    np.testing.assert_allclose(axes[6:8], 0.0, atol=1e-15)  # ±e3 = ±τ_x
    assert np.all(np.delete(axes, [6, 7]) > 1e-6)


def test_constants():
    assert (g.MU, g.N_EDGES, g.N_DIRECTIONS) == (0.5, 8, 64)
