"""The privileged oracle, certificates and certified references."""

from __future__ import annotations

import json

import numpy as np
import pytest

from dexbench import certify as cert_mod
from dexbench.errors import DexBenchError
from dexbench.evaluation.episode import run_episode, task_info
from dexbench.policies.baselines import ReplayPolicy
from dexbench.policies.oracle import OraclePolicy, OracleSettings, _to_frame
from dexbench.references.reference import Reference
from dexbench.tasks.factory import make_env

TASK = "DexBench/Relocate-mustard-v2"
TINY = {"samples": 4, "horizon": 2, "knots": 2, "mode": "mppi"}


@pytest.fixture
def certified_home(tmp_path, monkeypatch):
    """Certified references go to (and are discovered from) a temporary folder."""
    folder = tmp_path / "imported" / "certified"
    monkeypatch.setenv("DEXBENCH_CERTIFIED", str(folder))
    monkeypatch.setenv("DEXBENCH_IMPORTED", str(tmp_path / "imported"))
    return folder


def _actions(env, policy, steps):
    obs, _ = env.reset(seed=0)
    info = task_info(env, 0)
    info["env"] = env
    policy.reset(info)
    out = []
    for _ in range(steps):
        a = policy.act(obs)
        out.append(a)
        obs, *_ = env.step(a)
    return np.array(out)


def test_to_frame_is_the_inverse_rotation():
    import mujoco

    rng = np.random.default_rng(0)
    q = rng.standard_normal(4)
    q /= np.linalg.norm(q)
    v = rng.standard_normal((5, 3))
    R = np.empty(9)
    mujoco.mju_quat2Mat(R, q)
    np.testing.assert_allclose(_to_frame(v, q), v @ R.reshape(3, 3), atol=1e-12)


def test_oracle_refuses_without_the_env():
    with pytest.raises(RuntimeError, match="privileged"):
        OraclePolicy(**TINY).reset({"task_id": TASK, "seed": 0})


def test_oracle_is_deterministic_and_seeded():
    env = make_env(TASK)
    a1 = _actions(env, OraclePolicy(**TINY), 6)
    a2 = _actions(env, OraclePolicy(**TINY), 6)
    a3 = _actions(env, OraclePolicy(**TINY, seed=5), 6)
    assert a1.dtype == np.float32 and a1.shape == (6, env.action_space.shape[0])
    assert np.array_equal(a1, a2)
    assert not np.array_equal(a1, a3)
    assert np.all(np.abs(a1) <= 1.0)


def test_one_sample_oracle_is_replay():
    """Sample 0 is the unperturbed plan: with one sample the oracle commands the reference —
    as is, or moved with the object's perturbed start (`follow_object_start`), which moves the
    pre-grasp approach by the drawn offset and leaves the goal frame's targets alone."""
    from dexbench.policies.oracle import follow_object_start

    env = make_env(TASK)
    acts = _actions(env, OraclePolicy(samples=1, horizon=2, knots=2, follow_object_start=False), 5)
    np.testing.assert_allclose(acts, env.reference_actions[1:6], atol=1e-6)
    acts = _actions(env, OraclePolicy(samples=1, horizon=2, knots=2), 5)
    plan = follow_object_start(env, env.episode_reference())
    np.testing.assert_allclose(acts, plan.actions[1:6], atol=1e-6)
    assert env.start_draw["object_shift"] and not np.allclose(acts, env.reference_actions[1:6])
    np.testing.assert_allclose(plan.actions[-1], env.reference_actions[-1], atol=1e-6)


class _Probe:
    def __init__(self, privileged):
        self.privileged = privileged
        self.saw_env = None

    def reset(self, info):
        self.saw_env = "env" in info

    def act(self, obs):
        return np.zeros(30, dtype=np.float32)


def test_only_privileged_policies_get_the_env():
    env = make_env(TASK)
    plain, privileged = _Probe(False), _Probe(True)
    run_episode(env, plain, 0)
    run_episode(env, privileged, 0)
    assert plain.saw_env is False and privileged.saw_env is True


