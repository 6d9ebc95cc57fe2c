"""Episodes in worker processes (``evaluate(..., workers=N)``).

Each worker is a ``spawn``-started process that loads the policy from its spec string, builds its
own envs (keeping the last few, one per task) and runs whole chunks of episodes — consecutive
seeds of one task — taken from a shared queue, so a busy worker never holds up an idle one and an
env is built once per chunk rather than once per episode. `plan_chunks` splits a task into
several chunks only when there are fewer tasks than workers would need to stay busy (it simulates
the queue with an env build costing `ENV_BUILD_COST` episodes). Workers send every finished
episode record to the parent at once (the parent alone writes the store); `run_parallel` yields
them in completion order and `evaluate` puts them back in (task, seed) order.

Since every episode starts with ``env.reset(seed=...)`` and ``policy.reset(task_info)`` (which
re-seeds the baselines), a record does not depend on which worker ran it or what ran before.

A worker that dies mid-episode (a crash in native code) fails that episode with reason
``worker_crash``; the rest of its chunk goes back on the queue for a fresh worker. A worker that
sends nothing for longer than the episode deadline (`episode_deadline`: ``episode_timeout_s``, or
``step_timeout_s`` × the task's horizon plus a margin) is hung — stuck in native code, or with
SIGALRM blocked, where the per-step timeout cannot reach it: the parent kills it, fails that
episode with reason ``worker_hung`` and gives the rest of its chunk to a fresh worker. The
deadline runs from the worker's "episode starts" message (after its env is built, so a cold
asset cache is never mistaken for a hang) to the episode's record. A task whose env cannot be
built (`make_env` raises) fails each of its episodes with reason ``build_error`` (the worker
tries each task once), as it would without workers. Any other exception outside an episode (the
policy cannot be loaded) stops the evaluation with `WorkerError`. Workers are started with
``spawn``, which imports the main module in each: a script calling ``evaluate(workers=N)`` needs
the usual ``if __name__ == "__main__":`` guard (the error says so).

The worker side (`EpisodeRunner`: the policy, the env cache, one episode) and the parent-side
pieces (`plan_chunks`, `episode_deadline`, `failed_record`) are shared with the Ray backend
(`dexbench.evaluation.ray_backend`).
"""

from __future__ import annotations

import heapq
import os
import queue
import threading
import time
import traceback
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from typing import Any

from dexbench.errors import DexBenchError
from dexbench.evaluation.episode import open_env
from dexbench.evaluation.records import build_error_record, failed_record

#: Cost of building an env, in episodes, for chunk planning (a built-in task's env builds in 0.1–0.3 s,
#: a replay episode takes 0.2–1.6 s; a cold asset cache makes builds far slower).
ENV_BUILD_COST = 2.0
#: Envs a worker keeps open (least recently used closed first).
ENV_CACHE_SIZE = 2
#: Fresh workers started to replace crashed ones before the evaluation gives up (workers killed
#: as hung do not count: each of those costs a whole deadline and fails exactly one episode).
MAX_RESTARTS = 4
#: The derived episode deadline: ``step_timeout_s`` per step for the policy, plus this much per
#: step for the physics and this much per episode (reset, metrics, a loaded machine).
STEP_MARGIN_S = 0.1
EPISODE_MARGIN_S = 60.0
_THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")
#: A worker checks this often (s) whether its parent is still alive, and exits if not.
PARENT_POLL_S = 0.5
EXIT_ORPHANED = 75  # a worker's exit status when it ended because its parent died


class WorkerError(DexBenchError):
    """A worker could not load the policy or build/run an env (``details``: its traceback)."""

    def __init__(self, message: str, details: str = "") -> None:
        super().__init__(message)
        self.details = details


Job = tuple[str, int]  # (task id, seed)


# ---------------------------------------------------------------- planning
def _split(seeds: Sequence[int], k: int) -> list[list[int]]:
    n = len(seeds)
    bounds = [round(i * n / k) for i in range(k + 1)]
    return [list(seeds[bounds[i]:bounds[i + 1]]) for i in range(k) if bounds[i + 1] > bounds[i]]


def _makespan(chunks: list[list[Job]], workers: int) -> float:
    free = [0.0] * workers  # list scheduling in queue order, as the workers pull chunks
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


# ---------------------------------------------------------------- deadlines and failures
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


def crash_record(tid: str, seed: int, why: str) -> dict[str, Any]:
    return failed_record(tid, seed, "worker_crash",
                         f"the worker process died ({why}) during this episode")


