"""Seeded start states, ViViDex's relocate cut, settled (table-anchored) starts, task versions."""

from __future__ import annotations

import fresh_digests
import gymnasium as gym
import mujoco
import numpy as np
import pytest

import dexbench.registry  # noqa: F401 - registers the ids
from dexbench.errors import UnknownTaskError
from dexbench.evaluation.episode import run_episode
from dexbench.policies.baselines import ReplayPolicy, ZeroPolicy
from dexbench.tasks import starts
from dexbench.tasks.factory import load_task, make_env

TASK = "DexBench/Relocate-mustard-v2"


def _start(env, **reset):
    """(robot qpos, object pose, episode reference arrays) right after ``reset(**reset)``."""
    env.reset(**reset)
    d, idx = env.data, env.index
    a = idx.object_qpos[0]
    ep = env.episode_reference()
    return (d.qpos[idx.robot_qpos].copy(), d.qpos[a:a + 7].copy(), ep.object_pos.copy(),
            ep.keypoints.copy(), ep.goal.copy(), env.reference_actions.copy())


# ---------------------------------------------------------------------------- start modes
def test_seed_none_and_the_nominal_option_give_the_nominal_start():
    env = make_env(TASK)
    assert env.start == starts.DEFAULT_START == "object"
    nominal = _start(env)
    for kw in ({"seed": None}, {"seed": 7, "options": {"start": "nominal"}}):
        assert all(np.array_equal(a, b) for a, b in zip(_start(env, **kw), nominal, strict=True))
    assert env.start_draw["mode"] == "nominal"


def test_object_start_moves_the_object_only():
    env = make_env(TASK)
    q0, obj0, ref_pos, ref_kp, goal, actions = _start(env)
    seen = []
    for seed in range(6):
        q, obj, rp, rk, g, a = _start(env, seed=seed)
        draw = env.start_draw
        assert draw["mode"] == "object" and not draw.get("fallback")
        (yaw,), ((dx, dy),) = draw["object_yaw"], draw["object_shift"]
        assert abs(yaw) <= starts.OBJECT_YAW and max(abs(dx), abs(dy)) <= starts.OBJECT_SHIFT
        # the reference, goal, replay actions and the hand's start do not move
        for x, y in ((q, q0), (rp, ref_pos), (rk, ref_kp), (g, goal), (a, actions)):
            np.testing.assert_array_equal(x, y)
        placed = draw["object_pos"][0]
        np.testing.assert_allclose(placed[:2] - ref_pos[0, 0, :2], (dx, dy), atol=1e-12)
        seen.append(obj[:2])
        # settled on the table near the drawn pose, not in the hand
        assert np.linalg.norm(obj[:2] - placed[:2]) < 0.01
    assert len({tuple(np.round(p, 6)) for p in seen}) == len(seen)  # each seed its own start


def _place(env, pos, quat):
    """Put the first object at ``pos`` / ``quat`` (through the public state layout)."""
    layout = env.state_layout
    env.data.qpos[layout.object_pos_qpos[0]] = pos
    env.data.qpos[layout.object_quat_qpos[0]] = quat


def test_unsound_object_starts_are_rejected():
    env = make_env(TASK)
    env.reset()
    ep = env.episode_reference()
    pos, quat = ep.object_pos[0, 0].copy(), ep.object_quat[0, 0].copy()
    _place(env, pos, quat)
    assert starts.object_start_clear(env, [0])
    _place(env, env.episode_reference().keypoints[0, 1], quat)  # in the thumb
    assert not starts.object_start_clear(env, [0])
    _place(env, pos + [0.5, 0.0, 0.0], quat)  # past the table's edge
    assert not starts.object_start_clear(env, [0])


