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

Columns: every family reports its own metrics (`FAMILY_COLUMNS`: its success key first, then its
main error metrics), so a block holds ``success`` (each family's success metric, one comparable
column for a mixed suite) and the columns of the families its run contains. The tables
(`markdown_table`, `table_sections`) and the per-episode lines (`episode_text`) show each family's
own columns, one table per family in a mixed run.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

#: Per family (`dexbench.tasks.factory.FAMILY_MODULES` names), the columns its tables show: its
#: ``Family.success_key`` first, then its other success variants and main error metrics.
FAMILY_COLUMNS: dict[str, tuple[str, ...]] = {
    "Relocate": ("SR10_contact", "E_o_cm", "E_h_cm", "SR_o", "SR_h", "SR10", "SR3_contact", "SR3",
                 "max_lift_cm"),
    "Track": ("track_success", "E_r_deg", "E_t_cm", "E_ft_cm", "ADD_AUC"),
    "Grasp": ("grasp_success", "lift_cm", "hold_s", "wrench_residual", "Q1", "penetration_max_mm"),
    "Pour": ("pour_success", "target_distance_cm", "tilt_error_deg"),
    "PlaceInside": ("place_success", "inside_final", "final_speed"),
    "Bimanual": ("track_success", "E_r_deg", "E_t_cm", "E_ft_cm", "ADD_AUC"),
    "Conveyor": ("conveyor_success", "held_final", "final_gripper_distance_cm", "grasp_time_s"),
    "Articulate": ("articulate_success", "E_q_deg", "E_q_final_deg", "tcdm_obj_success", "E_t_cm"),
}
#: Metrics that are a success (0/1): zero in the record of a failed episode.
SUCCESS_KEYS = ("SR10", "SR3", "SR10_contact", "SR3_contact", "track_success", "grasp_success",
                "pour_success", "place_success", "conveyor_success", "articulate_success")
#: ``success`` is each family's own success metric (``Family.success_key``), so a mixed suite
#: has one comparable column; then every family's columns (a block holds those of its families).
SUMMARY_KEYS = ("success", *dict.fromkeys(k for cols in FAMILY_COLUMNS.values() for k in cols))
N_RESAMPLES = 2000
BOOTSTRAP_SEED = 0
_BATCH_ELEMENTS = 1 << 20  # resample indices drawn at a time (bounds memory for large blocks)
#: Terminal reasons that fail an episode although the record has no ``error``.
FAILED_REASONS = ("physics_error",)


def family_of(task_id: str) -> str | None:
    """The family named by a task id (``DexBench/<Family>-…``), None when it names none we know."""
    name = str(task_id).split("/", 1)[-1].split("-", 1)[0]
    return name if name in FAMILY_COLUMNS else None


def columns_for(task_ids: Sequence[str]) -> tuple[str, ...]:
    """``success`` and the columns of the families of ``task_ids`` (in `SUMMARY_KEYS` order);
    every summary key when one of them names no known family."""
    families = {family_of(t) for t in task_ids}
    if None in families:
        return SUMMARY_KEYS
    wanted = {k for f in families for k in FAMILY_COLUMNS[f]}
    return ("success", *(k for k in SUMMARY_KEYS if k in wanted))


def success_keys(family: str | None) -> tuple[str, ...]:
    """The success metrics (`SUCCESS_KEYS`) a family reports; all of them for None."""
    if family not in FAMILY_COLUMNS:
        return SUCCESS_KEYS
    return tuple(k for k in FAMILY_COLUMNS[family] if k in SUCCESS_KEYS)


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
                    keys: Sequence[str] | None = None) -> dict[str, Any]:
    """Means, ``ci95``, ``n_episodes`` and ``n_failed`` of a list of episode records (``keys``
    None: `columns_for` their tasks)."""
    if keys is None:
        keys = columns_for([e["task_id"] for e in episodes])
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
              keys: Sequence[str] | None = None) -> dict[str, Any]:
    """``{"tasks": {task_id: block}, "overall": block, "failed_episodes": n}`` (tasks in
    first-seen order; ``failed_episodes`` is the overall block's ``n_failed``). ``keys`` None: the
    columns of the run's families (`columns_for`), the same in every block."""
    if keys is None:
        keys = columns_for([e["task_id"] for e in episodes])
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