def hung_record(tid: str, seed: int, seconds: float) -> dict[str, Any]:
    return failed_record(tid, seed, "worker_hung",
                         f"worker hung: no result for {seconds:g} s (killed)")


# ---------------------------------------------------------------- the worker
class EpisodeRunner:
    """The worker side of both backends: the policy loaded from its spec, the last
    `ENV_CACHE_SIZE` envs (one per task), the build errors of the tasks whose env could not be
    built (each tried once) and `run` for one episode."""

    def __init__(self, policy_spec: str, env_kwargs: dict[str, Any],
                 step_timeout_s: float | None) -> None:
        from dexbench.policies import load_policy

        self.policy = load_policy(policy_spec)
        self.env_kwargs = dict(env_kwargs)
        self.step_timeout_s = step_timeout_s
        self.envs: dict[str, Any] = {}
        self.build_errors: dict[str, str] = {}

    def prepare(self, tid: str) -> int:
        """Build (or reuse) the env of ``tid``; its horizon (the episode's most steps), 0 when it
        cannot be built (`run` then gives build error records)."""
        if tid in self.build_errors:
            return 0
        env = self.envs.pop(tid, None)
        if env is None:
            while len(self.envs) >= ENV_CACHE_SIZE:
                self.envs.pop(next(iter(self.envs))).close()
            env, error = open_env(tid, self.env_kwargs)
            if env is None:
                self.build_errors[tid] = error or "build_error"
                return 0
        self.envs[tid] = env  # most recently used last
        return int(env.horizon)

    def run(self, tid: str, seed: int) -> dict[str, Any]:
        """One episode (the env is built first if `prepare` was not called)."""
        from dexbench.evaluation.episode import run_episode

        if tid not in self.envs:
            self.prepare(tid)
        if tid in self.build_errors:
            return build_error_record(tid, seed, self.build_errors[tid])
        return run_episode(self.envs[tid], self.policy, seed, self.step_timeout_s)

    def close(self) -> None:
        for env in self.envs.values():
            try:
                env.close()
            except Exception:
                pass
        self.envs.clear()


