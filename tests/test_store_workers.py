"""Results store (SQLite), resume after a kill, worker processes, step timeouts, bootstrap CIs."""

from __future__ import annotations

import io
import json
import math
import os
import signal
import sqlite3
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import pytest

import dexbench
from dexbench.evaluation import (
    ConsoleProgress,
    ResultsStore,
    bootstrap_ci,
    evaluate,
    markdown_table,
    policy_hash,
    read_json,
    run_episode,
    summarise,
)
from dexbench.evaluation.scheduler import plan_chunks
from dexbench.evaluation.store import config_key
from dexbench.registry import TASK_VERSION

TASKS = ["DexBench/Relocate-mustard-v2", "DexBench/Relocate-banana-v2"]
REPO = Path(dexbench.__file__).resolve().parent.parent  # the code under test, for subprocesses


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(REPO), *filter(None, [env.get("PYTHONPATH")])])
    return env


def _cli(*args: str, timeout: float = 180) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "dexbench", *args], capture_output=True,
                          text=True, timeout=timeout, env=_env())


def _same(a, b) -> bool:
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    return a == b


def _assert_same_episodes(got: list[dict], want: list[dict]) -> None:
    """Episode for episode, in order: everything but the wall time."""
    assert [(e["task_id"], e["seed"]) for e in got] == [(e["task_id"], e["seed"]) for e in want]
    for g, w in zip(got, want, strict=True):
        for key in ("steps", "terminated_reason", "error", "fingerprint", "object_mesh"):
            assert g.get(key) == w.get(key), (g["task_id"], g["seed"], key)
        assert _same(float(g["return"]), float(w["return"])), (g["task_id"], g["seed"])
        assert set(g["metrics"]) == set(w["metrics"])
        for k in w["metrics"]:
            assert _same(float(g["metrics"][k]), float(w["metrics"][k])), (g["task_id"], k)


@pytest.fixture(scope="module")
def reference_random():
    """The uninterrupted, single-process run the others are compared with."""
    return evaluate(TASKS, "random", episodes=3, seed=0)


def _config(**over) -> dict:
    cfg = {"dexbench_version": "0.1.0", "suite": {"name": "default", "version": 1},
           "policy": "random", "policy_hash": policy_hash("random"), "env_kwargs": {},
           "seed": 0, "episodes": 2, "tasks": TASKS, "step_timeout_s": None}
    cfg.update(over)
    return cfg


def _record(task: str, seed: int, **metrics) -> dict:
    return {"task_id": task, "seed": seed, "steps": 7, "return": -1.25, "wall_time_s": 0.5,
            "terminated_reason": "horizon", "error": None,
            "metrics": {"success": 1.0, "E_o_cm": float("nan"), **metrics}}


# ---------------------------------------------------------------- store
def test_store_round_trip(tmp_path):
    path = tmp_path / "r.sqlite"
    with ResultsStore(path) as db:
        assert db.journal_mode == "wal"
        run = db.start_run(_config())
        recs = [_record(TASKS[1], 1, SR10=0.0), _record(TASKS[0], 1), _record(TASKS[0], 0)]
        recs[1].update(error="boom", terminated_reason="policy_error", steps=0)
        for r in recs:
            db.add_episode(run, r)
        assert db.done(run) == {(TASKS[0], 0), (TASKS[0], 1), (TASKS[1], 1)}
        back = db.episodes(run)  # canonical order: task list, then seed
        _assert_same_episodes(back, [recs[2], recs[1], recs[0]])
        assert back[0]["wall_time_s"] == 0.5 and math.isnan(back[0]["metrics"]["E_o_cm"])
        (info,) = db.runs()
        assert info["run_id"] == run and info["n_episodes"] == 3 and info["tasks"] == TASKS
        assert info["suite"] == {"name": "default", "version": 1} and info["policy"] == "random"
        assert info["created"].endswith("+00:00")
        # resuming finds the same config; anything else is a new run
        assert db.start_run(_config(), resume=True) == run
        assert db.start_run(_config()) != run
        assert db.start_run(_config(seed=1), resume=True) not in (run, run + 1)
    raw = sqlite3.connect(path)
    assert raw.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
    row = raw.execute("SELECT task_version, episode_index, metrics FROM episodes WHERE seed = 0")
    version, index, metrics = row.fetchone()
    assert (version, index) == (TASK_VERSION, 0) and json.loads(metrics)["E_o_cm"] is None  # strict JSON


