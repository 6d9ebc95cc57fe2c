"""Run a policy on tasks for a number of seeded episodes and summarise the metrics.

Episode i of a task uses seed ``seed + i``. A policy that raises, or whose action the env rejects
(wrong shape, NaN: `dexbench.errors.ActionError`), fails that episode only: it is recorded with
its reason, the env's metrics up to that point and success counted as 0, and evaluation goes on.
With ``step_timeout_s``, a ``policy.act`` call slower than that fails its episode the same way
(reason ``policy_timeout``). A task whose env cannot be built (`open_env`: ``make_env`` raised)
fails each of its episodes (`build_error_record`, reason ``build_error``); the other tasks run.
Every record carries its task's ``fingerprint`` and ``object_mesh`` from the built env
(`dexbench.evaluation.provenance.env_info`; None without an env).

Episodes are independent (``env.reset(seed=...)`` and ``policy.reset(task_info)`` every time), so
`evaluate` may run them in worker processes (``workers``: `dexbench.evaluation.parallel`) or on
Ray actors (``backend="ray"``: `dexbench.evaluation.ray_backend`), store
each one as it finishes (``store``: `dexbench.evaluation.store`) and skip the stored ones when
resumed; the records come back in the canonical (task, seed) order whatever ran where.
"""

from __future__ import annotations

import json
import math
import numbers
import shutil
import signal
import sys
import threading
import time
import warnings
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any, TextIO

import numpy as np

from dexbench.errors import ActionError, UnknownTaskError
from dexbench.evaluation.provenance import env_info, tasks_info
from dexbench.evaluation.summary import (
    columns_for,
    episode_text,
    is_failed,
    success_keys,
    summarise,
)
from dexbench.timing import CONTROL_HZ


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


def task_info(env: Any, seed: int | None = None) -> dict[str, Any]:
    """What a policy's ``reset`` receives for ``env`` (a `DexEnv`)."""
    return {
        "task_id": env.task_id,
        "observation_space": env.observation_space,
        "action_space": env.action_space,
        "control_hz": int(round(1.0 / env.control_dt)) if env.control_dt else CONTROL_HZ,
        "horizon": int(env.horizon),
        "obs_layout": dict(env.obs_layout),
        "reference_actions": env.reference_actions.copy(),
        "action_mode": env.action_mode,
        "seed": seed,
    }


def _partial_metrics(env: Any) -> dict[str, float]:
    """Metrics of an episode the evaluator stopped (a policy or action error): the env's, scored
    over the whole horizon (the frames not reached count as failures, `dexbench.metrics.horizon`),
    with the family's success metrics 0."""
    try:
        metrics = dict(env.episode_metrics())
    except Exception:  # the record may be unusable; report what we can
        metrics = {key: float("nan") for key in columns_for([env.task_id])}
    for key in (*success_keys(env.family.name), env.family.success_key):
        metrics[key] = 0.0
    return metrics


def _with_success(env: Any, metrics: dict[str, float]) -> dict[str, float]:
    metrics["success"] = float(metrics.get(env.family.success_key, math.nan))
    return metrics


# ---------------------------------------------------------------- the step deadline
class PolicyTimeout(BaseException):
    """Raised inside ``policy.act`` by `StepDeadline` (a BaseException, so that a policy's own
    ``except Exception`` does not swallow it)."""


_warned_no_alarm = False


