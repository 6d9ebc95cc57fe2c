"""Episodes on a Ray cluster (``evaluate(..., backend="ray")``, ``dexbench evaluate --backend ray``).

Ray is imported here only, and only when this backend runs: it is the optional ``distributed``
extra (``pip install "dexbench[distributed]"``). `run_ray` connects to the cluster at
``address`` (or ``RAY_ADDRESS``) when one is given, else starts a local instance with ``workers``
CPUs (no dashboard, worker logs not forwarded) and shuts it down at the end; a Ray already
initialised in this process (``ray.init`` by the caller) is used as it is. A dead ``host:port``
address is reported at once (Ray itself retries one for minutes).

The semantics are the process backend's (`dexbench.evaluation.parallel`), from the same parts:
`plan_chunks` cuts the jobs into chunks of consecutive seeds of one task, ``workers`` actors (one
CPU each) each hold an `EpisodeRunner` (the policy and the last few envs) and take the next chunk
when idle. The parent drives each actor one call at a time — ``prepare(task)`` (build or reuse
the env: no deadline, so a cold asset cache is not a hang), then ``run(task, seed)`` (one
episode) — and yields every record as it arrives, so `evaluate` stores it and reports progress
at once. An actor that dies during an episode fails it as ``worker_crash``; one whose episode
overruns `episode_deadline` is killed and the episode failed as ``worker_hung``; either way a
fresh actor gets the rest of the chunk. A task whose env cannot be built fails each of its
episodes with reason ``build_error`` (`EpisodeRunner`); any other exception outside an episode
(the policy cannot be loaded) stops the evaluation with `WorkerError`.

On a cluster of other machines, each node needs dexbench and its dependencies installed (the
same version), the shared data under the same ``DEXBENCH_DATA`` and a ``file.py:attr`` policy at
the same absolute path (relative paths are made absolute here, from the current directory).
"""

from __future__ import annotations

import collections
import os
import site
import time
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from dexbench.errors import DexBenchError
from dexbench.evaluation.parallel import (
    MAX_RESTARTS,
    EpisodeRunner,
    Job,
    WorkerError,
    crash_record,
    episode_deadline,
    hung_record,
    plan_chunks,
)

INSTALL_HINT = 'pip install "dexbench[distributed]"'


def import_ray() -> Any:
    """The ``ray`` module, or a one-line `DexBenchError` saying how to install it."""
    try:
        import ray
    except ImportError as exc:
        raise DexBenchError(f"the Ray backend needs the `distributed` extra: {INSTALL_HINT} "
                            f"({exc}), or use --workers N without --backend ray") from None
    return ray


class RayWorker:
    """The actor: an `EpisodeRunner` built by `start` (so a failure there is an ordinary task
    error carrying its traceback, not a dead actor)."""

    def __init__(self) -> None:
        self.runner: EpisodeRunner | None = None

    def start(self, policy_spec: str, env_kwargs: dict[str, Any],
              step_timeout_s: float | None) -> int:
        self.runner = EpisodeRunner(policy_spec, env_kwargs, step_timeout_s)
        return os.getpid()

    def prepare(self, tid: str) -> int:
        assert self.runner is not None
        return self.runner.prepare(tid)

    def run(self, tid: str, seed: int) -> dict[str, Any]:
        assert self.runner is not None
        return self.runner.run(tid, seed)


def _absolute_spec(spec: str) -> str:
    """``file.py:attr`` with the file's absolute path (actors may run elsewhere)."""
    from dexbench.policies.loader import is_file_target

    spec = spec.strip()
    if spec.startswith("tcp://") or ":" not in spec:
        return spec
    target, attr = spec.rsplit(":", 1)
    if target and is_file_target(target):
        return f"{Path(target).expanduser().resolve()}:{attr}"
    return spec


