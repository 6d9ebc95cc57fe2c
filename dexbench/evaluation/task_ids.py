"""The task ids an evaluation runs: `normalise_task_ids` (canonical, registered, no duplicates)."""

from __future__ import annotations

from collections.abc import Iterable

from dexbench.errors import UnknownTaskError


def normalise_task_ids(task_ids: Iterable[str]) -> list[str]:
    """Canonical, registered ids (order kept, duplicates dropped); `UnknownTaskError` otherwise."""
    from dexbench.registry import iter_tasks
    from dexbench.task_id import parse_task_id

    known = {e.id for e in iter_tasks()}
    out: list[str] = []
    for raw in task_ids:
        tid = str(parse_task_id(raw))
        if tid not in known:
            raise UnknownTaskError(
                f"{raw!r} is not a registered task: `dexbench list` prints the ids "
                "(DexYCB-derived ones need DEXBENCH_DATA)"
            )
        if tid not in out:
            out.append(tid)
    return out
