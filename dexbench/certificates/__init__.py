"""The published certificates (``dexbench/certificates/*.json``, written by ``dexbench certify
--publish``): a lookup that needs neither the oracle nor an env, for suites and task cards."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

CERTIFICATE_DIR = Path(__file__).parent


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


def witnessed(entry: dict[str, Any] | None) -> tuple[int, int] | None:
    """(k, n) of a published certificate's start-seed witnesses (``"witnessed": "k/n"``); None
    when it has none or is stale."""
    if not entry or entry.get("stale") or "/" not in str(entry.get("witnessed", "")):
        return None
    k, n = (int(v) for v in str(entry["witnessed"]).split("/"))
    return k, n
