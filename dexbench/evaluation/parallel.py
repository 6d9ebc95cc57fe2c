"""Episodes in worker processes (``evaluate(..., workers=N)``): the process transport of the
episode scheduler (`dexbench.evaluation.scheduler`).

Each worker is a ``spawn``-started process that loads the policy from its spec string
(`dexbench.evaluation.worker.EpisodeRunner`, which keeps the last few envs, one per task) and
runs the episodes the scheduler sends it on its own job queue, one at a time, saying on the
shared result queue when it is ready, when an episode starts (its env built) and its record. The
scheduler decides everything else (chunks, restarts, the watchdog, the crash and hung records).

`ProcessTransport` reports a worker as dead (`Died`, with its exit code) once the messages it sent
before dying are read; `kill` is SIGKILL (a worker stuck in native code or blocking signals
ignores less). A worker checks every `PARENT_POLL_S` whether its parent is alive and exits
(`EXIT_ORPHANED`) when it is not. Workers are started with ``spawn``, which imports the main
module in each: a script calling ``evaluate(workers=N)`` needs the usual ``if __name__ ==
"__main__":`` guard (the error says so).
"""

from __future__ import annotations

import os
import queue
import threading
import time
import traceback
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from typing import Any

from dexbench.evaluation.scheduler import (
    Died,
    EpisodeScheduler,
    Event,
    Fatal,
    Finished,
    Job,
    Ready,
    Started,
    WorkerError,
)
from dexbench.evaluation.worker import EpisodeRunner

_THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")
#: A worker checks this often (s) whether its parent is still alive, and exits if not.
PARENT_POLL_S = 0.5
EXIT_ORPHANED = 75  # a worker's exit status when it ended because its parent died
#: The transport looks for dead workers at least this often (s) while messages keep coming.
LIVENESS_CHECK_S = 1.0


def run_parallel(jobs: Sequence[Job], policy_spec: str, env_kwargs: dict[str, Any], workers: int,
                 step_timeout_s: float | None = None,
                 episode_timeout_s: float | None = None) -> Iterator[dict[str, Any]]:
    """Run ``jobs`` in ``workers`` processes; yield each episode record as it finishes.

    A worker silent for longer than `episode_deadline` during an episode is killed and that
    episode recorded as ``worker_hung``.
    """
    transport = ProcessTransport(policy_spec, env_kwargs, step_timeout_s)
    yield from EpisodeScheduler(transport, jobs, workers, step_timeout_s, episode_timeout_s).run()


# ---------------------------------------------------------------- the worker
def _worker_main(wid: int, policy_spec: str, env_kwargs: dict[str, Any],
                 step_timeout_s: float | None, jobs: Any, results: Any) -> None:
    """A worker process: episodes from ``jobs`` until a None, messages to ``results``."""
    runner: EpisodeRunner | None = None
    _exit_with_parent()
    try:
        runner = EpisodeRunner(policy_spec, env_kwargs, step_timeout_s)
        results.put(("ready", wid))
        while (job := jobs.get()) is not None:
            tid, seed = job
            results.put(("running", wid, runner.prepare(tid)))
            results.put(("episode", wid, runner.run(tid, seed)))
    except BaseException as exc:  # everything goes to the parent, which decides
        results.put(("fatal", wid, f"{type(exc).__name__}: {exc}", traceback.format_exc()))
    finally:
        if runner is not None:
            runner.close()
        results.put(("exit", wid))
        results.close()
        results.join_thread()


def _exit_with_parent(poll_s: float = PARENT_POLL_S) -> None:
    """End this worker at once when the evaluator that started it dies (SIGKILL or SIGTERM of
    the parent reparents the worker): a daemon thread polls the parent pid every ``poll_s``."""
    parent = os.getppid()

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(poll_s)
        os._exit(EXIT_ORPHANED)

    threading.Thread(target=watch, name="dexbench-parent-watch", daemon=True).start()


@contextmanager
def _single_threaded_children() -> Iterator[None]:
    """Children inherit 1-thread BLAS/OpenMP settings (N workers on N cores, no oversubscription)."""
    saved = {k: os.environ.get(k) for k in _THREAD_VARS}
    for k in _THREAD_VARS:
        os.environ.setdefault(k, "1")
    try:
        yield
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


