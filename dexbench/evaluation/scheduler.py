"""The episode scheduler of the worker backends: one `EpisodeScheduler` drives worker processes
(`dexbench.evaluation.parallel`) or Ray actors (`dexbench.evaluation.ray_backend`) through a small
`Transport` — start a worker, send it one episode, poll what the workers said, kill one.

`plan_chunks` cuts the jobs into chunks of consecutive seeds of one task (an env is built once
per chunk, not once per episode) and splits a task into several chunks only when there are fewer
tasks than workers would need to stay busy (it simulates the queue with an env build costing
`ENV_BUILD_COST` episodes). The scheduler gives each idle worker the next chunk and sends it that
chunk's episodes one at a time; the worker builds (or reuses) the env, says `Started` (with the
task's horizon), runs the episode and sends its record (`Finished`), which the scheduler yields at
once (the parent alone writes the store; `evaluate` puts the records back in (task, seed) order).

A worker that dies during an episode (a crash in native code, an OOM kill) fails that episode
with reason ``worker_crash`` (`crash_record`); the rest of its chunk goes back on the queue for a
fresh worker, up to `MAX_RESTARTS` fresh workers. A worker that sends nothing for longer than the
episode deadline (`episode_deadline`: ``episode_timeout_s``, or ``step_timeout_s`` × the task's
horizon plus a margin) is hung — stuck in native code, or with SIGALRM blocked, where the
per-step timeout cannot reach it: the scheduler kills it, fails that episode with reason
``worker_hung`` (`hung_record`) and gives the rest of its chunk to a fresh worker (hung workers do
not count as restarts: each costs a whole deadline and fails exactly one episode). The deadline
runs from `Started` (after the env is built, so a cold asset cache is never mistaken for a hang)
to the record. A worker that dies before it is `Ready` (it could not start) and a `Fatal` one (an
exception outside an episode: the policy cannot be loaded) stop the evaluation with `WorkerError`.
"""

from __future__ import annotations

import collections
import heapq
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

from dexbench.errors import DexBenchError
from dexbench.evaluation.records import crash_record, hung_record

#: Cost of building an env, in episodes, for chunk planning (a built-in task's env builds in 0.1–0.3 s,
#: a replay episode takes 0.2–1.6 s; a cold asset cache makes builds far slower).
ENV_BUILD_COST = 2.0
#: Fresh workers started to replace crashed ones before the evaluation gives up (workers killed
#: as hung do not count: each of those costs a whole deadline and fails exactly one episode).
MAX_RESTARTS = 4
#: The derived episode deadline: ``step_timeout_s`` per step for the policy, plus this much per
#: step for the physics and this much per episode (reset, metrics, a loaded machine).
STEP_MARGIN_S = 0.1
EPISODE_MARGIN_S = 60.0
#: How long (s) one `Transport.poll` waits for a message (the watchdog runs in between).
POLL_S = 0.25

Job = tuple[str, int]  # (task id, seed)


class WorkerError(DexBenchError):
    """A worker could not load the policy or build/run an env (``details``: its traceback)."""

    def __init__(self, message: str, details: str = "") -> None:
        super().__init__(message)
        self.details = details


# ---------------------------------------------------------------- planning
def _split(seeds: Sequence[int], k: int) -> list[list[int]]:
    n = len(seeds)
    bounds = [round(i * n / k) for i in range(k + 1)]
    return [list(seeds[bounds[i]:bounds[i + 1]]) for i in range(k) if bounds[i + 1] > bounds[i]]


def _makespan(chunks: list[list[Job]], workers: int) -> float:
    free = [0.0] * workers  # list scheduling in queue order, as the workers take chunks
    for chunk in chunks:
        t = heapq.heappop(free)
        heapq.heappush(free, t + ENV_BUILD_COST + len(chunk))
    return max(free)


