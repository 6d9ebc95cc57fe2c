"""The episode scheduler (`dexbench.evaluation.scheduler`) on an in-process fake transport: chunks
and ordering, crashes and restarts, hung workers, workers that cannot start, fatal errors.

The same scheduler drives the process pool (tests/test_store_workers.py: real workers, records
compared with one process) and Ray (tests/test_ray_backend.py, slow); this file checks its logic
alone, in milliseconds."""

from __future__ import annotations

from types import SimpleNamespace

import pytest

from dexbench.evaluation.scheduler import (
    MAX_RESTARTS,
    Died,
    EpisodeScheduler,
    Fatal,
    Finished,
    Ready,
    Started,
    WorkerError,
    plan_chunks,
)

JOBS = [(t, s) for t in ("DexBench/Relocate-mustard-v2", "DexBench/Track-banana-v2")
        for s in range(3)]


class FakeTransport:
    """Workers that run a job the moment it is sent. ``crash``: jobs whose worker dies in them;
    ``hang``: jobs that never finish; ``late``: jobs that finish only once their worker is killed
    (the record was on its way); ``broken``: workers that die while starting; ``fatal``: workers
    that fail to load the policy."""

    def __init__(self, crash=(), hang=(), late=(), broken=(), fatal=()) -> None:
        self.crash, self.hang, self.late = set(crash), set(hang), set(late)
        self.broken, self.fatal = set(broken), set(fatal)
        self.events: list = []
        self.sent: list[tuple[int, tuple[str, int]]] = []
        self.started: list[int] = []
        self.killed: list[int] = []
        self.running: dict[int, tuple[str, int]] = {}
        self.closed: bool | None = None

    def start(self, worker):
        self.started.append(worker)
        if worker in self.broken:
            self.events.append(Died(worker, "exit code 1", 1))
        elif worker in self.fatal:
            self.events.append(Fatal(worker, f"worker {worker}: ImportError: no policy", "tb"))
        else:
            self.events.append(Ready(worker))

    def send(self, worker, job):
        assert worker not in self.killed and worker not in self.running, "one job at a time"
        self.sent.append((worker, job))
        self.events.append(Started(worker, 100))
        if job in self.crash:
            self.events.append(Died(worker, "exit code -11", -11))
        elif job in self.hang or job in self.late:
            self.running[worker] = job
        else:
            self.events.append(Finished(worker, record(job, worker)))

    def poll(self, timeout):
        out, self.events = self.events[:1], self.events[1:]  # one at a time, as a queue would
        return out

    def kill(self, worker):
        self.killed.append(worker)
        job = self.running.pop(worker)
        if job in self.late:
            self.events.append(Finished(worker, record(job, worker)))
        self.events.append(Died(worker, "killed"))
        return True

    def close(self, complete):
        self.closed = complete

    def died_while_starting(self, event):
        return WorkerError(f"worker {event.worker} died while starting")

    def died_too_often(self, restarts, event):
        return WorkerError(f"{restarts} workers died")


def record(job, worker):
    return {"task_id": job[0], "seed": job[1], "error": None, "worker": worker}


def run(transport, jobs=JOBS, workers=2, **kw):
    return list(EpisodeScheduler(transport, jobs, workers, **kw).run())


def test_every_job_once_in_chunks():
    t = FakeTransport()
    recs = run(t)
    assert sorted((r["task_id"], r["seed"]) for r in recs) == JOBS
    assert t.started == [0, 1] and t.closed is True and not t.killed
    assert plan_chunks(JOBS, 2) == [JOBS[:3], JOBS[3:]]  # one chunk per task, each to a worker
    assert [job for w, job in t.sent if w == 0] == JOBS[:3]
    assert [job for w, job in t.sent if w == 1] == JOBS[3:]
    assert [r["worker"] for r in recs] == [w for w, _ in t.sent]  # yielded as they finished


def test_idle_workers_take_the_next_chunk():
    jobs = [(f"DexBench/Relocate-{o}-v2", 0) for o in ("a", "b", "c", "d", "e")]
    t = FakeTransport()
    recs = run(t, jobs=jobs, workers=2)
    assert sorted((r["task_id"], r["seed"]) for r in recs) == jobs
    assert [job for _, job in t.sent] == jobs  # the queue in order


