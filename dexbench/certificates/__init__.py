"""The published certificates (``dexbench/certificates/*.json``, written by ``dexbench certify
--publish``): a lookup that needs neither the oracle nor an env, for suites and task cards."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

CERTIFICATE_DIR = Path(__file__).parent
#: Wall-time budget (s) of one (task, start seed) on 2 cores, restarts included (issue "Every
#: suite task provably solvable": 3 min). `dexbench certify` starts no attempt after it; a start
#: seed counts as witnessed only when its witness passed within it (`witnessed`).
BUDGET_S = 180.0


def certificate_for(task_id: str, directory: Path | None = None) -> dict[str, Any] | None:
    """The committed certificate of ``task_id`` (None when no published file in ``directory``,
    default `CERTIFICATE_DIR`, lists it)."""
    for path in sorted((directory or CERTIFICATE_DIR).glob("*.json")):
        try:
            doc = json.loads(path.read_text())
        except (OSError, ValueError):
            continue
        entry = doc.get("tasks", {}).get(task_id)
        if entry is not None:
            return {**entry, "published_in": path.name, "stale": doc.get("stale")}
    return None


def witnessed(entry: dict[str, Any] | None, budget_s: float = BUDGET_S) -> tuple[int, int] | None:
    """(k, n) of a published certificate's start seeds: n run (or skipped), k passed by a
    witness within ``budget_s`` of wall time (a pass that ended after it does not count). None
    when the entry has no start-seed record or is stale."""
    if not entry or entry.get("stale") or "/" not in str(entry.get("witnessed", "")):
        return None
    n = int(str(entry["witnessed"]).split("/")[1])
    rows = entry.get("start_seeds")
    if rows is None:  # published before the per-seed rows: the recorded k
        return int(str(entry["witnessed"]).split("/")[0]), n
    k = sum(bool(r["passed"]) and float(r.get("wall_time_s") or 0.0) <= budget_s for r in rows)
    return k, n