def test_store_unique_task_seed(tmp_path):
    with ResultsStore(tmp_path / "r.sqlite") as db:
        run = db.start_run(_config())
        db.add_episode(run, _record(TASKS[0], 0))
        with pytest.raises(sqlite3.IntegrityError, match="UNIQUE"):
            db.add_episode(run, _record(TASKS[0], 0))
        other = db.start_run(_config())
        db.add_episode(other, _record(TASKS[0], 0))  # unique per run only
        assert len(db.episodes(run)) == len(db.episodes(other)) == 1


def test_store_rejects_non_sqlite(tmp_path):
    bad = tmp_path / "notes.txt"
    bad.write_text("hello")
    with pytest.raises(dexbench.errors.DexBenchError, match="not a SQLite file"):
        ResultsStore(bad)


def test_policy_hash_follows_the_source(tmp_path):
    f = tmp_path / "pol.py"
    f.write_text("def act(obs):\n    return obs\n")
    h1 = policy_hash(f"{f}:act")
    assert h1.startswith("sha256:") and h1 == policy_hash(f"{f}:act")
    f.write_text("def act(obs):\n    return -obs\n")
    h2 = policy_hash(f"{f}:act")
    assert h2 != h1
    assert config_key(_config(policy_hash=h1)) != config_key(_config(policy_hash=h2))
    import hashlib

    import dexbench.policies.baselines as base

    assert policy_hash("dexbench.policies.baselines:ZeroPolicy") == \
        "sha256:" + hashlib.sha256(Path(base.__file__).read_bytes()).hexdigest()
    assert policy_hash("zero") != policy_hash("random") != policy_hash("replay")
    assert policy_hash("tcp://localhost:5555") != policy_hash("tcp://localhost:5556")


def test_edited_policy_file_starts_a_new_run(tmp_path):
    f, db = tmp_path / "pol.py", tmp_path / "r.sqlite"
    f.write_text("from dexbench.policies.baselines import ZeroPolicy as P\n")
    r1 = evaluate(TASKS[:1], f"{f}:P", 1, 0, store=db, resume=True)
    r2 = evaluate(TASKS[:1], f"{f}:P", 1, 0, store=db, resume=True)  # nothing left to run
    assert r2["run_id"] == r1["run_id"]
    _assert_same_episodes(r2["episodes"], r1["episodes"])
    f.write_text("from dexbench.policies.baselines import ZeroPolicy as P  # v2\n")
    r3 = evaluate(TASKS[:1], f"{f}:P", 1, 0, store=db, resume=True)
    assert r3["run_id"] != r1["run_id"]


