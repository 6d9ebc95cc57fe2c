"""The Ray backend (``--backend ray``) on a local Ray instance: the same records as one process,
stored as they finish (so resume works), failures (policy raise, step timeout, a dying worker, a
hung worker) recorded, progress per episode.

All slow (CI installs the `distributed` extra for its slow step only); skipped without ray."""

from __future__ import annotations

import io
import sqlite3
import subprocess
import sys
import textwrap
import time

import pytest

try:
    import ray
except ImportError as exc:  # absent, or broken
    pytest.skip(f'ray is not importable ({exc}): the `distributed` extra, pip install '
                '"dexbench[distributed]"', allow_module_level=True)

from test_store_workers import TASKS, _assert_same_episodes, _env  # noqa: E402

from dexbench.evaluation import ConsoleProgress, ResultsStore, evaluate, read_json  # noqa: E402
from dexbench.evaluation.ray_backend import connect  # noqa: E402

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def local_ray():
    """One local instance for the module (evaluate joins it instead of starting its own)."""
    t0 = time.perf_counter()
    started = connect(ray, 2)
    print(f"local Ray instance up in {time.perf_counter() - t0:.1f} s")
    yield
    if started:
        ray.shutdown()


@pytest.fixture(scope="module")
def reference_random():
    return evaluate(TASKS, "random", episodes=3, seed=0)


def test_ray_matches_single_process_and_resumes(tmp_path, local_ray, reference_random):
    store = tmp_path / "r.sqlite"
    plain = io.StringIO()
    res = evaluate(TASKS, "random", episodes=3, seed=0, workers=2, backend="ray", store=store,
                   progress=ConsoleProgress(stream=plain, tty=False))
    _assert_same_episodes(res["episodes"], reference_random["episodes"])
    assert res["config"]["backend"] == "ray"
    assert len(plain.getvalue().splitlines()) == 6  # one line per episode, as they finished
    with ResultsStore(store) as db:
        _assert_same_episodes(db.episodes(res["run_id"]), reference_random["episodes"])

    # drop two stored episodes: a resumed Ray run runs exactly those, and the result is whole
    with sqlite3.connect(store) as db:
        db.execute("DELETE FROM episodes WHERE seed = 1")
    tty = io.StringIO()
    again = evaluate(TASKS, "random", episodes=3, seed=0, workers=2, backend="ray", store=store,
                     resume=True, progress=ConsoleProgress(stream=tty, tty=True))
    assert again["run_id"] == res["run_id"]
    _assert_same_episodes(again["episodes"], reference_random["episodes"])
    text = tty.getvalue()
    assert "resuming: 4 of 6 episodes already in the store" in text
    assert "6/6 episodes (100%)" in text and "ETA" in text and text.endswith("\n")


NASTY = textwrap.dedent(
    """
    import os, signal, time
    from dexbench.policies.baselines import ReplayPolicy

    class Nasty(ReplayPolicy):
        # seed 0: raises at step 10; 1: the worker dies (SIGKILL) at step 5; 2: hangs at step 3
        # with SIGALRM blocked; 3: sleeps past the step timeout at step 3; others: replay.
        def reset(self, task_info):
            super().reset(task_info)
            self.seed = task_info["seed"]
        def act(self, obs):
            k = self._step
            if self.seed == 0 and k == 10:
                raise RuntimeError("boom at step 10")
            if self.seed == 1 and k == 5:
                os.kill(os.getpid(), signal.SIGKILL)
            if self.seed == 2 and k == 3:
                signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGALRM})
                time.sleep(600)
            if self.seed == 3 and k == 3:
                time.sleep(5)
            return super().act(obs)
    """
)


def test_ray_failures_are_recorded(tmp_path, local_ray):
    f = tmp_path / "nasty.py"
    f.write_text(NASTY)
    t0 = time.perf_counter()
    res = evaluate(TASKS[:1], f"{f}:Nasty", episodes=6, seed=0, workers=2, backend="ray",
                   step_timeout_s=0.5, episode_timeout_s=8, store=tmp_path / "n.sqlite")
    assert time.perf_counter() - t0 < 90
    raised, crashed, hung, slow, *ok = res["episodes"]
    assert raised["terminated_reason"] == "policy_error" and "boom" in raised["error"]
    assert crashed["terminated_reason"] == "worker_crash" and "died" in crashed["error"]
    assert hung["terminated_reason"] == "worker_hung"
    assert hung["error"] == "worker hung: no result for 8 s (killed)"
    assert slow["terminated_reason"] == "policy_timeout" and slow["steps"] == 3
    assert slow["wall_time_s"] < 4  # SIGALRM works in a Ray actor (its main thread)
    replay = evaluate(TASKS[:1], "replay", episodes=6, seed=0)["episodes"]
    _assert_same_episodes(ok, replay[4:])
    assert res["summary"]["overall"]["n_failed"] == 4
    with ResultsStore(tmp_path / "n.sqlite") as db:
        _assert_same_episodes(db.episodes(res["run_id"]), res["episodes"])


def test_ray_cli_starts_a_local_instance(tmp_path, reference_random):
    out = tmp_path / "r.json"
    env = _env()
    env.pop("RAY_ADDRESS", None)
    t0 = time.perf_counter()
    res = subprocess.run([sys.executable, "-m", "dexbench", "evaluate",
                          *[a for t in TASKS for a in ("--task", t)], "--episodes", "3",
                          "--policy", "random", "--workers", "2", "--backend", "ray",
                          "--json", str(out)], capture_output=True, text=True, timeout=300, env=env)
    # Exit 3 = some episodes failed; random actions can make the physics unstable (recorded as
    # physics_error episodes), which is the only failure accepted here.
    failed = [e for e in read_json(out)["episodes"] if e["terminated_reason"] in
              ("build_error", "policy_error", "policy_timeout", "action_error", "worker_crash",
               "worker_hung")]
    assert res.returncode in (0, 3) and not failed, res.stderr
    print(f"CLI with its own local Ray instance: {time.perf_counter() - t0:.1f} s")
    assert res.stdout.count("seed=") == 6
    _assert_same_episodes(read_json(out)["episodes"], reference_random["episodes"])