def plan_chunks(jobs: Sequence[Job], workers: int) -> list[list[Job]]:
    """``jobs`` (in canonical order) as chunks of consecutive seeds of one task each, in order.

    Every task is cut into the same number of chunks k (1 when there are enough tasks), the k
    with the shortest simulated makespan on ``workers`` (ties: fewer chunks, fewer env builds).
    """
    by_task: dict[str, list[int]] = {}
    for tid, seed in jobs:
        by_task.setdefault(tid, []).append(seed)
    longest = max((len(s) for s in by_task.values()), default=0)
    best: tuple[float, int] | None = None
    for k in range(1, min(longest, 4 * workers) + 1):
        chunks = [[(tid, s) for s in part] for tid, seeds in by_task.items()
                  for part in _split(seeds, min(k, len(seeds)))]
        span = _makespan(chunks, workers)
        if best is None or span < best[0] - 1e-9:
            best = (span, k)
    k = 1 if best is None else best[1]
    return [[(tid, s) for s in part] for tid, seeds in by_task.items()
            for part in _split(seeds, min(k, len(seeds)))]


def episode_deadline(horizon: int, step_timeout_s: float | None,
                     episode_timeout_s: float | None) -> float | None:
    """Seconds an episode of ``horizon`` steps may run before its worker counts as hung (None: no
    limit): ``episode_timeout_s`` when given, else ``step_timeout_s`` × horizon plus
    `STEP_MARGIN_S` × horizon + `EPISODE_MARGIN_S`, else no limit."""
    if episode_timeout_s is not None:
        return float(episode_timeout_s)
    if step_timeout_s is None:
        return None
    return float(step_timeout_s) * horizon + STEP_MARGIN_S * horizon + EPISODE_MARGIN_S


# ---------------------------------------------------------------- what a transport reports
@dataclass(frozen=True)
class Ready:
    """The worker started (loaded the policy) and waits for a job."""

    worker: int


@dataclass(frozen=True)
class Started:
    """The worker built (or reused) the env of the job it was sent; the episode starts now."""

    worker: int
    horizon: int  # the episode's most steps (0: the env could not be built)


@dataclass(frozen=True)
class Finished:
    """The worker's record of the job it was sent."""

    worker: int
    record: dict[str, Any]


@dataclass(frozen=True)
class Died:
    """The worker is gone: it died, or was killed (`Transport.kill`). ``why`` goes into the crash
    record; ``detail`` is the transport's own (an exit code, an exception) for its messages."""

    worker: int
    why: str
    detail: Any = None


@dataclass(frozen=True)
class Fatal:
    """An exception in the worker outside an episode (the policy could not be loaded)."""

    worker: int
    message: str
    details: str = ""


Event = Ready | Started | Finished | Died | Fatal


class Transport(Protocol):
    """How the scheduler reaches its workers (each named by an int the scheduler picks).

    A worker runs one job at a time: after `send`, it reports `Started` then `Finished` for that
    job; at any point it may report `Died` (once, also after `kill`) or `Fatal`. Messages a
    worker sent before dying are reported before its `Died`.
    """

    def start(self, worker: int) -> None:
        """Start a worker; it reports `Ready` (or `Died`, `Fatal`)."""

    def send(self, worker: int, job: Job) -> None:
        """Give a `Ready`, idle worker one episode."""

    def poll(self, timeout: float) -> list[Event]:
        """What the workers reported, waiting up to ``timeout`` s for something."""

    def kill(self, worker: int) -> bool:
        """Stop a hung worker at once; its `Died` follows. False when it had died already (its
        `Died` follows too, and its episode is a crash)."""

    def close(self, complete: bool) -> None:
        """Stop every worker (``complete``: all episodes are done, so they may exit cleanly)."""

    def died_while_starting(self, event: Died) -> WorkerError:
        """The error that ends an evaluation whose worker died before it was `Ready`."""

    def died_too_often(self, restarts: int, event: Died) -> WorkerError:
        """The error that ends an evaluation after more than `MAX_RESTARTS` crashed workers."""


# ---------------------------------------------------------------- the scheduler
@dataclass
class _Worker:
    """What the scheduler knows of one worker."""

    ready: bool = False
    chunk: collections.deque[Job] = field(default_factory=collections.deque)  # [0]: the job sent
    busy: bool = False  # a job was sent and its record has not come
    limit: float | None = None  # the running episode's deadline
    t0: float | None = None  # when it started (None: not started)
    hung: float | None = None  # the deadline it overran, when killed as hung
    dead: bool = False

    @property
    def has_work(self) -> bool:
        return not self.dead and (not self.ready or self.busy or self.hung is not None)