def test_reference_robot_ctrl_round_trip(tmp_path):
    T = 4
    ref = Reference(object_ids=("mustard",), object_pos=np.zeros((T, 1, 3)),
                    object_quat=np.tile([1.0, 0, 0, 0], (T, 1, 1)),
                    robot_ctrl={"adroit": np.arange(T * 3, dtype=float).reshape(T, 3)})
    back = Reference.load(ref.save(tmp_path / "r.npz"))
    assert back.equals(ref)
    assert ref.slice(1, 3).robot_ctrl["adroit"].shape == (2, 3)
    from dexbench.errors import ReferenceFormatError

    bad = ref.copy()
    bad.robot_ctrl = {"adroit": np.zeros((T + 1, 3))}
    with pytest.raises(ReferenceFormatError, match="robot_ctrl/adroit"):
        bad.validate()


def test_certified_reference_replays_bit_for_bit(certified_home):
    """A certified (here: one-sample, i.e. replay) oracle episode becomes a reference whose
    replay re-runs the same physics exactly."""
    cert = cert_mod.certify_task(TASK, attempts=1, settings=OracleSettings(
        samples=1, horizon=2, knots=2, follow_object_start=False))
    assert cert["error"] is None
    assert cert["certified"], cert
    cid = cert["certified_task_id"]
    assert cid == "DexBench/Relocate-mustard-builtin_certified-v2"
    index = json.loads((certified_home / "index.json").read_text())
    assert [r["name"] for r in index["references"]] == ["builtin_certified"]

    original = make_env(TASK)
    run_episode(original, ReplayPolicy(), 0)
    certified = make_env(cid)
    assert certified.horizon == original.horizon
    rec = run_episode(certified, ReplayPolicy(), 0)
    assert rec["metrics"]["SR10"] == 1.0 and rec["metrics"]["E_o_cm"] == 0.0
    # scored against the human demonstration's goal, not the oracle's own end state
    np.testing.assert_array_equal(certified.goal, original.goal)
    assert "human goal" not in certified.reference.meta and "human_goal" in certified.reference.meta
    a, b = original.episode_record(), certified.episode_record()
    assert np.array_equal(a.object_pos[1:], b.object_pos[1:])
    assert np.array_equal(a.keypoints, b.keypoints)


def test_certify_resumes_without_redoing(tmp_path, monkeypatch):
    calls = []

    def fake(task_id, attempts=3, settings=None, save=True, index=True, **kw):
        calls.append(task_id)
        if task_id.endswith("stop-v2"):
            raise KeyboardInterrupt  # the run is killed here
        return {"task_id": task_id, "certified": True, "attempts": [{}], "metrics": {"SR10": 1.0},
                "wall_time_s": 1.0, "error": None}

    monkeypatch.setattr(cert_mod, "certify_task", fake)
    ids = ["DexBench/Relocate-a-v2", "DexBench/Relocate-stop-v2", "DexBench/Relocate-c-v2"]
    with pytest.raises(KeyboardInterrupt):
        cert_mod.certify(ids, tmp_path)
    with open(tmp_path / cert_mod.LOG_NAME, "a") as f:
        f.write('{"task_id": "torn')  # a line cut by the kill is ignored
    calls.clear()
    ids[1] = "DexBench/Relocate-b-v2"
    done = cert_mod.certify(ids, tmp_path)
    assert calls == ["DexBench/Relocate-b-v2", "DexBench/Relocate-c-v2"]
    assert list(done) == ids


def test_a_task_that_cannot_be_certified_is_recorded():
    cert = cert_mod.certify_task("DexBench/Relocate-nosuchthing-v2", attempts=1)
    assert cert["certified"] is False and cert["error"]


