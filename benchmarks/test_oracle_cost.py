"""Planner cost: oracle control steps per second vs the raw physics it rolls out.

One oracle control step rolls out ``samples × horizon × n_substeps`` physics steps (plus one real
env step). ``test_oracle_ratio_report`` prints oracle step time / (that many ``mj_step`` on one
thread) — the rollout overhead, below 1 when `mujoco.rollout` spreads the samples over cores.

Run: ``python -m pytest benchmarks/test_oracle_cost.py --benchmark-only -s``.
"""

from __future__ import annotations

import os
import time

import mujoco
import numpy as np
import pytest

from dexbench.evaluation.episode import task_info
from dexbench.policies.oracle import OraclePolicy
from dexbench.registry import list_tasks
from dexbench.tasks.factory import make_env


def _tasks() -> list[str]:
    ids = ["DexBench/Relocate-mustard-v2"]
    dexycb = list_tasks(family="Relocate", obj="mustard", source="dexycb")
    if dexycb:
        ids.append(dexycb[0].id)
    return ids


def _prepared(task_id: str, **settings):
    """The env 20 oracle steps into an episode (into the grasp, where contacts make the physics
    dearer), the policy and the observation."""
    env = make_env(task_id)
    obs, _ = env.reset(seed=0)
    policy = OraclePolicy(**settings)
    info = task_info(env, 0)
    info["env"] = env
    policy.reset(info)
    for _ in range(20):
        obs, *_ = env.step(policy.act(obs))
    return env, policy, obs


def _oracle_steps(env, policy, obs, n: int = 5) -> tuple[float, np.ndarray]:
    """Seconds per oracle control step over the next ``n`` steps, and the state before them."""
    state = np.empty(mujoco.mj_stateSize(env.model, mujoco.mjtState.mjSTATE_INTEGRATION))
    mujoco.mj_getState(env.model, env.data, state, mujoco.mjtState.mjSTATE_INTEGRATION)
    t0 = time.perf_counter()
    for _ in range(n):
        obs, *_ = env.step(policy.act(obs))
    return (time.perf_counter() - t0) / n, state


@pytest.mark.parametrize("task_id", _tasks())
def test_oracle_control_step(benchmark, task_id):
    env, policy, obs = _prepared(task_id)
    box = [obs]

    def step():
        box[0], *_ = env.step(policy.act(box[0]))

    benchmark.pedantic(step, rounds=10, iterations=1)


def _best_of(fn, setup, rounds: int = 5) -> float:
    best = float("inf")
    for _ in range(rounds):
        setup()
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def _raw_time(env, state, n: int) -> float:
    m, d = env.model, mujoco.MjData(env.model)

    def setup():
        mujoco.mj_setState(m, d, state, mujoco.mjtState.mjSTATE_INTEGRATION)

    return _best_of(lambda: mujoco.mj_step(m, d, nstep=n), setup)


def test_oracle_ratio_report():
    rows = []
    for task_id in _tasks():
        env, policy, obs = _prepared(task_id)
        s = policy.settings
        t_oracle, state = _oracle_steps(env, policy, obs)
        n = s.samples * s.horizon * env.n_substeps
        rows.append((task_id, t_oracle, n, _raw_time(env, state, n)))
    print(f"\noracle: samples × horizon × substeps physics steps per control step, "
          f"{os.cpu_count()} threads")
    print(f"{'task':<58} {'oracle step':>12} {'raw steps':>10} {'raw time':>9} {'ratio':>6} "
          f"{'steps/s':>8}")
    for task_id, t_o, n, t_r in rows:
        print(f"{task_id:<58} {1e3 * t_o:>10.0f}ms {n:>10d} {1e3 * t_r:>7.0f}ms "
              f"{t_o / t_r:>6.2f} {1 / t_o:>8.1f}")
