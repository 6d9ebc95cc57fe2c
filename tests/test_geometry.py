"""dexbench.geometry: hand-computed cases for each function, batched shapes, the exact formulas the
replaced copies used, the layering rule, and the old public names that now resolve to it."""

from __future__ import annotations

import ast
import math
import re
import subprocess
import sys
from pathlib import Path

import mujoco
import numpy as np
import pytest

from dexbench import geometry as g

IDENT = np.array([1.0, 0.0, 0.0, 0.0])
S = math.sqrt(0.5)
ZQ90 = np.array([S, 0.0, 0.0, S])  # 90° about +z
XQ90 = np.array([S, S, 0.0, 0.0])  # 90° about +x
RZ90 = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
EX, EY, EZ = np.eye(3)


def _random_quats(n: int, seed: int = 0) -> np.ndarray:
    q = np.random.default_rng(seed).normal(size=(n, 4))
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def test_normalize_and_conj():
    np.testing.assert_allclose(g.quat_normalize([2.0, 0.0, 0.0, 0.0]), IDENT)
    np.testing.assert_allclose(g.quat_normalize([[1.0, 1.0, 1.0, 1.0]] * 3), np.full((3, 4), 0.5))
    np.testing.assert_array_equal(g.quat_conj([0.1, 0.2, -0.3, 0.4]), [0.1, -0.2, 0.3, -0.4])
    assert g.quat_conj(np.zeros((2, 5, 4))).shape == (2, 5, 4)


def test_product():
    np.testing.assert_allclose(g.quat_mul(ZQ90, ZQ90), [0.0, 0.0, 0.0, 1.0], atol=1e-15)  # 180° about z
    np.testing.assert_allclose(g.quat_mul(IDENT, XQ90), XQ90)
    q = _random_quats(6)
    np.testing.assert_allclose(g.quat_mul(q, g.quat_conj(q)), np.tile(IDENT, (6, 1)), atol=1e-15)
    np.testing.assert_allclose(g.quat_mul(g.quat_conj(q), q), np.tile(IDENT, (6, 1)), atol=1e-15)
    # a ⊗ b rotates by b first: R(a ⊗ b) = R(a) R(b), and the product does not commute
    a, b = ZQ90, XQ90
    np.testing.assert_allclose(g.quat_to_mat(g.quat_mul(a, b)), g.quat_to_mat(a) @ g.quat_to_mat(b),
                               atol=1e-15)
    assert not np.allclose(g.quat_mul(a, b), g.quat_mul(b, a))
    assert g.quat_mul(np.zeros((5, 1, 4)), np.zeros((3, 4))).shape == (5, 3, 4)  # broadcast


def test_matrices():
    for fn in (g.quat_to_mat, g.mj_quat_to_mat):
        np.testing.assert_allclose(fn(ZQ90), RZ90, atol=1e-15)
        np.testing.assert_allclose(fn(ZQ90) @ EX, EY, atol=1e-15)  # 90° about z takes x to y
        np.testing.assert_allclose(fn(XQ90) @ EY, EZ, atol=1e-15)  # 90° about x takes y to z
        np.testing.assert_allclose(fn(IDENT), np.eye(3))
        assert fn(np.tile(IDENT, (2, 3, 1))).shape == (2, 3, 3, 3)
    q = _random_quats(8)
    R = g.mj_quat_to_mat(q.reshape(2, 4, 4))
    np.testing.assert_allclose(R.reshape(8, 3, 3), g.quat_to_mat(q), atol=1e-15)
    np.testing.assert_allclose(R @ R.swapaxes(-1, -2), np.broadcast_to(np.eye(3), R.shape), atol=1e-14)
    np.testing.assert_allclose(g.quat_to_mat(3.0 * q), g.quat_to_mat(q), atol=1e-15)  # normalises
    out = np.empty(9)  # exactly MuJoCo's matrix, call by call
    for i in range(8):
        mujoco.mju_quat2Mat(out, q[i])
        np.testing.assert_array_equal(R.reshape(8, 9)[i], out)


