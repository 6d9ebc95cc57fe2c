"""The committed `default` baselines are what a fresh run gives on this machine (slow: CI's step).

Every field of every episode record must match, except wall times: integers, strings and success
exactly, other floats to a relative 1e-9 (*choice*: NumPy picks SIMD kernels per CPU, so a reward
summed on another CPU may differ in its last bits; physics and outcomes may not). The failure
names the first differing task and field.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent / "leaderboard" / "submissions" / "default"
POLICIES = ("zero", "random", "replay", "follow")
IGNORED = {"wall_time_s"}


def first_difference(old, new, path: str = "") -> str | None:
    """Where two JSON-like values first differ (None when they agree)."""
    if isinstance(old, dict) and isinstance(new, dict):
        for key in sorted(set(old) | set(new)):
            if key in IGNORED:
                continue
            if key not in old or key not in new:
                return f"{path}{key}: only in {'committed' if key in old else 'fresh'} record"
            diff = first_difference(old[key], new[key], f"{path}{key}.")
            if diff:
                return diff
        return None
    if isinstance(old, float) or isinstance(new, float):
        a, b = float(old if old is not None else math.nan), float(new if new is not None else math.nan)
        same = (math.isnan(a) and math.isnan(b)) or math.isclose(a, b, rel_tol=1e-9, abs_tol=1e-12)
        return None if same else f"{path.rstrip('.')}: committed {old!r}, fresh {new!r}"
    return None if old == new else f"{path.rstrip('.')}: committed {old!r}, fresh {new!r}"


@pytest.mark.slow
@pytest.mark.parametrize("policy", POLICIES)
def test_committed_default_baseline_reproduces(policy, monkeypatch, tmp_path):
    from dexbench.evaluation import evaluate, to_jsonable
    from dexbench.suites import load_suite

    committed = json.loads((ROOT / policy / "results.json").read_text())
    monkeypatch.setenv("DEXBENCH_DATA", "")
    suite = load_suite("default")
    fresh = evaluate(list(suite.tasks), policy, suite.episodes, suite.seed, suite=suite, workers=2)
    old = {(e["task_id"], e["seed"]): e for e in committed["episodes"]}
    for rec in to_jsonable(fresh["episodes"]):
        key = (rec["task_id"], rec["seed"])
        assert key in old, f"{key}: not in the committed {policy} baseline"
        diff = first_difference(old[key], rec)
        assert diff is None, f"{policy} on {key[0]} (seed {key[1]}) differs: {diff}"


def test_first_difference_names_the_field():
    assert first_difference({"a": 1, "m": {"x": 1.0}}, {"a": 1, "m": {"x": 1.0 + 1e-12}}) is None
    assert first_difference({"a": 1, "m": {"x": 1.0}}, {"a": 1, "m": {"x": 1.1}}) == \
        "m.x: committed 1.0, fresh 1.1"
    assert first_difference({"wall_time_s": 1.0}, {"wall_time_s": 2.0}) is None
    assert "only in fresh" in first_difference({}, {"b": 1})
