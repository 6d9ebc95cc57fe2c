"""Episodes on a Ray cluster (``evaluate(..., backend="ray")``, ``dexbench evaluate --backend ray``).

Ray is imported here only, and only when this backend runs: it is the optional ``distributed``
extra (``pip install "dexbench[distributed]"``). `run_ray` connects to the cluster at
``address`` (or ``RAY_ADDRESS``) when one is given, else starts a local instance with ``workers``
CPUs (no dashboard, worker logs not forwarded) and shuts it down at the end; a Ray already
initialised in this process (``ray.init`` by the caller) is used as it is. A dead ``host:port``
address is reported at once (Ray itself retries one for minutes).

The semantics are the process backend's: the same episode scheduler
(`dexbench.evaluation.scheduler`: chunks, restarts, the watchdog, the crash and hung records)
drives ``workers`` actors (one CPU each) through `RayTransport`. Each actor holds an
`EpisodeRunner` (the policy and the last few envs); the transport runs an episode the scheduler
sends as two actor calls — ``prepare(task)`` (build or reuse the env: no deadline, so a cold
asset cache is not a hang; its return is `Started`), then ``run(task, seed)`` (one episode: its
record is `Finished`). An actor that dies is `Died` (its episode a ``worker_crash``); a task
error outside an episode (the policy cannot be loaded) is `Fatal`.

On a cluster of other machines, each node needs dexbench and its dependencies installed (the
same version), the shared data under the same ``DEXBENCH_DATA`` and a ``file.py:attr`` policy at
the same absolute path (relative paths are made absolute here, from the current directory).
"""

from __future__ import annotations

import os
import site
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from dexbench.errors import DexBenchError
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


def run_ray(jobs: Sequence[Job], policy_spec: str, env_kwargs: dict[str, Any], workers: int,
            step_timeout_s: float | None = None, episode_timeout_s: float | None = None,
            address: str | None = None) -> Iterator[dict[str, Any]]:
    """Run ``jobs`` on ``workers`` Ray actors; yield each episode record as it finishes."""
    ray = import_ray()
    spec = _absolute_spec(policy_spec)
    started = connect(ray, workers, address)
    transport = RayTransport(ray, spec, env_kwargs, step_timeout_s, shutdown=started)
    yield from EpisodeScheduler(transport, jobs, workers, step_timeout_s, episode_timeout_s).run()


class RayTransport:
    """The scheduler's `Transport` over Ray actors (`RayWorker`), one call in flight per actor."""

    def __init__(self, ray: Any, policy_spec: str, env_kwargs: dict[str, Any],
                 step_timeout_s: float | None, shutdown: bool = False) -> None:
        self.ray = ray
        self.actor_cls = ray.remote(num_cpus=1, max_restarts=0, max_task_retries=0)(RayWorker)
        self.args = (policy_spec, dict(env_kwargs), step_timeout_s)
        self.shutdown = shutdown  # this run started Ray, so it stops it
        self.actors: dict[int, Any] = {}  # the live ones
        self.calls: dict[Any, tuple[int, str, Job | None]] = {}  # ref -> (worker, method, job)
        self.events: list[Event] = []  # reported at the next poll

    def start(self, worker: int) -> None:
        actor = self.actors[worker] = self.actor_cls.remote()
        self.calls[actor.start.remote(*self.args)] = (worker, "start", None)

    def send(self, worker: int, job: Job) -> None:
        self.calls[self.actors[worker].prepare.remote(job[0])] = (worker, "prepare", job)

    def poll(self, timeout: float) -> list[Event]:
        from ray.exceptions import RayActorError, RayTaskError

        events, self.events = self.events, []
        if events or not self.calls:
            return events
        done, _ = self.ray.wait(list(self.calls), num_returns=1, timeout=timeout)
        for ref in done:
            worker, method, job = self.calls.pop(ref)
            try:
                value = self.ray.get(ref)
            except RayTaskError as exc:  # outside an episode: the policy failed to load
                cause = exc.cause if getattr(exc, "cause", None) is not None else exc
                events.append(Fatal(worker, f"Ray worker: {type(cause).__name__}: {cause}",
                                    str(exc)))
            except RayActorError as exc:
                self._drop(worker)
                events.append(Died(worker, f"Ray: {type(exc).__name__}", exc))
            else:
                events.append(self._returned(worker, method, job, value))
        return events

    def _returned(self, worker: int, method: str, job: Job | None, value: Any) -> Event:
        """The event of a call that returned; after ``prepare``, the episode's ``run`` call."""
        if method == "start":
            return Ready(worker)
        if method == "prepare":
            assert job is not None
            self.calls[self.actors[worker].run.remote(*job)] = (worker, "run", job)
            return Started(worker, int(value))
        return Finished(worker, value)

    def _drop(self, worker: int) -> None:
        """Kill the actor (if alive) and forget its calls."""
        for ref in [r for r, (w, _, _) in self.calls.items() if w == worker]:
            del self.calls[ref]
        actor = self.actors.pop(worker, None)
        if actor is not None:
            try:
                self.ray.kill(actor, no_restart=True)
            except Exception:
                pass

    def kill(self, worker: int) -> bool:
        self._drop(worker)
        self.events.append(Died(worker, "Ray: killed"))
        return True

    def close(self, complete: bool) -> None:
        for worker in list(self.actors):
            self._drop(worker)
        if self.shutdown:
            self.ray.shutdown()

    def died_while_starting(self, event: Died) -> WorkerError:
        exc = event.detail
        return WorkerError(f"a Ray worker died while starting ({type(exc).__name__}): "
                           f"{str(exc).splitlines()[0]}")

    def died_too_often(self, restarts: int, event: Died) -> WorkerError:
        return WorkerError(f"{restarts} Ray workers died (last: {type(event.detail).__name__}): "
                           "run with --workers 1 to see why")
