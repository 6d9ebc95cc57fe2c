"""Witness every `default` candidate on start seeds 0, 1, 2, publish, and redefine the suite.

    python benchmarks/certification/default_witnesses.py            # run or resume, then publish
    python benchmarks/certification/default_witnesses.py --publish  # publish what is done

1. `dexbench.certify.certify` on `dexbench.suites.default_candidates()` (built-in references, no
   data needed), three start seeds each, the witnesses in order replay, follow, oracle (seeds
   0, 1, 2 while 180 s of the start seed last; docs/CERTIFY.md). Resumable: the log is
   ``benchmarks/certification/default/certificates.jsonl`` (committed as it grows).
   ``--attempts`` and ``--families`` let a later pass give a family fewer oracle seeds.
2. Publishes the derived numbers to ``dexbench/certificates/default.json``.
3. Rewrites the ``default`` manifest: the witnessed tasks stay, the others go to its ``removed``
   with their reason (`dexbench.suites.witnessed_only`); a changed task list bumps the version.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from dexbench.certificates import witnessed
from dexbench.certify import CERTIFICATE_DIR, certify, publish, read_log
from dexbench.evaluation import ConsoleProgress
from dexbench.suites import default_candidates, write_manifests
from dexbench.task_id import parse_task_id

LOG_DIR = Path(__file__).parent / "default"
#: The order the families are run in: the likeliest to gain a witness first.
ORDER = ("Relocate", "Track", "Grasp", "PlaceInside", "Bimanual", "Pour", "Conveyor")


def family_table(published: dict[str, dict]) -> list[str]:
    """Per family of the published entries (task id -> entry): tasks, witnessed (2 of 3 start
    seeds within the budget: `dexbench.certificates.witnessed`, the suite's own rule), start seeds
    passed by each witness, median wall time per task."""
    from collections import defaultdict

    import numpy as np

    rows = defaultdict(list)
    for tid, entry in published.items():
        rows[parse_task_id(tid).family].append(entry)
    lines = ["| family | tasks | witnessed (2 of 3) | start seeds passed: replay / follow / oracle "
             "| start seeds run | median s / task |", "|---|---|---|---|---|---|"]
    for fam in [f for f in ORDER if f in rows] + ["**all**"]:
        es = list(published.values()) if fam == "**all**" else rows[fam]
        seeds = [r for e in es for r in e["start_seeds"]]
        by = [sum(r["passed"] and r["witness"] == w for r in seeds)
              for w in ("replay", "follow", "oracle")]
        ok = sum(3 * k >= 2 * n for k, n in (witnessed(e) or (0, 0) for e in es) if n)
        lines.append(f"| {fam} | {len(es)} | {ok} | {' / '.join(map(str, by))} | {len(seeds)} | "
                     f"{np.median([e['wall_time_s'] for e in es]):.0f} |")
    return lines


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--publish", action="store_true", help="only publish and rewrite the suite")
    ap.add_argument("--attempts", type=int, default=3, help="oracle seeds per start seed")
    ap.add_argument("--families", nargs="*", default=ORDER, help="only these families")
    ap.add_argument("--tasks", nargs="*", help="only these candidates, in this order")
    ap.add_argument("--retry-failed", action="store_true",
                    help="run the not-witnessed tasks again (e.g. with more --attempts)")
    args = ap.parse_args()
    candidates = default_candidates()
    if not args.publish:
        todo = sorted((t for t in candidates if parse_task_id(t).family in args.families),
                      key=lambda t: ORDER.index(parse_task_id(t).family))
        if args.tasks:
            unknown = sorted(set(args.tasks) - set(candidates))
            if unknown:
                raise SystemExit(f"not default candidates: {', '.join(unknown)}")
            todo = [t for t in args.tasks if t in todo]
        certify(todo, LOG_DIR, attempts=args.attempts, progress=ConsoleProgress(),
                start_seeds=(0, 1, 2), retry_failed=args.retry_failed)
    done = read_log(LOG_DIR / "certificates.jsonl")
    print(f"{len(done)} of {len(candidates)} candidates have a certificate")
    path = publish("default", [done[t] for t in candidates if t in done],
                   CERTIFICATE_DIR / "default.json")
    print(path)
    print("\n".join(family_table(json.loads(path.read_text())["tasks"])))
    for path in write_manifests(names=("default",)):
        print(path)


if __name__ == "__main__":
    main()
