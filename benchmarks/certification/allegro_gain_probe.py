"""Probe for the Allegro finger-gain decision (issue "Every suite task provably solvable", Allegro
on ``dexycb-relocate-5``): open-loop replay from the nominal start with Menagerie's finger servos
scaled at run time, on the oracle's tuning subjects only (01–03).

    python benchmarks/certification/allegro_gain_probe.py [--gains 1 2 3 4 5 6]

For each gain factor k the 16 finger position servos get kp × k (``gainprm[0]`` and
``biasprm[1]``) and their joints damping × √k (the same damping ratio); the mount servos and
everything else are the task's. This is not a task change: it measures what a new Allegro hand
version would give, before one is chosen. One episode per (reference, k): replay is
deterministic from the nominal start. Results append to ``allegro_gain_probe.jsonl`` beside this
file (resumable); ``--report`` prints the table.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

LOG = Path(__file__).with_name("allegro_gain_probe.jsonl")
TUNING_SUBJECTS = ("s01", "s02", "s03")
FINGERS = 16  # Allegro's finger actuators come first, then the 6 mount servos


def tuning_tasks() -> list[str]:
    from dexbench.suites import load_suite

    suite = load_suite("dexycb-relocate-5")
    return [t.replace("-v2", "-allegro-v2") for t in suite.tasks
            if t.split("-")[2].split("_")[0] in TUNING_SUBJECTS]


def scale_fingers(env, k: float) -> None:
    """Finger servos kp × k, their joints' damping × √k (in place, before the first reset)."""
    m = env.model
    assert m.nu == FINGERS + 6, f"{env.task_id}: expected Allegro's 16 + 6 actuators"
    m.actuator_gainprm[:FINGERS, 0] *= k
    m.actuator_biasprm[:FINGERS, 1] *= k
    dofs = m.jnt_dofadr[m.actuator_trnid[:FINGERS, 0]]
    m.dof_damping[dofs] *= math.sqrt(k)


def replay(task_id: str, k: float) -> dict:
    import gymnasium as gym

    env = gym.make(task_id, start="nominal").unwrapped
    scale_fingers(env, k)
    env.reset()
    reason, lift = "horizon", 0.0
    for t in range(1, env.horizon + 1):
        *_, term, trunc, info = env.step(env.reference_actions[t])
        lift = max(lift, env.state.object_lift)
        if term or trunc:
            reason = info.get("terminated_reason", reason)
            break
    metrics = env.episode_metrics()
    success = metrics.get(env.family.success_key)
    env.close()
    return {"task_id": task_id, "k": k, "reason": reason, "max_lift_cm": 100 * lift,
            "success": success, **{key: metrics.get(key) for key in ("SR10", "SR3", "E_o_cm",
                                                                     "E_h_cm")}}


def oracle(task_id: str, k: float, seed: int = 0) -> dict:
    """One oracle episode (its default settings, planner ``seed``) from the nominal start, the
    fingers scaled by ``k`` (the planner's rollouts use the env's scaled model)."""
    import time

    import gymnasium as gym

    from dexbench.evaluation.episode import run_episode
    from dexbench.policies.oracle import OraclePolicy, OracleSettings

    env = gym.make(task_id, start="nominal").unwrapped
    scale_fingers(env, k)
    t0 = time.perf_counter()
    record = run_episode(env, OraclePolicy(OracleSettings(), seed=seed), 0)
    env.close()
    m = record.get("metrics") or {}
    return {"task_id": task_id, "k": k, "witness": "oracle", "seed": seed,
            "reason": record.get("terminated_reason"), "error": record.get("error"),
            "max_lift_cm": m.get("max_lift_cm"), "success": m.get("success"),
            "wall_time_s": time.perf_counter() - t0,
            **{key: m.get(key) for key in ("SR10", "SR3", "E_o_cm", "E_h_cm")}}


def oracle_sample(n: int) -> list[str]:
    """``n`` tuning references, a seeded draw spread over the objects."""
    tasks = tuning_tasks()
    rng = np.random.default_rng(17)
    by_object: dict[str, list[str]] = {}
    for t in rng.permutation(tasks).tolist():
        by_object.setdefault(t.split("-")[1], []).append(t)
    order = [t for group in zip(*by_object.values(), strict=False) for t in group]
    return order[:n]


def report(rows: list[dict]) -> str:
    lines = ["| witness | finger kp × | references | success | SR10 | max lift ≥ 5 cm | "
             "median max lift (cm) | median E_o (cm) | physics errors |",
             "|---|---|---|---|---|---|---|---|---|"]
    for witness, k in sorted({(r.get("witness", "replay"), r["k"]) for r in rows}):
        sel = [r for r in rows if r["k"] == k and r.get("witness", "replay") == witness]
        lifts = [r["max_lift_cm"] for r in sel]
        lines.append(
            f"| {witness} | {k:g} | {len(sel)} | {np.mean([r['success'] or 0 for r in sel]):.2f} | "
            f"{np.mean([r['SR10'] or 0 for r in sel]):.2f} | {np.mean([x >= 5 for x in lifts]):.2f} | "
            f"{np.median(lifts):.1f} | {np.median([r['E_o_cm'] or np.nan for r in sel]):.1f} | "
            f"{sum(r['reason'] == 'physics_error' for r in sel)} |")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--gains", type=float, nargs="+", default=[1, 2, 3, 4, 5, 6])
    ap.add_argument("--oracle", type=int, metavar="N", default=0,
                    help="run the oracle (planner seed 0) on N tuning references instead of replay")
    ap.add_argument("--report", action="store_true")
    args = ap.parse_args()
    rows = [json.loads(line) for line in LOG.read_text().splitlines()] if LOG.exists() else []
    if not args.report:
        witness = "oracle" if args.oracle else "replay"
        done = {(r["task_id"], r["k"], r.get("witness", "replay")) for r in rows}
        tasks = oracle_sample(args.oracle) if args.oracle else tuning_tasks()
        with LOG.open("a") as log:
            for task_id in tasks:
                for k in args.gains:
                    if (task_id, k, witness) in done:
                        continue
                    row = oracle(task_id, k) if args.oracle else replay(task_id, k)
                    log.write(json.dumps(row) + "\n")
                    log.flush()
                    rows.append(row)
                    print(f"{task_id} k={k:g} {witness}: {row['reason']}, lift "
                          f"{row['max_lift_cm']} cm, E_o {row['E_o_cm']} cm, success "
                          f"{row['success']}", flush=True)
    print(report(rows))


if __name__ == "__main__":
    main()
