"""Validate a physics profile against the shipped one: the same policy, tasks and seeds.

For each (task, seed) both profiles run the policy; the table compares success rates per family,
the family's error metrics (E_o / E_t / ADD-AUC ... where the family has them) and the peak
hand-object contact count per episode. Results are cached per (profile, policy) in ``--out`` so an
interrupted run resumes.

Run: ``python benchmarks/validate_physics_profile.py --profile fast --policy replay --suite default``
(``--workers 2`` on a free machine). Writes ``OUT/<profile>-<policy>.json`` and prints markdown.
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
from collections import defaultdict
from pathlib import Path

from dexbench.evaluation import evaluate, to_jsonable
from dexbench.suites import load_suite

ERRORS = ("E_o_cm", "E_h_cm", "E_t_cm", "E_r_deg", "ADD_AUC", "lift_cm", "target_distance_cm",
          "wrench_residual")


def run(profile: str, policy: str, tasks: list[str], episodes: int, seed: int, workers: int,
        out: Path) -> list[dict]:
    path = out / f"{profile}-{policy}.json"
    if path.is_file():
        cached = json.loads(path.read_text())
        if cached["tasks"] == tasks and cached["episodes"] == episodes and cached["seed"] == seed:
            return cached["records"]
    res = evaluate(tasks, policy, episodes, seed, env_kwargs={"physics": profile}, workers=workers)
    records = to_jsonable(res["episodes"])
    path.write_text(json.dumps({"tasks": tasks, "episodes": episodes, "seed": seed,
                                "records": records}))
    return records


def family(task_id: str) -> str:
    return task_id.split("/", 1)[1].split("-", 1)[0]


def table(base: list[dict], other: list[dict], name: str) -> str:
    by = defaultdict(lambda: {"n": 0, "s0": 0.0, "s1": 0.0, "flips": 0, "err": defaultdict(list)})
    other_by_key = {(r["task_id"], r["seed"]): r for r in other}
    for r0 in base:
        r1 = other_by_key[(r0["task_id"], r0["seed"])]
        row = by[family(r0["task_id"])]
        s0 = float((r0.get("metrics") or {}).get("success") or 0)
        s1 = float((r1.get("metrics") or {}).get("success") or 0)
        row["n"] += 1
        row["s0"] += s0
        row["s1"] += s1
        row["flips"] += s0 != s1
        for key in ERRORS:
            a, b = (r0.get("metrics") or {}).get(key), (r1.get("metrics") or {}).get(key)
            if isinstance(a, (int, float)) and isinstance(b, (int, float)):
                row["err"][key].append((a, b))
    lines = [f"| family | episodes | success shipped | success {name} | Δ | flips | errors "
             f"(median shipped → {name}) |", "|---|---|---|---|---|---|---|"]
    for fam, row in sorted(by.items()):
        n = row["n"]
        errs = "; ".join(f"{k} {statistics.median(a for a, _ in v):.2f} → "
                         f"{statistics.median(b for _, b in v):.2f}"
                         for k, v in row["err"].items())
        lines.append(f"| {fam} | {n} | {row['s0'] / n:.2f} | {row['s1'] / n:.2f} | "
                     f"{(row['s1'] - row['s0']) / n:+.2f} | {row['flips']} | {errs} |")
    return "\n".join(lines)


def contact_forces(task_id: str, profile: str) -> dict[str, float]:
    """Replay from the nominal start: hand-object contact statistics over the manipulation phase
    (mean and 95th-percentile total normal force on the first object, N; mean contact count)."""
    import gymnasium as gym
    import numpy as np

    from dexbench.contacts import hand_object_contacts

    env = gym.make(task_id, physics=profile, start="nominal").unwrapped
    env.reset(seed=0)
    idx, force, count = env.index, [], []
    for k in range(1, env.horizon + 1):
        *_, term, trunc, _ = env.step(env.reference_actions[k])
        if k > env.reference.pregrasp_step:
            c = hand_object_contacts(env.model, env.data, idx.geom_link, idx.geom_object)
            force.append(float(c.normal_force[c.obj == 0].sum()))
            count.append(int((c.obj == 0).sum()))
        if term or trunc:
            break
    env.close()
    if not force:  # no manipulation frame reached
        return {"mean_N": math.nan, "p95_N": math.nan, "contacts": math.nan, "steps": 0}
    return {"mean_N": float(np.mean(force)), "p95_N": float(np.percentile(force, 95)),
            "contacts": float(np.mean(count)), "steps": len(force)}


def contact_table(tasks: list[str], profile: str) -> str:
    seen, lines = set(), [f"| task | mean force N (shipped → {profile}) | p95 N | contacts |",
                          "|---|---|---|---|"]
    for tid in tasks:
        if family(tid) in seen:
            continue
        seen.add(family(tid))
        a, b = contact_forces(tid, "shipped"), contact_forces(tid, profile)
        lines.append(f"| {tid} | {a['mean_N']:.2f} → {b['mean_N']:.2f} | {a['p95_N']:.2f} → "
                     f"{b['p95_N']:.2f} | {a['contacts']:.1f} → {b['contacts']:.1f} |")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--profile", default="fast")
    ap.add_argument("--policy", default="replay")
    ap.add_argument("--suite", default="default")
    ap.add_argument("--episodes", type=int, default=None, help="seeds per task (default: the suite's)")
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--out", type=Path, default=Path("benchmarks/results/physics"))
    args = ap.parse_args()
    suite = load_suite(args.suite)
    episodes = args.episodes or suite.episodes
    args.out.mkdir(parents=True, exist_ok=True)
    tasks = list(suite.tasks)
    base = run("shipped", args.policy, tasks, episodes, suite.seed, args.workers, args.out)
    other = run(args.profile, args.policy, tasks, episodes, suite.seed, args.workers, args.out)
    print(f"{args.policy} on {args.suite} ({len(tasks)} tasks × {episodes} seeds)\n")
    print(table(base, other, args.profile))
    print("\nReplay from the nominal start, manipulation phase, one task per family:\n")
    print(contact_table(tasks, args.profile))


if __name__ == "__main__":
    main()