class StepDeadline:
    """Limits each ``policy.act`` call to ``seconds`` (None: no limit).

    Uses ``signal.setitimer`` (SIGALRM), which needs the main thread of the process that runs the
    episode (the evaluating process, or a worker's). Elsewhere (another thread, no SIGALRM) it
    falls back, with one warning, to timing the call: a slow call that returns is still a timeout,
    but a call that never returns cannot be interrupted. A call busy in native code is stopped
    when it returns to Python.
    """

    def __init__(self, seconds: float | None) -> None:
        self.seconds = float(seconds) if seconds else None
        self._signals = False
        self._armed = False
        self._old: Any = None
        self._t0 = 0.0

    def __enter__(self) -> StepDeadline:
        global _warned_no_alarm
        if self.seconds is None:
            return self
        if hasattr(signal, "setitimer") and threading.current_thread() is threading.main_thread():
            self._old = signal.signal(signal.SIGALRM, self._fire)
            self._signals = True
        elif not _warned_no_alarm:
            _warned_no_alarm = True
            warnings.warn("step_timeout_s: SIGALRM is unavailable here (not the main thread, or "
                          "no setitimer); slow steps are detected only once they return",
                          RuntimeWarning, stacklevel=3)
        return self

    def __exit__(self, *exc: object) -> None:
        if self._signals:
            self._armed = False
            signal.setitimer(signal.ITIMER_REAL, 0)
            signal.signal(signal.SIGALRM, self._old if self._old is not None else signal.SIG_DFL)
            self._signals = False

    def _fire(self, signum: int, frame: Any) -> None:
        if self._armed:  # a signal handled after disarm() is ignored: the call returned in time
            self._armed = False
            raise PolicyTimeout

    def arm(self) -> None:
        """Start timing one call."""
        if self.seconds is None:
            return
        self._t0 = time.perf_counter()
        if self._signals:
            self._armed = True
            signal.setitimer(signal.ITIMER_REAL, self.seconds)

    def disarm(self) -> None:
        """Stop the timer; `PolicyTimeout` if the call took longer than the limit anyway."""
        if self.seconds is None:
            return
        if self._signals:
            self._armed = False
            signal.setitimer(signal.ITIMER_REAL, 0)
        if time.perf_counter() - self._t0 > self.seconds:
            raise PolicyTimeout


# ---------------------------------------------------------------- privilege
#: Env options that give the policy privileged help (the reference oracle teleports the objects).
PRIVILEGED_ENV_KWARGS = ("teleport_object",)


def has_simulator_access(policy: Any) -> bool:
    """Whether `run_episode` hands ``policy`` the simulator (``task_info["env"]``): it (or its
    class) declares ``privileged = True``."""
    return bool(getattr(policy, "privileged", False) or getattr(type(policy), "privileged", False))


def run_is_privileged(policy: Any, env_kwargs: dict[str, Any]) -> bool:
    """Whether a run of ``policy`` with ``env_kwargs`` is privileged: the policy gets the
    simulator, or an env option in `PRIVILEGED_ENV_KWARGS` is on. Recorded as
    ``config["privileged"]`` whatever the policy spec string says."""
    return has_simulator_access(policy) or any(env_kwargs.get(k) for k in PRIVILEGED_ENV_KWARGS)


def _spec_policy(policy_spec: str) -> Any:
    """The built-in policy class a spec names (None for other specs): for a config made without
    a loaded policy (``dexbench certify``'s report)."""
    from dexbench.policies.baselines import BASELINES

    return BASELINES.get(policy_spec.strip())


def run_episode(env: Any, policy: Any, seed: int,
                step_timeout_s: float | None = None) -> dict[str, Any]:
    """One episode of ``policy`` on ``env``; failures are returned in the record, not raised."""
    t0 = time.perf_counter()
    obs, _ = env.reset(seed=seed)
    steps, ret = 0, 0.0
    error: str | None = None
    reason: str | None = None
    metrics: dict[str, float] | None = None
    try:
        if callable(getattr(policy, "reset", None)):
            info = task_info(env, seed)
            if has_simulator_access(policy):  # e.g. the oracle: it plans on the physics
                info["env"] = env
            policy.reset(info)
    except Exception as exc:
        error, reason = f"policy.reset raised {type(exc).__name__}: {exc}", "policy_error"
    with StepDeadline(step_timeout_s) as deadline:
        while error is None:
            try:
                deadline.arm()
                try:
                    action = policy.act(obs)
                finally:
                    deadline.disarm()
            except PolicyTimeout:
                error = (f"policy.act took longer than step_timeout_s={step_timeout_s:g} s at "
                         f"step {steps}")
                reason = "policy_timeout"
                break
            except Exception as exc:
                error = f"policy.act raised {type(exc).__name__} at step {steps}: {exc}"
                reason = "policy_error"
                break
            try:
                obs, reward, terminated, truncated, info = env.step(action)
            except ActionError as exc:
                error, reason = f"invalid action at step {steps}: {exc}", "action_error"
                break
            except Exception as exc:  # e.g. an action numpy cannot convert
                error = f"env.step raised {type(exc).__name__} at step {steps}: {exc}"
                reason = "action_error"
                break
            steps += 1
            ret += float(reward)
            if terminated or truncated:
                metrics = dict(info["episode_metrics"])
                reason = info.get("terminated_reason", "terminated" if terminated else "horizon")
                break
    if metrics is None:
        metrics = _partial_metrics(env)
    metrics = _with_success(env, metrics)
    return {
        "task_id": env.task_id,
        "seed": int(seed),
        "steps": steps,
        "return": ret,
        "wall_time_s": time.perf_counter() - t0,
        "terminated_reason": reason,
        "metrics": metrics,
        "error": error,
        **env_info(env),
    }


