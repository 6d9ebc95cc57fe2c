"""Track, Grasp, Pour and PlaceInside metrics against hand-computed cases.

Every success criterion has a hand-computed success and a near miss just past one threshold.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from dexbench.metrics.grasp_hold import grasp_hold_metrics, wrench_residual
from dexbench.metrics.place_inside import Container, container_from_mesh, inside, place_inside_metrics
from dexbench.metrics.pour import pour_metrics, tilt_deg
from dexbench.metrics.track import (
    ADD_THRESHOLDS,
    add_auc,
    add_auc_multi,
    add_per_frame,
    rotation_errors_deg,
    sample_points,
    track_metrics,
)

IDENT = np.array([1.0, 0.0, 0.0, 0.0])


def _axis_quat(axis: str, deg: float) -> np.ndarray:
    """Quaternion (wxyz) of a rotation by ``deg`` about a coordinate axis."""
    h = math.radians(deg) / 2.0
    q = np.array([math.cos(h), 0.0, 0.0, 0.0])
    q["xyz".index(axis) + 1] = math.sin(h)
    return q


# ---------------------------------------------------------------------------------------------- Track


def test_rotation_errors_deg():
    q90 = _axis_quat("z", 90.0)
    assert rotation_errors_deg(q90, IDENT) == pytest.approx(90.0)
    assert rotation_errors_deg(IDENT, q90) == pytest.approx(90.0)
    assert rotation_errors_deg(-q90, IDENT) == pytest.approx(90.0)  # double cover
    assert rotation_errors_deg(q90, -q90) == pytest.approx(0.0, abs=1e-6)
    # q_ref · q⁻¹: 30° about x followed by a reference of 75° about x → 45°; batched shape kept.
    err = rotation_errors_deg(np.stack([_axis_quat("x", 30.0)] * 3), np.stack([_axis_quat("x", 75.0)] * 3))
    assert err.shape == (3,) and err == pytest.approx([45.0] * 3)
    # Accurate near 0 (atan2, not acos).
    assert rotation_errors_deg(_axis_quat("y", 1e-4), IDENT) == pytest.approx(1e-4, rel=1e-6)


def _track_case(rot_deg=20.0, t_frame1=0.03, j_frame1=0.07, tip=0.05):
    """2 frames, 1 object, 2 joints, 5 fingertips; defaults give E_r = 20°, E_t = (2 + 3)/2 = 2.5 cm,
    E_j = 7 cm (frame 0: joints 6 and 8 cm; frame 1: both ``j_frame1``), E_ft = 5 cm."""
    ref_pos = np.array([[[0.1, 0.0, 0.05]], [[0.1, 0.0, 0.10]]])
    pos = ref_pos + np.array([[[0.02, 0.0, 0.0]], [[0.6 * t_frame1, 0.8 * t_frame1, 0.0]]])
    ref_quat = np.tile(IDENT, (2, 1, 1))
    quat = np.tile(_axis_quat("x", rot_deg), (2, 1, 1))
    ref_j = np.zeros((2, 2, 3))
    joints = ref_j + np.array([[[0.06, 0, 0], [0, 0.08, 0]], [[0, 0, j_frame1], [j_frame1, 0, 0]]])
    ref_tips = np.random.default_rng(0).normal(size=(2, 5, 3))
    tips = ref_tips + np.array([0.0, 0.0, tip])
    return pos, quat, ref_pos, ref_quat, joints, ref_j, tips, ref_tips


def test_track_metrics_hand_computed_success():
    m = track_metrics(*_track_case())
    assert m["E_r_deg"] == pytest.approx(20.0)
    assert m["E_t_cm"] == pytest.approx(2.5)
    assert m["E_j_cm"] == pytest.approx(7.0)
    assert m["E_ft_cm"] == pytest.approx(5.0)
    assert m["track_success"] == 1.0
    assert math.isnan(m["ADD_AUC"])  # no sample points given


@pytest.mark.parametrize(
    "kwargs, key, value",
    [
        ({"rot_deg": 31.0}, "E_r_deg", 31.0),
        ({"t_frame1": 0.042}, "E_t_cm", 3.1),  # (2 + 4.2)/2
        ({"j_frame1": 0.092}, "E_j_cm", 8.1),  # (7 + 9.2)/2
        ({"tip": 0.061}, "E_ft_cm", 6.1),
    ],
)
def test_track_metrics_near_miss(kwargs, key, value):
    m = track_metrics(*_track_case(**kwargs))
    assert m[key] == pytest.approx(value)
    assert m["track_success"] == 0.0


def test_track_metrics_without_joints_and_failed():
    pos, quat, ref_pos, ref_quat, _, _, tips, ref_tips = _track_case()
    m = track_metrics(pos, quat, ref_pos, ref_quat, None, None, tips, ref_tips)
    assert math.isnan(m["E_j_cm"]) and m["track_success"] == 1.0  # E_j is left out of the gate
    m = track_metrics(*_track_case(), failed=True)
    assert m["track_success"] == 0.0 and m["E_t_cm"] == pytest.approx(2.5)  # errors still reported


def test_add_per_frame_translation_and_rotation():
    pts = np.array([[0.1, 0.0, 0.0], [-0.1, 0.0, 0.0], [0.0, 0.0, 0.05]])
    n = 3
    ref_pos = np.zeros((n, 3))
    ref_quat = np.tile(IDENT, (n, 1))
    # A pure 3-4-5 translation moves every sample by 5 cm.
    add = add_per_frame(pts, ref_pos + [0.03, 0.04, 0.0], ref_quat, ref_pos, ref_quat)
    assert add.shape == (n,) and add == pytest.approx([0.05] * n)
    # 90° about z: the two x samples move by 0.1·√2, the z sample (on the axis) not at all.
    add = add_per_frame(pts, ref_pos, np.tile(_axis_quat("z", 90.0), (n, 1)), ref_pos, ref_quat)
    assert add == pytest.approx([2 * 0.1 * math.sqrt(2) / 3] * n)
    assert add_per_frame(pts, ref_pos, ref_quat, ref_pos, ref_quat) == pytest.approx([0.0] * n)


def test_add_auc_hand_computed():
    assert len(ADD_THRESHOLDS) == 9 and ADD_THRESHOLDS == pytest.approx(np.arange(1, 10) / 100)
    assert add_auc(np.zeros(7)) == 1.0  # perfect tracking: accuracy 1 at every threshold
    assert add_auc(np.full(5, 0.2)) == 0.0
    # Constant 4.5 cm: accuracy 0 at 1-4 cm, 1 at 5-9 cm; x step 1/8 → (½ + 4)/8.
    assert add_auc(np.full(5, 0.045)) == pytest.approx(4.5 / 8)
    # Half the frames at 1.5 cm, half at 20 cm: accuracy 0, then 0.5 at 2-9 cm → (0.25 + 7·0.5)/8.
    assert add_auc(np.array([0.015, 0.2, 0.015, 0.2])) == pytest.approx(3.75 / 8)


def test_add_auc_multi_and_in_track_metrics():
    pts = sample_points(np.random.default_rng(1).normal(size=(800, 3)) * 0.05)
    assert pts.shape == (500, 3)
    pos, quat, ref_pos, ref_quat, joints, ref_j, tips, ref_tips = _track_case()
    # Two objects: object 0 tracked perfectly (AUC 1), object 1 off by a constant 4.5 cm translation.
    ref_pos2 = np.concatenate([ref_pos, ref_pos], axis=1)
    pos2 = ref_pos2 + np.array([[0.0, 0.0, 0.0], [0.027, 0.036, 0.0]])
    ref_quat2 = quat2 = np.tile(IDENT, (2, 2, 1))
    expected = (1.0 + 4.5 / 8) / 2
    assert add_auc_multi([pts, pts], pos2, quat2, ref_pos2, ref_quat2) == pytest.approx(expected)
    m = track_metrics(
        pos2, quat2, ref_pos2, ref_quat2, joints, ref_j, tips, ref_tips, object_points=[pts, pts]
    )
    assert m["ADD_AUC"] == pytest.approx(expected)
    assert m["ADD_cm"] == pytest.approx(4.5 / 2)
    assert m["E_t_cm"] == pytest.approx(4.5 / 2) and m["track_success"] == 1.0


# ---------------------------------------------------------------------------------------------- Grasp

DT = 0.025  # s, 40 Hz
START = np.array([0.1, 0.0, 0.03])


def _lift(hold_frames: int, height: float = 0.10, final_height: float | None = None) -> np.ndarray:
    """20 frames rising from the start to 4 cm above it (all below the 5 cm threshold), then
    ``hold_frames`` frames ``height`` above it; the last frame optionally at ``final_height``."""
    rise = START + np.outer(np.linspace(0.0, 0.04, 20), [0.0, 0.0, 1.0])
    hold = np.tile(START + [0.0, 0.0, height], (hold_frames, 1))
    pos = np.concatenate([rise, hold])
    if final_height is not None:
        pos[-1, 2] = START[2] + final_height
    return pos


def test_grasp_hold_success_hand_computed():
    m = grasp_hold_metrics(_lift(81), START, DT)  # 81 held frames = 80 intervals = 2.0 s
    assert m["grasp_success"] == 1.0
    assert m["lift_cm"] == pytest.approx(10.0)
    assert m["hold_s"] == pytest.approx(2.0)
    assert m["hold_drift_cm"] == pytest.approx(0.0)
    m = grasp_hold_metrics(_lift(81, height=0.0501), START, DT)  # just above the lift threshold
    assert m["lift_cm"] == pytest.approx(5.01) and m["grasp_success"] == 1.0


def test_grasp_hold_near_misses():
    # One held frame short: 80 frames = 79 intervals = 1.975 s < 2 s.
    m = grasp_hold_metrics(_lift(80), START, DT)
    assert m["hold_s"] == pytest.approx(79 * DT) and m["grasp_success"] == 0.0
    # Held at 4.99 cm: never lifted enough.
    m = grasp_hold_metrics(_lift(81, height=0.0499), START, DT)
    assert m["hold_s"] == 0.0 and m["grasp_success"] == 0.0
    # Final frame drops to 4.99 cm above the start: the hold run does not reach the last frame.
    m = grasp_hold_metrics(_lift(200, final_height=0.0499), START, DT)
    assert m["hold_s"] == 0.0 and m["lift_cm"] == pytest.approx(10.0) and m["grasp_success"] == 0.0
    # Drift: sliding 1.9 cm in y over the final 2 s window passes; 2.1 cm fails.
    for slide, expect in ((0.019, 1.0), (0.021, 0.0)):
        pos = _lift(81)
        pos[-81:, 1] += np.linspace(0.0, slide, 81)
        m = grasp_hold_metrics(pos, START, DT)
        assert m["hold_drift_cm"] == pytest.approx(100 * slide) and m["grasp_success"] == expect
    assert grasp_hold_metrics(_lift(81), START, DT, failed=True)["grasp_success"] == 0.0
    assert grasp_hold_metrics(_lift(40), START, DT)["grasp_success"] == 0.0  # episode too short


def test_wrench_residual_hand_computed():
    m, r = 0.5, 0.04
    mg = m * 9.81
    assert wrench_residual(np.array([0, 0, mg, 0, 0, 0]), m, torque_scale=r) == pytest.approx(0.0, abs=1e-12)
    assert wrench_residual(np.zeros(6), m, torque_scale=r) == pytest.approx(1.0)  # unbalanced by m·g
    assert wrench_residual(np.array([0, 0, 2 * mg, 0, 0, 0]), m, torque_scale=r) == pytest.approx(1.0)
    # Balanced force but a torque of m·g·r about the COM → 1; both off by one unit → √2.
    assert wrench_residual(np.array([0, 0, mg, 0, 0, mg * r]), m, torque_scale=r) == pytest.approx(1.0)
    both = np.array([mg, 0, mg, 0, mg * r, 0])
    assert wrench_residual(both, m, torque_scale=r) == pytest.approx(math.sqrt(2))
    # Per-contact wrenches are summed: two contacts carrying half the weight each.
    two = np.array([[0, 0, mg / 2, 0, 0.01, 0], [0, 0, mg / 2, 0, -0.01, 0]])
    assert wrench_residual(two, m, torque_scale=r) == pytest.approx(0.0, abs=1e-12)


# ----------------------------------------------------------------------------------------------- Pour


def test_tilt_deg():
    assert tilt_deg(IDENT) == pytest.approx(0.0)
    assert tilt_deg(_axis_quat("x", 45.0)) == pytest.approx(45.0)
    assert tilt_deg(_axis_quat("y", -120.0)) == pytest.approx(120.0)
    assert tilt_deg(_axis_quat("x", 180.0)) == pytest.approx(180.0)
    assert tilt_deg(_axis_quat("z", 70.0)) == pytest.approx(0.0, abs=1e-6)  # yaw is not tilt
    batch = tilt_deg(np.stack([_axis_quat("x", 45.0), _axis_quat("y", 90.0)]))
    assert isinstance(batch, np.ndarray) and batch == pytest.approx([45.0, 90.0])
    assert isinstance(tilt_deg(IDENT), float)


def _pour_case(final_offset, final_tilt):
    target = np.array([-0.025, -0.1, 0.12])
    pos = np.stack([np.array([0.2, 0.0, 0.05]), target + 0.1, target + np.asarray(final_offset)])
    quat = np.stack([IDENT, _axis_quat("y", 60.0), _axis_quat("y", -final_tilt)])
    return pos, quat, target


def test_pour_metrics_success_and_near_misses():
    pos, quat, target = _pour_case([0.02, 0.0, 0.02], 100.0)
    m = pour_metrics(pos, quat, target, ref_tilt_deg=110.0)
    assert m["pour_success"] == 1.0
    assert m["target_distance_cm"] == pytest.approx(100 * math.hypot(0.02, 0.02))  # 2.83 cm
    assert m["final_tilt_deg"] == pytest.approx(100.0) and m["tilt_error_deg"] == pytest.approx(10.0)
    # 3-D distance 3.01 cm (horizontal only 2 cm) fails.
    pos, quat, target = _pour_case([0.02, 0.0, 0.0225], 100.0)
    m = pour_metrics(pos, quat, target, ref_tilt_deg=110.0)
    assert m["target_distance_cm"] == pytest.approx(100 * math.hypot(0.02, 0.0225))
    assert m["pour_success"] == 0.0
    # Tilt 16° short of the reference fails; 16° past it fails too.
    for tilt in (94.0, 126.0):
        pos, quat, target = _pour_case([0.0, 0.0, 0.0], tilt)
        m = pour_metrics(pos, quat, target, ref_tilt_deg=110.0)
        assert m["tilt_error_deg"] == pytest.approx(16.0) and m["pour_success"] == 0.0
    pos, quat, target = _pour_case([0.0, 0.0, 0.0], 110.0)
    assert pour_metrics(pos, quat, target, 110.0)["pour_success"] == 1.0
    assert pour_metrics(pos, quat, target, 110.0, failed=True)["pour_success"] == 0.0


# ---------------------------------------------------------------------------------------- PlaceInside

CUP = Container(center_local=np.array([0.01, 0.0, 0.05]), radius=0.05, floor_z_local=0.0, rim_z_local=0.1)
CUP_POS = np.array([0.2, 0.1, 0.0])
CUP_YAW = _axis_quat("z", 90.0)  # local x → world y, local y → world −x


def test_inside_in_the_container_frame():
    # Local (0.01 + 0.045, 0, 0.05) → world (0.2, 0.155, 0.05): 4.5 cm from the axis.
    assert inside(CUP_POS + [0.0, 0.055, 0.05], CUP_POS, CUP_YAW, CUP)
    # World (0.255, 0.1, 0.05) → local (0, −0.055, 0.05): √(0.01² + 0.055²) = 5.59 cm > 5 cm.
    assert not inside(CUP_POS + [0.055, 0.0, 0.05], CUP_POS, CUP_YAW, CUP)
    assert inside(CUP_POS + [0.0, 0.01, 0.099], CUP_POS, CUP_YAW, CUP)
    assert not inside(CUP_POS + [0.0, 0.01, 0.101], CUP_POS, CUP_YAW, CUP)  # above the rim
    assert not inside(CUP_POS + [0.0, 0.01, -0.001], CUP_POS, CUP_YAW, CUP)  # below the floor
    # Tipped on its side (90° about x: local z → world −y) the volume goes with it.
    tipped = _axis_quat("x", 90.0)
    assert inside(CUP_POS + [0.01, -0.05, 0.0], CUP_POS, tipped, CUP)
    assert not inside(CUP_POS + [0.01, 0.0, 0.06], CUP_POS, tipped, CUP)


def test_container_from_mesh():
    corners = np.array([[x, y, z] for x in (-0.05, 0.05) for y in (-0.04, 0.04) for z in (0.0, 0.12)])
    c = container_from_mesh(corners + [0.01, 0.0, 0.0])
    assert c.center_local == pytest.approx([0.01, 0.0, 0.06])
    assert c.radius == pytest.approx(0.9 * 0.04)
    assert (c.floor_z_local, c.rim_z_local) == pytest.approx((0.0, 0.12))


def _place_case(final_local_x=0.05, last_step=0.001):
    """3 frames, container fixed; object ends at local (final_local_x, 0, 0.03), having moved
    ``last_step`` (m) in the last frame."""
    final = CUP_POS + [0.0, final_local_x, 0.03]
    obj = np.stack([CUP_POS + [0.0, -0.3, 0.1], final - [0.0, 0.0, last_step], final])
    return obj, np.tile(CUP_POS, (3, 1)), np.tile(CUP_YAW, (3, 1))


def test_place_inside_success_and_near_misses():
    obj, cpos, cquat = _place_case()
    m = place_inside_metrics(obj, cpos, cquat, CUP, dt=DT)
    assert m == {"place_success": 1.0, "inside_final": 1.0, "final_speed": pytest.approx(0.04)}
    # Moving 1.3 mm in the last 25 ms: 0.052 m/s is not resting.
    m = place_inside_metrics(*_place_case(last_step=0.0013), CUP, dt=DT)
    assert m["final_speed"] == pytest.approx(0.052) and m["inside_final"] == 1.0 and m["place_success"] == 0.0
    # Centre 5.05 cm from the axis (local x 0.0605): outside.
    m = place_inside_metrics(*_place_case(final_local_x=0.0605), CUP, dt=DT)
    assert m["inside_final"] == 0.0 and m["place_success"] == 0.0
    # A given velocity (linear part first) overrides the finite difference.
    vel = np.zeros((3, 6))
    vel[-1, :3] = [0.03, 0.039, 0.0]  # 4.92 cm/s
    assert place_inside_metrics(obj, cpos, cquat, CUP, object_vel=vel)["place_success"] == 1.0
    vel[-1, :3] = [0.03, 0.041, 0.0]  # 5.08 cm/s
    m = place_inside_metrics(obj, cpos, cquat, CUP, object_vel=vel, dt=DT)
    assert m["final_speed"] == pytest.approx(math.hypot(0.03, 0.041)) and m["place_success"] == 0.0
    m = place_inside_metrics(obj, cpos, cquat, CUP)  # no dt, no velocity: speed unknown, not resting
    assert math.isnan(m["final_speed"]) and m["place_success"] == 0.0
    assert place_inside_metrics(obj, cpos, cquat, CUP, dt=DT, failed=True)["place_success"] == 0.0


# ----------------------------------------------------------------------------- Track, full horizon


def _track_still(n_valid: int | None, still_from: int | None = None):
    """One object, 81 frames (horizon 80). Translation error 0 before frame 3, then 0.5, 2, 4 cm at
    frames 3, 4, 5 and 4 cm after; rotation error 0 before frame 3, 10° after; 5 fingertips 3 cm
    off throughout. ``n_valid``: the episode ended after that many frames. ``still_from``: from that
    frame the object stands still while the reference moves on (1 mm and 1° further a frame)."""
    n = 81
    ref_pos = np.zeros((n, 1, 3))
    ref_pos[:, 0, 2] = np.linspace(0.0, 0.08, n)
    ref_quat = np.tile(IDENT, (n, 1, 1))
    err = np.zeros(n)
    err[3:6] = [0.005, 0.02, 0.04]
    err[6:] = 0.04
    pos = ref_pos + err[:, None, None] * np.array([1.0, 0.0, 0.0])
    quat = np.stack([[_axis_quat("z", 10.0 if t >= 3 else 0.0)] for t in range(n)])
    if still_from is not None:
        j = np.arange(n - still_from)
        pos[still_from:] = pos[still_from]
        quat[still_from:] = quat[still_from]
        ref_pos[still_from:] = ref_pos[still_from] - (j * 0.001)[:, None, None] * np.array([1, 0, 0])
        ref_quat[still_from:, 0] = [_axis_quat("z", -float(d)) for d in j]
    ref_tips = np.zeros((n, 5, 3))
    tips = ref_tips + np.array([0.0, 0.03, 0.0])
    k = n if n_valid is None else n_valid
    return pos[:k], quat[:k], ref_pos[:k], ref_quat[:k], None, None, tips[:k], ref_tips[:k]


def test_track_full_horizon_hand_computed():
    """Terminated at step 5 of 80: 75 frames at the caps (180°, 25 cm), misses for ADD."""
    pts = np.zeros((1, 3))  # one sample at the origin: ADD_t is the translation error
    early = track_metrics(*_track_still(6), failed=True, object_points=[pts], n_frames=81)
    assert early["E_t_cm"] == pytest.approx((0.5 + 2 + 4 + 75 * 25) / 81)
    assert early["E_r_deg"] == pytest.approx((3 * 10 + 75 * 180) / 81)
    assert early["E_ft_cm"] == pytest.approx((6 * 3 + 75 * 25) / 81)
    assert early["ADD_cm"] == pytest.approx(early["E_t_cm"])
    # ADD < thr (1 … 9 cm) for the 3 zero frames and the 0.5 cm one at every threshold, the 2 cm
    # frame from 3 cm, the 4 cm frame from 5 cm; the 75 padded frames never.
    acc = np.array([4, 4, 5, 5, 6, 6, 6, 6, 6]) / 81
    assert early["ADD_AUC"] == pytest.approx(float(np.trapezoid(acc, dx=1 / 8)))
    assert early["track_success"] == 0.0
    # The same episode continued with the object standing still scores better on every error.
    cont = track_metrics(*_track_still(None, still_from=5), object_points=[pts], n_frames=81)
    assert cont["E_t_cm"] == pytest.approx((0.5 + 2 + 304 + 285) / 81)
    for key in ("E_t_cm", "E_r_deg", "E_ft_cm", "ADD_cm"):
        assert early[key] >= cont[key], key
    assert early["ADD_AUC"] <= cont["ADD_AUC"]
    # n_frames equal to the frames given (a full episode) changes nothing.
    full = track_metrics(*_track_still(None), object_points=[pts])
    same = track_metrics(*_track_still(None), object_points=[pts], n_frames=81)
    assert full == pytest.approx(same, nan_ok=True)
    assert full["E_t_cm"] == pytest.approx((0.5 + 2 + 76 * 4) / 81)


def test_track_gate_on_object_errors_only():
    """A frozen-hand reference (TCDM/GRAB) gates on E_r and E_t only; E_ft still reported."""
    case = _track_case(tip=0.20)  # fingertips 20 cm off the (frozen) hand reference
    assert track_metrics(*case)["track_success"] == 0.0
    m = track_metrics(*case, gate_fingertips=False)
    assert m["track_success"] == 1.0 and m["E_ft_cm"] == pytest.approx(20.0)
    assert m["track_gate_fingertips"] == 0.0 and track_metrics(*case)["track_gate_fingertips"] == 1.0
    assert track_metrics(*_track_case(rot_deg=31.0), gate_fingertips=False)["track_success"] == 0.0
    assert track_metrics(*_track_case(t_frame1=0.042), gate_fingertips=False)["track_success"] == 0.0


# ------------------------------------------------------------------------------------------- ADD-S


def _cylinder_rings(r: float = 0.05, n: int = 12) -> np.ndarray:
    """Samples of a cylinder surface: three rings of ``n`` points at z = −5, 0, 5 cm."""
    a = 2 * np.pi * np.arange(n) / n
    ring = np.stack([r * np.cos(a), r * np.sin(a), np.zeros(n)], axis=1)
    return np.concatenate([ring + [0, 0, z] for z in (-0.05, 0.0, 0.05)])


def test_add_s_of_a_spun_cylinder_is_zero_while_add_is_not():
    from dexbench.metrics.track import add_s_per_frame

    pts = _cylinder_rings()
    n = 4
    zero = np.zeros((n, 3))
    ref_q = np.tile(IDENT, (n, 1))
    spun = np.tile(_axis_quat("z", 30.0), (n, 1))  # one ring step: the samples map onto themselves
    assert add_s_per_frame(pts, zero, spun, zero, ref_q) == pytest.approx([0.0] * n, abs=1e-12)
    chord = 2 * 0.05 * math.sin(math.radians(15.0))  # every sample moves by this chord
    assert add_per_frame(pts, zero, spun, zero, ref_q) == pytest.approx([chord] * n)
    # ADD-S of a 5 cm shift along the axis: the bottom and middle rings land on the middle and top
    # ones (0), the top ring is 5 cm above the nearest ring → 5/3 cm; ADD is 5 cm.
    up = zero + [0.0, 0.0, 0.05]
    assert add_s_per_frame(pts, up, ref_q, zero, ref_q) == pytest.approx([0.05 / 3] * n)
    assert add_per_frame(pts, up, ref_q, zero, ref_q) == pytest.approx([0.05] * n)
    # ADD-S never exceeds ADD (the matched sample is a candidate for the closest one).
    rng = np.random.default_rng(0)
    q = rng.normal(size=(n, 4))
    t = rng.normal(size=(n, 3)) * 0.03
    assert (add_s_per_frame(pts, t, q, zero, ref_q) <= add_per_frame(pts, t, q, zero, ref_q) + 1e-12).all()


def test_track_metrics_use_add_s_for_symmetric_objects():
    pts = _cylinder_rings()
    n = 3
    ref_pos = np.zeros((n, 1, 3))
    ref_quat = np.tile(IDENT, (n, 1, 1))
    quat = np.tile(_axis_quat("z", 30.0), (n, 1, 1))
    tips = np.zeros((n, 5, 3))
    args = (ref_pos, quat, ref_pos, ref_quat, None, None, tips, tips)
    sym = track_metrics(*args, object_points=[pts], symmetric=[True])
    assert sym["ADD_AUC"] == pytest.approx(1.0) and sym["ADD_S"] == 1.0
    assert sym["ADD_cm"] == pytest.approx(0.0, abs=1e-9)
    plain = track_metrics(*args, object_points=[pts], symmetric=[False])
    # ADD = 2.588 cm every frame: accuracy 0 at 1-2 cm, 1 from 3 cm → (½ + 6)/8.
    assert plain["ADD_AUC"] == pytest.approx(6.5 / 8) and plain["ADD_S"] == 0.0
    assert plain["ADD_cm"] == pytest.approx(100 * 2 * 0.05 * math.sin(math.radians(15.0)))
    assert track_metrics(*args, object_points=[pts]) == pytest.approx(plain, nan_ok=True)  # ADD
    assert sym["E_r_deg"] == pytest.approx(30.0)  # E_r is a rotation error, symmetric or not
    # Two objects, one symmetric: the mean of their AUCs; ADD_S says half used ADD-S.
    two = (np.zeros((n, 2, 3)), np.concatenate([quat, quat], 1), np.zeros((n, 2, 3)),
           np.concatenate([ref_quat, ref_quat], 1), None, None, tips, tips)
    mixed = track_metrics(*two, object_points=[pts, pts], symmetric=[True, False])
    assert mixed["ADD_AUC"] == pytest.approx((1.0 + 6.5 / 8) / 2) and mixed["ADD_S"] == 0.5
    assert add_auc_multi([pts, pts], *two[:4], symmetric=[True, False]) == pytest.approx(
        mixed["ADD_AUC"])


def test_catalogue_symmetric_objects():
    from dexbench.assets.objects.catalogue import OBJECTS
    from dexbench.assets.objects.grab import GRAB_SYMMETRIC, grab_info

    assert {o.short for o in OBJECTS if o.symmetric} == {
        "master_chef_can", "tomato_soup_can", "tuna_fish_can", "bowl", "large_marker"}
    box = ((-0.01, -0.01, -0.01), (0.01, 0.01, 0.01))
    assert grab_info("wineglass", box, 0.1).symmetric and not grab_info("mug", box, 0.1).symmetric
    assert "cylindersmall" in GRAB_SYMMETRIC and "apple" not in GRAB_SYMMETRIC


@pytest.mark.slow  # 3 s: reads every shared YCB scan
def test_catalogue_symmetry_matches_the_scans(data_root):
    """A declared-symmetric object's scan, spun by 30–135° about one of its axes, keeps its ADD-S
    at the sampling floor (the mean nearest-neighbour spacing of the samples); the others do not
    (measured ratios: symmetric ≤ 1.31, others ≥ 2.18)."""
    import trimesh
    from scipy.spatial import cKDTree
    from scipy.spatial.transform import Rotation

    from dexbench.assets.objects.catalogue import OBJECTS
    from dexbench.metrics.track import add_s_per_frame

    angles = (30, 60, 90, 135)
    zero, ident = np.zeros((len(angles), 3)), np.tile(IDENT, (len(angles), 1))
    for o in OBJECTS:
        scan = data_root / "ycb" / o.ycb_name / "textured.obj"
        if not scan.is_file():
            continue
        pts = trimesh.sample.sample_surface(trimesh.load(scan, force="mesh"), 1500, seed=0)[0]
        p = pts - (pts.min(0) + pts.max(0)) / 2
        floor = cKDTree(p).query(p, k=2)[0][:, 1].mean()
        spin = min(
            add_s_per_frame(p, zero, np.array([Rotation.from_rotvec(math.radians(a) * axis)
                                               .as_quat(scalar_first=True) for a in angles]),
                            zero, ident).max()
            for axis in np.eye(3))
        assert (spin / floor < 1.6) == o.symmetric, (o.short, spin / floor)


# -------------------------------------------------------------------------- Grasp quality, hold


def test_support_residual_of_an_untouched_object_is_the_worst():
    from dexbench.metrics.grasp_hold import NO_SUPPORT, net_wrench, support_residual

    m, r = 0.5, 0.04
    mg = m * 9.81
    untouched = support_residual(np.zeros(6), m, torque_scale=r)
    assert untouched == NO_SUPPORT == 1.0
    assert support_residual(np.array([0, 0, mg, 0, 0, 0]), m, torque_scale=r) == pytest.approx(0.0)
    # Pushing it down with m·g: raw residual 2 (twice the weight unbalanced), capped at no support.
    down = np.array([0, 0, -mg, 0, 0, 0])
    assert wrench_residual(down, m, torque_scale=r) == pytest.approx(2.0)
    assert support_residual(down, m, torque_scale=r) == 1.0
    rng = np.random.default_rng(0)
    assert all(support_residual(w, m, torque_scale=r) <= untouched for w in rng.normal(size=(50, 6)))
    # net_wrench: 1 N and 2 N up at x = ±1 cm → 3 N up, torque (0, −0.01 + 0.02, 0) N·m.
    w = net_wrench([[0.01, 0, 0], [-0.01, 0, 0]], [[0, 0, 1.0], [0, 0, 2.0]], np.zeros(3))
    assert w == pytest.approx([0, 0, 3.0, 0, 0.01, 0])
    assert net_wrench(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(3)) == pytest.approx(np.zeros(6))


def test_penetration_metrics():
    from dexbench.metrics.grasp_hold import penetration_metrics

    m = penetration_metrics(np.array([0.0, 0.002, 0.0005]))
    assert m == {"penetration_final_mm": pytest.approx(0.5), "penetration_max_mm": pytest.approx(2.0)}
    assert all(math.isnan(v) for v in penetration_metrics(None).values())


def test_hold_success_agrees_with_the_metric_and_early_ends():
    from dexbench.metrics.grasp_hold import hold_success

    cases = [_lift(81), _lift(80), _lift(81, height=0.0499), _lift(200, final_height=0.0499), _lift(40)]
    for pos in cases:
        assert hold_success(pos, START, DT) == bool(grasp_hold_metrics(pos, START, DT)["grasp_success"])
    assert hold_success(_lift(81), START, DT) and not hold_success(_lift(81), START, DT, failed=True)
    # Ended before its horizon (a policy error, no failure flag): nothing held at the end.
    m = grasp_hold_metrics(_lift(81), START, DT, n_frames=150)
    assert m["hold_s"] == 0.0 and m["grasp_success"] == 0.0 and m["hold_drift_cm"] == 25.0
    assert m["lift_cm"] == pytest.approx(10.0)
