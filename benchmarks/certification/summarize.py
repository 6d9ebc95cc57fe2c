"""Per-object tables of a certification log (issue "Every suite task provably solvable", item 5).

    python benchmarks/certification/summarize.py [benchmarks/certification/dexycb-held_out]

Per object and overall: tasks done, SR10 with contact (the Relocate headline: the certificate's
``certified``), SR3 with contact and SR10 / SR3 without it, of the best attempt per task (best of
the oracle's planner seeds, replay and follow), which witness passed, and the wall time. Below it,
the failures: how each uncertified task ended (its best attempt's end and errors).
"""

from __future__ import annotations

import sys
from collections import Counter, defaultdict
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))
from dexbench.certify import LOG_NAME, read_log  # noqa: E402


def _object(task_id: str) -> str:
    return task_id.split("/", 1)[1].split("-")[1]


def table(certs: list[dict]) -> list[str]:
    by_obj: dict[str, list[dict]] = defaultdict(list)
    for c in certs:
        by_obj[_object(c["task_id"])].append(c)
    lines = ["| object | tasks | SR10 (contact) | SR3 (contact) | SR10 | SR3 | witness: replay / "
             "follow / oracle | median s / task | over budget |",
             "|---|---|---|---|---|---|---|---|---|"]
    for name, rows in [*sorted(by_obj.items()), ("**all**", certs)]:
        m = [c.get("metrics") or {} for c in rows]
        lines.append(
            f"| {name} | {len(rows)} | {np.mean([bool(c['certified']) for c in rows]):.2f} | "
            f"{_mean(m, 'SR3_contact'):.2f} | {_mean(m, 'SR10'):.2f} | {_mean(m, 'SR3'):.2f} | "
            f"{' / '.join(str(_witnessed_by(rows, w)) for w in WITNESSES)} | "
            f"{np.median([c['wall_time_s'] for c in rows]):.0f} | "
            f"{sum(bool(c.get('over_budget')) for c in rows)} |")
    return lines


#: The witnesses `dexbench certify` tries, in its order.
WITNESSES = ("replay", "follow", "oracle")


def _witnessed_by(rows: list[dict], witness: str) -> int:
    return sum(bool(c["certified"]) and c.get("witness") == witness for c in rows)


def _mean(metrics: list[dict], key: str) -> float:
    return float(np.mean([x.get(key) or 0.0 for x in metrics]))


def failures(certs: list[dict]) -> list[str]:
    bad = [c for c in certs if not c["certified"]]
    ends = Counter((c.get("error") and "error") or (c.get("attempts") or [{}])[-1].get(
        "terminated_reason", "?") for c in bad)
    lines = [f"{len(bad)} not certified; last attempt's end: "
             + ", ".join(f"{k} {v}" for k, v in ends.most_common())]
    for c in bad:
        m = c.get("metrics") or {}
        lines.append(f"- `{c['task_id']}`: E_o {m.get('E_o_cm', float('nan')):.1f} cm, "
                     f"SR10 {m.get('SR10')}, max lift {m.get('max_lift_cm', float('nan')):.1f} cm"
                     + (f", error {c['error']}" if c.get("error") else ""))
    return lines


if __name__ == "__main__":
    folder = Path(sys.argv[1] if len(sys.argv) > 1 else Path(__file__).parent / "dexycb-held_out")
    certs = list(read_log(folder / LOG_NAME).values())
    print("\n".join(table(certs) + [""] + failures(certs)))