@contextmanager
def _this_dexbench_on_path() -> Iterator[None]:
    """Local Ray workers import the dexbench this process runs (a checkout on ``sys.path``, not
    only an installed copy): its folder goes first on the ``PYTHONPATH`` they inherit."""
    import dexbench

    root = str(Path(dexbench.__file__).resolve().parent.parent)
    installed = {str(Path(p).resolve()) for p in [*site.getsitepackages(), site.getusersitepackages()]}
    saved = os.environ.get("PYTHONPATH")
    if root not in installed:
        os.environ["PYTHONPATH"] = os.pathsep.join([root, *filter(None, [saved])])
    try:
        yield
    finally:
        if saved is None:
            os.environ.pop("PYTHONPATH", None)
        else:
            os.environ["PYTHONPATH"] = saved


def _probe(address: str, timeout_s: float = 5.0) -> None:
    """A quick TCP check of a ``host:port`` / ``ray://host:port`` address (``ray.init`` retries a
    dead one for minutes); other forms (``auto``) are left to Ray."""
    import socket

    target = address.removeprefix("ray://")
    host, sep, port = target.rpartition(":")
    if not sep or not port.isdigit():
        return
    try:
        socket.create_connection((host.strip("[]") or "127.0.0.1", int(port)), timeout_s).close()
    except OSError as exc:
        raise DexBenchError(f"no Ray cluster answers at {address} ({exc}): check --ray-address / "
                            "RAY_ADDRESS, or leave both unset for a local instance") from None


def connect(ray: Any, workers: int, address: str | None = None) -> bool:
    """Initialise Ray: the cluster at ``address`` / ``RAY_ADDRESS``, else a local instance with
    ``workers`` CPUs. True when this call started it (the caller then shuts it down)."""
    import logging

    if ray.is_initialized():
        return False
    address = address or os.environ.get("RAY_ADDRESS") or None
    common = {"log_to_driver": False, "logging_level": logging.WARNING}
    try:
        if address:
            _probe(address)
            ray.init(address=address, **common)
        else:
            with _this_dexbench_on_path():
                ray.init(num_cpus=int(workers), include_dashboard=False, **common)
    except DexBenchError:
        raise
    except Exception as exc:
        where = f"the Ray cluster at {address}" if address else "a local Ray instance"
        raise DexBenchError(f"could not start {where}: {type(exc).__name__}: "
                            f"{str(exc).splitlines()[0] if str(exc) else ''}") from None
    return True


class _Slot:
    """One actor and what the parent asked of it."""

    def __init__(self, actor: Any, start_ref: Any) -> None:
        self.actor = actor
        self.phase = "starting"  # starting | idle | preparing | running
        self.ref: Any = start_ref
        self.chunk: collections.deque[Job] = collections.deque()
        self.limit: float | None = None
        self.t0 = 0.0