# ---------------------------------------------------------------- the parent
class ProcessTransport:
    """The scheduler's `Transport` over ``spawn``-started processes: a job queue per worker, one
    result queue for all."""

    def __init__(self, policy_spec: str, env_kwargs: dict[str, Any],
                 step_timeout_s: float | None) -> None:
        import multiprocessing as mp

        self.ctx = mp.get_context("spawn")
        self.args = (policy_spec, dict(env_kwargs), step_timeout_s)
        self.results = self.ctx.Queue()
        self.jobs: dict[int, Any] = {}  # worker -> its job queue
        self.procs: dict[int, Any] = {}
        self.exited: set[int] = set()  # said goodbye, or reported dead
        self.last_check = time.monotonic()
        self.check_now = False

    def start(self, worker: int) -> None:
        jobs = self.ctx.Queue()
        p = self.ctx.Process(target=_worker_main, name=f"dexbench-worker-{worker}", daemon=True,
                             args=(worker, *self.args, jobs, self.results))
        with _single_threaded_children():
            p.start()
        self.procs[worker], self.jobs[worker] = p, jobs

    def send(self, worker: int, job: Job) -> None:
        self.jobs[worker].put(job)

    def poll(self, timeout: float) -> list[Event]:
        try:
            msg = self.results.get(timeout=timeout)
        except queue.Empty:
            msg = None
        events = [] if msg is None else self._events(msg)
        now = time.monotonic()
        if msg is not None and not self.check_now and now - self.last_check < LIVENESS_CHECK_S:
            return events
        self.last_check, self.check_now = now, False
        return events + self._deaths()

    def _deaths(self) -> list[Event]:
        """`Died` for the workers that died without a goodbye (a crash, an OOM kill, killed),
        after what they sent before dying (it is in the pipe already)."""
        dead = [w for w, p in self.procs.items() if w not in self.exited and not p.is_alive()]
        if not dead:
            return []
        events: list[Event] = []
        while True:
            try:
                events.extend(self._events(self.results.get(timeout=0.05)))
            except queue.Empty:
                break
        for w in dead:
            if w not in self.exited:
                self.exited.add(w)
                code = self.procs[w].exitcode
                events.append(Died(w, f"exit code {code}", code))
        return events

    def _events(self, msg: tuple) -> list[Event]:
        kind, wid = msg[0], msg[1]
        if kind == "ready":
            return [Ready(wid)]
        if kind == "running":
            return [Started(wid, int(msg[2]))]
        if kind == "episode":
            return [Finished(wid, msg[2])]
        if kind == "fatal":
            return [Fatal(wid, f"worker {wid}: {msg[2]}", msg[3])]
        if kind == "exit":
            self.exited.add(wid)
        return []

    def kill(self, worker: int) -> bool:
        self.check_now = True  # report its death at the next poll
        p = self.procs[worker]
        if not p.is_alive():
            return False
        p.kill()  # SIGKILL: a worker stuck in native code or blocking signals ignores less
        p.join(timeout=5)
        return True

    def close(self, complete: bool) -> None:
        for jobs in self.jobs.values():
            try:
                jobs.put(None)
            except (OSError, ValueError):
                pass
        for p in self.procs.values():
            p.join(timeout=5 if complete else 0.5)
        for p in self.procs.values():
            if p.is_alive():
                p.terminate()
                p.join(timeout=5)
        for jobs in self.jobs.values():
            jobs.cancel_join_thread()
            jobs.close()
        self.results.close()

    def died_while_starting(self, event: Died) -> WorkerError:
        return WorkerError(
            f"worker process {event.worker} exited (code {event.detail}) while starting: if "
            "evaluate(workers>1) runs from a script, guard the call with `if __name__ "
            "== '__main__':` (spawned workers import the main module)")

    def died_too_often(self, restarts: int, event: Died) -> WorkerError:
        return WorkerError(f"{restarts} worker processes died (last exit code {event.detail}): "
                           "run with workers=1 to see why")
