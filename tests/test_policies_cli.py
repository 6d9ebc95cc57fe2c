"""Policies (baselines, spec loader), the evaluation runner and the ``dexbench`` CLI."""

from __future__ import annotations

import importlib.util
import json
import math
import subprocess
import sys
import textwrap

import gymnasium as gym
import numpy as np
import pytest

from dexbench.errors import DexBenchError
from dexbench.evaluation import evaluate, to_jsonable, write_json
from dexbench.evaluation.summary import FAMILY_COLUMNS
from dexbench.policies import (
    FunctionPolicy,
    PolicySpecError,
    RandomPolicy,
    ReplayPolicy,
    ZeroPolicy,
    load_policy,
)
from dexbench.registry import list_tasks

BUILTIN_ID = "DexBench/Relocate-mustard-v2"
BUILTIN_ID2 = "DexBench/Relocate-master_chef_can-v2"


def _task_ids() -> list[str]:
    """Two tasks: the built-in ones once synthetic references exist, else DexYCB-derived ones."""
    if importlib.util.find_spec("dexbench.references.synthetic") is not None:
        return [BUILTIN_ID, BUILTIN_ID2]
    ids = [e.id for e in list_tasks(obj="mustard", source="dexycb")]
    ids += [e.id for e in list_tasks(source="dexycb") if e.task.object != "mustard"]
    if len(ids) < 2:
        pytest.skip("no built-in references yet and no DexYCB-derived tasks (set DEXBENCH_DATA)")
    return ids[:2]


@pytest.fixture(scope="module")
def task_ids() -> list[str]:
    return _task_ids()


POLICY_FILE = textwrap.dedent(
    """
    import numpy as np

    class Replay:
        def reset(self, task_info):
            self.actions, self.k = task_info["reference_actions"], 0
        def act(self, obs):
            self.k += 1
            return self.actions[min(self.k, len(self.actions) - 1)]

    instance = Replay()

    def make():
        return Replay()

    def constant(obs):
        return np.zeros(30, dtype=np.float32)

    class NeedsArgs:
        def __init__(self, width):
            pass
        def act(self, obs):
            return obs

    NOT_A_POLICY = 3

    class Flaky(Replay):
        '''Seed 0: raises at step 10; 1: NaN; 2: wrong shape; others: replay.'''
        def reset(self, task_info):
            super().reset(task_info)
            self.mode = task_info["seed"]
        def act(self, obs):
            action = super().act(obs)
            if self.mode == 0 and self.k == 11:
                raise RuntimeError("boom at step 10")
            if self.mode == 1 and self.k == 5:
                return np.full_like(action, np.nan)
            if self.mode == 2:
                return action[:-1]
            return action
    """
)


@pytest.fixture()
def policy_file(tmp_path):
    path = tmp_path / "my_policies.py"
    path.write_text(POLICY_FILE)
    return path


def _box_info(n: int = 4, actions: np.ndarray | None = None, seed: int | None = 0) -> dict:
    return {"action_space": gym.spaces.Box(-1.0, 1.0, (n,), np.float32), "seed": seed,
            "reference_actions": actions if actions is not None else np.zeros((3, n), np.float32)}


# ---------------------------------------------------------------- baselines and loader
def test_baselines_behave():
    zero = load_policy("zero")
    assert isinstance(zero, ZeroPolicy)
    zero.reset(_box_info(4))
    assert np.array_equal(zero.act(np.zeros(5)), np.zeros(4))

    rand = load_policy("random")
    assert isinstance(rand, RandomPolicy)
    rand.reset(_box_info(4, seed=3))
    a = [rand.act(None) for _ in range(3)]
    rand.reset(_box_info(4, seed=3))
    assert np.array_equal(a[0], rand.act(None))  # reseeded per episode
    assert np.all(np.abs(a) <= 1.0) and not np.array_equal(a[0], a[1])
    rand.reset(_box_info(4, seed=4))
    assert not np.array_equal(a[0], rand.act(None))

    replay = load_policy("replay")
    assert isinstance(replay, ReplayPolicy)
    ref = np.arange(12, dtype=np.float32).reshape(3, 4)
    replay.reset(_box_info(4, ref))
    rows = [replay.act(None) for _ in range(3)]
    assert np.array_equal(rows[0], ref[1]) and np.array_equal(rows[1], ref[2])
    assert np.array_equal(rows[2], ref[2])  # held past the end
    replay.reset(_box_info(4, ref))
    assert np.array_equal(replay.act(None), ref[1])


def test_load_policy_forms(policy_file, tmp_path, monkeypatch):
    assert type(load_policy(f"{policy_file}:Replay")).__name__ == "Replay"  # class
    assert type(load_policy(f"{policy_file}:instance")).__name__ == "Replay"  # instance
    assert type(load_policy(f"{policy_file}:make")).__name__ == "Replay"  # factory
    fn = load_policy(f"{policy_file}:constant")  # obs -> action function
    assert isinstance(fn, FunctionPolicy) and fn.act(None).shape == (30,)
    assert isinstance(load_policy("dexbench.policies.baselines:ZeroPolicy"), ZeroPolicy)
    monkeypatch.syspath_prepend(str(tmp_path))
    assert type(load_policy("my_policies:Replay")).__name__ == "Replay"  # module:attr


@pytest.mark.parametrize(
    "spec, match",
    [
        ("nope", "unknown policy spec"),
        ("no_such_module_xyz:Policy", "no module named 'no_such_module_xyz'"),
        ("missing/file.py:Policy", "not found"),
        ("{file}:Missing", "has no attribute 'Missing'"),
        ("{file}:NeedsArgs", "cannot be built with no arguments"),
        ("{file}:NOT_A_POLICY", "not a policy"),
        ("dexbench.policies:", "lacks a module/file or attribute"),
    ],
)
def test_bad_specs(spec, match, policy_file):
    with pytest.raises(PolicySpecError, match=match) as err:
        load_policy(spec.format(file=policy_file))
    assert isinstance(err.value, DexBenchError) and "\n" not in str(err.value)