# ---------------------------------------------------------------- kill and resume
@pytest.mark.slow  # 3-4 s of subprocesses: CI's slow step (the fast tests' budget is 90 s)
def test_sigkill_then_resume_matches_uninterrupted(tmp_path, reference_random):
    store = tmp_path / "s.sqlite"
    args = ["evaluate", *[a for t in TASKS for a in ("--task", t)], "--episodes", "3",
            "--policy", "random", "--store", str(store)]
    proc = subprocess.Popen([sys.executable, "-m", "dexbench", *args], env=_env(),
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    n, deadline = 0, time.monotonic() + 120
    try:
        while time.monotonic() < deadline and proc.poll() is None:
            try:
                with sqlite3.connect(f"file:{store}?mode=ro", uri=True, timeout=1) as db:
                    n = db.execute("SELECT COUNT(*) FROM episodes").fetchone()[0]
            except sqlite3.Error:  # not created yet
                n = 0
            if n >= 2:
                break
            time.sleep(0.01)
        proc.send_signal(signal.SIGKILL)
    finally:
        proc.kill()
        proc.wait()
    assert proc.returncode == -signal.SIGKILL and 2 <= n < 6, (proc.returncode, n)
    with ResultsStore(store) as db:
        before = {(e["task_id"], e["seed"]): e for e in db.episodes(db.latest_run())}
    assert 2 <= len(before) < 6

    out = tmp_path / "resumed.json"
    res = _cli(*args, "--resume", "--json", str(out))
    # exit 3 when an episode failed: the random policy makes the physics blow up (physics_error)
    n_failed = reference_random["summary"]["failed_episodes"]
    assert res.returncode == (3 if n_failed else 0), res.stderr
    if n_failed:
        assert f"{n_failed} of 6 episodes failed" in res.stderr
    assert f"resuming: {len(before)} of 6 episodes already in the store" in res.stdout
    assert res.stdout.count("seed=") == 6 - len(before)  # only the missing ones ran
    resumed = read_json(out)
    _assert_same_episodes(resumed["episodes"], reference_random["episodes"])

    db = sqlite3.connect(store)
    assert db.execute("SELECT COUNT(*) FROM runs").fetchone()[0] == 1
    assert db.execute("SELECT COUNT(*), COUNT(DISTINCT task_id || '#' || seed) FROM episodes"
                      ).fetchone() == (6, 6)
    with ResultsStore(store) as rs:
        after = {(e["task_id"], e["seed"]): e for e in rs.episodes(rs.latest_run())}
    for key, rec in before.items():  # the stored episodes were kept, not rerun
        assert after[key]["wall_time_s"] == rec["wall_time_s"]

    rep = _cli("report", str(store))
    assert rep.returncode == 0, rep.stderr
    assert "| Relocate-banana-v2 |" in rep.stdout and "| **overall** |" in rep.stdout
    rep_json = _cli("report", str(out))
    assert rep_json.returncode == 0 and markdown_table(summarise(resumed["episodes"])) \
        in rep_json.stdout
    assert out.with_suffix(".md").read_text().strip() == markdown_table(resumed["summary"])


# ---------------------------------------------------------------- workers
def test_workers_match_single_process(reference_random):
    two = evaluate(TASKS, "random", episodes=3, seed=0, workers=2)
    _assert_same_episodes(two["episodes"], reference_random["episodes"])
    assert two["summary"]["overall"]["n_episodes"] == 6


@pytest.mark.slow  # 5 s; test_workers_match_single_process is the fast check of workers
def test_workers_split_one_task(tmp_path):
    """One task, 4 episodes on 2 workers: the task is split, so some episodes run on a fresh env
    in one process and on a used one in the other; the records do not care."""
    assert len(plan_chunks([("t", s) for s in range(4)], 2)) == 2
    one = evaluate(["DexBench/Track-mustard-v2"], "random", episodes=4, seed=3)
    two = evaluate(["DexBench/Track-mustard-v2"], "random", episodes=4, seed=3, workers=2,
                   store=tmp_path / "w.sqlite")
    _assert_same_episodes(two["episodes"], one["episodes"])
    with ResultsStore(tmp_path / "w.sqlite") as db:
        _assert_same_episodes(db.episodes(two["run_id"]), one["episodes"])


def test_plan_chunks():
    jobs = [(t, s) for t in "abc" for s in range(3)]
    chunks = plan_chunks(jobs, 2)
    assert [job for c in chunks for job in c] == jobs  # canonical order, nothing lost
    assert all(len({t for t, _ in c}) == 1 for c in chunks)  # one task per chunk
    assert len(chunks) == 3  # enough tasks: no task is split (one env build each)
    assert len(plan_chunks([("a", s) for s in range(100)], 4)) == 4
    assert plan_chunks([("a", 0)], 8) == [[("a", 0)]]


# ---------------------------------------------------------------- failures and timeouts
FLAKY = textwrap.dedent(
    """
    import time
    import numpy as np

    class Flaky:
        '''Seed 0: raises at step 10; 1: NaN at step 4; 2: wrong shape; 3: sleeps past the step
        timeout at step 3 (and swallows exceptions there); others: replay.'''
        def reset(self, task_info):
            self.actions, self.k = task_info["reference_actions"], 0
            self.mode = task_info["seed"]
        def act(self, obs):
            self.k += 1
            action = self.actions[min(self.k, len(self.actions) - 1)]
            if self.mode == 0 and self.k == 11:
                raise RuntimeError("boom at step 10")
            if self.mode == 1 and self.k == 5:
                return np.full_like(action, np.nan)
            if self.mode == 2:
                return action[:-1]
            if self.mode == 3 and self.k == 4:
                try:
                    time.sleep(5)
                except Exception:
                    pass
            return action
    """
)


@pytest.mark.parametrize("workers", [1, pytest.param(2, marks=pytest.mark.slow)])
def test_failures_and_timeouts_are_recorded(tmp_path, workers):
    f = tmp_path / "flaky.py"
    f.write_text(FLAKY)
    t0 = time.perf_counter()
    res = evaluate(TASKS[:1], f"{f}:Flaky", episodes=5, seed=0, step_timeout_s=0.5,
                   workers=workers, store=tmp_path / "f.sqlite")
    assert time.perf_counter() - t0 < 60
    raised, nan, shape, slow, ok = res["episodes"]
    assert raised["terminated_reason"] == "policy_error" and raised["steps"] == 10
    assert "boom" in raised["error"]
    assert nan["terminated_reason"] == "action_error" and "NaN" in nan["error"]
    assert nan["steps"] == 4
    assert shape["terminated_reason"] == "action_error" and "shape" in shape["error"]
    assert slow["terminated_reason"] == "policy_timeout" and slow["steps"] == 3
    assert "step_timeout_s=0.5" in slow["error"] and slow["wall_time_s"] < 4
    for failed in (raised, nan, shape, slow):
        assert failed["metrics"]["success"] == 0.0 and failed["metrics"]["SR10"] == 0.0
    assert ok["error"] is None and ok["steps"] > 10
    assert res["summary"]["overall"]["n_failed"] == 4
    with ResultsStore(tmp_path / "f.sqlite") as db:
        stored = db.episodes(res["run_id"])
    _assert_same_episodes(stored, res["episodes"])


@pytest.mark.slow  # 3-4 s of subprocesses: CI's slow step (the fast tests' budget is 90 s)
def test_worker_crash_fails_only_that_episode(tmp_path):
    """A worker killed mid-episode (think: a segfault in native code): that episode is a
    ``worker_crash`` failure, a fresh worker runs the rest."""
    f = tmp_path / "crashy.py"
    f.write_text(textwrap.dedent("""
        import os, signal
        from dexbench.policies.baselines import ReplayPolicy

        class Crashy(ReplayPolicy):
            def reset(self, task_info):
                super().reset(task_info)
                self.seed = task_info["seed"]
            def act(self, obs):
                if self.seed == 0 and self._step == 5:
                    os.kill(os.getpid(), signal.SIGKILL)
                return super().act(obs)
    """))
    res = evaluate(TASKS[:1], f"{f}:Crashy", episodes=4, seed=0, workers=2,
                   store=tmp_path / "c.sqlite")
    crashed, *rest = res["episodes"]  # seed 1, in the crashed worker's chunk, ran elsewhere
    assert crashed["terminated_reason"] == "worker_crash" and "died" in crashed["error"]
    assert crashed["metrics"]["success"] == 0.0
    assert [e["seed"] for e in rest] == [1, 2, 3] and all(e["error"] is None for e in rest)
    with ResultsStore(tmp_path / "c.sqlite") as db:
        assert len(db.episodes(res["run_id"])) == 4


HANGS = textwrap.dedent(
    """
    import signal, time
    from dexbench.policies.baselines import ReplayPolicy

    class Hangs(ReplayPolicy):
        # Seed 1, at step 3: blocks SIGALRM (the step timeout's signal) and sleeps, a stand-in
        # for a call stuck in native code that the per-step timeout cannot interrupt.
        def reset(self, task_info):
            super().reset(task_info)
            self.seed = task_info["seed"]
        def act(self, obs):
            if self.seed == 1 and self._step == 3:
                signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGALRM})
                time.sleep(600)
            return super().act(obs)
    """
)


# Slow (8 s: the hang must outlast a 3 s deadline); the fast suite checks timeouts in
# test_failures_and_timeouts_are_recorded.
@pytest.mark.slow
@pytest.mark.parametrize("workers", [2, 1])
def test_hung_worker_is_killed(tmp_path, workers):
    """A worker silent past the episode deadline is killed: that episode fails as
    ``worker_hung``, a fresh worker runs the rest of its chunk, the run ends in bounded time.
    With workers=1 the episode timeout runs the episodes in one worker process."""
    f = tmp_path / "hangs.py"
    f.write_text(HANGS)
    t0 = time.perf_counter()
    res = evaluate(TASKS[:1], f"{f}:Hangs", episodes=4, seed=0, step_timeout_s=0.5,
                   episode_timeout_s=3, workers=workers, store=tmp_path / "h.sqlite")
    assert time.perf_counter() - t0 < 60
    first, hung, *rest = res["episodes"]
    assert hung["seed"] == 1 and hung["terminated_reason"] == "worker_hung"
    assert hung["error"] == "worker hung: no result for 3 s (killed)"
    assert hung["metrics"]["success"] == 0.0
    replay = evaluate(TASKS[:1], "replay", episodes=4, seed=0)["episodes"]
    _assert_same_episodes([first, *rest], [replay[0], *replay[2:]])
    assert res["summary"]["overall"]["n_failed"] == 1
    with ResultsStore(tmp_path / "h.sqlite") as db:
        _assert_same_episodes(db.episodes(res["run_id"]), res["episodes"])


def test_episode_deadline():
    from dexbench.evaluation.scheduler import EPISODE_MARGIN_S, STEP_MARGIN_S, episode_deadline

    assert episode_deadline(100, None, None) is None  # no step timeout, no episode timeout
    assert episode_deadline(100, 0.5, 30) == 30.0  # explicit wins
    assert episode_deadline(100, 0.5, None) == pytest.approx(
        0.5 * 100 + STEP_MARGIN_S * 100 + EPISODE_MARGIN_S)


def test_timeout_outside_the_main_thread_falls_back(monkeypatch):
    """No SIGALRM off the main thread: a slow call is still a timeout once it returns."""
    from dexbench.evaluation import deadline
    from dexbench.tasks.factory import make_env

    monkeypatch.setattr(deadline, "_warned_no_alarm", False)

    class Slow:
        def reset(self, info):
            self.k = 0
            self.shape = info["action_space"].shape

        def act(self, obs):
            self.k += 1
            if self.k == 3:
                time.sleep(0.3)
            import numpy as np

            return np.zeros(self.shape, np.float32)

    env = make_env(TASKS[0])
    out: dict = {}
    try:
        with pytest.warns(RuntimeWarning, match="SIGALRM is unavailable"):
            t = threading.Thread(target=lambda: out.update(run_episode(env, Slow(), 0, 0.1)))
            t.start()
            t.join(30)
    finally:
        env.close()
    assert out["terminated_reason"] == "policy_timeout" and out["steps"] == 2


# ---------------------------------------------------------------- summaries and progress
def test_bootstrap_ci():
    assert bootstrap_ci([0.7] * 5) == (0.7, 0.7)
    assert bootstrap_ci([2.5]) == (2.5, 2.5)
    lo, hi = bootstrap_ci([float("nan"), None])
    assert math.isnan(lo) and math.isnan(hi)
    sample = [0, 1, 1, 0, 1, 0, 0, 1, 1, 1]
    lo, hi = bootstrap_ci(sample + [float("nan")])  # NaN ignored
    assert 0.0 <= lo < 0.6 < hi <= 1.0 and (lo, hi) == bootstrap_ci(sample)  # fixed seed
    assert hi - lo < 0.7
    wide = bootstrap_ci([0, 1])
    assert wide[0] == 0.0 and wide[1] == 1.0
    summary = summarise([{"task_id": "DexBench/X-a-v2", "metrics": {"success": v}, "error": None}
                         for v in sample])
    block = summary["overall"]
    assert block["success"] == 0.6 and block["ci95"]["success"] == [lo, hi]
    assert summary["tasks"]["DexBench/X-a-v2"]["ci95"]["success"] == [lo, hi]
    table = markdown_table(summary, keys=["success"])
    assert table.splitlines()[0] == "| task | success | episodes | failed |"
    assert f"| X-a-v2 | 0.60 [{lo:.2f}, {hi:.2f}] | 10 | 0 |" in table


def test_console_progress():
    rec = {"task_id": TASKS[0], "seed": 4, "steps": 5, "terminated_reason": "horizon",
           "error": None, "metrics": {"success": 1.0}}
    tty = io.StringIO()
    p = ConsoleProgress(stream=tty, tty=True)
    p.begin(4, [dict(rec, metrics={"success": 0.0})])
    p(rec)
    p(dict(rec, error="boom", terminated_reason="policy_error", metrics={"success": 0.0}))
    p.end()
    text = tty.getvalue()
    assert "\r" in text and "3/4 episodes (75%)" in text and "success 0.33" in text
    assert "ETA" in text and "FAILED: boom" in text and text.endswith("\n")
    plain = io.StringIO()
    p = ConsoleProgress(stream=plain, tty=False)
    p.begin(2)
    p(rec)
    assert plain.getvalue().splitlines() == [f"{TASKS[0]}  seed=4  success=1  steps=5  (horizon)"]


def test_cli_errors_are_one_line(capsys, monkeypatch):
    from dexbench.cli import main

    monkeypatch.setitem(sys.modules, "ray", None)  # as if the `distributed` extra were absent
    assert main(["evaluate", "--task", TASKS[0], "--policy", "zero", "--backend", "ray"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "the Ray backend needs the `distributed` extra" in err[0]
    assert 'pip install "dexbench[distributed]"' in err[0]
    with pytest.raises(dexbench.errors.DexBenchError, match="distributed"):
        evaluate(TASKS[:1], "zero", 1, 0, backend="ray")
    assert main(["evaluate", "--task", TASKS[0], "--policy", "zero", "--ray-address", "x:1"]) == 2
    assert "--ray-address needs --backend ray" in capsys.readouterr().err
    from dexbench.evaluation.ray_backend import _probe

    with pytest.raises(dexbench.errors.DexBenchError, match="no Ray cluster answers at 127.0.0.1:1"):
        _probe("127.0.0.1:1")  # ray.init would retry a dead address for minutes
    _probe("auto")  # left to Ray
    assert main(["evaluate", "--task", TASKS[0], "--policy", "zero", "--resume"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--resume needs --store" in err[0]


# ---------------------------------------------------------------- heavier
@pytest.mark.slow
def test_workers_match_on_every_family():
    """The first task of each family in the default suite, replay and random, 1 vs 3 workers."""
    from dexbench.suites import load_suite

    tasks, seen = [], set()
    for t in load_suite("default").tasks:
        family = t.split("/", 1)[1].split("-", 1)[0]
        if family not in seen:
            seen.add(family)
            tasks.append(t)
    for policy in ("replay", "random"):
        one = evaluate(tasks, policy, episodes=2, seed=11)
        three = evaluate(tasks, policy, episodes=2, seed=11, workers=3)
        _assert_same_episodes(three["episodes"], one["episodes"])