def _has(blocks: Sequence[tuple[str, dict[str, Any]]], key: str) -> bool:
    """Some block has a finite ``key``."""
    return any(_cell(b.get(key), None) != "–" for _, b in blocks)


def table_sections(summary: dict[str, Any]) -> list[tuple[str | None, list[str], list[tuple[str, dict]]]]:
    """The summary as tables: ``(family, columns, rows)`` per family of its tasks (first-seen
    order; rows are ``(short task id, block)``), the family's `FAMILY_COLUMNS` that some row has
    (its success key at least). One family: the ``overall`` row ends its table. Several: a last
    ``(None, ["success"], [("overall", block)])`` section pools them on the common column.
    Task ids that name no known family form one section with every summary column they have."""
    groups: dict[str | None, list[tuple[str, dict]]] = {}
    for tid, block in summary.get("tasks", {}).items():
        groups.setdefault(family_of(tid), []).append((tid.split("/", 1)[-1], block))
    sections: list[tuple[str | None, list[str], list[tuple[str, dict]]]] = []
    for fam, rows in groups.items():
        wanted = FAMILY_COLUMNS[fam] if fam is not None else SUMMARY_KEYS
        keys = [k for k in wanted if _has(rows, k)] or [FAMILY_COLUMNS[fam][0] if fam else "success"]
        if fam is not None and FAMILY_COLUMNS[fam][0] not in keys:
            keys.insert(0, FAMILY_COLUMNS[fam][0])
        sections.append((fam, keys, rows))
    overall = ("overall", summary["overall"])
    if len(sections) == 1:
        fam, keys, rows = sections[0]
        sections[0] = (fam, keys, [*rows, overall])
    else:
        sections.append((None, ["success"], [overall]))
    return sections


def markdown_table(summary: dict[str, Any], keys: Sequence[str] | None = None) -> str:
    """The summary as Markdown: each cell ``mean [low, high]`` (95% bootstrap interval; – where no
    episode has the metric). With ``keys``: one table of those columns, a row per task and an
    ``overall`` row. Without: `table_sections` — one table per family with its own columns (the
    first header cell names the family when there are several), then the overall row."""
    if keys is not None:
        blocks = [(tid.split("/", 1)[-1], b) for tid, b in summary.get("tasks", {}).items()]
        blocks.append(("**overall**", summary["overall"]))
        return _markdown(list(keys), blocks, "task")
    sections = table_sections(summary)
    many = len(sections) > 1
    out = []
    for fam, cols, rows in sections:
        rows = [("**overall**" if name == "overall" and block is summary["overall"] else name, block)
                for name, block in rows]
        out.append(_markdown(cols, rows, (fam or "all") if many else "task"))
    return "\n\n".join(out)


def _markdown(keys: list[str], blocks: list[tuple[str, dict]], head: str) -> str:
    lines = [f"| {head} | " + " | ".join(keys) + " | episodes | failed |",
             "|---|" + "---|" * len(keys) + "---:|---:|"]
    for name, block in blocks:
        ci = block.get("ci95", {})
        cells = [_cell(block.get(k), ci.get(k)) for k in keys]
        lines.append(f"| {name} | " + " | ".join(cells)
                     + f" | {block.get('n_episodes', '–')} | {block.get('n_failed', '–')} |")
    return "\n".join(lines)


def _num(value: Any, digits: int) -> str:
    try:
        v = float(value)
    except (TypeError, ValueError):
        return "-"
    return f"{v:.{digits}f}" if math.isfinite(v) else "-"


def episode_text(task_id: str, metrics: dict[str, Any], n: int = 5, skip: int = 0) -> str:
    """``key=value`` of an episode's family columns ``skip`` … ``skip + n − 1`` that ``metrics``
    has (success metrics without decimals, the others with two), e.g. ``SR10_contact=1 E_o_cm=0.42
    E_h_cm=1.89 SR_o=1.00 SR_h=0.94``; ``success=…`` for a task of no known family."""
    fam = family_of(task_id)
    keys = FAMILY_COLUMNS[fam][skip:skip + n] if fam is not None else ("success",)
    return "  ".join(f"{k}={_num(metrics.get(k), 0 if k in (*SUCCESS_KEYS, 'success') else 2)}"
                     for k in keys if k in metrics)