# ---------------------------------------------------------------- evaluation
def test_evaluate_replay_finite(task_ids):
    result = evaluate(task_ids[:1], "replay", episodes=2, seed=5)
    eps = result["episodes"]
    assert [e["seed"] for e in eps] == [5, 6]
    for ep in eps:
        assert ep["error"] is None and ep["steps"] > 0 and math.isfinite(ep["return"])
        assert ep["terminated_reason"] in ("horizon", "off_track")
        # Every family reports its own columns (SUMMARY_KEYS spans all seven families).
        for key in FAMILY_COLUMNS["Relocate"]:
            assert math.isfinite(ep["metrics"][key]), key
    overall = result["summary"]["overall"]
    assert overall["n_episodes"] == 2 and overall["n_failed"] == 0
    assert all(math.isfinite(overall[k]) for k in ("success", *FAMILY_COLUMNS["Relocate"]))
    assert list(result["summary"]["tasks"]) == task_ids[:1]


def test_failing_policies_are_recorded(task_ids, policy_file):
    result = evaluate(task_ids, f"{policy_file}:Flaky", episodes=4, seed=0)
    eps = result["episodes"]
    assert len(eps) == 8
    for t, tid in enumerate(task_ids):
        raised, nan, shape, ok = eps[4 * t : 4 * t + 4]
        assert all(e["task_id"] == tid for e in (raised, nan, shape, ok))
        assert raised["terminated_reason"] == "policy_error" and raised["steps"] == 10
        assert "RuntimeError" in raised["error"] and "boom" in raised["error"]
        assert nan["terminated_reason"] == "action_error" and "NaN" in nan["error"]
        assert nan["steps"] == 4
        assert shape["terminated_reason"] == "action_error" and "shape" in shape["error"]
        assert shape["steps"] == 0
        for failed in (raised, nan, shape):
            assert failed["metrics"]["SR10"] == 0.0 and failed["metrics"]["SR3_contact"] == 0.0
            assert "E_h_cm" in failed["metrics"]
        assert ok["error"] is None and ok["steps"] > 10
        block = result["summary"]["tasks"][tid]
        assert block["n_episodes"] == 4 and block["n_failed"] == 3
    assert result["summary"]["overall"]["n_failed"] == 6


def test_json_nan_is_null(tmp_path):
    out = write_json({"a": float("nan"), "b": [np.float32(1.5), np.int64(2)], "c": np.inf},
                     tmp_path / "r.json")
    data = json.loads(out.read_text(), parse_constant=lambda c: pytest.fail(f"bare {c}"))
    assert data == {"a": None, "b": [1.5, 2], "c": None}
    assert to_jsonable({"x": (np.bool_(True),)}) == {"x": [True]}


def test_evaluate_rejects_bad_ids():
    with pytest.raises(DexBenchError, match="not a DexBench task id"):
        evaluate(["garbage"], "zero", episodes=1, seed=0)
    with pytest.raises(DexBenchError, match="not a registered task"):
        evaluate(["DexBench/Relocate-mustard-nosuchref-v2"], "zero", episodes=1, seed=0)


# ---------------------------------------------------------------- CLI
def _cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "dexbench", *args], capture_output=True,
                          text=True, timeout=120)


def test_cli_list_count():
    proc = _cli("list", "--count")
    assert proc.returncode == 0, proc.stderr
    assert int(proc.stdout.strip()) == len(list_tasks())
    proc = _cli("list", "--family", "Relocate", "--object", "mustard")
    assert proc.stdout.split() == [e.id for e in list_tasks(family="Relocate", obj="mustard")]


def test_cli_evaluate_json(task_ids, tmp_path):
    out = tmp_path / "sub" / "report.json"
    proc = _cli("evaluate", "--task", task_ids[0], "--policy", "zero", "--episodes", "2",
                "--seed", "3", "--json", str(out))
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.count("seed=") == 2 and "overall" in proc.stdout
    data = json.loads(out.read_text(), parse_constant=lambda c: pytest.fail(f"bare {c}"))
    assert set(data) >= {"episodes", "summary"}
    assert [e["seed"] for e in data["episodes"]] == [3, 4]
    assert data["summary"]["overall"]["n_episodes"] == 2
    # A block holds success and the columns of the run's families (here Relocate's).
    assert {"success", *FAMILY_COLUMNS["Relocate"]} <= set(data["summary"]["tasks"][task_ids[0]])


@pytest.mark.parametrize(
    "args, match",
    [
        (["--task", "garbage", "--policy", "zero"], "not a DexBench task id"),
        (["--task", "{task}", "--policy", "no_such_module_xyz:P"], "no module named"),
        (["--task", "{task}", "--policy", "zero", "--reward", "bogus"], "unknown reward module"),
        (["--task", "{task}", "--policy", "zero", "--physics", "turbo"], "choose one of shipped"),
    ],
)
def test_cli_errors_are_one_line(args, match, task_ids, capsys):
    from dexbench.cli import main

    assert main(["evaluate", *[a.format(task=task_ids[0]) for a in args]]) != 0
    err = capsys.readouterr().err
    assert match in err and len(err.strip().splitlines()) == 1


def test_cli_info(task_ids, capsys):
    from dexbench.cli import main

    assert main(["info", task_ids[0]]) == 0
    out = capsys.readouterr().out
    for word in ("family", "Relocate", "horizon", "action size", "success", "default reward"):
        assert word in out