def test_task_start_moves_everything_rigidly_and_replay_still_works():
    env = make_env(TASK, start="task")
    nominal = _start(env)
    rec = run_episode(env, ReplayPolicy(), 5)  # physically the same task, moved
    draw = env.start_draw
    assert abs(draw["task_yaw"]) <= starts.TASK_YAW
    assert max(abs(v) for v in draw["task_shift"]) <= starts.TASK_SHIFT
    g = starts.Rigid(draw["task_yaw"], tuple(nominal[2][0, 0, :2]) + (0.0,),
                     (*draw["task_shift"], 0.0))
    np.testing.assert_allclose(env.episode_reference().object_pos, g.points(nominal[2]), atol=1e-12)
    np.testing.assert_allclose(env.episode_reference().keypoints, g.points(nominal[3]), atol=1e-12)
    np.testing.assert_allclose(env.episode_reference().goal, g.points(nominal[4]), atol=1e-12)
    assert rec["metrics"]["SR10"] == 1.0
    assert not np.array_equal(env.reference_actions, nominal[5])


@pytest.mark.parametrize("task_id", [
    TASK, "DexBench/Relocate-mustard-adroit_left-v2", "DexBench/Bimanual-mustard-carry-adroit-v2",
    "DexBench/Relocate-mustard-shadow-v2", "DexBench/Relocate-mustard-allegro-v2",
    "DexBench/Relocate-mustard-robotiq-v2"])
def test_moved_joints_reproduce_the_moved_keypoints(task_id):
    """(a) re-solves the mount joints analytically: their forward kinematics is the moved hand."""
    env = make_env(task_id, start="task")
    m, d, idx = env.model, env.data, env.index
    for seed in range(3):
        env.reset(seed=seed)
        for f in range(0, len(env.episode_reference().qpos), 3):
            d.qpos[idx.robot_qpos] = env.episode_reference().qpos[f]
            mujoco.mj_kinematics(m, d)
            np.testing.assert_allclose(d.site_xpos[idx.keypoint_site],
                                       env.episode_reference().keypoints[f], atol=1e-9)


def test_transform_joints_covers_large_yaws_and_both_euler_branches():
    mounts = starts.hand_mounts("adroit")
    rng = np.random.default_rng(0)
    q = np.zeros((40, 30))
    q[:, 3:6] = rng.uniform(-3.0, 3.0, (40, 3))
    q[:, :3] = rng.uniform(-0.2, 0.2, (40, 3))
    from dexbench.assets.hands import get_hand
    from dexbench.assets.scene import build_scene

    model, index = build_scene(get_hand("adroit"), [])
    d = mujoco.MjData(model)
    body = model.joint("ARRz").bodyid[0]

    def pose(qq):
        d.qpos[index.robot_qpos] = qq
        mujoco.mj_kinematics(model, d)
        return d.xpos[body].copy(), d.xmat[body].reshape(3, 3).copy()

    for yaw in (0.3, -2.5):
        g = starts.Rigid(yaw, (0.1, -0.05, 0.0), (0.02, -0.03, 0.0))
        moved = starts.transform_joints(q, mounts, g)
        for a, b in zip(q, moved, strict=True):
            (p, R), (p2, R2) = pose(a), pose(b)
            np.testing.assert_allclose(p2, g.points(p), atol=1e-9)
            np.testing.assert_allclose(R2, g.rot @ R, atol=1e-9)


def test_start_is_part_of_the_task_config_and_fingerprint():
    fps = {s: make_env(TASK, start=s) for s in starts.START_MODES}
    assert {e.task_config()["start"] for e in fps.values()} == set(starts.START_MODES)
    assert len({e.fingerprint for e in fps.values()}) == len(starts.START_MODES)
    assert make_env(TASK, augment=True).start == "task"  # the old flag is an alias
    assert make_env(TASK, augment=False).start == "nominal"
    with pytest.raises(ValueError, match="not both"):
        make_env(TASK, augment=True, start="object")
    with pytest.raises(ValueError, match="start="):
        make_env(TASK, start="sideways")


def test_hands_without_a_mount_and_conveyor_refuse_the_task_start():
    with pytest.raises(ValueError, match="belt speed"):
        make_env("DexBench/Conveyor-mustard-v2", start="task")
    assert make_env("DexBench/Conveyor-mustard-v2").start == "nominal"


