"""Vector-env scaling: ``gym.make_vec(id, num_envs=N)`` steps/s for N = 1, 2, 4, 8, 16.

Each figure comes with its ratio to raw physics on the same model: the time of N × ``n_substeps``
``mj_step`` on one thread, per env step. A ratio below 1 means the batch runs faster than one core
could run its physics alone. Actions are uniform in ±0.3 (issue "Speed at scale"); episodes end and
autoreset as in training.

Run: ``python -m pytest benchmarks/test_vector_scaling.py --benchmark-only -s`` (the report test
prints the interleaved medians; nothing is asserted).
"""

from __future__ import annotations

import statistics
import time

import gymnasium as gym
import mujoco
import numpy as np
import pytest

TASK = "DexBench/Relocate-mustard-v1"
SIZES = (1, 2, 4, 8, 16)
STEPS = 150
ROUNDS = 5


def _actions(shape: tuple[int, ...], seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).uniform(-0.3, 0.3, (STEPS, *shape))


def _run_vector(vec, actions: np.ndarray) -> float:
    """Seconds per env step of the batch over ``actions``."""
    vec.reset(seed=0)
    t0 = time.perf_counter()
    for a in actions:
        vec.step(a)
    return (time.perf_counter() - t0) / (len(actions) * vec.num_envs)


def _run_single(env, actions: np.ndarray) -> float:
    """Seconds per step of one env (resetting when an episode ends)."""
    env.reset(seed=0)
    t0 = time.perf_counter()
    for a in actions:
        _, _, te, tr, _ = env.step(a)
        if te or tr:
            env.reset(options={"start": env.unwrapped.start})
    return (time.perf_counter() - t0) / len(actions)


def _raw_physics(env, n: int = 200) -> float:
    """Seconds of one env step's physics (``n_substeps`` × ``mj_step``) on one thread."""
    u = env.unwrapped
    u.reset(seed=0)
    t0 = time.perf_counter()
    for _ in range(n):
        mujoco.mj_step(u.model, u.data, nstep=u.n_substeps)
    return (time.perf_counter() - t0) / n


@pytest.mark.parametrize("num_envs", SIZES)
def test_vector_step(benchmark, num_envs):
    vec = gym.make_vec(TASK, num_envs=num_envs)
    actions = _actions(vec.action_space.shape)
    vec.reset(seed=0)
    it = iter(np.concatenate([actions] * 20))
    benchmark.pedantic(lambda: vec.step(next(it)), rounds=STEPS, iterations=1)
    vec.close()


def test_vector_scaling_report():
    """Interleaved rounds (single env, then each N), median per configuration."""
    single = gym.make(TASK)
    vecs = {n: gym.make_vec(TASK, num_envs=n) for n in SIZES}
    times: dict[str, list[float]] = {"single": [], "raw": [], **{str(n): [] for n in SIZES}}
    for r in range(ROUNDS):
        times["raw"].append(_raw_physics(single))
        times["single"].append(_run_single(single, _actions(single.action_space.shape, r)))
        for n, vec in vecs.items():
            times[str(n)].append(_run_vector(vec, _actions(vec.action_space.shape, r)))
    raw = statistics.median(times["raw"])
    one = statistics.median(times["single"])
    print(f"\n{TASK}, {ROUNDS} interleaved rounds of {STEPS} steps, medians; raw physics "
          f"{raw * 1e3:.3f} ms/step")
    print("| env | steps/s | × single env | per env step ÷ raw physics |")
    print("|---|---|---|---|")
    print(f"| single | {1 / one:.0f} | 1.00 | {one / raw:.2f} |")
    for n in SIZES:
        t = statistics.median(times[str(n)])
        print(f"| make_vec N={n} | {1 / t:.0f} | {one / t:.2f} | {t / raw:.2f} |")
    single.close()
    for vec in vecs.values():
        vec.close()
