"""Relocate metrics and the position reward against hand-computed cases."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dexbench.metrics.relocate import grasp_contact, relocate_metrics
from dexbench.rewards import ComposedReward, StepContext, parse_reward_spec
from dexbench.rewards.position import position_reward, quat_angle

IDENT = np.array([1.0, 0.0, 0.0, 0.0])


def test_relocate_metrics_hand_computed():
    # 4 frames; frames 0-1 pre-grasp, 2-3 manipulation.
    ref = np.array([[0, 0, 0], [0, 0, 0], [0, 0, 0.1], [0, 0, 0.2]], float)
    obj = ref + np.array([[0, 0, 0], [0, 0, 0], [0.005, 0, 0], [0.02, 0, 0]])
    tips_ref = np.zeros((4, 5, 3))
    tips = tips_ref.copy()
    tips[:, :, 0] = [[0.0], [0.1], [0.02], [0.06]]  # per-frame fingertip error 0, 10, 2, 6 cm
    manip = np.array([False, False, True, True])
    goal = np.array([0.0, 0.0, 0.2])
    contact = np.array([0, 1, 1, 0, 0, 0], bool)
    m = relocate_metrics(obj, ref, tips, tips_ref, manip, goal, contact)
    assert m["SR10"] == 1.0 and m["SR3"] == 1.0  # final error 2 cm
    assert m["SR3_contact"] == 1.0
    assert m["E_o_cm"] == pytest.approx((0.5 + 2.0) / 2)
    # E_h and SR_h run over the manipulation frames only (ViViDex); the pre-grasp 0 and 10 cm
    # frames no longer count (before: (0 + 10 + 2 + 6)/4 = 4.5 cm over every frame).
    assert m["E_h_cm"] == pytest.approx((2 + 6) / 2)
    assert m["SR_o"] == pytest.approx(0.5)  # 0.5 cm ok, 2 cm not
    assert m["SR_h"] == pytest.approx(0.5)  # 2 cm ok, 6 cm not
    # Near miss: final error 3.5 cm fails SR3 but passes SR10; no thumb contact fails *_contact.
    obj[3, 0] = 0.035
    m = relocate_metrics(obj, ref, tips, tips_ref, manip, goal, np.array([0, 0, 1, 1, 0, 0], bool))
    assert m["SR3"] == 0.0 and m["SR10"] == 1.0 and m["SR10_contact"] == 0.0
    # An episode that ended by failure is never a success, wherever the object stopped.
    m = relocate_metrics(obj, ref, tips, tips_ref, manip, goal, contact, failed=True)
    assert m["SR10"] == 0.0 and m["SR3"] == 0.0 and m["SR10_contact"] == 0.0
    assert m["E_o_cm"] == pytest.approx((0.5 + 3.5) / 2)  # errors are still reported


def test_grasp_contact_needs_thumb_and_finger():
    assert grasp_contact([0, 1, 0, 0, 1, 0])
    assert not grasp_contact([1, 1, 0, 0, 0, 0])  # palm does not count as a finger
    assert not grasp_contact([0, 0, 1, 1, 1, 1])


def test_quat_angle():
    q = np.array([math.cos(0.25), 0.0, 0.0, math.sin(0.25)])  # 0.5 rad about z
    assert quat_angle(IDENT, q) == pytest.approx(0.5)
    assert quat_angle(q, -q) == pytest.approx(0.0, abs=1e-7)  # double cover


def test_position_reward_hand_computed():
    kp_ref = np.zeros((6, 3))
    kp = kp_ref + np.array([0.01, 0, 0])  # every keypoint 1 cm off
    pre = position_reward(True, np.zeros(3), IDENT, np.zeros(3), IDENT, kp, kp_ref, 3, 0.0)
    assert pre == {"hand_approach": pytest.approx(10 * math.exp(-0.1))}
    obj = np.array([0.005, 0.0, 0.0])  # 5 mm from the reference, no rotation
    t = position_reward(False, obj, IDENT, np.zeros(3), IDENT, kp, kp_ref, 3, 0.03)
    assert t["contact"] == pytest.approx(1.5)
    assert t["object"] == pytest.approx(10 * math.exp(-50 * 0.005))
    assert t["lift"] == 2.5
    assert t["hand"] == pytest.approx(4 * math.exp(-0.1))
    far = position_reward(False, np.array([0.02, 0, 0]), IDENT, np.zeros(3), IDENT, kp, kp_ref, 0, 0.0)
    assert far["hand"] == 0.0 and far["lift"] == 0.0 and far["contact"] == 0.0
    sq = position_reward(False, obj, IDENT, np.zeros(3), IDENT, kp, kp_ref, 0, 0.0, squared=True)
    assert sq["object"] == pytest.approx(10 * math.exp(-50 * 0.005**2))


def _ctx(pregrasp: bool) -> StepContext:
    return StepContext(
        step=1, frame=1, pregrasp=pregrasp, object_pos=np.zeros(3), object_quat=IDENT,
        ref_object_pos=np.array([0.0, 0.0, 0.004]), ref_object_quat=IDENT,
        keypoints=np.zeros((6, 3)), ref_keypoints=np.full((6, 3), 0.01),
        finger_contact=np.array([0, 1, 1, 0, 0, 0], bool), object_lift=0.03, ref_object_lift=0.03,
        object_table_contact=False,
    )


def test_composed_reward_is_weighted_sum():
    single = ComposedReward("position")
    double = ComposedReward("position+0.5*position")
    for pre in (True, False):
        v1, t1 = single(_ctx(pre))
        v2, t2 = double(_ctx(pre))
        assert v1 == pytest.approx(sum(t1.values()))
        assert v2 == pytest.approx(1.5 * v1)


@pytest.mark.parametrize("spec", ["", "position+", "2*", "nope", "position*2"])
def test_bad_reward_spec(spec):
    from dexbench.errors import DexBenchError

    with pytest.raises(DexBenchError, match="reward"):
        parse_reward_spec(spec)


def test_tracking_reward_groups_each_hands_keypoints():
    """Two four-finger hands (wrist + 4 tips each); only the left wrist (row 5) is 1 cm off, so it
    must be scored as a wrist (0.1·exp(−40·0.01)), and all eight tips in full, hand by hand."""
    from dexbench.rewards.tracking import tracking_reward

    kp = np.random.default_rng(0).normal(size=(10, 3))
    ref = kp.copy()
    ref[5, 0] += 0.01
    q = np.array([1.0, 0.0, 0.0, 0.0])
    terms = tracking_reward(kp, ref, np.zeros(3), q, np.zeros(3), q, n_hands=2)
    assert terms["wrist"] == pytest.approx(0.1 + 0.1 * math.exp(-0.4))
    assert terms["fingers"] == pytest.approx(2 * (0.9 + 0.8 + 0.75 + 0.6))
    assert terms["object_pos"] == pytest.approx(5.0) and terms["object_rot"] == pytest.approx(1.0)