def _worker_main(wid: int, policy_spec: str, env_kwargs: dict[str, Any],
                 step_timeout_s: float | None, jobs: Any, results: Any) -> None:
    """A worker process: chunks from ``jobs`` until a None, messages to ``results``."""
    runner: EpisodeRunner | None = None
    _exit_with_parent()
    try:
        runner = EpisodeRunner(policy_spec, env_kwargs, step_timeout_s)
        results.put(("ready", wid))
        while True:
            item = jobs.get()
            if item is None:
                break
            chunk_id, chunk = item
            results.put(("begin", wid, chunk_id))
            for tid, seed in chunk:
                horizon = runner.prepare(tid)
                results.put(("running", wid, chunk_id, tid, seed, horizon))
                results.put(("episode", wid, chunk_id, runner.run(tid, seed)))
            results.put(("end", wid, chunk_id))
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
def run_parallel(jobs: Sequence[Job], policy_spec: str, env_kwargs: dict[str, Any], workers: int,
                 step_timeout_s: float | None = None,
                 episode_timeout_s: float | None = None) -> Iterator[dict[str, Any]]:
    """Run ``jobs`` in ``workers`` processes; yield each episode record as it finishes.

    A worker silent for longer than `episode_deadline` during an episode is killed and that
    episode recorded as ``worker_hung``.
    """
    import multiprocessing as mp

    ctx = mp.get_context("spawn")
    chunks = plan_chunks(jobs, workers)
    n_workers = max(1, min(workers, len(chunks)))
    job_q, res_q = ctx.Queue(), ctx.Queue()
    pending: dict[int, list[Job]] = {}  # chunk id -> episodes not yet reported
    for cid, chunk in enumerate(chunks):
        pending[cid] = list(chunk)
        job_q.put((cid, chunk))
    procs: dict[int, Any] = {}
    current: dict[int, int | None] = {}  # worker -> chunk it runs
    running: dict[int, tuple[Job, float | None, float]] = {}  # worker -> (episode, limit, t0)
    hung: dict[int, float] = {}  # workers killed as hung -> the limit they overran
    exited: set[int] = set()
    next_cid = len(chunks)
    restarts = 0

    def start(wid: int) -> None:
        p = ctx.Process(target=_worker_main, name=f"dexbench-worker-{wid}", daemon=True,
                        args=(wid, policy_spec, env_kwargs, step_timeout_s, job_q, res_q))
        with _single_threaded_children():
            p.start()
        procs[wid], current[wid] = p, None

    remaining = len(jobs)
    seen: set[Job] = set()
    ready: set[int] = set()  # workers that started (imported dexbench, loaded the policy)

    def handle(msg: tuple) -> dict[str, Any] | None:
        """Book-keeping for one worker message; the record to yield, if any."""
        nonlocal remaining
        kind, wid = msg[0], msg[1]
        if kind == "ready":
            ready.add(wid)
        elif kind == "begin":
            current[wid] = msg[2]
        elif kind == "running":
            limit = episode_deadline(msg[5], step_timeout_s, episode_timeout_s)
            running[wid] = ((msg[3], int(msg[4])), limit, time.monotonic())
        elif kind == "episode":
            running.pop(wid, None)
            rec = msg[3]
            key = (rec["task_id"], int(rec["seed"]))
            chunk = pending.get(msg[2], [])
            if key in chunk:
                chunk.remove(key)
            if key not in seen:
                seen.add(key)
                remaining -= 1
                return rec
        elif kind == "end":
            pending.pop(msg[2], None)
            current[wid] = None
        elif kind == "fatal":
            raise WorkerError(f"worker {wid}: {msg[2]}", msg[3])
        elif kind == "exit":
            exited.add(wid)
        return None

    def watchdog() -> None:
        """Kill the workers that overran their episode's deadline (they are then dead)."""
        now = time.monotonic()
        for wid, (_, limit, t0) in list(running.items()):
            p = procs[wid]
            if limit is not None and now - t0 > limit and wid not in hung and p.is_alive():
                hung[wid] = limit
                p.kill()  # SIGKILL: a worker stuck in native code or blocking signals ignores less
                p.join(timeout=5)

    try:
        for wid in range(n_workers):
            start(wid)
        last_check = time.monotonic()
        while remaining:
            try:
                msg = res_q.get(timeout=0.25)
            except queue.Empty:
                msg = None
            if msg is not None:
                rec = handle(msg)
                if rec is not None:
                    yield rec
                if time.monotonic() - last_check < 1.0:
                    continue
            last_check = time.monotonic()
            watchdog()
            dead = [w for w, p in procs.items() if w not in exited and not p.is_alive()]
            if not dead:
                continue
            while True:  # what the dead sent before dying is in the pipe already: read it first
                try:
                    msg = res_q.get(timeout=0.05)
                except queue.Empty:
                    break
                rec = handle(msg)
                if rec is not None:
                    yield rec
            for wid in dead:
                if wid in exited:
                    continue
                exited.add(wid)  # died without a goodbye: a crash (segfault, OOM kill) or killed
                code = procs[wid].exitcode
                if wid not in ready and wid not in hung:
                    raise WorkerError(
                        f"worker process {wid} exited (code {code}) while starting: if "
                        "evaluate(workers>1) runs from a script, guard the call with `if __name__ "
                        "== '__main__':` (spawned workers import the main module)")
                cid = current.get(wid)
                episode = running.pop(wid, None)
                if cid is not None and pending.get(cid):
                    key: Job | None = None
                    if episode is not None and episode[0] in pending[cid]:
                        key = episode[0]  # the episode it was running
                    elif wid not in hung:
                        key = pending[cid][0]  # died between episodes (building an env)
                    if key is not None:  # (a hung worker whose result came after all: none)
                        pending[cid].remove(key)
                        if key not in seen:
                            seen.add(key)
                            remaining -= 1
                            yield (hung_record(*key, hung[wid]) if wid in hung
                                   else crash_record(*key, f"exit code {code}"))
                    if pending[cid]:
                        pending[next_cid] = pending.pop(cid)
                        job_q.put((next_cid, pending[next_cid]))
                        next_cid += 1
                if remaining:
                    if wid not in hung:
                        restarts += 1
                        if restarts > MAX_RESTARTS:
                            raise WorkerError(f"{restarts} worker processes died (last exit code "
                                              f"{code}): run with workers=1 to see why")
                    start(max(procs) + 1)
    finally:
        for _ in procs:
            try:
                job_q.put(None)
            except (OSError, ValueError):
                pass
        for p in procs.values():
            p.join(timeout=5 if remaining == 0 else 0.5)
        for p in procs.values():
            if p.is_alive():
                p.terminate()
                p.join(timeout=5)
        job_q.cancel_join_thread()
        job_q.close()
        res_q.close()