def test_more_workers_than_chunks_start_only_what_is_needed():
    t = FakeTransport()
    run(t, jobs=JOBS[:1], workers=8)
    assert t.started == [0]


def test_a_crash_fails_its_episode_and_a_fresh_worker_runs_the_rest():
    crashed = JOBS[1]
    t = FakeTransport(crash={crashed})
    recs = {(r["task_id"], r["seed"]): r for r in run(t)}
    assert sorted(recs) == JOBS
    rec = recs[crashed]
    assert rec["terminated_reason"] == "worker_crash" and rec["steps"] == 0
    assert rec["error"] == "the worker process died (exit code -11) during this episode"
    assert rec["metrics"]["success"] == 0.0 and rec["fingerprint"] is None
    assert t.started == [0, 1, 2]  # one restart
    assert [w for w, job in t.sent if job == JOBS[2]] != [0]  # its chunk's rest ran elsewhere
    assert all(recs[j]["error"] is None for j in JOBS if j != crashed)


def test_too_many_crashes_stop_the_run():
    t = FakeTransport(crash=set(JOBS))
    got = []
    with pytest.raises(WorkerError, match=f"{MAX_RESTARTS + 1} workers died"):
        for rec in EpisodeScheduler(t, JOBS, 2).run():
            got.append(rec)
    assert len(got) == MAX_RESTARTS + 1 and all(r["terminated_reason"] == "worker_crash" for r in got)
    assert t.closed is False


def test_a_hung_worker_is_killed_and_its_episode_fails():
    hung = JOBS[4]
    t = FakeTransport(hang={hung})
    recs = {(r["task_id"], r["seed"]): r for r in run(t, episode_timeout_s=0.05)}
    assert sorted(recs) == JOBS
    assert recs[hung]["terminated_reason"] == "worker_hung"
    assert recs[hung]["error"] == "worker hung: no result for 0.05 s (killed)"
    assert len(t.killed) == 1 and t.started == [0, 1, 2]  # replaced
    assert recs[JOBS[5]]["error"] is None  # the rest of the hung worker's chunk ran elsewhere


def test_hung_workers_are_not_restarts():
    t = FakeTransport(hang=set(JOBS))
    recs = run(t, episode_timeout_s=0.01)
    assert len(recs) == len(JOBS) and len(t.killed) == len(JOBS) > MAX_RESTARTS
    assert all(r["terminated_reason"] == "worker_hung" for r in recs)


def test_the_deadline_comes_from_the_step_timeout_and_horizon(monkeypatch):
    """No episode timeout: step_timeout_s x horizon + STEP_MARGIN_S x horizon + EPISODE_MARGIN_S
    (here 0.5 x 100 + 0.1 x 100 + 60 s), on a clock that moves 10 s a reading."""
    import dexbench.evaluation.scheduler as scheduler

    clock = iter(range(0, 10**6, 10))
    monkeypatch.setattr(scheduler, "time", SimpleNamespace(monotonic=lambda: next(clock)))
    (rec,) = run(FakeTransport(hang={JOBS[0]}), jobs=JOBS[:1], workers=1, step_timeout_s=0.5)
    assert rec["error"] == "worker hung: no result for 120 s (killed)"
    (rec,) = run(FakeTransport(), jobs=JOBS[:1], workers=1)  # no deadline at all
    assert rec["error"] is None


def test_a_record_that_comes_after_the_kill_is_kept():
    late = JOBS[0]
    t = FakeTransport(late={late})
    recs = {(r["task_id"], r["seed"]): r for r in run(t, episode_timeout_s=0.05)}
    assert recs[late]["error"] is None and recs[late]["worker"] == 0  # not a hung record
    assert all(r["error"] is None for r in recs.values())  # and no other episode is blamed
    assert not [job for w, job in t.sent if w == 0 and job != late]  # nothing more sent to it
    assert sorted(recs) == JOBS


def test_a_worker_that_cannot_start_stops_the_run():
    t = FakeTransport(broken={1})
    with pytest.raises(WorkerError, match="worker 1 died while starting"):
        run(t)
    assert t.closed is False


def test_a_fatal_worker_error_stops_the_run():
    t = FakeTransport(fatal={0})
    with pytest.raises(WorkerError, match="worker 0: ImportError: no policy") as err:
        run(t)
    assert err.value.details == "tb"