# ---------------------------------------------------------------- failure records
def failed_record(tid: str, seed: int, reason: str, error: str) -> dict[str, Any]:
    """The record of an episode that has no env-side record (its env could not be built, its
    worker died or hung): no steps, its family's summary metrics NaN, its family's success metrics
    and ``success`` 0 (every summary metric for an id of no known family), no task fingerprint."""
    from dexbench.evaluation.summary import family_of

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


def open_env(tid: str, env_kwargs: dict[str, Any]) -> tuple[Any, str | None]:
    """``(env, None)``, or ``(None, build error message)`` when ``make_env`` raises."""
    from dexbench.tasks.factory import make_env

    try:
        return make_env(tid, **env_kwargs), None
    except Exception as exc:  # AssetError, DataRootError, OSError, ...: the task fails, not the run
        return None, build_error_message(exc)


# ---------------------------------------------------------------- progress
class ConsoleProgress:
    """Progress of an evaluation on ``stream`` (stdout by default).

    On a terminal: one line redrawn in place — episodes done/total, ETA, the running success rate
    (mean of the finished episodes' ``metrics["success"]``, the family's success metric, NaN
    ignored) and the latest episode; failed episodes are also printed as lines of their own.
    Elsewhere (a pipe, a log file): ``line(record)`` for every finished episode (by default the
    task, seed, success, the family's own columns (`episode_text`), steps and end reason). `evaluate` calls
    ``begin(total, stored_records)`` before the first episode and ``end()`` after the last.
    """

    def __init__(self, line: Callable[[dict[str, Any]], None] | None = None,
                 stream: TextIO | None = None, tty: bool | None = None) -> None:
        self.stream = stream if stream is not None else sys.stdout
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)()) if tty is None else tty
        self.line = line or self._plain_line
        self.total = self.done = self.new = 0
        self.successes: list[float] = []
        self.t0 = time.perf_counter()
        self._drawn = False

    def _plain_line(self, rec: dict[str, Any]) -> None:
        family = episode_text(rec["task_id"], rec["metrics"], skip=1)  # success is its first
        text = (f"{rec['task_id']}  seed={rec['seed']}  "
                f"success={_fmt_num(rec['metrics'].get('success'), 0)}  "
                + (f"{family}  " if family else "")
                + f"steps={rec['steps']}  ({rec['terminated_reason']})")
        if is_failed(rec):
            text += f"  FAILED: {rec['error'] or rec['terminated_reason']}"
        print(text, file=self.stream, flush=True)

    def begin(self, total: int, already: Iterable[dict[str, Any]] = ()) -> None:
        already = list(already)
        self.total, self.done, self.new = total, len(already), 0
        self.successes = [float(r["metrics"].get("success", math.nan)) for r in already]
        self.t0 = time.perf_counter()
        if already:
            print(f"resuming: {len(already)} of {total} episodes already in the store",
                  file=self.stream, flush=True)
        if self.tty:
            self._draw(None)

    def __call__(self, rec: dict[str, Any]) -> None:
        self.done += 1
        self.new += 1
        self.successes.append(float(rec["metrics"].get("success", math.nan)))
        if not self.tty:
            self.line(rec)
            return
        if is_failed(rec):  # keep failures visible above the status line
            self.stream.write("\r\x1b[K")
            self.stream.flush()
            self.line(rec)
        self._draw(rec)

    def status(self, rec: dict[str, Any] | None = None) -> str:
        """The one-line status (what a terminal shows)."""
        total = max(self.total, self.done)
        pct = 100.0 * self.done / total if total else 100.0
        eta = "?"
        if self.new:
            eta = _fmt_duration((time.perf_counter() - self.t0) / self.new * (total - self.done))
        vals = [v for v in self.successes if math.isfinite(v)]
        rate = f"{sum(vals) / len(vals):.2f}" if vals else "-"
        text = f"{self.done}/{total} episodes ({pct:.0f}%)  ETA {eta}  success {rate}"
        if rec is not None:
            text += f"  last: {rec['task_id'].split('/', 1)[-1]} seed={rec['seed']}"
        return text

    def _draw(self, rec: dict[str, Any] | None) -> None:
        width = shutil.get_terminal_size((100, 20)).columns - 1
        self.stream.write("\r" + self.status(rec)[:max(width, 20)] + "\x1b[K")
        self.stream.flush()
        self._drawn = True

    def end(self) -> None:
        if self.tty and self._drawn:
            self.stream.write("\n")
            self.stream.flush()
            self._drawn = False


