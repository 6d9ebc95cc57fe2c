"""The native vector env (``gym.make_vec``): the batch is the single env, bit for bit."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

from dexbench.errors import ActionError
from dexbench.tasks.vector import DexVectorEnv

TASK = "DexBench/Relocate-mustard-v2"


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


class _RaisesAt:
    """A policy that replays the reference and raises at step ``k``."""

    def __init__(self, k: int) -> None:
        self.k, self.t = k, 0

    def reset(self, task_info):
        self.actions, self.t = task_info["reference_actions"], 0

    def act(self, obs):
        self.t += 1
        if self.t == self.k:
            raise RuntimeError("boom")
        return self.actions[min(self.t, len(self.actions) - 1)]


def test_lockstep_episodes_are_the_single_episodes():
    """`run_episodes` on a thread pool: each record is `run_episode`'s alone (wall time aside),
    and a policy that raises in one episode fails that one only."""
    from dexbench.evaluation.episode import run_episode, run_episodes
    from dexbench.policies.baselines import RandomPolicy, ReplayPolicy
    from dexbench.tasks.factory import make_envs
    from dexbench.tasks.vector import PhysicsPool

    def policies():
        return [ReplayPolicy(), RandomPolicy(), _RaisesAt(7)]

    seeds = [0, 1, 2]
    envs = make_envs(TASK, 3)
    pool = PhysicsPool(2)
    batch = run_episodes(envs, policies(), seeds, physics=pool)
    pool.close()
    alone = [run_episode(env, p, s) for env, p, s in zip(make_envs(TASK, 3), policies(), seeds,
                                                           strict=True)]
    strip = [{k: v for k, v in r.items() if k != "wall_time_s"} for r in (*batch, *alone)]
    assert strip[:3] == strip[3:]
    assert batch[2]["error"].startswith("policy.act raised RuntimeError at step 6")
    assert batch[0]["error"] is None and batch[0]["steps"] > batch[2]["steps"]


def test_evaluate_in_batches_gives_the_same_records():
    from dexbench.evaluation import evaluate

    def records(**kw):
        res = evaluate([TASK, "DexBench/Grasp-mustard-v2"], "random", 3, 0, **kw)
        return [{k: v for k, v in e.items() if k != "wall_time_s"} for e in res["episodes"]]

    assert records(batch=2) == records()
    with pytest.raises(ValueError, match="batch=0"):
        evaluate([TASK], "zero", 1, 0, batch=0)
