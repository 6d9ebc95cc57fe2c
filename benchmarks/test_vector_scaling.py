"""Vector-env scaling: ``gym.make_vec(id, num_envs=N)`` steps/s for N = 1, 2, 4, 8, 16.

Each figure comes with its ratio to raw physics on the same model: ``n_substeps`` × ``mj_step`` on
one thread from the states and controls of the single env's own run, per env step (its autoresets'
settling is in the env's time, not the raw). A ratio below 1 means the batch runs faster than one
core could run its physics alone. Actions are uniform in ±0.3 (issue "Speed at scale"); episodes end and
autoreset as in training.

The report also runs the process-sharded env (``workers=2``: two worker processes, one physics
thread each) beside the in-process one (``workers=1``, a 2-thread physics pool), for N = 8 and 16.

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

TASK = "DexBench/Relocate-mustard-v2"
SIZES = (1, 2, 4, 8, 16)
STEPS = 60
ROUNDS = 15
STATE = mujoco.mjtState.mjSTATE_INTEGRATION


def _actions(shape: tuple[int, ...], seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).uniform(-0.3, 0.3, (STEPS, *shape))


def _run_vector(vec, actions: np.ndarray) -> float:
    """Seconds per env step of the batch over ``actions`` (num_envs, ...) per step, every env
    seeded 0 (with `_same_work`: every env runs the single env's episode)."""
    vec.reset(seed=[0] * vec.num_envs)
    t0 = time.perf_counter()
    for a in actions:
        vec.step(a)
    return (time.perf_counter() - t0) / (len(actions) * vec.num_envs)


def _same_work(actions: np.ndarray, num_envs: int) -> np.ndarray:
    """The single env's ``actions`` for each of ``num_envs`` envs. With the same seed every env
    of the batch then runs the single env's episodes, resets included: the per-env work is the
    single env's (random actions end episodes at different steps, and a reset settles the start
    with 0.1 s of physics, so unequal sequences made the ratio swing by ±30 %)."""
    return np.repeat(actions[:, None], num_envs, axis=1)


def _run_single(env, actions: np.ndarray) -> tuple[float, float]:
    """Seconds per step of one env over ``actions``, and the raw physics (``n_substeps`` ×
    ``mj_step``) per step from the same states and controls. An episode's end is followed by a
    reset in place of the next action, as the vector env's next-step autoreset does, so the
    single env and each env of a batch run the same episodes."""
    u = env.unwrapped
    u.reset(seed=0)
    saved, spent, ended = [], 0.0, False
    for a in actions:
        if ended:
            t0 = time.perf_counter()
            u.reset(options={"start": u.start})
            spent += time.perf_counter() - t0
            ended = False
            continue
        t0 = time.perf_counter()
        u.begin_step(a)
        spent += time.perf_counter() - t0
        state = np.empty(mujoco.mj_stateSize(u.model, STATE))
        mujoco.mj_getState(u.model, u.data, state, STATE)
        saved.append((state, u.data.ctrl.copy()))
        t0 = time.perf_counter()
        mujoco.mj_step(u.model, u.data, nstep=u.n_substeps)
        _, _, te, tr, _ = u.end_step()
        ended = te or tr
        spent += time.perf_counter() - t0
    raw = 0.0
    for state, ctrl in saved:
        mujoco.mj_setState(u.model, u.data, state, STATE)
        u.data.ctrl[:] = ctrl
        t0 = time.perf_counter()
        mujoco.mj_step(u.model, u.data, nstep=u.n_substeps)
        raw += time.perf_counter() - t0
    return spent / len(actions), raw / len(saved)


@pytest.mark.parametrize("num_envs", SIZES)
def test_vector_step(benchmark, num_envs):
    vec = gym.make_vec(TASK, num_envs=num_envs, workers=1)
    actions = _actions(vec.action_space.shape)
    vec.reset(seed=0)
    it = iter(np.concatenate([actions] * 20))
    benchmark.pedantic(lambda: vec.step(next(it)), rounds=STEPS, iterations=1)
    vec.close()


def test_vector_scaling_report():
    """Interleaved rounds (the single env and each N, in a shuffled order per round). The
    speed-up is the single env's time over the batch's per env step *within each round*, then
    the median and quartiles over rounds: this machine's single-thread speed drifts by ±25 %
    over minutes, which a ratio of medians taken over different minutes would carry."""
    single = gym.make(TASK)
    vecs = {f"make_vec N={n}": gym.make_vec(TASK, num_envs=n, workers=1) for n in SIZES}
    vecs.update({f"make_vec N={n} workers=2": gym.make_vec(TASK, num_envs=n, workers=2, threads=1)
                 for n in (8, 16)})
    times: dict[str, list[float]] = {"single": [], "raw": [], **{name: [] for name in vecs}}
    for r in range(ROUNDS):
        actions = _actions(single.action_space.shape, r)
        order = ["single", *vecs]
        np.random.default_rng(1000 + r).shuffle(order)
        for name in order:
            if name == "single":
                one, raw = _run_single(single, actions)
                times["single"].append(one)
                times["raw"].append(raw)
            else:
                times[name].append(_run_vector(vecs[name], _same_work(actions, vecs[name].num_envs)))
    raw = np.array(times["raw"])
    one = np.array(times["single"])
    print(f"\n{TASK}, {ROUNDS} interleaved rounds of {STEPS} steps; raw physics "
          f"{np.median(raw) * 1e3:.3f} ms/step (median)")
    print("| env | steps/s (median) | × single env: median (quartiles) | per env step ÷ raw physics |")
    print("|---|---|---|---|")
    print(f"| single | {1 / np.median(one):.0f} | 1.00 | {np.median(one / raw):.2f} |")
    for name in vecs:
        t = np.array(times[name])
        q1, q2, q3 = np.percentile(one / t, [25, 50, 75])
        print(f"| {name} | {1 / np.median(t):.0f} | {q2:.2f} ({q1:.2f}–{q3:.2f}) | "
              f"{np.median(t / raw):.2f} |")
    single.close()
    for vec in vecs.values():
        vec.close()


def test_physics_routes_report():
    """The batch's physics alone, three ways, for N envs at their seeded starts: serial
    ``mj_step``, the vector env's thread pool, and `mujoco.rollout` (states copied in and out:
    its threads own scratch data, so each env's state travels; the env then needs ``mj_forward``
    for its derived quantities, which ``mj_step`` leaves one substep stale — so this route is not
    bit-identical to the single env, and is reported for its speed only)."""
    from mujoco import rollout

    from dexbench.tasks.vector import PhysicsPool

    n_envs = 8
    vec = gym.make_vec(TASK, num_envs=n_envs, workers=1).unwrapped
    vec.reset(seed=0)
    envs = vec.envs
    m0, n = envs[0].model, envs[0].n_substeps
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    pools = {t: PhysicsPool(t) for t in (1, 2)}
    roll = rollout.Rollout(nthread=2)
    scratch = [mujoco.MjData(m0) for _ in range(2)]
    times: dict[str, list[float]] = {"serial": [], "threads=2": [], "rollout nthread=2": []}
    for _ in range(ROUNDS):
        for name, pool in (("serial", pools[1]), ("threads=2", pools[2])):
            t0 = time.perf_counter()
            for _ in range(50):
                pool.step(envs)
            times[name].append((time.perf_counter() - t0) / (50 * n_envs))
        t0 = time.perf_counter()
        for _ in range(50):
            state = np.stack([_get_state(e, spec) for e in envs])
            ctrl = np.repeat(np.stack([e.data.ctrl for e in envs])[:, None], n, axis=1)
            out, _ = roll.rollout([e.model for e in envs], scratch, state, ctrl, nstep=n)
            for e, s in zip(envs, out[:, -1], strict=True):
                mujoco.mj_setState(e.model, e.data, s, spec)
                mujoco.mj_forward(e.model, e.data)
        times["rollout nthread=2"].append((time.perf_counter() - t0) / (50 * n_envs))
    base = statistics.median(times["serial"])
    print(f"\n{TASK}: physics of {n_envs} envs per env step, {ROUNDS} rounds, medians")
    for name, t in times.items():
        print(f"  {name}: {statistics.median(t) * 1e3:.3f} ms ({base / statistics.median(t):.2f}× serial)")
    roll.close()
    for pool in pools.values():
        pool.close()
    vec.close()


def _get_state(env, spec) -> np.ndarray:
    state = np.empty(mujoco.mj_stateSize(env.model, spec))
    mujoco.mj_getState(env.model, env.data, state, spec)
    return state
