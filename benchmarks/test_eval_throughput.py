"""Evaluation throughput: episodes per minute of ``dexbench.evaluation.evaluate`` by workers and
batch size, beside the raw physics those episodes need.

Grid: ``workers`` ∈ {1, 2} (processes) × ``batch`` ∈ {1, 4} (episodes of a task in lockstep in
one process, `run_episodes`; a worker runs one episode at a time, so batches need ``workers=1``).
Workload: the ``replay`` policy on the 7 ``default`` mustard tasks (one per family) × 8 seeds =
56 episodes, warm cache. Each figure comes with the raw
``mj_step`` time of the same episodes (one thread) as its ratio: evaluation wall time ÷ raw
physics (below 1 means the run uses more than one core).

Run: ``python -m pytest benchmarks/test_eval_throughput.py -s`` (prints the table; asserts
nothing about speed).
"""

from __future__ import annotations

import time

import mujoco

TASKS = ["DexBench/Relocate-mustard-v2", "DexBench/Track-mustard-v2", "DexBench/Grasp-mustard-v2",
         "DexBench/Pour-mustard-v2", "DexBench/PlaceInside-mustard-v2",
         "DexBench/Bimanual-mustard-carry-adroit-v2", "DexBench/Conveyor-mustard-v2"]
SEEDS = 8
GRID = ((1, 1), (1, 4), (2, 1))


def _raw_physics_s() -> float:
    """Seconds of ``n_substeps`` × ``mj_step`` for the replay episodes' own steps, one thread."""
    from dexbench.evaluation.episode import task_info
    from dexbench.policies.baselines import ReplayPolicy
    from dexbench.tasks.factory import make_env

    total = 0.0
    for task in TASKS:
        env = make_env(task)
        for seed in range(SEEDS):
            obs, _ = env.reset(seed=seed)
            policy = ReplayPolicy()
            policy.reset(task_info(env, seed))
            done = False
            while not done:
                env.begin_step(policy.act(obs))
                t0 = time.perf_counter()
                mujoco.mj_step(env.model, env.data, nstep=env.n_substeps)
                total += time.perf_counter() - t0
                obs, _, term, trunc, _ = env.end_step()
                done = term or trunc
        env.close()
    return total


def test_evaluation_throughput_report():
    from dexbench.evaluation import evaluate

    evaluate(TASKS, "replay", 1, 0)  # warm the cache and the imports
    raw = _raw_physics_s()
    n = len(TASKS) * SEEDS
    print(f"\n{n} replay episodes ({len(TASKS)} tasks × {SEEDS} seeds); raw physics {raw:.1f} s")
    print("| workers | batch | wall (s) | episodes/min | wall ÷ raw physics |")
    print("|---|---|---|---|---|")
    for workers, batch in GRID:
        t0 = time.perf_counter()
        res = evaluate(TASKS, "replay", SEEDS, 0, workers=workers, batch=batch)
        wall = time.perf_counter() - t0
        assert len(res["episodes"]) == n and not any(e["error"] for e in res["episodes"])
        print(f"| {workers} | {batch} | {wall:.1f} | {60 * n / wall:.0f} | {wall / raw:.2f} |")