def _fmt_num(value: Any, digits: int) -> str:
    if value is None or not math.isfinite(float(value)):
        return "-"
    return f"{float(value):.{digits}f}"


def _fmt_duration(seconds: float) -> str:
    seconds = max(0, int(round(seconds)))
    h, rem = divmod(seconds, 3600)
    m, s = divmod(rem, 60)
    return f"{h}h{m:02d}m" if h else (f"{m}m{s:02d}s" if m else f"{s}s")


# ---------------------------------------------------------------- evaluate
def run_config(ids: list[str], policy_spec: str, episodes: int, seed: int,
               env_kwargs: dict | None, suite: Any, policy: Any, *,
               step_timeout_s: float | None = None, episode_timeout_s: float | None = None,
               backend: str = "local") -> dict[str, Any]:
    """The ``config`` block of an evaluation report (what `evaluate` records for its run), with
    the ``provenance`` of this machine and software (`dexbench.evaluation.provenance.describe`;
    its ``tasks`` block is filled by `evaluate` from the episode records). ``privileged``:
    `run_is_privileged` (``policy`` None: the built-in policy ``policy_spec`` names, if any)."""
    from dexbench import __version__
    from dexbench.evaluation.provenance import describe
    from dexbench.evaluation.store import policy_hash

    if policy is None:
        policy = _spec_policy(policy_spec)
    kwargs = {**dict(env_kwargs or {}), **getattr(policy, "env_kwargs", {})}
    if suite is not None and not isinstance(suite, dict):
        suite = {"name": suite.name, "version": int(suite.version)}
    return {"tasks": list(ids), "policy": policy_spec, "episodes": episodes, "seed": seed,
            "env_kwargs": kwargs, "dexbench_version": __version__, "suite": suite,
            "policy_hash": policy_hash(policy_spec), "step_timeout_s": step_timeout_s,
            "episode_timeout_s": episode_timeout_s, "backend": backend,
            "privileged": run_is_privileged(policy, kwargs), "provenance": describe(ids)}


def check_env_kwargs(env_kwargs: dict[str, Any]) -> None:
    """Usage errors in the env options (a bad reward spec, action mode or a non-bool boolean
    option: `dexbench.tasks.options`), before any env is built: a task that then fails to build
    is a task failure, not a bad argument."""
    from dexbench.tasks.options import check_env_options

    check_env_options(env_kwargs)
    mode = env_kwargs.get("action_mode", "absolute")
    if mode not in ("absolute", "residual"):
        raise ValueError(f"action_mode={mode!r}: use 'absolute' or 'residual'")


def check_fingerprint(rec: dict[str, Any], stored: dict[str, Any]) -> None:
    """`StoreError` when a resumed run's new episode ran another definition of its task than the
    stored episodes (``stored``: `tasks_info` of the stored records); unknown (None) matches."""
    from dexbench.evaluation.store import StoreError

    old = (stored.get(rec["task_id"]) or {}).get("fingerprint")
    new = rec.get("fingerprint")
    if old is not None and new is not None and old != new:
        raise StoreError(f"--resume: {rec['task_id']} is no longer the task the stored episodes "
                         f"ran (fingerprint {old[:12]}… now {new[:12]}…: its definition or data "
                         "changed): start a new run (drop --resume, or use another --store)")