def test_publish_and_lookup(tmp_path):
    certs = [{"task_id": TASK, "certified": True, "seed": 1, "attempts": [{}, {}],
              "wall_time_s": 12.34, "metrics": {"SR10": 1.0, "E_o_cm": 1.23456, "other": 3.0},
              "settings": OracleSettings().to_dict(), "error": None}]
    path = cert_mod.publish("demo", certs, tmp_path / "demo.json")
    doc = json.loads(path.read_text())
    assert doc["certified"] == 1 and doc["tasks"][TASK]["metrics"] == {"SR10": 1.0, "E_o_cm": 1.2346}
    found = cert_mod.certificate_for(TASK, tmp_path)
    assert found["attempts"] == 2 and found["published_in"] == "demo.json"
    assert cert_mod.certificate_for("DexBench/Relocate-mug-v2", tmp_path) is None


def test_task_card_shows_the_certificate(tmp_path, monkeypatch, capsys):
    from dexbench.cli import main

    monkeypatch.setattr(cert_mod, "CERTIFICATE_DIR", tmp_path)
    assert main(["info", TASK]) == 0
    assert "certified" in capsys.readouterr().out
    cert_mod.publish("demo", [{"task_id": TASK, "certified": True, "seed": 0, "attempts": [{}],
                               "wall_time_s": 30.0, "metrics": {"E_o_cm": 1.5, "SR_o": 0.9},
                               "error": None}])
    assert main(["info", TASK]) == 0
    line = next(ln for ln in capsys.readouterr().out.splitlines() if ln.startswith("certified"))
    assert "yes" in line and "E_o_cm 1.50" in line and "demo.json" in line


@pytest.mark.slow
def test_certify_first_attempt_is_the_oracle_evaluation(certified_home, tmp_path):
    """`dexbench certify --json` reports exactly the episodes `evaluate --policy oracle` runs."""
    from dexbench.evaluation.runner import evaluate

    certs = cert_mod.certify([TASK], tmp_path / "run", attempts=1, oracle_first=True)  # as --json
    report = cert_mod.oracle_report([TASK], certs)
    direct = evaluate([TASK], "oracle", 1, 0)
    assert report["config"] == direct["config"]
    a, b = report["episodes"][0], direct["episodes"][0]
    assert {k: a[k] for k in a if k != "wall_time_s"} == {k: b[k] for k in b if k != "wall_time_s"}
    assert report["summary"]["overall"]["success"] == direct["summary"]["overall"]["success"]


def test_retry_failed_reruns_only_the_uncertified(tmp_path, monkeypatch):
    calls = []

    def fake(task_id, attempts=3, settings=None, save=True, index=True, **kw):
        calls.append((task_id, attempts))
        return {"task_id": task_id, "certified": attempts > 1 or task_id.endswith("a-v2"),
                "attempts": [{}] * attempts, "metrics": {}, "wall_time_s": 1.0, "error": None}

    monkeypatch.setattr(cert_mod, "certify_task", fake)
    ids = ["DexBench/Relocate-a-v2", "DexBench/Relocate-b-v2"]
    cert_mod.certify(ids, tmp_path, attempts=1)
    calls.clear()
    done = cert_mod.certify(ids, tmp_path, attempts=3, retry_failed=True)
    assert calls == [("DexBench/Relocate-b-v2", 3)]
    assert all(c["certified"] for c in done.values())
    # with start seeds, "failed" means not witnessed (2 of 3), even when seed 0 passed
    for c in done.values():
        c["witnessed"] = c["task_id"].endswith("b-v2")
    (tmp_path / cert_mod.LOG_NAME).write_text("".join(json.dumps(c) + "\n" for c in done.values()))
    calls.clear()
    cert_mod.certify(ids, tmp_path, attempts=3, retry_failed=True, start_seeds=(0, 1, 2))
    assert calls == [("DexBench/Relocate-a-v2", 3)]


