"""Choose the oracle's settings on its tuning split only (subjects 01–03, docs/CERTIFY.md).

    python benchmarks/oracle_tuning/tune.py [--configs A B ...] [--per-object 1]

Runs `dexbench.certify.certify_task` (one planner seed, the nominal start, nothing saved) for
each configuration in `CONFIGS` on a seeded sample of the tuning split (``--per-object``
references per object), and appends one JSON line per (config, task) to
``benchmarks/oracle_tuning/runs.jsonl``: resumable, and committed as it grows. ``--report``
prints the table (success = the Relocate headline, SR10 with contact; SR3; E_o). The held-out
subjects 04–08 are never run here.
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

HERE = Path(__file__).parent
RUNS = HERE / "runs.jsonl"

#: name → OracleSettings overrides. "v1" is the settings chosen before the split (on all 77
#: references of dexycb-relocate-5, so on held-out subjects too); "grasp5" won on the tuning
#: sample and is `OracleSettings()` now.
CONFIGS: dict[str, dict] = {
    "v1": {"w_grasp": 0.0},
    "grasp5": {"w_grasp": 5.0},
    "arm2x": {"arm_slide_sigma": 0.02, "arm_hinge_sigma": 0.1},
}


def sample(per_object: int, seed: int = 17) -> list[str]:
    """``per_object`` tuning-split tasks per object, drawn with ``seed`` (stable order)."""
    from dexbench.certify import oracle_split_tasks

    by_object: dict[str, list[str]] = {}
    for t in oracle_split_tasks("tuning"):
        by_object.setdefault(t.split("/")[1].split("-")[1], []).append(t)
    rng = np.random.default_rng(seed)
    return [str(t) for obj in sorted(by_object)
            for t in sorted(rng.choice(by_object[obj], min(per_object, len(by_object[obj])),
                                       replace=False))]


def done() -> set[tuple[str, str]]:
    if not RUNS.is_file():
        return set()
    return {(r["config"], r["task_id"]) for r in map(json.loads, RUNS.read_text().splitlines())}


def run(configs: list[str], tasks: list[str]) -> None:
    from dexbench.certify import certify_task
    from dexbench.policies.oracle import OracleSettings

    finished = done()
    for task in tasks:  # task-major: every config gets the same tasks as the run goes
        for name in configs:
            if (name, task) in finished:
                continue
            settings = replace(OracleSettings(), **CONFIGS[name])
            cert = certify_task(task, attempts=1, settings=settings, save=False, index=False,
                                env_kwargs={"start": "nominal"}, budget_s=None)
            m = cert.get("metrics") or {}
            row = {"config": name, "task_id": task, "fingerprint": cert.get("fingerprint"),
                   "error": cert["error"], "wall_time_s": round(cert["wall_time_s"], 1),
                   **{k: m.get(k) for k in ("success", "SR10", "SR3", "SR3_contact", "E_o_cm",
                                            "E_h_cm")}}
            with RUNS.open("a") as fh:
                fh.write(json.dumps(row) + "\n")
            print(json.dumps(row), flush=True)


def report(configs: list[str]) -> None:
    """The table over the tasks every one of ``configs`` has run."""
    rows = [json.loads(x) for x in RUNS.read_text().splitlines()] if RUNS.is_file() else []
    rows = [r for r in rows if r["config"] in configs]
    common = set.intersection(*[{r["task_id"] for r in rows if r["config"] == c}
                                for c in configs] or [set()])
    print(f"{len(common)} tasks run under every config (nominal start, one planner seed)\n")
    print("| config | success (SR10, contact) | SR3 (contact) | E_o (cm) | s / task |")
    print("|---|---|---|---|---|")
    for c in configs:
        rs = [r for r in rows if r["config"] == c and r["task_id"] in common]
        if rs:
            print(f"| {c} | {_mean(rs, 'success'):.2f} | {_mean(rs, 'SR3_contact'):.2f} | "
                  f"{np.median([r['E_o_cm'] for r in rs if r['E_o_cm'] is not None]):.2f} | "
                  f"{_mean(rs, 'wall_time_s'):.0f} |")


def _mean(rows: list[dict], key: str) -> float:
    return float(np.mean([r[key] or 0.0 for r in rows]))


if __name__ == "__main__":
    ap = argparse.ArgumentParser()
    ap.add_argument("--configs", nargs="+", default=list(CONFIGS), choices=list(CONFIGS))
    ap.add_argument("--per-object", type=int, default=1)
    ap.add_argument("--report", action="store_true")
    a = ap.parse_args()
    if a.report:
        report(a.configs)
        sys.exit(0)
    run(a.configs, sample(a.per_object))
    report(a.configs)