def test_to_frame():
    pos = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 0.5]])
    quat = np.stack([ZQ90, IDENT])
    pts = np.array([[[1.0, 1.0, 0.0], [1.0, 0.0, 2.0]], [[0.0, 0.0, 0.5], [1.0, 2.0, 3.5]]])
    local = g.to_frame(pts, pos, quat)
    assert local.shape == (2, 2, 3)
    # frame 0: p − x = (0, 1, 0) is the body's +x after 90° about z; (0, 0, 2) stays on z
    np.testing.assert_allclose(local[0], [[1.0, 0.0, 0.0], [0.0, 0.0, 2.0]], atol=1e-15)
    np.testing.assert_allclose(local[1], [[0.0, 0.0, 0.0], [1.0, 2.0, 3.0]])
    back = np.einsum("nij,nmj->nmi", g.mj_quat_to_mat(quat), local) + pos[:, None]
    np.testing.assert_allclose(back, pts, atol=1e-15)


def test_angles():
    assert g.quat_angle(IDENT, XQ90) == pytest.approx(math.pi / 2)
    assert isinstance(g.quat_angle(IDENT, XQ90), float)
    assert g.quat_angle(XQ90, -XQ90) == pytest.approx(0.0, abs=1e-7)  # q and −q: one rotation
    q = _random_quats(50, seed=1)
    r = _random_quats(50, seed=2)
    rad = g.quat_angles(q, r)
    assert rad.shape == (50,) and (rad >= 0).all() and (rad <= math.pi).all()
    np.testing.assert_allclose(g.quat_angles(q, -r), rad)
    np.testing.assert_allclose(rad, [g.quat_angle(a, b) for a, b in zip(q, r, strict=True)], atol=1e-12)
    np.testing.assert_allclose(g.quat_angles(np.stack([IDENT, ZQ90, -ZQ90]), ZQ90), [math.pi / 2, 0, 0],
                               atol=1e-7)
    deg = g.quat_angles_deg(q, r)
    np.testing.assert_allclose(deg, np.degrees(rad), atol=1e-6)
    assert g.quat_angles_deg(ZQ90, IDENT) == pytest.approx(90.0)
    assert g.quat_angles_deg(IDENT, -ZQ90) == pytest.approx(90.0)
    assert g.quat_angles_deg(ZQ90, -ZQ90) == pytest.approx(0.0, abs=1e-6)
    assert g.quat_angles_deg(2.0 * ZQ90, IDENT) == pytest.approx(90.0)  # normalises
    tiny = g.axis_angle_quat([0.0, 1.0, 0.0], math.radians(1e-6))  # atan2 keeps tiny angles
    assert g.quat_angles_deg(tiny, IDENT) == pytest.approx(1e-6, rel=1e-6)
    assert g.quat_angles_deg(np.zeros((4, 3, 4)) + IDENT, IDENT).shape == (4, 3)


def test_angle_formulas_are_the_replaced_ones():
    """Each angle keeps its call sites' exact floating-point operations (bit for bit)."""
    q, r = _random_quats(200, seed=3), _random_quats(200, seed=4)
    for a, b in zip(q, r, strict=True):  # the rewards' and the settle check's one-pair form
        assert g.quat_angle(a, b) == 2.0 * math.acos(min(1.0, abs(float(a @ b))))
    np.testing.assert_array_equal(  # TCDM's pre-grasp rule (np.clip of |dot| to [0, 1])
        g.quat_angles(q, q[0]), 2.0 * np.arccos(np.clip(np.abs(np.sum(q * q[0], axis=-1)), 0.0, 1.0)))
    un = q / np.linalg.norm(q, axis=-1, keepdims=True)  # the Track metric: atan2 of q̂ ⊗ q⁻¹
    d = g.quat_mul(r / np.linalg.norm(r, axis=-1, keepdims=True), un * np.array([1.0, -1.0, -1.0, -1.0]))
    expected = np.degrees(2.0 * np.arctan2(np.linalg.norm(d[..., 1:], axis=-1), np.abs(d[..., 0])))
    np.testing.assert_array_equal(g.quat_angles_deg(q, r), expected)