def evaluate(
    task_ids: list[str],
    policy_spec: str,
    episodes: int,
    seed: int,
    env_kwargs: dict | None = None,
    progress: Callable[[dict[str, Any]], None] | None = None,
    *,
    store: str | Path | None = None,
    resume: bool = False,
    workers: int = 1,
    step_timeout_s: float | None = None,
    suite: Any = None,
    backend: str = "local",
    episode_timeout_s: float | None = None,
    ray_address: str | None = None,
) -> dict[str, Any]:
    """Evaluate ``policy_spec`` on ``task_ids``: ``{"config", "episodes", "summary"}`` (plus
    ``"run_id"`` and ``"store"`` with a store).

    Ids and the policy spec are checked before any episode runs. ``progress`` is called with each
    episode record as it completes (and, where it has them, ``progress.begin(total,
    stored_records)`` first and ``progress.end()`` last: see `ConsoleProgress`).

    ``store``: a SQLite results file (`dexbench.evaluation.store.ResultsStore`); each episode is
    committed as it finishes. ``resume``: continue the latest run in ``store`` with the same
    config (tasks, policy spec and hash, episodes, seed, env kwargs, step timeout, suite, dexbench
    version), running only the missing episodes; the result holds them all, as an uninterrupted
    run's would. ``workers``: run episodes in that many processes
    (`dexbench.evaluation.parallel`); the records are the same as with one. ``step_timeout_s``: a
    ``policy.act`` call slower than this fails its episode (``policy_timeout``). ``suite``: the
    `dexbench.suites.Suite` (or ``{"name", "version"}``) the tasks come from, recorded with the run.

    ``backend``: ``"local"`` (this process, or ``workers`` processes) or ``"ray"`` (``workers``
    Ray actors: on the cluster at ``ray_address`` / ``RAY_ADDRESS``, else a local instance; the
    same records). ``episode_timeout_s``: the deadline after which a silent worker counts as hung,
    is killed and its episode fails (``worker_hung``); by default ``step_timeout_s`` × the task's
    horizon plus a margin, or none without ``step_timeout_s`` (`dexbench.evaluation.parallel.
    episode_deadline`). Only a separate worker can be killed: with ``workers=1``, an
    ``episode_timeout_s`` runs the episodes in one worker process. Neither ``backend`` nor
    ``episode_timeout_s`` changes a completed episode's record, so neither is part of the run
    config that ``resume`` matches (both are in the result's ``config``).

    Failures never stop the run: a *failed episode* is one with an error — a build error (the
    task's env could not be built: every episode of that task is recorded with
    ``terminated_reason="build_error"``, ``error="build_error: <message>"``, 0 steps, return 0,
    success 0), a policy error or timeout, an action error, a worker crash or hang — or one that
    ended in a physics error (``terminated_reason="physics_error"``, no ``error``): see
    `dexbench.evaluation.summary.is_failed`. An unsuccessful episode (success 0, no error) is not
    a failed one. ``summary["failed_episodes"]`` counts them (and each block's ``n_failed``).
    Unknown task ids, a bad policy spec or a bad reward spec are still rejected before any
    episode runs.

    ``config["privileged"]`` is True when the policy received the simulator (it declares
    ``privileged = True``: `has_simulator_access`) or a privileged env option was on
    (`PRIVILEGED_ENV_KWARGS`), whatever its spec string; the leaderboard files such runs only as
    ``policy_type: privileged``.

    ``config["provenance"]`` says where the result came from (versions, git commit, CPU, threads,
    OS: `dexbench.evaluation.provenance`) and, in ``provenance["tasks"]``, each task's
    ``fingerprint`` and ``object_mesh`` as the episode records (fields of the same names) report
    them from the built env. The provenance is not part of the config ``resume`` matches, but a
    resumed run whose new episode of a task reports another fingerprint than that task's stored
    episodes stops with a `StoreError` (the episode is not stored).
    """
    from dexbench.evaluation.store import ResultsStore
    from dexbench.policies import load_policy

    if episodes < 1:
        raise ValueError(f"episodes={episodes}: run at least 1 episode")
    if isinstance(seed, bool) or not isinstance(seed, numbers.Integral) or seed < 0:
        raise ValueError(f"seed={seed!r}: seeds are integers >= 0")
    if int(workers) < 1:
        raise ValueError(f"workers={workers}: use at least 1 worker")
    if int(workers) > 1 and policy_spec.strip().startswith("tcp://"):
        raise ValueError(f"{policy_spec}: a policy server serves one client at a time, so it "
                         "cannot feed several workers: use --workers 1 (or one server per worker)")
    if step_timeout_s is not None and not step_timeout_s > 0:
        raise ValueError(f"step_timeout_s={step_timeout_s}: give a positive number of seconds")
    if resume and store is None:
        raise ValueError("resume=True needs a store (the results file to resume)")
    if backend not in ("local", "ray"):
        raise ValueError(f"backend={backend!r}: use 'local' or 'ray'")
    if episode_timeout_s is not None and not episode_timeout_s > 0:
        raise ValueError(f"episode_timeout_s={episode_timeout_s}: give a positive number of seconds")
    if backend == "ray":
        from dexbench.evaluation.ray_backend import import_ray

        import_ray()  # before any work: a missing extra is a one-line error
    ids = normalise_task_ids(task_ids)
    if not ids:
        raise UnknownTaskError("no tasks to evaluate: pass at least one task id")
    policy = load_policy(policy_spec)
    check_env_kwargs({**dict(env_kwargs or {}), **getattr(policy, "env_kwargs", {})})
    config = run_config(ids, policy_spec, episodes, seed, env_kwargs, suite, policy,
                        step_timeout_s=step_timeout_s, episode_timeout_s=episode_timeout_s,
                        backend=backend)
    kwargs = config["env_kwargs"]
    jobs = [(tid, seed + i) for tid in ids for i in range(episodes)]
    results: dict[tuple[str, int], dict[str, Any]] = {}
    db = ResultsStore(store) if store is not None else None
    run_id: int | None = None
    try:
        if db is not None:
            run_id = db.start_run(config, resume=resume)
            wanted = set(jobs)
            for rec in db.episodes(run_id):
                if (rec["task_id"], rec["seed"]) in wanted:
                    results[(rec["task_id"], rec["seed"])] = rec
        stored = tasks_info(results.values())
        pending = [job for job in jobs if job not in results]
        if callable(getattr(progress, "begin", None)):
            progress.begin(len(jobs), [results[j] for j in jobs if j in results])

        def finished(rec: dict[str, Any]) -> None:
            check_fingerprint(rec, stored)
            results[(rec["task_id"], rec["seed"])] = rec
            if db is not None:
                db.add_episode(run_id, rec, episode_index=rec["seed"] - seed)
            if progress is not None:
                progress(rec)

        if backend == "ray" and pending:
            from dexbench.evaluation.ray_backend import run_ray

            for rec in run_ray(pending, policy_spec, kwargs, int(workers), step_timeout_s,
                               episode_timeout_s, ray_address):
                finished(rec)
        elif (int(workers) > 1 and len(pending) > 1) or (episode_timeout_s is not None and pending):
            from dexbench.evaluation.parallel import run_parallel

            for rec in run_parallel(pending, policy_spec, kwargs, int(workers), step_timeout_s,
                                    episode_timeout_s):
                finished(rec)
        else:
            _run_sequential(pending, policy, kwargs, step_timeout_s, finished)
    finally:
        if db is not None:
            db.close()
        if callable(getattr(progress, "end", None)):
            progress.end()
    out = make_report(config, [results[job] for job in jobs])
    if db is not None:
        out["run_id"], out["store"] = run_id, str(store)
    return out