# Slow (two fresh interpreters per start); test_env.py::test_bit_identical_across_processes is the
# fast cross-process check.
@pytest.mark.slow
@pytest.mark.parametrize("start", ["object", "task+object"])
def test_equal_seeds_equal_starts_in_two_processes(start):
    """Two fresh interpreters (`fresh_digests`) draw the same start for a seed, another for
    another seed."""
    first = fresh_digests.start_digest(0, 11, start)
    assert fresh_digests.start_digest(1, 11, start) == first
    assert fresh_digests.start_digest(0, 12, start) != first


def test_replay_cannot_pass_an_object_start_by_construction():
    """Replay's success on the built-in mustard: 1 from the nominal start, rarely from seeded ones."""
    env = make_env(TASK)
    assert run_episode(make_env(TASK, start="nominal"), ReplayPolicy(), 0)["metrics"]["SR10"] == 1.0
    wins = [run_episode(env, ReplayPolicy(), s)["metrics"]["SR10"] for s in range(10)]
    assert sum(wins) <= 3


# ---------------------------------------------------------------------------- relocate cut
def test_relocate_goal_is_the_object_where_it_has_risen_10_cm():
    from dexbench.tasks.relocate import HOLD_STEPS, RISE

    task = load_task(TASK)
    ref = task.reference
    cut = ref.meta["relocate_cut"]
    c = cut["frame"]
    z = ref.object_pos[:, 0, 2] - ref.object_pos[ref.pregrasp_step, 0, 2]
    assert z[c] > RISE and (z[ref.pregrasp_step + 1:c] <= RISE).all()
    assert ref.T == c + 1 + HOLD_STEPS
    np.testing.assert_array_equal(ref.object_pos[c:], np.repeat(ref.object_pos[c:c + 1], HOLD_STEPS + 1, 0))
    env = make_env(TASK)
    np.testing.assert_array_equal(env.goal, ref.object_pos[c])
    assert env.horizon == max(ref.T - 1, ref.pregrasp_step + 60)
    # the whole clip is a named variant; its goal is the clip's last frame
    full = load_task(TASK, reference_cut=False).reference
    assert full.T == cut["clip_frames"] and "relocate_cut" not in full.meta
    np.testing.assert_array_equal(full.object_pos[:c + 1], ref.object_pos[:c + 1])


def test_doing_nothing_never_reaches_a_cut_goal():
    for tid in (TASK, "DexBench/Relocate-banana-v2"):
        env = make_env(tid)
        for seed in (0, 1):
            assert run_episode(env, ZeroPolicy(), seed)["metrics"]["SR10"] == 0.0


def test_a_reference_that_never_rises_10_cm_is_flagged_and_left_out():
    from dexbench.suites import load_suite, reference_flags

    tid = "DexBench/Relocate-scissors-v2"  # the built-in scissors rise 8.8 cm
    assert load_task(tid).reference.meta["relocate_cut"]["frame"] is None
    assert "never rises" in reference_flags(tid)[0]
    assert tid not in load_suite("default").tasks and TASK in load_suite("default").tasks
    assert reference_flags("DexBench/Track-scissors-v2") == []  # a Relocate rule only


def test_the_cut_comes_after_retargeting(monkeypatch):
    """The cut must not change what `for_hand` sees (the shipped trajectories' keys)."""
    from dexbench.references import retarget
    from dexbench.tasks import factory

    seen = []
    real = retarget.for_hand

    def spy(ref, hand, shipped_as=None):
        seen.append(ref.T)
        return real(ref, hand, shipped_as=shipped_as)

    monkeypatch.setattr(factory, "for_hand", spy)
    task = factory.load_task("DexBench/Relocate-mustard-shadow-v2")
    assert seen == [task.reference.meta["relocate_cut"]["clip_frames"]]


