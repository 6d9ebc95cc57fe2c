"""Results as strict JSON: `to_jsonable` (NaN/inf → null, numpy → Python), `write_json` and
`read_json` (null metrics read back as NaN). The store (`dexbench.evaluation.store`) writes its
JSON columns with `to_jsonable` too."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np


def to_jsonable(obj: Any) -> Any:
    """``obj`` with NaN/inf → None and numpy values → Python ones, ready for strict JSON."""
    if isinstance(obj, dict):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [to_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return to_jsonable(obj.tolist())
    if isinstance(obj, (np.bool_, bool)):
        return bool(obj)
    if isinstance(obj, (np.integer, int)):
        return int(obj)
    if isinstance(obj, (np.floating, float)):
        value = float(obj)
        return value if math.isfinite(value) else None
    return obj


def write_json(result: dict[str, Any], path: str | Path) -> Path:
    """Write ``result`` as indented JSON (NaN as null); creates parent folders."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w") as fh:
        json.dump(to_jsonable(result), fh, indent=2, allow_nan=False)
        fh.write("\n")
    return path


def read_json(path: str | Path) -> dict[str, Any]:
    """A result written by `write_json`, with the episodes' null metrics read back as NaN."""
    data = json.loads(Path(path).read_text())
    for ep in data.get("episodes", []):
        ep["metrics"] = {k: (math.nan if v is None else v) for k, v in ep.get("metrics", {}).items()}
        if ep.get("return") is None:
            ep["return"] = math.nan
    return data
