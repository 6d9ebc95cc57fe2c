"""The native vector env (``gym.make_vec``): the batch is the single env, bit for bit."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

from dexbench.errors import ActionError
from dexbench.tasks.vector import DexVectorEnv

TASK = "DexBench/Relocate-mustard-v1"


@pytest.fixture(scope="module")
def vec():
    v = gym.make_vec(TASK, num_envs=3)
    yield v
    v.close()


def test_make_vec_uses_the_native_vector_env(vec):
    assert isinstance(vec.unwrapped, DexVectorEnv)
    assert vec.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP
    assert vec.observation_space.shape == (3, *vec.single_observation_space.shape)
    assert vec.action_space.shape == (3, *vec.single_action_space.shape)


def _single_run(seed: int, actions: np.ndarray, resets: np.ndarray):
    """One env through the same actions, resetting where the vector autoresets."""
    env = gym.make(TASK).unwrapped
    obs, _ = env.reset(seed=seed)
    out_obs, out_rew = [], []
    for a, reset in zip(actions, resets, strict=True):
        if reset:
            obs, _ = env.reset(options={"start": env.start})
            rew = 0.0
        else:
            obs, rew, *_ = env.step(a)
        out_obs.append(obs)
        out_rew.append(rew)
    env.close()
    return np.array(out_obs), np.array(out_rew)


def test_each_env_of_a_batch_is_the_single_env_bit_for_bit(vec):
    """Seeded starts, random actions, early terminations and autoresets: every observation and
    reward of env i equals one env's with seed 10 + i."""
    rng = np.random.default_rng(0)
    obs0, _ = vec.reset(seed=10)
    steps = 70
    actions = rng.uniform(-0.4, 0.4, (steps, *vec.action_space.shape))
    obs, rew, resets = [], [], []
    pending = np.zeros(3, dtype=bool)
    for a in actions:
        resets.append(pending.copy())
        o, r, te, tr, _ = vec.step(a)
        obs.append(o)
        rew.append(r)
        pending = te | tr
    obs, rew, resets = np.array(obs), np.array(rew), np.array(resets)
    assert resets.any(), "no episode ended: the autoreset path went untested"
    starts = {tuple(o) for o in obs0}
    assert len(starts) == 3, "different seeds gave the same start"
    for i in range(3):
        single_obs, single_rew = _single_run(10 + i, actions[:, i], resets[:, i])
        np.testing.assert_array_equal(obs[:, i], single_obs)
        np.testing.assert_array_equal(rew[:, i], single_rew)


def test_info_is_batched_with_masks(vec):
    vec.reset(seed=0)
    _, _, _, _, info = vec.step(np.zeros(vec.action_space.shape))
    assert info["object_pos"].shape == (3, 3) and info["_object_pos"].all()
    assert info["is_success"].dtype == bool and info["_is_success"].all()
    assert "reward_terms" in info and info["_reward_terms"].all()


def test_seed_forms_and_reset_mask(vec):
    a, _ = vec.reset(seed=[3, 4, 5])
    b, _ = vec.reset(seed=3)
    np.testing.assert_array_equal(a, b)
    c, _ = vec.reset(seed=None)
    np.testing.assert_array_equal(c[0], c[1])  # the nominal start
    with pytest.raises(ValueError, match="one per env"):
        vec.reset(seed=[1, 2])
    d, _ = vec.reset(seed=[7, 8, 9], options={"reset_mask": np.array([False, True, False])})
    assert (d[0] == 0).all() and (d[1] != 0).any()


def test_bad_actions_name_the_fix(vec):
    vec.reset(seed=0)
    with pytest.raises(ValueError, match="one row per env"):
        vec.step(np.zeros((2, *vec.single_action_space.shape)))
    bad = np.zeros(vec.action_space.shape)
    bad[1, 0] = np.nan
    with pytest.raises(ActionError, match="NaN"):
        vec.step(bad)


def test_num_envs_must_be_positive():
    with pytest.raises(ValueError, match="num_envs"):
        DexVectorEnv(TASK, 0)
