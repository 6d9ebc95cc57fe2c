"""Run a policy on tasks for a number of seeded episodes and summarise the metrics (`evaluate`).

Episode i of a task uses seed ``seed + i``. Ids and the policy spec are checked before any
episode runs. ``progress`` is called with each episode record as it completes (and, where it has
them, ``progress.begin(total, stored_records)`` first and ``progress.end()`` last: see
`dexbench.evaluation.progress.ConsoleProgress`).

``store``: a SQLite results file (`dexbench.evaluation.store.ResultsStore`); each episode is
committed as it finishes. ``resume``: continue the latest run in ``store`` with the same config
(tasks, policy spec and hash, episodes, seed, env kwargs, step timeout, suite, dexbench version),
running only the missing episodes; the result holds them all, as an uninterrupted run's would.
``workers``: run episodes in that many processes (`dexbench.evaluation.parallel`); the records
are the same as with one. ``step_timeout_s``: a ``policy.act`` call slower than this fails its
episode (``policy_timeout``). ``suite``: the `dexbench.suites.Suite` (or ``{"name", "version"}``)
the tasks come from, recorded with the run. ``batch``: in this process (one worker), run that many
episodes of a task in lockstep, the physics of all of them on a thread pool
(`dexbench.evaluation.episode.run_episodes`; one env and one policy instance per episode of the
batch); the records are the same as one at a time, so the batch is not part of the run config.

``backend``: ``"local"`` (this process, or ``workers`` processes) or ``"ray"`` (``workers`` Ray
actors: on the cluster at ``ray_address`` / ``RAY_ADDRESS``, else a local instance; the same
records: `dexbench.evaluation.ray_backend`). Both worker backends run on one episode scheduler
(`dexbench.evaluation.scheduler`). ``episode_timeout_s``: the deadline after which a silent
worker counts as hung, is killed and its episode fails (``worker_hung``); by default
``step_timeout_s`` × the task's horizon plus a margin, or none without ``step_timeout_s``
(`dexbench.evaluation.scheduler.episode_deadline`). Only a separate worker can be killed: with
``workers=1``, an ``episode_timeout_s`` runs the episodes in one worker process. Neither
``backend`` nor ``episode_timeout_s`` changes a completed episode's record, so neither is part of
the run config that ``resume`` matches (both are in the result's ``config``). Episodes are
independent (``env.reset(seed=...)`` and ``policy.reset(task_info)`` every time), so the records
come back in the canonical (task, seed) order whatever ran where.

Failures never stop the run: a *failed episode* is one with an error — a build error (the task's
env could not be built, `dexbench.evaluation.episode.open_env`: every episode of that task is
recorded with ``terminated_reason="build_error"``, ``error="build_error: <message>"``, 0 steps,
return 0, success 0), a policy error or timeout, an action error (`dexbench.evaluation.episode`),
a worker crash or hang — or one that ended in a physics error (``terminated_reason=
"physics_error"``, no ``error``): see `dexbench.evaluation.summary.is_failed`. An unsuccessful
episode (success 0, no error) is not a failed one. ``summary["failed_episodes"]`` counts them
(and each block's ``n_failed``). Unknown task ids, a bad policy spec or a bad reward spec are
still rejected before any episode runs.

``config["privileged"]`` is True when the policy received the simulator (it declares
``privileged = True``) or a privileged env option was on, whatever its spec string
(`dexbench.evaluation.privilege`); the leaderboard files such runs only as ``policy_type:
privileged``.

``config["provenance"]`` says where the result came from (versions, git commit, CPU, threads, OS:
`dexbench.evaluation.provenance`) and, in ``provenance["tasks"]``, each task's ``fingerprint`` and
``object_mesh`` as the episode records (fields of the same names) report them from the built env.
The provenance is not part of the config ``resume`` matches, but a resumed run whose new episode
of a task reports another fingerprint than that task's stored episodes stops with a `StoreError`
(the episode is not stored).
"""

from __future__ import annotations

import contextlib
import numbers
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

from dexbench.errors import DexBenchError, UnknownTaskError
from dexbench.evaluation.episode import open_env, run_episodes
from dexbench.evaluation.privilege import run_is_privileged
from dexbench.evaluation.provenance import tasks_info
from dexbench.evaluation.records import build_error_record
from dexbench.evaluation.summary import summarise
from dexbench.evaluation.task_ids import normalise_task_ids