class EpisodeScheduler:
    """Runs jobs on a `Transport`'s workers: chunks, restarts, the watchdog, failure records.

    ``for rec in EpisodeScheduler(transport, jobs, workers, ...).run()`` yields each episode
    record as it finishes (its worker's, or a `crash_record` / `hung_record`); ``run`` closes the
    transport at the end, or when it stops early (an error, the caller's ``close()``).
    """

    def __init__(self, transport: Transport, jobs: Sequence[Job], workers: int,
                 step_timeout_s: float | None = None,
                 episode_timeout_s: float | None = None) -> None:
        self.transport = transport
        self.queue: collections.deque[list[Job]] = collections.deque(plan_chunks(jobs, workers))
        self.n_workers = max(1, min(int(workers), len(self.queue)))
        self.step_timeout_s, self.episode_timeout_s = step_timeout_s, episode_timeout_s
        self.workers: dict[int, _Worker] = {}
        self.remaining = len(jobs)
        self.seen: set[Job] = set()
        self.restarts = 0

    def run(self) -> Iterator[dict[str, Any]]:
        """Yield every job's record once, in completion order."""
        try:
            for _ in range(self.n_workers):
                self._start()
            while self.remaining:
                if not any(w.has_work for w in self.workers.values()):
                    raise WorkerError(f"{self.remaining} episodes left but no worker has any "
                                      "work: please report this")
                for event in self.transport.poll(POLL_S):
                    yield from self._handle(event)
                self._watchdog()
                for wid, w in self.workers.items():  # chunks put back by a dead worker
                    if w.ready and not w.busy and self.queue:
                        self._advance(wid)
        finally:
            self.transport.close(complete=self.remaining == 0)

    # ------------------------------------------------------------ book-keeping
    def _start(self) -> None:
        wid = len(self.workers)
        self.workers[wid] = _Worker()
        self.transport.start(wid)

    def _advance(self, wid: int) -> None:
        """Send the worker the next episode of its chunk, else of the next chunk (else: idle)."""
        w = self.workers[wid]
        if w.dead or w.hung is not None:
            return
        if not w.chunk and self.queue:
            w.chunk.extend(self.queue.popleft())
        w.busy, w.t0, w.limit = bool(w.chunk), None, None
        if w.chunk:
            self.transport.send(wid, w.chunk[0])

    def _finish(self, job: Job, rec: dict[str, Any]) -> Iterator[dict[str, Any]]:
        if job not in self.seen:
            self.seen.add(job)
            self.remaining -= 1
            yield rec

    def _handle(self, event: Event) -> Iterator[dict[str, Any]]:
        w = self.workers[event.worker]
        if isinstance(event, Ready):
            w.ready = True
            self._advance(event.worker)
        elif isinstance(event, Started):
            w.limit = episode_deadline(event.horizon, self.step_timeout_s, self.episode_timeout_s)
            w.t0 = time.monotonic()
        elif isinstance(event, Finished):
            if w.busy:
                w.busy, job = False, w.chunk.popleft()
                self._advance(event.worker)  # the next episode first: storing this one takes time
                yield from self._finish(job, event.record)
        elif isinstance(event, Died):
            yield from self._died(event)
        elif isinstance(event, Fatal):
            raise WorkerError(event.message, event.details)

    def _died(self, event: Died) -> Iterator[dict[str, Any]]:
        """A dead worker's episode fails (crash, or hung when it was killed as hung), the rest of
        its chunk goes back on the queue and a fresh worker is started."""
        w = self.workers[event.worker]
        if w.dead:
            return
        w.dead = True
        if not w.ready and w.hung is None:
            raise self.transport.died_while_starting(event)
        if w.busy:  # the episode it ran (or the one whose env it was building)
            job = w.chunk.popleft()
            yield from self._finish(job, hung_record(*job, w.hung) if w.hung is not None
                                    else crash_record(*job, event.why))
        rest = [job for job in w.chunk if job not in self.seen]
        w.chunk.clear()
        if rest:
            self.queue.append(rest)
        if not self.remaining:
            return
        if w.hung is None:
            self.restarts += 1
            if self.restarts > MAX_RESTARTS:
                raise self.transport.died_too_often(self.restarts, event)
        self._start()

    def _watchdog(self) -> None:
        """Kill the workers that overran their episode's deadline (their `Died` fails it)."""
        now = time.monotonic()
        for wid, w in self.workers.items():
            if (w.busy and w.t0 is not None and w.limit is not None and w.hung is None
                    and not w.dead and now - w.t0 > w.limit):
                if self.transport.kill(wid):
                    w.hung = w.limit
