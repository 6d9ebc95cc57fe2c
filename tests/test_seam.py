"""The seam between the env and a family: a frozen per-step state, hooks, batchable rules, a
config that is part of the task's identity (issue 13 item 1)."""

from __future__ import annotations

import dataclasses

import gymnasium as gym
import numpy as np
import pytest

import dexbench  # noqa: F401  (registers the ids)
from dexbench.metrics.layout import KeypointLayout
from dexbench.rewards.base import StepState, stack_states
from dexbench.tasks.env import DexEnv
from dexbench.tasks.family import off_track
from tests.family_examples import EXAMPLES


def _env(family: str) -> DexEnv:
    return gym.make(EXAMPLES[family]).unwrapped


def test_the_step_state_is_frozen_and_is_what_info_reports():
    env = _env("Relocate")
    _, info = env.reset(seed=1)
    _, _, _, _, info = env.step(env.reference_actions[1])
    state = env.state
    assert isinstance(state, StepState) and state.step == 1
    with pytest.raises(dataclasses.FrozenInstanceError):
        state.step = 5
    np.testing.assert_array_equal(state.objects_pos[0], info["object_pos"])
    np.testing.assert_array_equal(state.keypoints[state.layout.tips], info["fingertip_pos"])
    assert state.objects_vel.shape == (1, 6) and state.layout == env.hand.keypoint_layout()


def test_keypoint_layout_of_the_adroit_pair_splits_two_hands():
    layout = _env("Bimanual").keypoint_layout
    assert layout.n_hands == 2
    np.testing.assert_array_equal(layout.wrists, [0, 6])
    np.testing.assert_array_equal(layout.tips, [1, 2, 3, 4, 5, 7, 8, 9, 10, 11])
    assert layout == KeypointLayout.stacked(12, 2)
    with pytest.raises(ValueError, match="equal hands"):
        KeypointLayout.stacked(7, 2)


def _states(env, seeds, steps, action):
    out = []
    for seed in seeds:
        env.reset(seed=seed)
        out.append(env.state)
        for k in range(steps):
            _, _, term, trunc, _ = env.step(action(env, k))
            out.append(env.state)
            if term or trunc:
                break
    return out


def test_the_off_track_rule_gives_the_same_answer_on_a_batch():
    env = _env("Relocate")
    # Zero action: the hand falls open and the object stays behind its rising reference.
    states = _states(env, [0, 1], env.horizon, lambda e, k: np.zeros(e.action_space.shape))
    each = np.array([off_track(s, 0.05) for s in states])
    assert each.any() and not each.all()  # both answers occur
    np.testing.assert_array_equal(off_track(stack_states(states), 0.05), each)


def test_the_conveyor_failures_give_the_same_answers_on_a_batch():
    from dexbench.tasks.conveyor import conveyor_failure

    env = _env("Conveyor")
    states = _states(env, [0], env.horizon, lambda e, k: np.zeros(e.action_space.shape))
    each = [conveyor_failure(s) or "" for s in states]
    assert each[-1] == "object_left_region" and each[0] == ""
    assert list(conveyor_failure(stack_states(states))) == each


def test_the_family_config_is_part_of_the_task_fingerprint():
    env = _env("Relocate")
    family = env.family
    same = DexEnv(dataclasses.replace(env.task, family=dataclasses.replace(family)))
    moved = dataclasses.replace(family, config=dataclasses.replace(family.config, sr10_m=0.2))
    other = DexEnv(dataclasses.replace(env.task, family=moved))
    assert same.fingerprint == env.fingerprint != other.fingerprint
    assert env.task_config()["family_config"]["kind"] == "RelocateConfig"


@pytest.mark.parametrize("family, runs", [
    ("Track", [({}, 1.0), ({}, 0.7)]),  # replay passes for a while; a damped replay fails
    ("Bimanual", [({"teleport_object": True}, 1.0), ({}, 1.0)]),  # teleported passes; replay not
    ("Relocate", [({"start": "nominal"}, 1.0)]),  # replay reaches the goal with a grasp at the end
])
def test_running_success_equals_the_rule_on_the_record(family, runs):
    """The O(1)-per-step ``info["is_success"]`` (`TrackHooks.success`: running sums;
    `RelocateHooks.success`: the step's state) = `Family.success_so_far` on the record so far
    (O(T)) at every step, with both answers occurring."""
    seen = set()
    for kwargs, scale in runs:
        env = gym.make(EXAMPLES[family], **kwargs).unwrapped
        env.reset(seed=0)
        for k in range(1, env.horizon + 1):
            _, _, term, trunc, info = env.step(scale * env.reference_actions[k])
            if term or trunc:
                break
            rule = env.family.success_so_far(env.episode_record(full_horizon=False))
            assert info["is_success"] == rule, (kwargs, scale, k)
            seen.add(rule)
    assert seen == {True, False}
