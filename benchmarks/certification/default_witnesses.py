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
from pathlib import Path

from dexbench.certify import BUDGET_S, CERTIFICATE_DIR, certify, publish, read_log
from dexbench.evaluation import ConsoleProgress
from dexbench.suites import default_candidates, write_manifests
from dexbench.task_id import parse_task_id

LOG_DIR = Path(__file__).parent / "default"
#: The order the families are run in: the likeliest to gain a witness first.
ORDER = ("Relocate", "Track", "Grasp", "PlaceInside", "Bimanual", "Pour", "Conveyor")


def family_table(certs: list[dict]) -> list[str]:
    """Per family: tasks, witnessed (2 of 3 start seeds, each within the budget), start seeds
    passed by each witness, median wall time per task."""
    from collections import defaultdict

    import numpy as np

    rows = defaultdict(list)
    for c in certs:
        rows[parse_task_id(c["task_id"]).family].append(c)
    lines = ["| family | tasks | witnessed (2 of 3) | start seeds passed: replay / follow / oracle "
             "| start seeds run | median s / task |", "|---|---|---|---|---|---|"]
    for fam in [f for f in ORDER if f in rows] + ["**all**"]:
        cs = certs if fam == "**all**" else rows[fam]
        seeds = [r for c in cs for r in c["start_seeds"]]
        by = [sum(r["certified"] and r["witness"] == w for r in seeds)
              for w in ("replay", "follow", "oracle")]
        ok = sum(sum(r["certified"] and r["wall_time_s"] <= BUDGET_S for r in c["start_seeds"]) >= 2
                 for c in cs)
        lines.append(f"| {fam} | {len(cs)} | {ok} | "
                     f"{' / '.join(map(str, by))} | {len(seeds)} | "
                     f"{np.median([c['wall_time_s'] for c in cs]):.0f} |")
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
    print("\n".join(family_table([done[t] for t in candidates if t in done])))
    print(publish("default", [done[t] for t in candidates if t in done],
                  CERTIFICATE_DIR / "default.json"))
    for path in write_manifests(names=("default",)):
        print(path)


if __name__ == "__main__":
    main()
