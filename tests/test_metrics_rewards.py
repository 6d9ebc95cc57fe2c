"""Relocate metrics and the position reward against hand-computed cases."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dexbench.metrics.relocate import grasp_contact, relocate_metrics
from dexbench.rewards import ComposedReward, StepState, parse_reward_spec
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
    # one copy of the rule, batched: the metrics, the Conveyor reward and its failure rule share it
    import dexbench.metrics.conveyor as mc
    import dexbench.metrics.layout as layout
    import dexbench.rewards.conveyor as rc
    import dexbench.tasks.conveyor as tc

    assert grasp_contact is layout.grasp_contact is mc.grasp_contact is rc.grasp_contact \
        is tc.grasp_contact
    batch = np.array([[0, 1, 0, 0, 1, 0], [1, 1, 0, 0, 0, 0], [0, 1, 1, 1, 1, 1]], bool)
    np.testing.assert_array_equal(grasp_contact(batch), [True, False, True])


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


def _ctx(pregrasp: bool) -> StepState:
    return StepState(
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


# ------------------------------------------------------------------------- full horizon, Relocate


def test_pad_to_horizon_hand_computed():
    from dexbench.metrics.horizon import POSITION_CAP, ROTATION_CAP_DEG, pad_mask, pad_to_horizon

    assert POSITION_CAP == 0.25 and ROTATION_CAP_DEG == 180.0
    from dexbench.tasks.env import FAILURE_DISTANCE

    assert POSITION_CAP == FAILURE_DISTANCE  # the cap is the off-track distance
    # Below the cap the missing frames take the cap; above it, the last valid error.
    assert pad_to_horizon([0.01, 0.02], 5, 0.25).tolist() == [0.01, 0.02, 0.25, 0.25, 0.25]
    assert pad_to_horizon([0.01, 0.3], 3, 0.25).tolist() == [0.01, 0.3, 0.3]
    # Per-object columns pad independently; no horizon / a full episode is unchanged.
    assert pad_to_horizon([[0.1, 0.4]], 2, 0.25).tolist() == [[0.1, 0.4], [0.25, 0.4]]
    assert pad_to_horizon([0.01, 0.02], None, 0.25).tolist() == [0.01, 0.02]
    assert pad_to_horizon([0.01, 0.02], 2, 0.25).tolist() == [0.01, 0.02]
    with pytest.raises(ValueError):
        pad_to_horizon(np.zeros(0), 3, 0.25)
    # Masks: from the whole-horizon mask when given, else the last value repeated.
    assert pad_mask([True, False], 4, np.array([True, False, True, False])).tolist() == [
        True, False, True, False]
    assert pad_mask([True, False], 4).tolist() == [True, False, False, False]


def _relocate_case(n_valid: int | None, still_from: int | None = None):
    """81 frames (horizon 80); frames 0-2 pre-grasp, 3-80 manipulation (78 frames).

    Object error 0 before frame 3, then 0.5, 2, 4 cm at frames 3, 4, 5; fingertips 3 cm off in
    the manipulation frames, 0 before. ``n_valid``: keep only the first frames (ended early).
    ``still_from``: from that frame on the object stands still while the reference moves away
    along −x at 1 mm per frame (the object error grows 0.1 cm a frame from 4 cm)."""
    n = 81
    ref = np.zeros((n, 3))
    ref[:, 2] = np.linspace(0.0, 0.08, n)  # the reference rises 1 mm a frame
    err = np.zeros(n)
    err[3:6] = [0.005, 0.02, 0.04]
    err[6:] = 0.04
    obj = ref + np.outer(err, [1.0, 0.0, 0.0])
    if still_from is not None:
        obj[still_from:] = obj[still_from]
        ref[still_from:] = ref[still_from] - np.outer(np.arange(n - still_from) * 0.001, [1, 0, 0])
        ref[still_from:, 2] = ref[still_from, 2]
    tips_ref = np.zeros((n, 5, 3))
    tips = tips_ref.copy()
    tips[3:, :, 1] = 0.03
    manip = np.arange(n) >= 3
    k = n if n_valid is None else n_valid
    return obj[:k], ref[:k], tips[:k], tips_ref[:k], manip


def test_relocate_full_horizon_hand_computed():
    """Terminated at step 5 of 80: the 75 frames not reached score the 25 cm cap."""
    obj, ref, tips, tips_ref, manip = _relocate_case(n_valid=6)
    goal = np.zeros(3)
    m = relocate_metrics(obj, ref, tips, tips_ref, manip, goal, np.ones(6, bool), failed=True)
    assert m["E_o_cm"] == pytest.approx((0.5 + 2 + 4 + 75 * 25) / 78)
    assert m["E_h_cm"] == pytest.approx((3 * 3 + 75 * 25) / 78)
    assert m["SR_o"] == pytest.approx(1 / 78)  # only the 0.5 cm frame; padded frames miss
    assert m["SR_h"] == pytest.approx(3 / 78)  # the three 3 cm frames
    assert m["SR10"] == 0.0 and m["SR10_contact"] == 0.0
    # The same episode continued with the object standing still from frame 5: E_o = (0.5 + 2 +
    # Σ_{j=0..75} (4 + 0.1 j)) / 78 = (2.5 + 304 + 285) / 78 cm; the early end is worse.
    cont = relocate_metrics(*_relocate_case(None, still_from=5), goal, np.ones(6, bool))
    assert cont["E_o_cm"] == pytest.approx((2.5 + 304 + 285) / 78)
    assert m["E_o_cm"] >= cont["E_o_cm"] and m["E_h_cm"] >= cont["E_h_cm"]
    assert m["SR_o"] <= cont["SR_o"] and m["SR_h"] <= cont["SR_h"]
    # A full episode (81 valid frames) is not padded.
    full = relocate_metrics(*_relocate_case(None), goal, np.ones(6, bool))
    assert full["E_o_cm"] == pytest.approx((0.5 + 2 + 76 * 4) / 78)


def test_relocate_early_end_beyond_the_cap_keeps_its_error():
    """An error above the cap at the last valid frame (the object flung 40 cm) pads with itself."""
    obj, ref, tips, tips_ref, manip = _relocate_case(n_valid=6)
    obj[5, 0] = ref[5, 0] + 0.40
    m = relocate_metrics(obj, ref, tips, tips_ref, manip, np.zeros(3), np.ones(6, bool), True)
    assert m["E_o_cm"] == pytest.approx((0.5 + 2 + 40 + 75 * 40) / 78)


def test_relocate_success_now():
    from dexbench.metrics.relocate import relocate_success_now

    goal = np.array([0.0, 0.0, 0.2])
    grasp = np.array([0, 1, 1, 0, 0, 0], bool)
    assert relocate_success_now(goal + [0.099, 0, 0], goal, grasp)
    assert not relocate_success_now(goal + [0.101, 0, 0], goal, grasp)  # 10.1 cm
    assert not relocate_success_now(goal, goal, np.array([1, 0, 1, 1, 0, 0], bool))  # no thumb
    assert not relocate_success_now(goal, goal, np.array([1, 1, 0, 0, 0, 0], bool))  # thumb only
    assert not relocate_success_now(goal, goal, grasp, failed=True)
