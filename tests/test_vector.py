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
    v = gym.make_vec(TASK, num_envs=3, workers=1)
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


# ---------------------------------------------------------------- the process-sharded vector env
def _assert_infos_equal(a: dict, b: dict, path: str = "info") -> None:
    assert a.keys() == b.keys(), (path, sorted(set(a) ^ set(b)))
    for key in a:
        if isinstance(a[key], dict):
            _assert_infos_equal(a[key], b[key], f"{path}.{key}")
            continue
        assert a[key].dtype == b[key].dtype, (path, key)
        if a[key].dtype == object:
            assert list(map(repr, a[key])) == list(map(repr, b[key])), (path, key)
        else:
            np.testing.assert_array_equal(a[key], b[key], err_msg=f"{path}.{key}")


@pytest.fixture(scope="module")
def sharded():
    v = gym.make_vec(TASK, num_envs=3, workers=2)
    yield v
    v.close()


def test_the_sharded_env_is_the_in_process_env_bit_for_bit(sharded, vec):
    """Two worker processes (shards of 2 and 1 envs) against one process: observations, rewards,
    ends and every field of the batched info, through autoresets and a masked reset."""
    from dexbench.tasks.sharded import ShardedVectorEnv

    assert isinstance(sharded.unwrapped, ShardedVectorEnv) and len(sharded.unwrapped.shards) == 2
    assert sharded.observation_space == vec.observation_space
    rng = np.random.default_rng(3)
    for env in (sharded, vec):
        env.reset(seed=[5, 6, 7])
    ends = 0
    for k in range(70):
        a = rng.uniform(-0.4, 0.4, vec.action_space.shape)
        if k == 35:
            opts = {"reset_mask": np.array([True, False, True])}
            (o1, i1), (o2, i2) = (env.reset(seed=k, options=opts) for env in (sharded, vec))
        else:
            (o1, *r1, i1), (o2, *r2, i2) = sharded.step(a), vec.step(a)
            for x, y in zip(r1, r2, strict=True):
                np.testing.assert_array_equal(x, y)
            ends += int((r1[1] | r1[2]).sum())
        np.testing.assert_array_equal(o1, o2)
        _assert_infos_equal(i1, i2)
    assert ends, "no episode ended: the autoreset path went untested"


def test_the_sharded_env_checks_actions_before_any_physics(sharded):
    sharded.reset(seed=0)
    bad = np.zeros(sharded.action_space.shape)
    bad[2, 1] = np.inf
    with pytest.raises(ActionError, match="NaN or inf at indices \\[1\\]"):
        sharded.step(bad)
    with pytest.raises(ValueError, match="one row per env"):
        sharded.step(np.zeros((2, *sharded.single_action_space.shape)))
    obs, *_ = sharded.step(np.zeros(sharded.action_space.shape))  # still usable
    assert np.isfinite(obs).all()


def test_a_worker_error_or_death_is_named_in_the_parent():
    import multiprocessing as mp

    from dexbench.errors import DexBenchError

    before = set(mp.active_children())  # other tests' vector envs may be open
    with pytest.raises(DexBenchError, match="reward"):
        gym.make_vec(TASK, num_envs=2, workers=2, reward="no_such_reward")
    assert set(mp.active_children()) <= before, "a worker was left running"
    v = gym.make_vec(TASK, num_envs=2, workers=2)
    v.reset(seed=0)
    v.unwrapped._procs[1].kill()
    v.unwrapped._procs[1].join()
    with pytest.raises(RuntimeError, match="worker 1 died.*workers=1"):
        v.step(np.zeros(v.action_space.shape))
    v.close()


def test_workers_must_be_a_whole_number_or_auto():
    with pytest.raises(ValueError, match="workers"):
        gym.make_vec(TASK, num_envs=2, workers=0)