Job = tuple[str, int]  # (task id, seed)
Finished = Callable[[dict[str, Any]], None]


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
    batch: int = 1,
) -> dict[str, Any]:
    """Evaluate ``policy_spec`` on ``task_ids``: ``{"config", "episodes", "summary"}`` (plus
    ``"run_id"`` and ``"store"`` with a store). The arguments, what a failed episode is, resuming
    and the ``config`` are described in the module docstring (`dexbench.evaluation.runner`)."""
    from dexbench.evaluation.store import ResultsStore
    from dexbench.policies import load_policy

    check_arguments(policy_spec, episodes, seed, workers=workers, step_timeout_s=step_timeout_s,
                    resume=resume, store=store, backend=backend,
                    episode_timeout_s=episode_timeout_s, batch=batch)
    ids = normalise_task_ids(task_ids)
    if not ids:
        raise UnknownTaskError("no tasks to evaluate: pass at least one task id")
    policy = load_policy(policy_spec)
    check_env_kwargs({**dict(env_kwargs or {}), **getattr(policy, "env_kwargs", {})})
    config = run_config(ids, policy_spec, episodes, seed, env_kwargs, suite, policy,
                        step_timeout_s=step_timeout_s, episode_timeout_s=episode_timeout_s,
                        backend=backend)
    jobs = [(tid, seed + i) for tid in ids for i in range(episodes)]
    db = ResultsStore(store) if store is not None else None
    run_id: int | None = None
    try:
        if db is not None:
            run_id = db.start_run(config, resume=resume)
        results = _stored_results(db, run_id, jobs)
        if callable(getattr(progress, "begin", None)):
            progress.begin(len(jobs), [results[j] for j in jobs if j in results])
        finished = _Recorder(results, db, run_id, seed, progress)
        _run_jobs([job for job in jobs if job not in results], policy_spec, policy,
                  config["env_kwargs"], finished, workers=int(workers),
                  step_timeout_s=step_timeout_s, backend=backend,
                  episode_timeout_s=episode_timeout_s, ray_address=ray_address, batch=batch)
    finally:
        if db is not None:
            db.close()
        if callable(getattr(progress, "end", None)):
            progress.end()
    out = make_report(config, [results[job] for job in jobs])
    if db is not None:
        out["run_id"], out["store"] = run_id, str(store)
    return out


# ---------------------------------------------------------------- checks
def check_arguments(policy_spec: str, episodes: int, seed: int, *, workers: int,
                    step_timeout_s: float | None, resume: bool, store: Any, backend: str,
                    episode_timeout_s: float | None, batch: int = 1) -> None:
    """`evaluate`'s usage errors that need no task or policy: `ValueError` (a `DexBenchError`
    when the Ray backend's extra is missing), before any work."""
    if episodes < 1:
        raise ValueError(f"episodes={episodes}: run at least 1 episode")
    if isinstance(seed, bool) or not isinstance(seed, numbers.Integral) or seed < 0:
        raise ValueError(f"seed={seed!r}: seeds are integers >= 0")
    if int(workers) < 1:
        raise ValueError(f"workers={workers}: use at least 1 worker")
    if isinstance(batch, bool) or not isinstance(batch, numbers.Integral) or batch < 1:
        raise ValueError(f"batch={batch!r}: run at least 1 episode at a time")
    if int(batch) > 1 and policy_spec.strip().startswith("tcp://"):
        raise ValueError(f"{policy_spec}: a policy server serves one episode at a time: use "
                         "--batch 1")
    if int(workers) > 1 and policy_spec.strip().startswith("tcp://"):
        raise ValueError(f"{policy_spec}: a policy server serves one client at a time, so it "
                         "cannot feed several workers: use --workers 1 (or one server per worker)")
    if step_timeout_s is not None and not step_timeout_s > 0:
        raise ValueError(f"step_timeout_s={step_timeout_s}: give a positive number of seconds")
    check_resume(resume, store)
    if backend not in ("local", "ray"):
        raise ValueError(f"backend={backend!r}: use 'local' or 'ray'")
    if episode_timeout_s is not None and not episode_timeout_s > 0:
        raise ValueError(f"episode_timeout_s={episode_timeout_s}: give a positive number of seconds")
    if backend == "ray":
        from dexbench.evaluation.ray_backend import import_ray

        import_ray()  # before any work: a missing extra is a one-line error


def check_resume(resume: bool, store: Any, *, cli: bool = False) -> None:
    """Resuming needs a store (the results file to resume): `ValueError`, or with ``cli`` a
    `DexBenchError` in the command line's words (``dexbench evaluate`` checks it first)."""
    if resume and store is None:
        if cli:
            raise DexBenchError("--resume needs --store DB (the results file to resume)")
        raise ValueError("resume=True needs a store (the results file to resume)")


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


# ---------------------------------------------------------------- the config and the report
def _spec_policy(policy_spec: str) -> Any:
    """The built-in policy class a spec names (None for other specs): for a config made without
    a loaded policy (``dexbench certify``'s report)."""
    from dexbench.policies.baselines import BASELINES

    return BASELINES.get(policy_spec.strip())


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


