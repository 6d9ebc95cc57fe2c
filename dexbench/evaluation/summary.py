"""Summaries of episode records: per-task and overall means with 95% bootstrap intervals.

For every metric of `SUMMARY_KEYS` a block holds the mean over its episodes (NaN and missing
values ignored) and ``ci95[metric] = [low, high]``: a percentile bootstrap of that mean —
`N_RESAMPLES` (2000) resamples of the block's finite values with replacement, the 2.5th and 97.5th
percentiles of the resampled means. The generator is seeded with `BOOTSTRAP_SEED` afresh for every
(block, metric), so an interval depends only on the values (and their order), never on what else
was summarised. A block with no finite value has ``[NaN, NaN]``; one value, or all-equal values,
give a zero-width interval at that value. The ``overall`` block pools every episode of the run
(tasks are resampled along with their episodes: not stratified by task).

A *failed* episode (`is_failed`) is one that did not run to an ordinary end: it has an ``error``
(a build error, a policy error or timeout, an action error, a worker crash or hang) or ended in a
physics error (``terminated_reason == "physics_error"``: the env sets no ``error`` for it). An
unsuccessful episode (success 0, no error) is not a failed one. Blocks count them as
``n_failed``; ``summary["failed_episodes"]`` is the run's total.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

SUCCESS_KEYS = ("SR10", "SR3", "SR10_contact", "SR3_contact")
#: ``success`` is each family's own success metric (``Family.success_key``), so a mixed suite
#: has one comparable column; the others are the Relocate/Track numbers where they apply.
SUMMARY_KEYS = ("success", *SUCCESS_KEYS, "E_o_cm", "E_h_cm", "SR_o", "SR_h", "max_lift_cm")
N_RESAMPLES = 2000
BOOTSTRAP_SEED = 0
_BATCH_ELEMENTS = 1 << 20  # resample indices drawn at a time (bounds memory for large blocks)
#: Terminal reasons that fail an episode although the record has no ``error``.
FAILED_REASONS = ("physics_error",)


def is_failed(record: dict[str, Any]) -> bool:
    """Whether an episode record is a failed episode (module docstring), not just unsuccessful."""
    return record.get("error") is not None or record.get("terminated_reason") in FAILED_REASONS


def finite_values(values: Sequence[Any]) -> np.ndarray:
    """``values`` as float64 with None, NaN and inf dropped."""
    arr = np.asarray([math.nan if v is None else v for v in values], dtype=np.float64)
    return arr[np.isfinite(arr)]


def mean(values: Sequence[Any]) -> float:
    """Mean of the finite values (NaN when there are none)."""
    arr = finite_values(values)
    return float(arr.mean()) if arr.size else float("nan")


def bootstrap_ci(values: Sequence[Any], n_resamples: int = N_RESAMPLES, level: float = 0.95,
                 seed: int = BOOTSTRAP_SEED) -> tuple[float, float]:
    """Percentile-bootstrap interval of the mean of the finite ``values`` (see module docstring)."""
    arr = finite_values(values)
    if arr.size == 0:
        return float("nan"), float("nan")
    if arr.size == 1 or float(arr.min()) == float(arr.max()):
        return float(arr[0]), float(arr[0])
    rng = np.random.default_rng(seed)
    n = arr.size
    per_batch = max(1, _BATCH_ELEMENTS // n)
    means = np.empty(n_resamples, dtype=np.float64)
    for start in range(0, n_resamples, per_batch):
        stop = min(start + per_batch, n_resamples)
        idx = rng.integers(0, n, size=(stop - start, n))
        means[start:stop] = arr[idx].mean(axis=1)
    alpha = (1.0 - level) / 2.0
    low, high = np.quantile(means, [alpha, 1.0 - alpha])
    # Rounding in the resampled means may put an edge a hair outside the observed range.
    return float(max(low, arr.min())), float(min(high, arr.max()))


def summarise_block(episodes: Sequence[dict[str, Any]],
                    keys: Sequence[str] = SUMMARY_KEYS) -> dict[str, Any]:
    """Means, ``ci95``, ``n_episodes`` and ``n_failed`` of a list of episode records."""
    out: dict[str, Any] = {}
    ci: dict[str, list[float]] = {}
    for key in keys:
        values = [e["metrics"].get(key, math.nan) for e in episodes]
        out[key] = mean(values)
        ci[key] = list(bootstrap_ci(values))
    out["ci95"] = ci
    out["n_episodes"] = len(episodes)
    out["n_failed"] = sum(is_failed(e) for e in episodes)
    return out


def summarise(episodes: Sequence[dict[str, Any]],
              keys: Sequence[str] = SUMMARY_KEYS) -> dict[str, Any]:
    """``{"tasks": {task_id: block}, "overall": block, "failed_episodes": n}`` (tasks in
    first-seen order; ``failed_episodes`` is the overall block's ``n_failed``)."""
    by_task: dict[str, list[dict[str, Any]]] = {}
    for ep in episodes:
        by_task.setdefault(ep["task_id"], []).append(ep)
    overall = summarise_block(list(episodes), keys)
    return {"tasks": {tid: summarise_block(eps, keys) for tid, eps in by_task.items()},
            "overall": overall, "failed_episodes": overall["n_failed"]}


def _cell(value: Any, ci: Sequence[Any] | None, digits: int = 2) -> str:
    def ok(v: Any) -> bool:
        return v is not None and isinstance(v, (int, float)) and math.isfinite(v)

    if not ok(value):
        return "–"
    text = f"{value:.{digits}f}"
    if ci is not None and len(ci) == 2 and ok(ci[0]) and ok(ci[1]):
        text += f" [{ci[0]:.{digits}f}, {ci[1]:.{digits}f}]"
    return text


def markdown_table(summary: dict[str, Any], keys: Sequence[str] | None = None) -> str:
    """The summary as a Markdown table: one row per task and an ``overall`` row, each cell
    ``mean [low, high]`` (95% bootstrap interval; – where no episode has the metric)."""
    blocks = [(tid.split("/", 1)[-1], b) for tid, b in summary.get("tasks", {}).items()]
    blocks.append(("**overall**", summary["overall"]))
    if keys is None:
        keys = [k for k in SUMMARY_KEYS if any(k in b for _, b in blocks)]
        # Columns that are NaN everywhere (e.g. Relocate metrics on a Conveyor-only run) add noise.
        keys = [k for k in keys if any(_cell(b.get(k), None) != "–" for _, b in blocks)] or keys
    lines = ["| task | " + " | ".join(keys) + " | episodes | failed |",
             "|---|" + "---|" * len(keys) + "---:|---:|"]
    for name, block in blocks:
        ci = block.get("ci95", {})
        cells = [_cell(block.get(k), ci.get(k)) for k in keys]
        lines.append(f"| {name} | " + " | ".join(cells)
                     + f" | {block.get('n_episodes', '–')} | {block.get('n_failed', '–')} |")
    return "\n".join(lines)