def make_report(config: dict[str, Any], records: list[dict[str, Any]]) -> dict[str, Any]:
    """``{"config", "episodes", "summary"}`` of a run: ``config`` (from `run_config`) with its
    ``provenance["tasks"]`` filled from the records (`tasks_info`), and the summary."""
    config["provenance"]["tasks"] = tasks_info(records, config["tasks"])
    return {"config": config, "episodes": records, "summary": summarise(records)}


def _run_sequential(jobs: list[tuple[str, int]], policy: Any, env_kwargs: dict[str, Any],
                    step_timeout_s: float | None,
                    finished: Callable[[dict[str, Any]], None]) -> None:
    """Run ``jobs`` ((task, seed), grouped by task) in this process, one env at a time; a task
    whose env cannot be built gets a `build_error_record` per episode."""
    env, env_task, error = None, None, None
    try:
        for tid, ep_seed in jobs:
            if tid != env_task:
                if env is not None:
                    env.close()
                env, env_task = None, tid
                env, error = open_env(tid, env_kwargs)
            if env is None:
                finished(build_error_record(tid, ep_seed, error or "build_error"))
            else:
                finished(run_episode(env, policy, ep_seed, step_timeout_s))
    finally:
        if env is not None:
            env.close()


# ---------------------------------------------------------------- JSON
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