def test_a_suite_can_require_certified_tasks(tmp_path, monkeypatch):
    import dexbench.certificates
    from dexbench.errors import UnknownTaskError
    from dexbench.suites import Suite, check_available

    monkeypatch.setattr(cert_mod, "CERTIFICATE_DIR", tmp_path)  # where certify publishes
    monkeypatch.setattr(dexbench.certificates, "CERTIFICATE_DIR", tmp_path)  # where suites look
    other = "DexBench/Relocate-mug-v2"
    suite = Suite("demo", 1, "", "none", 0, 1, (TASK, other), require_certified=True)
    cert_mod.publish("demo", [{"task_id": TASK, "certified": True, "attempts": [{}],
                               "wall_time_s": 1.0, "metrics": {}, "error": None},
                              {"task_id": other, "certified": False, "attempts": [{}],
                               "wall_time_s": 1.0, "metrics": {}, "error": None}])
    check_available(suite, (TASK,))
    with pytest.raises(UnknownTaskError, match="requires certified tasks.*Relocate-mug-v2"):
        check_available(suite, (TASK, other))


@pytest.mark.slow
def test_killed_certification_resumes_without_redoing(tmp_path):
    """SIGKILL `dexbench certify` after its first certificate; the rerun does only the rest."""
    import os
    import signal
    import subprocess
    import sys
    import time

    ids = ["DexBench/Relocate-mustard-v2", "DexBench/Relocate-mug-v2",
           "DexBench/Relocate-sugar_box-v2"]
    out = tmp_path / "run"
    env = {**os.environ, "DEXBENCH_IMPORTED": str(tmp_path / "imported"),
           "DEXBENCH_CERTIFIED": str(tmp_path / "imported" / "certified")}
    cmd = [sys.executable, "-m", "dexbench", "certify", "--tasks", *ids, "--attempts", "1",
           "--samples", "1", "--horizon", "2", "--out", str(out)]
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    log = out / cert_mod.LOG_NAME
    deadline = time.time() + 300
    while time.time() < deadline and not (log.is_file() and log.read_text().count("\n") >= 1):
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    first = cert_mod.read_log(log)
    assert 1 <= len(first) < len(ids)
    done = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    final = cert_mod.read_log(log)
    assert list(final) == ids
    lines = [ln for ln in log.read_text().splitlines() if ln.strip()]
    assert len(lines) == len(ids)  # nothing certified twice
    for tid in first:
        assert final[tid]["wall_time_s"] == first[tid]["wall_time_s"]


def test_no_attempt_starts_after_the_budget(monkeypatch):
    """Attempts stop once the budget is spent; the certificate says it ran over."""
    seen = []

    def failing_episode(env, policy, seed):
        seen.append(policy)
        return {"metrics": {"success": 0.0, "E_o_cm": 5.0}, "wall_time_s": 0.0, "steps": 1,
                "terminated_reason": "horizon"}, {}

    monkeypatch.setattr(cert_mod, "_episode", failing_episode)
    cert = cert_mod.certify_task(TASK, attempts=3, save=False, budget_s=0.0,
                                 env_kwargs={"start": "nominal"})
    # the open-loop witnesses (one episode each, budget or not), then the first oracle attempt,
    # no other oracle seed
    assert len(seen) == len(cert["attempts"]) == 3 and cert["over_budget"] is True
    assert [a["witness"] for a in cert["attempts"]] == ["replay", "follow", "oracle"]
    assert cert["env_kwargs"] == {"start": "nominal"} and cert["certified"] is False
    cert = cert_mod.certify_task(TASK, attempts=3, save=False, budget_s=None)
    assert [a["witness"] for a in cert["attempts"]] == ["replay", "follow", "oracle", "oracle",
                                                         "oracle"]
    assert [a["seed"] for a in cert["attempts"]] == [None, None, 0, 1, 2]
    assert cert["over_budget"] is False
    cert = cert_mod.certify_task(TASK, attempts=2, save=False, budget_s=None, replay=False)
    assert [a["witness"] for a in cert["attempts"]] == ["oracle", "oracle"]
    # for `--json` (the oracle's report) the oracle's first seed leads, and its record is kept
    cert = cert_mod.certify_task(TASK, attempts=2, save=False, budget_s=None, oracle_first=True)
    assert [a["witness"] for a in cert["attempts"]] == ["oracle", "replay", "follow", "oracle"]
    assert "first_record" in cert


