"""Hostile process events: a killed or terminated evaluation leaves no worker behind and loses no
stored episode; one store has one writer; a damaged store is one line (issue 14 item 7)."""

from __future__ import annotations

import os
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import pytest

from dexbench.evaluation.store import ResultsStore, StoreError

CODE = Path(__file__).resolve().parents[2]
TASKS = ("DexBench/Relocate-mustard-v2", "DexBench/Relocate-sugar_box-v2")


def _children(pid: int) -> list[int]:
    """Pids whose parent is ``pid`` (Linux /proc)."""
    out = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                stat = (entry / "stat").read_text()
            except OSError:
                continue
            if int(stat.rsplit(")", 1)[1].split()[1]) == pid:
                out.append(int(entry.name))
    return out


def _alive(pid: int) -> bool:
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat.rsplit(")", 1)[1].split()[0] != "Z"


def _start(tmp_path: Path) -> tuple[subprocess.Popen, Path]:
    store = tmp_path / "runs.sqlite"
    args = [sys.executable, "-m", "dexbench", "evaluate", "--policy", "zero", "--episodes", "6",
            "--workers", "2", "--quiet", "--store", str(store)]
    for t in TASKS:
        args += ["--task", t]
    env = {**os.environ, "PYTHONPATH": str(CODE), "DEXBENCH_DATA": ""}
    proc = subprocess.Popen(args, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:  # wait for both workers and a first stored episode
        if len(_children(proc.pid)) >= 2 and _stored(store) >= 1:
            return proc, store
        time.sleep(0.2)
    proc.kill()
    pytest.fail("the evaluation did not start its workers within 60 s")


def _stored(store: Path) -> int:
    if not store.exists():
        return 0
    try:
        with sqlite3.connect(store, timeout=1) as db:
            return db.execute("SELECT COUNT(*) FROM episodes").fetchone()[0]
    except sqlite3.Error:
        return 0


@pytest.mark.slow  # two real 2-worker evaluations (~10 s each of both cores): CI's slow step
@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGTERM])
def test_killing_the_parent_leaves_no_worker_alive(tmp_path, sig):
    proc, store = _start(tmp_path)
    workers = _children(proc.pid)
    proc.send_signal(sig)
    proc.wait(timeout=30)
    deadline = time.monotonic() + 5.0
    while any(_alive(w) for w in workers) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not [w for w in workers if _alive(w)], "workers outlived their parent by 5 s"
    assert _stored(store) >= 1  # the committed episodes are still there ...
    copy = tmp_path / "copy.sqlite"  # ... and in the main file alone, even after a SIGKILL
    copy.write_bytes(store.read_bytes())
    assert _stored(copy) >= 1
    if sig == signal.SIGTERM:
        assert proc.returncode == 143 and "terminated (SIGTERM)" in proc.stderr.read()
        wal = store.with_name(store.name + "-wal")
        assert not wal.exists() or wal.stat().st_size == 0  # checkpointed into the main file


def test_one_writer_per_store(tmp_path):
    config = {"dexbench_version": "0", "policy": "zero", "policy_hash": "x", "env_kwargs": {},
              "seed": 0, "episodes": 1, "tasks": list(TASKS)}
    with ResultsStore(tmp_path / "s.sqlite") as first:
        first.start_run(config)
        with ResultsStore(tmp_path / "s.sqlite") as second:
            with pytest.raises(StoreError, match="being written by another dexbench run") as err:
                second.start_run(config)
            assert "\n" not in str(err.value)
            assert second.runs()  # reading while another run writes is fine
    with ResultsStore(tmp_path / "s.sqlite") as third:  # released on close
        third.start_run(config, resume=True)


@pytest.mark.parametrize("content", [
    b"SQLite format 3\x00" + b"garbage" * 200,
    b"not a database at all",
])
def test_a_damaged_store_is_one_line(tmp_path, content):
    path = tmp_path / "bad.sqlite"
    path.write_bytes(content)
    with pytest.raises(StoreError) as err:
        ResultsStore(path)
    assert str(path) in str(err.value) and "\n" not in str(err.value)
    out = subprocess.run([sys.executable, "-m", "dexbench", "report", str(path)], text=True,
                         capture_output=True, env={**os.environ, "PYTHONPATH": str(CODE)})
    assert out.returncode == 2 and len(out.stderr.strip().splitlines()) == 1


@pytest.mark.parametrize("seed", ["-1", "x", "1.5"])
def test_bad_seeds_are_usage_errors(seed):
    out = subprocess.run([sys.executable, "-m", "dexbench", "evaluate", "--task", TASKS[0],
                          "--policy", "zero", "--seed", seed], text=True, capture_output=True,
                         env={**os.environ, "PYTHONPATH": str(CODE)})
    assert out.returncode == 2 and "--seed" in out.stderr and "Traceback" not in out.stderr
