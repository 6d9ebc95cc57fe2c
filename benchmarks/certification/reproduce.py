"""Re-run a seeded tenth of the held-out certificates in a new cache and compare them.

    DEXBENCH_DATA=... python benchmarks/certification/reproduce.py [--fraction 0.1]

Issue "Every suite task provably solvable": a tenth of the held-out references, picked by a seeded
draw, re-run on a second day with a new cache must reproduce their certificates on the same
machine. The draw (seed 18) is over the whole held-out split, so it does not depend on how far the
run got; drawn tasks not yet in the log are reported as such. Each drawn, logged task is certified
again with the logged settings, start options and attempts in a fresh temporary
``DEXBENCH_CACHE`` (meshes, references and retargets rebuilt from the data). Compared: the
fingerprint, certified, witness, planner seed and every metric, exactly. Writes
``benchmarks/certification/reproduce-<UTC date>.json`` and exits 1 on any difference.
"""

from __future__ import annotations

import argparse
import datetime
import json
import math
import os
import sys
import tempfile
from pathlib import Path

import numpy as np

HERE = Path(__file__).parent
LOG = HERE / "dexycb-held_out" / "certificates.jsonl"
FIELDS = ("fingerprint", "certified", "witness", "seed")


def drawn(fraction: float, seed: int = 18) -> list[str]:
    from dexbench.certify import oracle_split_tasks

    tasks = oracle_split_tasks("held_out")
    n = max(1, math.ceil(fraction * len(tasks)))
    return sorted(np.random.default_rng(seed).choice(tasks, n, replace=False).tolist())


def compare(old: dict, new: dict) -> list[str]:
    """The fields and metrics that differ (empty: reproduced)."""
    out = [f"{k}: {old.get(k)!r} -> {new.get(k)!r}" for k in FIELDS if old.get(k) != new.get(k)]
    a, b = old.get("metrics") or {}, new.get("metrics") or {}
    out += [f"metrics.{k}: {a.get(k)!r} -> {b.get(k)!r}" for k in sorted(set(a) | set(b))
            if a.get(k) != b.get(k)]
    return out


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--fraction", type=float, default=0.1)
    args = ap.parse_args()
    os.environ["DEXBENCH_CACHE"] = tempfile.mkdtemp(prefix="dexbench-reproduce-")
    os.environ["DEXBENCH_CERTIFIED"] = os.path.join(os.environ["DEXBENCH_CACHE"], "certified")
    from dexbench.certify import certify_task, read_log
    from dexbench.policies.oracle import OracleSettings

    log = read_log(LOG)
    rows, failed = [], 0
    for task in drawn(args.fraction):
        old = log.get(task)
        if old is None:
            rows.append({"task_id": task, "status": "not in the log yet"})
            continue
        new = certify_task(task, attempts=sum(a["witness"] == "oracle" for a in old["attempts"]),
                           settings=OracleSettings(**old["settings"]), save=False, index=False,
                           env_kwargs=old.get("env_kwargs"), budget_s=None)
        diff = compare(old, new)
        failed += bool(diff)
        rows.append({"task_id": task, "status": "differs" if diff else "reproduced", "diff": diff})
        print(json.dumps(rows[-1]), flush=True)
    out = HERE / f"reproduce-{datetime.datetime.now(datetime.UTC):%Y-%m-%d}.json"
    out.write_text(json.dumps({"cache": os.environ["DEXBENCH_CACHE"], "tasks": rows}, indent=1) + "\n")
    print(f"{sum(r['status'] == 'reproduced' for r in rows)} reproduced, {failed} differ, "
          f"{sum(r['status'] == 'not in the log yet' for r in rows)} not run yet; wrote {out}")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