# ---------------------------------------------------------------------------- versions
@pytest.mark.parametrize("old", [0, 1])
def test_older_ids_are_refused_with_a_pointer_to_the_versioning_notes(old):
    with pytest.raises(UnknownTaskError, match="VERSIONING"):
        make_env(f"DexBench/Relocate-mustard-v{old}")
    with pytest.raises(gym.error.Error):
        gym.make(f"DexBench/Relocate-mustard-v{old}")


def test_suites_run_ten_seeded_object_start_episodes():
    from dexbench.suites import EPISODES, load_suite, suite_names

    for name in suite_names():
        suite = load_suite(name)
        assert suite.episodes == EPISODES >= 10 and suite.start == starts.DEFAULT_START
        assert suite.seeds == tuple(range(suite.seed, suite.seed + suite.episodes))
        assert all(t.endswith(f"-v{dexbench.registry.TASK_VERSION}") for t in suite.tasks)


# ---------------------------------------------------------------------------- settled starts
def test_dexycb_references_start_on_the_table(data_root):
    """The floating references are lowered onto the table with their whole demonstration."""
    from dexbench.references import library

    floating = "DexBench/Relocate-banana-s06_20200918_115025-v2"  # captured 6 cm up
    env = make_env(floating, start="nominal")
    raw = library.load(library.find("banana", "s06_20200918_115025"), mesh="ycb")
    dz = env.reference.meta["anchor_dz"]
    assert dz < -0.05
    c = env.reference.meta["relocate_cut"]["frame"] + 1
    np.testing.assert_allclose(env.reference.object_pos[:c, 0], raw.object_pos[:c, 0] + [0, 0, dz])
    np.testing.assert_allclose(env.reference.robot_keypoints["adroit"][:c],
                               raw.robot_keypoints["adroit"][:c] + [0, 0, dz])
    asset = env.task.objects[0]
    assert abs(starts.lowest_point(asset, env.ref_object_pos[0, 0], env.ref_object_quat[0, 0])) < 1e-9
    # the hand came down with the object: forward kinematics of the shifted joints
    m, d, idx = env.model, env.data, env.index
    d.qpos[idx.robot_qpos] = env.reference.robot_qpos["adroit"][0]
    mujoco.mj_kinematics(m, d)
    np.testing.assert_allclose(d.site_xpos[idx.keypoint_site], env.reference.robot_keypoints["adroit"][0],
                               atol=0.004)


def test_a_reference_whose_object_tips_over_is_flagged(data_root):
    from dexbench.suites import load_suite, reference_flags

    tipping = "DexBench/Relocate-scissors-s02_20200813_154848-v2"
    resting = "DexBench/Relocate-mustard-s01_20200709_143211-v2"
    assert "does not rest" in reference_flags(tipping)[0]
    assert reference_flags(resting) == []
    check = starts.settle_check(make_env(resting))
    assert check["rests"] and check["drift_cm"] < 100 * starts.SETTLE_DRIFT
    five = load_suite("dexycb-relocate").tasks
    assert tipping not in five and resting in five


def test_task_card_shows_the_start_the_cut_and_the_flags(capsys, data_root):
    from dexbench.cli import main

    assert main(["info", "DexBench/Relocate-scissors-s02_20200813_154848-v2"]) == 0
    card = capsys.readouterr().out
    for text in ("start ", "(b) object yaw", "relocate cut", "settled start", "FLAGGED",
                 "left out of the suites"):
        assert text in card, text


def test_the_leaderboard_accepts_only_the_suites_own_start():
    from dexbench.leaderboard.validate import Rejected, _check_privileged
    from dexbench.suites import load_suite

    suite = load_suite("default")
    _check_privileged({"env_kwargs": {"start": suite.start}}, "state", suite)
    for other in ({"start": "nominal"}, {"start": "task"}, {"reference_cut": False}):
        with pytest.raises(Rejected, match="change the task"):
            _check_privileged({"env_kwargs": other}, "state", suite)
