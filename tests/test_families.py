"""Every family: makes, resets and steps; task cards; registry size; family-specific info."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest
from family_examples import EXAMPLES, missing_data

from dexbench.cli import main
from dexbench.evaluation import evaluate
from dexbench.registry import RULES, list_tasks


def test_every_family_has_an_example():
    assert set(EXAMPLES) == set(RULES)


@pytest.mark.parametrize("family", sorted(EXAMPLES))
def test_family_makes_resets_steps_and_has_a_card(family, capsys):
    if missing_data(family):
        pytest.skip(missing_data(family))
    env = gym.make(EXAMPLES[family])
    obs, info = env.reset(seed=0)
    env.action_space.seed(0)  # unseeded full-range actions sometimes blew up the Conveyor physics
    for _ in range(3):
        obs, reward, term, trunc, info = env.step(env.action_space.sample())
        assert np.isfinite(obs).all() and np.isfinite(reward)
    env.close()
    assert main(["info", EXAMPLES[family]]) == 0
    card = capsys.readouterr().out
    for field in ("goal", "success", "horizon", "default reward"):
        assert field in card


def _fresh_count() -> int:
    code = "from dexbench.registry import iter_tasks; print(sum(1 for _ in iter_tasks()))"
    env = {**os.environ, "DEXBENCH_DATA": "", "DEXBENCH_IMPORTED": ""}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                         check=True)
    return int(out.stdout)


def test_registry_size_on_a_fresh_machine():
    assert _fresh_count() >= 1000


def test_registry_size_with_the_shared_data(data_root):
    assert len(list_tasks()) >= 5000


def test_bimanual_tracks_both_hands():
    env = gym.make("DexBench/Bimanual-mustard-carry-shadow-v2")
    obs, info = env.reset(seed=0)
    assert info["fingertip_pos"].shape == (10, 3) and info["palm_pos"].shape == (2, 3)
    u = env.unwrapped
    assert len(u.task.objects) == 2
    # Either hand losing its object fails the episode: push the left hand's object away.
    for k in range(u.reference.pregrasp_step + 1):
        env.step(u.reference_actions[k + 1])
    a = u.index.object_qpos[1]
    u.data.qpos[a:a + 3] += np.array([0.0, 0.6, 0.0])
    _, _, term, _, info = env.step(u.reference_actions[u.step_count + 1])
    assert term and info["terminated_reason"] == "off_track"
    assert info["episode_metrics"]["track_success"] == 0.0


def test_handover_passes_the_object_between_hands():
    env = gym.make("DexBench/Bimanual-tomato_soup_can-handover-shadow-v2").unwrapped
    ref = env.reference
    pos = ref.object_pos[:, 0]
    mid = pos[len(pos) // 2]
    assert pos[0, 0] > 0.1 and abs(mid[0]) < 0.05  # picked up on the right, put down at the centre
    assert np.linalg.norm(pos[-1] - mid) > 0.1  # then carried away by the left hand
    right, left = ref.human_keypoints[:, 0, 0], ref.human_keypoints[:, 1, 0]
    # First the right hand moves with the object while the left waits; at the end the left hand
    # moves with it while the right one stays where it let go.
    early, late = slice(20, 60), slice(-40, None)
    np.testing.assert_allclose(np.ptp(left[early], axis=0), 0.0, atol=1e-9)
    assert np.ptp(right[early], axis=0).max() > 0.05
    np.testing.assert_allclose(np.ptp(right[late], axis=0), 0.0, atol=1e-9)
    np.testing.assert_allclose(left[late] - left[-40], pos[late] - pos[-40], atol=0.03)


def test_pour_and_place_inside_report_their_state():
    env = gym.make("DexBench/Pour-mustard-v2")
    _, info = env.reset(seed=0)
    assert 0.0 <= info["tilt_deg"] < 20.0
    ref = env.unwrapped.reference
    from dexbench.metrics.pour import tilt_deg

    assert tilt_deg(ref.object_quat[-1, 0]) > 60.0  # the reference tilts the container
    env = gym.make("DexBench/PlaceInside-tomato_soup_can-v2")
    _, info = env.reset(seed=0)
    assert info["inside"] is False
    u = env.unwrapped
    assert u.task.objects[1].id == "ycb/024_bowl"
    from dexbench.metrics.place_inside import inside
    from dexbench.tasks.place_inside import container_volume

    r = u.reference
    bowl = container_volume(str(u.task.objects[1].visual_mesh))
    assert inside(r.object_pos[-1, 0], r.object_pos[-1, 1], r.object_quat[-1, 1], bowl)


def test_grasp_reports_the_wrench_residual_and_the_oracle_tracks_perfectly():
    # From the nominal start: a seeded one moves the object off the reference's first frame.
    result = evaluate(["DexBench/Grasp-mustard-v2", "DexBench/Track-banana-v2"], "reference", 1, 0,
                      env_kwargs={"start": "nominal"})
    grasp, track = (e["metrics"] for e in result["episodes"])
    assert np.isfinite(grasp["wrench_residual"]) and "hold_s" in grasp
    assert track["ADD_AUC"] == 1.0 and track["track_success"] == 1.0


def _sample(n: int, seed: int) -> list[str]:
    """A seeded sample of ids covering every (family, hand) pair, then filled at random."""
    rng = np.random.default_rng(seed)
    tasks = list_tasks()
    groups: dict[tuple[str, str], list[str]] = {}
    for e in tasks:
        groups.setdefault((e.task.family, e.task.hand), []).append(e.id)
    picked = {ids[rng.integers(len(ids))] for ids in groups.values()}
    rest = [e.id for e in tasks if e.id not in picked]
    picked |= set(rng.choice(rest, size=max(0, n - len(picked)), replace=False).tolist())
    return sorted(picked)


@pytest.mark.slow
def test_a_seeded_sample_of_200_ids_makes_and_steps():
    ids = _sample(200, seed=0)
    assert len(ids) == 200
    failures = []
    for tid in ids:
        try:
            env = gym.make(tid)
            env.reset(seed=0)
            for _ in range(3):
                obs, *_ = env.step(env.action_space.sample())
            assert np.isfinite(obs).all()
            env.close()
        except Exception as exc:  # collect them all, report at once
            failures.append(f"{tid}: {type(exc).__name__}: {exc}")
    assert not failures, "\n".join(failures)


def test_suite_manifests_are_consistent():
    from dexbench.suites import load_suite, suite_names

    names = suite_names()
    assert {"default", "dexycb-relocate-5", "dexycb-relocate", "tcdm", "cross-hand"} <= set(names)
    for name in names:
        suite = load_suite(name)
        assert suite.version >= 1 and suite.episodes >= 1 and suite.tasks
        assert len(set(suite.tasks)) == len(suite.tasks)
        for split in suite.splits.values():
            assert set(split) <= set(suite.tasks)
    five = load_suite("dexycb-relocate-5")
    assert {t.split("-")[1] for t in five.tasks} == {"mustard", "tomato_soup_can", "sugar_box",
                                                      "extra_large_clamp", "mug"}
    assert not set(five.splits["seen_subjects"]) & set(five.splits["unseen_subjects"])


def test_default_keeps_only_witnessed_tasks():
    """Every `default` task has a published witness on at least 2 of 3 start seeds; every candidate
    it leaves out is in ``removed`` with its reason (issue "Every suite task provably solvable")."""
    from dexbench.certificates import certificate_for, witnessed
    from dexbench.suites import WITNESS_CERTIFICATES, load_suite, witnessed_only

    suite = load_suite("default")
    for t in suite.tasks:
        k, n = witnessed(certificate_for(t))
        assert n == 3 and k >= 2, t
    assert not set(suite.tasks) & set(suite.removed)
    assert all(len(why) > 20 for why in suite.removed.values())
    kept, removed = witnessed_only(list(suite.tasks) + list(suite.removed),
                                   WITNESS_CERTIFICATES["default"])
    assert (sorted(kept), removed) == (sorted(suite.tasks), suite.removed)


def test_witnessed_only_keeps_two_of_three_and_says_why(tmp_path):
    from dexbench.suites import witnessed_only

    doc = {"tasks": {"DexBench/Pour-mug-v2": {"witnessed": "1/3"},
                     "DexBench/Relocate-mug-v2": {"witnessed": "2/3"}}}
    path = tmp_path / "c.json"
    path.write_text(json.dumps(doc))
    ids = ["DexBench/Relocate-mug-v2", "DexBench/Pour-mug-v2", "DexBench/Grasp-mug-v2"]
    kept, removed = witnessed_only(ids, path)
    assert kept == ["DexBench/Relocate-mug-v2"]
    assert removed["DexBench/Pour-mug-v2"].startswith("no witness on 2 of 3 start seeds (1/3")
    assert "drops it" in removed["DexBench/Pour-mug-v2"]  # the family's documented effort
    assert removed["DexBench/Grasp-mug-v2"].startswith("not certified yet")
    # a pass that ended after the 180 s budget does not count
    doc["tasks"]["DexBench/Relocate-mug-v2"]["start_seeds"] = [
        {"passed": True, "wall_time_s": 20.0}, {"passed": True, "wall_time_s": 182.8},
        {"passed": False, "wall_time_s": 180.5}]
    path.write_text(json.dumps(doc))
    kept, removed = witnessed_only(ids, path)
    assert kept == [] and "(1/3 within the 180 s budget; 1 more passed after it" in \
        removed["DexBench/Relocate-mug-v2"]
    path.write_text(json.dumps({**doc, "stale": "made before fingerprints"}))
    assert witnessed_only(ids, path)[0] == []


def test_default_suite_runs_on_a_fresh_machine():
    code = ("from dexbench.suites import load_suite, check_available; s = load_suite('default'); "
            "check_available(s, s.tasks); print(len(s.tasks), len({t.split('-')[0] for t in s.tasks}))")
    env = {**os.environ, "DEXBENCH_DATA": "", "DEXBENCH_IMPORTED": ""}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    n_tasks, n_families = map(int, out.stdout.split())
    # all of it registers without the data (the families without a witness are `removed`)
    from dexbench.suites import load_suite

    suite = load_suite("default")
    assert (n_tasks, n_families) == (len(suite.tasks), len({t.split("-")[0] for t in suite.tasks}))


def test_a_data_suite_without_data_says_how_to_get_it(monkeypatch):
    from dexbench.errors import UnknownTaskError
    from dexbench.suites import check_available, load_suite

    monkeypatch.setenv("DEXBENCH_DATA", "")
    suite = load_suite("dexycb-relocate-5")
    with pytest.raises(UnknownTaskError, match="DEXBENCH_DATA"):
        check_available(suite, suite.tasks)
