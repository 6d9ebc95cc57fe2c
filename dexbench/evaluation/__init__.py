"""Evaluation: run policies on tasks and summarise the metrics (`evaluate`, `write_json`)."""

from dexbench.evaluation.runner import (
    SUMMARY_KEYS,
    evaluate,
    normalise_task_ids,
    run_episode,
    summarise,
    task_info,
    to_jsonable,
    write_json,
)

__all__ = [
    "SUMMARY_KEYS", "evaluate", "normalise_task_ids", "run_episode", "summarise", "task_info",
    "to_jsonable", "write_json",
]
