"""Hostile actions: anything but a finite real array of the right shape is refused with one line
naming the cause and the fix, and the episode can go on (issue 14 item 8)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import dexbench  # noqa: F401
from dexbench.errors import ActionError

TASK = "DexBench/Relocate-mustard-v2"


@pytest.fixture(scope="module")
def env():
    e = gym.make(TASK).unwrapped
    e.reset(seed=0)
    return e


def _cases(nu):
    ok = np.zeros(nu)
    return [
        (ok.astype(bool), "dtype bool"),
        (ok.astype(complex) + 1j, "dtype complex128"),
        (np.array(["0.1"] * nu), "dtype <U3"),
        (np.array([object()] * nu, dtype=object), "dtype object"),
        ([True] * nu, "dtype bool"),
        ("0.0", "dtype <U3"),
        (np.zeros(nu + 1), "shape (31,)"),
        (np.zeros((1, nu)), "shape (1, 30)"),
        (np.zeros(0), "shape (0,)"),
        (5.0, "shape ()"),
        (np.full(nu, np.nan), "NaN or inf at indices"),
        (np.r_[np.inf, np.zeros(nu - 1)], "NaN or inf at indices [0]"),
        (np.r_[np.zeros(nu - 1), -np.inf], f"NaN or inf at indices [{nu - 1}]"),
    ]


@pytest.mark.parametrize("i", range(13))
def test_bad_actions_are_refused_and_the_episode_goes_on(env, i):
    nu = env.action_space.shape[0]
    action, cause = _cases(nu)[i]
    k = env.step_count
    with pytest.raises(ActionError) as err:
        env.step(action)
    msg = str(err.value)
    assert cause in msg and "\n" not in msg and TASK in msg
    assert env.step_count == k  # nothing happened
    env.step(env.reference_actions[k + 1])  # the episode goes on
    assert env.step_count == k + 1


def test_integer_and_float32_actions_are_real_numbers(env):
    nu = env.action_space.shape[0]
    env.step(np.zeros(nu, dtype=np.int64))
    env.step(np.zeros(nu, dtype=np.float32))
    env.step([0.0] * nu)


def test_out_of_range_actions_are_clipped_not_refused(env):
    nu = env.action_space.shape[0]
    env.step(np.full(nu, 1e30))
    assert np.all(np.abs(env.data.ctrl[env.index.actuators]) < np.inf)
