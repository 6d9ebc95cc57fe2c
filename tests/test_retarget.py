"""Retargeting: targets, the objective's optimum on exactly reachable keypoints, mirroring, cache."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from dexbench.assets.hands import get_hand
from dexbench.errors import ReferenceFormatError
from dexbench.references import library
from dexbench.references.reference import Reference
from dexbench.references.retarget import (
    ADROIT_DATA_MANO,
    Retargeter,
    for_hand,
    mirrored,
    retarget_reference,
    source_keypoints,
)


def _smooth_trajectory(rt: Retargeter, T: int, seed: int) -> np.ndarray:
    """A smooth joint trajectory inside the limits, around the home pose (free joints)."""
    rng = np.random.default_rng(seed)
    lo, hi = np.maximum(rt.lo, -1.0), np.minimum(rt.hi, 1.0)
    mid, half = (lo + hi) / 2, (hi - lo) / 2
    phase = rng.uniform(0, 2 * np.pi, len(lo))
    t = np.linspace(0, 1, T)[:, None]
    x = mid + 0.4 * half * np.sin(2 * np.pi * 0.5 * t + phase)
    x[:, :3] = 0.05 * np.sin(2 * np.pi * t + phase[:3])  # mount/arm translation, m
    x[:, 3:6] = 0.3 * np.sin(2 * np.pi * 0.5 * t + phase[3:6])  # mount/arm rotation, rad
    return x @ rt.C.T


@pytest.mark.parametrize("hand", ["adroit", "shadow", "allegro"])
def test_reachable_keypoints_are_recovered(hand):
    """Keypoints made by the hand's own forward kinematics are retargeted to within 5 mm."""
    rt = Retargeter(get_hand(hand))
    q = _smooth_trajectory(rt, 40, seed=1)
    kp = rt.forward(q)
    source = np.full((len(q), 21, 3), np.nan)
    for k, spec in enumerate(rt.hand.keypoints):
        source[:, spec.mano[0]] = kp[:, k]
    res = rt.solve(source)
    assert np.nanmax(res.tip_error) < 5e-3
    assert res.qpos.shape == q.shape and np.isfinite(res.qpos).all()
    assert (res.qpos @ np.eye(len(q[0])) >= -1e9).all()


def test_joint_limits_and_coupling_hold():
    rt = Retargeter(get_hand("robotiq"))
    ref = library.load(library.find("mustard", "builtin"))
    src, _ = source_keypoints(ref)
    res = rt.solve(src[:20])
    m, joints = rt.model, rt.hand.joints
    for j, (driver, ratio) in rt.hand.couplings.items():
        np.testing.assert_allclose(res.qpos[:, joints.index(j)],
                                   ratio * res.qpos[:, joints.index(driver)], atol=1e-12)
    jid = [m.joint(j).id for j in joints]
    assert (res.qpos >= m.jnt_range[jid, 0] - 1e-9).all()
    assert (res.qpos <= m.jnt_range[jid, 1] + 1e-9).all()


def test_fewer_finger_correspondences():
    source = np.zeros((1, 21, 3))
    source[0, :, 0] = np.arange(21)  # x = MANO index
    gripper = Retargeter(get_hand("robotiq")).targets(source)[0]
    assert gripper[1, 0] == 4  # thumb pad ← thumb tip
    assert gripper[2, 0] == pytest.approx((8 + 12 + 16 + 20) / 4)  # other pad ← tip centroid
    allegro = get_hand("allegro")
    assert 20 not in {i for kp in allegro.keypoints + allegro.aux_keypoints for i in kp.mano}
    source[0, 16] = np.nan  # ring tip unknown → the gripper pad uses the tips it has
    assert Retargeter(get_hand("robotiq")).targets(source)[0, 2, 0] == pytest.approx(40 / 3)


def _adroit_reference(kp: np.ndarray) -> Reference:
    T = len(kp)
    return Reference(object_ids=("ycb/006_mustard_bottle",), object_pos=np.zeros((T, 1, 3)),
                     object_quat=np.tile([1.0, 0, 0, 0], (T, 1, 1)),
                     robot_qpos={"adroit": np.zeros((T, 30))}, robot_keypoints={"adroit": kp})


def test_all_nan_keypoints_is_a_one_line_error():
    ref = _adroit_reference(np.full((5, 6, 3), np.nan))
    with pytest.raises(ReferenceFormatError) as err:
        source_keypoints(ref)
    assert "NaN" in str(err.value) and "\n" not in str(err.value)
    with pytest.raises(ReferenceFormatError, match="NaN"):
        Retargeter(get_hand("leap")).solve(np.full((3, 21, 3), np.nan))


def test_frames_without_targets_hold_the_previous_pose():
    rt = Retargeter(get_hand("shadow"))
    ref = library.load(library.find("mustard", "builtin"))
    src, _ = source_keypoints(ref)
    src = src[:12].copy()
    src[5:8] = np.nan
    res = rt.solve(src)
    np.testing.assert_array_equal(res.qpos[5], res.qpos[4])
    np.testing.assert_array_equal(res.qpos[7], res.qpos[4])
    assert np.isnan(res.tip_error[6]).all()


def test_mirror_reflects_rotations_and_is_an_involution():
    rng = np.random.default_rng(0)
    q = rng.normal(size=(4, 1, 4))
    q /= np.linalg.norm(q, axis=2, keepdims=True)
    kp = rng.normal(size=(4, 6, 3))
    ref = _adroit_reference(kp)
    ref.object_quat = q
    ref.object_pos = rng.normal(size=(4, 1, 3))
    mir = mirrored(ref)
    M = np.diag([-1.0, 1.0, 1.0])
    for t in range(4):
        R, Rm = np.empty(9), np.empty(9)
        mujoco.mju_quat2Mat(R, q[t, 0])
        mujoco.mju_quat2Mat(Rm, mir.object_quat[t, 0])
        np.testing.assert_allclose(Rm.reshape(3, 3), M @ R.reshape(3, 3) @ M, atol=1e-12)
    assert mir.hand_sides == ("left",)
    np.testing.assert_allclose(mir.human_keypoints[:, 0, list(ADROIT_DATA_MANO)], kp * [-1, 1, 1])
    back = mirrored(mir)
    np.testing.assert_allclose(back.object_pos, ref.object_pos)
    np.testing.assert_allclose(back.object_quat, ref.object_quat)
    assert back.hand_sides == ("right",)


def test_left_hand_gets_the_mirrored_demonstration():
    ref = library.load(library.find("mustard", "builtin"))
    left = for_hand(ref, get_hand("allegro_left"))
    np.testing.assert_allclose(left.object_pos[:, :, 0], -ref.object_pos[:, :, 0])
    assert "allegro_left" in left.robot_qpos and left.meta.get("mirrored")
    right = for_hand(ref, get_hand("allegro"))
    np.testing.assert_allclose(right.object_pos, ref.object_pos)


def test_second_retarget_is_read_from_the_cache(monkeypatch):
    ref = library.load(library.find("banana", "builtin"))
    hand = get_hand("leap")
    first = retarget_reference(ref, hand)

    def boom(*args, **kwargs):
        raise AssertionError("re-solved instead of reading the cache")

    monkeypatch.setattr(Retargeter, "solve", boom)
    again = retarget_reference(ref, hand)
    np.testing.assert_array_equal(first.qpos, again.qpos)
