"""The records of episodes that have no env-side record: their env could not be built
(`build_error_record`), their worker died (`crash_record`) or hung (`hung_record`). Each has the
fields of a `dexbench.evaluation.episode.run_episode` record: no steps, the family's summary
metrics NaN, its success metrics and ``success`` 0, no task fingerprint."""

from __future__ import annotations

import math
from typing import Any

from dexbench.evaluation.summary import columns_for, family_of, success_keys


def failed_record(tid: str, seed: int, reason: str, error: str) -> dict[str, Any]:
    """The record of an episode that has no env-side record (its env could not be built, its
    worker died or hung): no steps, its family's summary metrics NaN, its family's success metrics
    and ``success`` 0 (every summary metric for an id of no known family), no task fingerprint."""
    metrics = {key: math.nan for key in columns_for([tid])}
    metrics.update({key: 0.0 for key in (*success_keys(family_of(tid)), "success")})
    return {"task_id": tid, "seed": int(seed), "steps": 0, "return": math.nan,
            "wall_time_s": math.nan, "terminated_reason": reason, "metrics": metrics,
            "error": error, "fingerprint": None, "object_mesh": None}


def build_error_message(exc: BaseException) -> str:
    """``build_error: <the exception's message, first line>`` (its type named unless it is a
    DexBench error, whose messages say the cause and fix already)."""
    from dexbench.errors import DexBenchError

    lines = str(exc).strip().splitlines()
    text = lines[0].strip() if lines else ""
    if not isinstance(exc, DexBenchError) or not text:
        text = f"{type(exc).__name__}: {text}" if text else type(exc).__name__
    return f"build_error: {text}"


def build_error_record(tid: str, seed: int, error: str) -> dict[str, Any]:
    """The record of an episode whose task's env could not be built (``error`` from
    `build_error_message`)."""
    return {**failed_record(tid, seed, "build_error", error), "return": 0.0}


def crash_record(tid: str, seed: int, why: str) -> dict[str, Any]:
    """The record of an episode whose worker died while running it (``why``: the exit code, or
    the Ray error)."""
    return failed_record(tid, seed, "worker_crash",
                         f"the worker process died ({why}) during this episode")


def hung_record(tid: str, seed: int, seconds: float) -> dict[str, Any]:
    """The record of an episode whose worker sent nothing for ``seconds`` and was killed."""
    return failed_record(tid, seed, "worker_hung",
                         f"worker hung: no result for {seconds:g} s (killed)")