def test_replay_is_a_witness_when_it_passes():
    """The built-in mustard's replay relocates it from the nominal start: tried first (with the
    oracle's report asked for: after a failed first oracle attempt), replay certifies the task."""
    calls = []

    def oracle_fails_replay_runs(env, policy, seed):
        calls.append(type(policy).__name__)
        if isinstance(policy, OraclePolicy):
            return {"metrics": {"success": 0.0, "E_o_cm": 9.0}, "wall_time_s": 0.0, "steps": 1,
                    "terminated_reason": "horizon"}, {}
        return real_episode(env, policy, seed)

    real_episode = cert_mod._episode
    import unittest.mock

    with unittest.mock.patch.object(cert_mod, "_episode", oracle_fails_replay_runs):
        cert = cert_mod.certify_task(TASK, attempts=3, save=False, env_kwargs={"start": "nominal"},
                                     oracle_first=True)
    assert calls == ["OraclePolicy", "ReplayPolicy"]
    assert cert["certified"] is True and cert["witness"] == "replay" and cert["seed"] is None


def test_the_oracle_split_is_subjects_01_03_for_tuning_and_04_08_held_out():
    from dexbench.paths import data_root
    from dexbench.registry import list_tasks
    from dexbench.suites import load_suite

    if data_root() is None:
        pytest.skip("needs the DexYCB-derived references: set DEXBENCH_DATA")
    tuning, held = cert_mod.oracle_split_tasks("tuning"), cert_mod.oracle_split_tasks("held_out")
    subject = {e.id: e.subject for e in list_tasks(family="Relocate", source="dexycb")}
    assert {subject[t] for t in tuning} == {1, 2, 3}
    assert {subject[t] for t in held} == {4, 5, 6, 7, 8}
    assert sorted(tuning + held) == sorted(load_suite("dexycb-relocate").tasks)
    with pytest.raises(DexBenchError, match="tuning.*held_out"):
        cert_mod.oracle_split_tasks("seen")


def test_a_task_is_witnessed_on_two_of_three_start_seeds(monkeypatch):
    """Each start seed gets its own witnesses; k of n is recorded, witnessed when k ≥ 2n/3."""
    passes = {0: False, 1: True, 2: True}
    seen = []

    def episode(env, policy, seed):
        seen.append(seed)
        ok = passes[seed] and isinstance(policy, OraclePolicy)
        return {"metrics": {"success": float(ok), "E_o_cm": 1.0}, "wall_time_s": 0.0, "steps": 1,
                "terminated_reason": "horizon"}, {}

    monkeypatch.setattr(cert_mod, "_episode", episode)
    cert = cert_mod.certify_task(TASK, attempts=2, save=False, start_seeds=(0, 1, 2))
    # seed 0: replay, follow, oracle, oracle; seeds 1, 2: replay, follow, then the oracle passes
    assert seen == [0, 0, 0, 0, 1, 1, 1, 2, 2, 2]
    assert (cert["witnessed_k"], cert["witnessed_n"], cert["witnessed"]) == (2, 3, True)
    assert cert["certified"] is False and len(cert["attempts"]) == 4
    assert [r["certified"] for r in cert["start_seeds"]] == [False, True, True]
    passes[1] = False
    seen.clear()
    cert = cert_mod.certify_task(TASK, attempts=1, save=False, start_seeds=(0, 1, 2))
    # seeds 0 and 1 fail: 2 of 3 is out of reach, so seed 2 is not run (and counts as failed)
    assert seen == [0, 0, 0, 1, 1, 1] and cert["skipped_start_seeds"] == [2]
    assert cert["witnessed_n"] == 3
    assert (cert["witnessed_k"], cert["witnessed"]) == (0, False)