def make_report(config: dict[str, Any], records: list[dict[str, Any]]) -> dict[str, Any]:
    """``{"config", "episodes", "summary"}`` of a run: ``config`` (from `run_config`) with its
    ``provenance["tasks"]`` filled from the records (`tasks_info`), and the summary."""
    config["provenance"]["tasks"] = tasks_info(records, config["tasks"])
    return {"config": config, "episodes": records, "summary": summarise(records)}


# ---------------------------------------------------------------- running the episodes
def _stored_results(db: Any, run_id: int | None, jobs: list[Job]) -> dict[Job, dict[str, Any]]:
    """The records of ``jobs`` already in the store's run (none without a store)."""
    results: dict[Job, dict[str, Any]] = {}
    if db is not None:
        wanted = set(jobs)
        for rec in db.episodes(run_id):
            if (rec["task_id"], rec["seed"]) in wanted:
                results[(rec["task_id"], rec["seed"])] = rec
    return results


class _Recorder:
    """Where each finished episode goes: checked against the stored episodes' fingerprints
    (`check_fingerprint`), kept in ``results``, committed to the store, passed to ``progress``."""

    def __init__(self, results: dict[Job, dict[str, Any]], db: Any, run_id: int | None,
                 seed: int, progress: Finished | None) -> None:
        self.results, self.db, self.run_id, self.seed = results, db, run_id, seed
        self.progress = progress
        self.stored = tasks_info(results.values())

    def __call__(self, rec: dict[str, Any]) -> None:
        check_fingerprint(rec, self.stored)
        self.results[(rec["task_id"], rec["seed"])] = rec
        if self.db is not None:
            self.db.add_episode(self.run_id, rec, episode_index=rec["seed"] - self.seed)
        if self.progress is not None:
            self.progress(rec)


def _run_jobs(pending: list[Job], policy_spec: str, policy: Any, env_kwargs: dict[str, Any],
              finished: Finished, *, workers: int, step_timeout_s: float | None, backend: str,
              episode_timeout_s: float | None, ray_address: str | None, batch: int = 1) -> None:
    """Run ``pending``, passing each record to ``finished``: on Ray actors, in worker processes
    (several workers, or an episode timeout: only a separate worker can be killed), else here."""
    if backend == "ray" and pending:
        from dexbench.evaluation.ray_backend import run_ray

        records = run_ray(pending, policy_spec, env_kwargs, workers, step_timeout_s,
                          episode_timeout_s, ray_address)
    elif (workers > 1 and len(pending) > 1) or (episode_timeout_s is not None and pending):
        from dexbench.evaluation.parallel import run_parallel

        records = run_parallel(pending, policy_spec, env_kwargs, workers, step_timeout_s,
                               episode_timeout_s)
    else:
        _run_sequential(pending, policy, env_kwargs, step_timeout_s, finished, batch, policy_spec)
        return
    with contextlib.closing(records):  # an error in `finished` stops the workers at once
        for rec in records:
            finished(rec)


def _run_sequential(jobs: list[Job], policy: Any, env_kwargs: dict[str, Any],
                    step_timeout_s: float | None, finished: Finished, batch: int = 1,
                    policy_spec: str | None = None) -> None:
    """Run ``jobs`` ((task, seed), grouped by task) in this process, ``batch`` episodes of a task
    at a time in lockstep (`run_episodes`: one env and one policy per episode of a batch, the
    physics on a thread pool; the same records as one at a time); a task whose env cannot be
    built gets a `build_error_record` per episode."""
    from itertools import groupby

    from dexbench.tasks.vector import PhysicsPool

    pool = PhysicsPool(min(batch, os.cpu_count() or 1))
    try:
        for tid, group in groupby(jobs, key=lambda job: job[0]):
            seeds = [s for _, s in group]
            _run_task(tid, seeds, policy, env_kwargs, step_timeout_s, finished, batch,
                      policy_spec, pool)
    finally:
        pool.close()


def _run_task(tid: str, seeds: list[int], policy: Any, env_kwargs: dict[str, Any],
              step_timeout_s: float | None, finished: Finished, batch: int,
              policy_spec: str | None, pool: Any) -> None:
    """The episodes of one task, ``batch`` at a time (see `_run_sequential`)."""
    from dexbench.policies import load_policy

    n = min(batch, len(seeds))
    envs: list[Any] = []
    try:
        for _ in range(n):
            env, error = open_env(tid, env_kwargs)
            if env is None:
                for s in seeds:
                    finished(build_error_record(tid, s, error or "build_error"))
                return
            envs.append(env)
        policies = [policy] + [load_policy(policy_spec) for _ in range(n - 1)]
        for i in range(0, len(seeds), n):
            chunk = seeds[i:i + n]
            for rec in run_episodes(envs[:len(chunk)], policies[:len(chunk)], chunk,
                                    step_timeout_s, physics=pool):
                finished(rec)
    finally:
        for env in envs:
            env.close()