def test_axis_angle_and_yaw():
    np.testing.assert_allclose(g.axis_angle_quat([0.0, 0.0, 2.0], math.pi / 2), ZQ90)  # axis normalised
    np.testing.assert_allclose(g.axis_angle_quat([1.0, 0.0, 0.0], math.pi / 2), XQ90)
    np.testing.assert_allclose(g.quat_to_mat(g.axis_angle_quat([0.0, 1.0, 0.0], math.pi / 2)) @ EZ, EX,
                               atol=1e-15)  # 90° about y takes z to x
    np.testing.assert_allclose(g.yaw_quat(math.pi / 2), ZQ90)
    np.testing.assert_array_equal(g.yaw_quat(0.0), IDENT)
    for yaw in (0.3, -2.5):
        np.testing.assert_allclose(g.yaw_quat(yaw), g.axis_angle_quat([0.0, 0.0, 1.0], yaw))
        c, s = math.cos(yaw), math.sin(yaw)
        np.testing.assert_allclose(g.mj_quat_to_mat(g.yaw_quat(yaw)), [[c, -s, 0], [s, c, 0], [0, 0, 1]],
                                   atol=1e-15)


def test_slerp():
    np.testing.assert_allclose(g.slerp(IDENT, ZQ90, 0.0), IDENT, atol=1e-15)
    np.testing.assert_allclose(g.slerp(IDENT, ZQ90, 1.0), ZQ90, atol=1e-15)
    np.testing.assert_allclose(g.slerp(IDENT, ZQ90, 0.5), g.yaw_quat(math.pi / 4), atol=1e-15)
    np.testing.assert_allclose(g.slerp(IDENT, -ZQ90, 0.5), g.yaw_quat(math.pi / 4), atol=1e-15)  # short arc
    near = g.yaw_quat(1e-3)  # the normalised-lerp branch
    np.testing.assert_allclose(g.slerp(IDENT, near, 0.5), g.yaw_quat(5e-4), atol=1e-12)


def test_geometry_is_the_bottom_layer():
    tree = ast.parse(Path(g.__file__).read_text())
    names = {a.name.split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
    names |= {n.module.split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) and n.module}
    assert names <= {"__future__", "math", "mujoco", "numpy"}, names
    code = "import sys, dexbench.geometry; print('mujoco' in sys.modules)"  # MuJoCo only on first use
    assert subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          check=True).stdout.strip() == "False"


def test_old_public_names_resolve_to_geometry():
    from dexbench.metrics import track
    from dexbench.rewards import position, tracking

    assert track.rotation_errors_deg is g.quat_angles_deg
    assert track.quat_mul is g.quat_mul
    assert track.quat_to_mat is g.quat_to_mat
    assert position.quat_angle is g.quat_angle
    assert tracking.quat_angle is g.quat_angle


def test_no_copies_left():
    """The hand-written copies are gone from the package (the oracle keeps its two private helpers:
    its source hash is a long run's resume key, see dexbench/policies/oracle.py)."""
    root = Path(g.__file__).parent
    pattern = re.compile(r"^\s*def (quat_mul|_quat_mul|quat_to_mat|_quat_angle|quat_angle|_mat|_unit|"
                         r"axis_angle_quat|_slerp|_to_object|_to_frame|rotation_errors_deg)\(", re.M)
    found = {str(p.relative_to(root)): pattern.findall(p.read_text()) for p in root.rglob("*.py")}
    found = {k: v for k, v in found.items() if v and k != "geometry.py"}
    assert found == {"policies/oracle.py": ["_quat_angle", "_to_frame"]}