def run_ray(jobs: Sequence[Job], policy_spec: str, env_kwargs: dict[str, Any], workers: int,
            step_timeout_s: float | None = None, episode_timeout_s: float | None = None,
            address: str | None = None) -> Iterator[dict[str, Any]]:
    """Run ``jobs`` on ``workers`` Ray actors; yield each episode record as it finishes."""
    ray = import_ray()
    from ray.exceptions import RayActorError, RayTaskError

    spec = _absolute_spec(policy_spec)
    started = connect(ray, workers, address)
    actor_cls = ray.remote(num_cpus=1, max_restarts=0, max_task_retries=0)(RayWorker)
    queue: collections.deque[list[Job]] = collections.deque(plan_chunks(jobs, workers))
    n_actors = max(1, min(int(workers), len(queue)))
    slots: list[_Slot] = []
    by_ref: dict[Any, _Slot] = {}
    remaining, seen, restarts = len(jobs), set(), 0

    def spawn() -> None:
        actor = actor_cls.remote()
        slot = _Slot(actor, actor.start.remote(spec, env_kwargs, step_timeout_s))
        slots.append(slot)
        by_ref[slot.ref] = slot

    def advance(slot: _Slot) -> None:
        """Give the slot its next call: the next episode of its chunk, else the next chunk."""
        if not slot.chunk and queue:
            slot.chunk.extend(queue.popleft())
        if not slot.chunk:
            slot.phase, slot.ref = "idle", None
            return
        slot.phase, slot.ref = "preparing", slot.actor.prepare.remote(slot.chunk[0][0])
        by_ref[slot.ref] = slot

    def retire(slot: _Slot) -> None:
        """Drop a dead or killed actor; its chunk's rest goes back on the queue."""
        if slot.ref is not None:
            by_ref.pop(slot.ref, None)
        slot.phase, slot.ref = "dead", None
        try:
            ray.kill(slot.actor, no_restart=True)
        except Exception:
            pass
        rest = [job for job in slot.chunk if job not in seen]
        slot.chunk.clear()
        if rest:
            queue.append(rest)

    def finish(key: Job, rec: dict[str, Any]) -> dict[str, Any] | None:
        nonlocal remaining
        if key in seen:
            return None
        seen.add(key)
        remaining -= 1
        return rec

    try:
        for _ in range(n_actors):
            spawn()
        while remaining:
            refs = list(by_ref)
            if not refs:  # every actor idle with episodes unaccounted for: a bug, not a hang
                raise WorkerError(f"Ray backend: {remaining} episodes left but no worker has any "
                                  "work: please report this")
            done, _ = ray.wait(refs, num_returns=1, timeout=0.25)
            for ref in done:
                slot = by_ref.pop(ref)
                try:
                    value = ray.get(ref)
                except RayTaskError as exc:  # outside an episode: the policy failed to load
                    cause = exc.cause if getattr(exc, "cause", None) is not None else exc
                    raise WorkerError(f"Ray worker: {type(cause).__name__}: {cause}",
                                      str(exc)) from None
                except RayActorError as exc:
                    why = type(exc).__name__
                    if slot.phase == "starting":
                        raise WorkerError(f"a Ray worker died while starting ({why}): "
                                          f"{str(exc).splitlines()[0]}") from None
                    if slot.chunk:  # the episode it ran (or the first of its chunk)
                        key = slot.chunk.popleft()
                        rec = finish(key, crash_record(*key, f"Ray: {why}"))
                        if rec is not None:
                            yield rec
                    retire(slot)
                    if remaining:
                        restarts += 1
                        if restarts > MAX_RESTARTS:
                            raise WorkerError(f"{restarts} Ray workers died (last: {why}): run "
                                              "with --workers 1 to see why") from None
                        spawn()
                    continue
                if slot.phase == "preparing":
                    tid, seed = slot.chunk[0]
                    slot.limit = episode_deadline(int(value), step_timeout_s, episode_timeout_s)
                    slot.phase, slot.t0 = "running", time.monotonic()
                    slot.ref = slot.actor.run.remote(tid, seed)
                    by_ref[slot.ref] = slot
                    continue
                if slot.phase == "running":
                    key = slot.chunk.popleft()
                    rec = finish(key, value)
                    if rec is not None:
                        yield rec
                advance(slot)  # after "starting" or an episode
            now = time.monotonic()
            for slot in slots:  # the watchdog
                if slot.phase == "running" and slot.limit is not None and now - slot.t0 > slot.limit:
                    key = slot.chunk.popleft()
                    limit = slot.limit
                    retire(slot)
                    rec = finish(key, hung_record(*key, limit))
                    if rec is not None:
                        yield rec
                    if remaining:
                        spawn()
            for slot in slots:  # chunks put back by a retired actor go to idle ones
                if slot.phase == "idle" and queue:
                    advance(slot)
    finally:
        for slot in slots:
            if slot.phase != "dead":
                try:
                    ray.kill(slot.actor, no_restart=True)
                except Exception:
                    pass
        if started:
            ray.shutdown()
