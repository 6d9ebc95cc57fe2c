"""Raw physics cost of each physics profile (`dexbench.assets.physics_profiles`) on the same task.

Each profile replays the task's reference (its own trajectory: the profiles differ in physics);
the states of the manipulation phase are saved, then ``n_substeps × mj_step`` is timed from each
of them, interleaved over rounds, median reported. The figure is the ratio to the shipped
profile's raw physics on the same model.

Run: ``python -m pytest benchmarks/test_physics_profiles.py --benchmark-only -s``.
"""

from __future__ import annotations

import statistics
import time

import gymnasium as gym
import mujoco
import numpy as np
import pytest

from dexbench.assets.physics_profiles import PROFILES
from dexbench.registry import list_tasks

STATE = mujoco.mjtState.mjSTATE_INTEGRATION
ROUNDS = 7


def _tasks() -> list[str]:
    ids = ["DexBench/Relocate-mustard-v2", "DexBench/Grasp-mustard-v2"]
    dexycb = list_tasks(family="Relocate", obj="mustard", source="dexycb")
    return ids + [dexycb[0].id] if dexycb else ids


def _replay_states(task_id: str, profile: str):
    """The env and its states (with controls) at every replayed step after the pre-grasp."""
    env = gym.make(task_id, physics=profile, start="nominal").unwrapped
    env.reset(seed=0)
    states = []
    for k in range(1, env.horizon + 1):
        env.begin_step(env.reference_actions[k])
        if k > env.reference.pregrasp_step:
            state = np.empty(mujoco.mj_stateSize(env.model, STATE))
            mujoco.mj_getState(env.model, env.data, state, STATE)
            states.append((state, env.data.ctrl.copy()))
        mujoco.mj_step(env.model, env.data, nstep=env.n_substeps)
        if env.end_step()[2]:
            break
    return env, states


def _time_from(env, states) -> float:
    """Median seconds of one control step's physics over the saved states."""
    m, d, n = env.model, env.data, env.n_substeps
    out = []
    for state, ctrl in states:
        mujoco.mj_setState(m, d, state, STATE)
        d.ctrl[:] = ctrl
        t0 = time.perf_counter()
        mujoco.mj_step(m, d, nstep=n)
        out.append(time.perf_counter() - t0)
    return statistics.median(out)


@pytest.mark.parametrize("profile", list(PROFILES))
@pytest.mark.parametrize("task_id", _tasks())
def test_raw_physics(benchmark, task_id, profile):
    env, states = _replay_states(task_id, profile)
    m, d, n = env.model, env.data, env.n_substeps
    it = iter(states * 50)

    def setup():
        state, ctrl = next(it)
        mujoco.mj_setState(m, d, state, STATE)
        d.ctrl[:] = ctrl

    benchmark.pedantic(mujoco.mj_step, args=(m, d, n), setup=setup, rounds=len(states), iterations=1)


@pytest.mark.parametrize("task_id", _tasks())
def test_profile_ratio_report(task_id):
    """Interleaved rounds of every profile; median ratio to the shipped profile."""
    runs = {name: _replay_states(task_id, name) for name in PROFILES}
    times = {name: [] for name in PROFILES}
    for _ in range(ROUNDS):
        for name, (env, states) in runs.items():
            times[name].append(_time_from(env, states))
    base = statistics.median(times["shipped"])
    cells = ", ".join(f"{name} {statistics.median(t) * 1e3:.3f} ms ({statistics.median(t) / base:.2f}×)"
                      for name, t in times.items())
    print(f"\n{task_id}: raw physics per control step, {ROUNDS} rounds: {cells}")
