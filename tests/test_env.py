"""The environment core on the built-in default task: API, quality gates, determinism, errors."""

from __future__ import annotations

import hashlib
import os
import subprocess
import sys

import fresh_digests
import gymnasium as gym
import numpy as np
import pytest

import dexbench.registry  # noqa: F401 - makes sure the entry point module imports
from dexbench.errors import ActionError, DataRootError, ReferenceFormatError, UnknownTaskError

TASK = "DexBench/Relocate-mustard-v2"


@pytest.fixture(scope="module")
def env():
    e = gym.make(TASK)
    yield e
    e.close()


def test_make_in_fresh_interpreter_without_import():
    code = (
        "import gymnasium as gym; e = gym.make('DexBench/Relocate-mustard-v2'); "
        "o, _ = e.reset(seed=0); e.step(e.action_space.sample()); print(o.shape, e.unwrapped.task_id)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == f"{gym.make(TASK).observation_space.shape} {TASK}"


def test_check_env_passes(env):
    from gymnasium.utils.env_checker import check_env

    check_env(env.unwrapped, skip_render_check=True)


def test_info_and_metrics(env):
    obs, info = env.reset(seed=0)
    assert obs.shape == env.observation_space.shape
    layout = env.unwrapped.obs_layout
    assert sum(s.stop - s.start for s in layout.values()) == obs.shape[0]
    for key, shape in [("object_pos", (3,)), ("goal_pos", (3,)), ("fingertip_pos", (5, 3)),
                       ("ref_object_pos", (3,)), ("ref_fingertip_pos", (5, 3))]:
        assert info[key].shape == shape
    assert info["phase"] == "pregrasp"
    # At reset the hand stands at the reference start pose.
    assert np.abs(info["fingertip_pos"] - info["ref_fingertip_pos"]).max() < 0.01
    done, steps = False, 0
    while not done:
        obs, reward, term, trunc, info = env.step(env.action_space.sample())
        assert np.isfinite(reward) and np.isfinite(obs).all()
        assert "reward_terms" in info and reward == pytest.approx(sum(info["reward_terms"].values()))
        done = term or trunc
        steps += 1
    metrics = info["episode_metrics"]
    for key in ("SR10", "SR3", "SR10_contact", "SR3_contact", "E_o_cm", "E_h_cm", "SR_o", "SR_h"):
        assert key in metrics
    for attr in ("model", "data", "n_substeps"):
        assert hasattr(env.unwrapped, attr)


def test_replay_lifts_builtin_mustard():
    e = gym.make(TASK)
    e.reset()  # the nominal start: replay is the reference's own recording there
    actions = e.unwrapped.reference_actions
    for k in range(1, e.unwrapped.horizon + 1):
        _, _, term, trunc, info = e.step(actions[k])
        if term or trunc:
            break
    assert info["episode_metrics"]["SR10"] == 1.0
    assert info["episode_metrics"]["max_lift_cm"] > 5.0


def test_residual_mode_zero_action_is_replay():
    a = gym.make(TASK, action_mode="residual")
    b = gym.make(TASK)
    a.reset()
    b.reset()
    # Both command the same controls (`DexEnv.ref_targets` are the float32 replay actions mapped
    # back), so the physics is the same bit for bit: exact equality, every step of the episode.
    # (Targets 2e-8 apart, the float32 rounding of the actions, grew to 3e-3 by step 19 through
    # the grasp contacts on the procedural mustard.)
    for k in range(1, a.unwrapped.horizon + 1):
        oa, ra, ta, ua, _ = a.step(np.zeros(a.action_space.shape, np.float32))
        ob, rb, tb, ub, _ = b.step(b.unwrapped.reference_actions[k])
        np.testing.assert_array_equal(oa, ob, err_msg=f"step {k}")
        assert (ra, ta, ua) == (rb, tb, ub)
        if ta or ua:
            break
    assert k == a.unwrapped.horizon  # replay tracks the whole reference


@pytest.mark.parametrize("start", ["object", "task"])
def test_bit_identical_across_processes(env, start):
    """The same seeded episode, in two fresh interpreters (`fresh_digests`), bit for bit."""
    first = fresh_digests.rollout(0, 3, start)
    assert fresh_digests.rollout(1, 3, start) == first
    # The episode ran past the pre-grasp phase and ended by a task rule (not a physics blow-up),
    # so the digest covers manipulation frames and the off-track check, not only the first steps.
    assert first[2] in ("off_track", "horizon") and first[1] > env.unwrapped.reference.pregrasp_step
    assert fresh_digests.rollout(0, 4, start)[0] != first[0]  # the start depends on the seed


def test_same_seed_same_trajectory_in_process():
    e = gym.make(TASK, start="task+object")
    digests = []
    for _ in range(2):
        o, _ = e.reset(seed=11)
        h = hashlib.sha256(o.tobytes())
        for k in range(15):
            h.update(e.step(np.full(e.action_space.shape, 0.1 * (k % 3), np.float32))[0].tobytes())
        digests.append(h.hexdigest())
    assert digests[0] == digests[1]


def test_wrong_action_shape_and_nan(env):
    env.reset(seed=0)
    with pytest.raises(ActionError, match="shape"):
        env.step(np.zeros(3))
    bad = np.zeros(env.action_space.shape)
    bad[4] = np.nan
    with pytest.raises(ActionError, match="NaN"):
        env.step(bad)


def test_unknown_ids():
    with pytest.raises(gym.error.Error):
        gym.make("DexBench/Relocate-notanobject-v2")
    from dexbench.tasks.factory import make_env

    with pytest.raises(UnknownTaskError, match="dexbench list"):
        make_env("DexBench/Relocate-mustard-nosuchref-v2")
    with pytest.raises(UnknownTaskError, match="DexBench/<Family>"):
        make_env("Relocate_mustard")


def test_missing_data_root_is_a_clear_error(monkeypatch, tmp_path):
    from dexbench import paths

    monkeypatch.setenv("DEXBENCH_DATA", str(tmp_path / "absent"))
    with pytest.raises(DataRootError, match="DEXBENCH_DATA"):
        paths.data_root()


def test_corrupt_reference_file(tmp_path):
    from dexbench.references.reference import Reference

    path = tmp_path / "ref.npz"
    path.write_bytes(b"PK\x03\x04 truncated")
    with pytest.raises(ReferenceFormatError, match="ref.npz"):
        Reference.load(path)


def test_physics_blowup_ends_episode(env):
    env.reset(seed=0)
    env.unwrapped.data.qvel[:] = 1e30
    _, _, term, _, info = env.step(np.zeros(env.action_space.shape, np.float32))
    assert term and "physics_error" in info and "episode_metrics" in info
    obs, _ = env.reset(seed=0)
    assert np.isfinite(obs).all()


def test_step_after_end_raises(env):
    env.reset(seed=0)
    env.unwrapped.data.qvel[:] = 1e30
    env.step(np.zeros(env.action_space.shape, np.float32))
    with pytest.raises(RuntimeError, match="reset"):
        env.unwrapped.step(np.zeros(env.action_space.shape, np.float32))


def test_render_rgb_array():
    e = gym.make(TASK, render_mode="rgb_array")
    e.reset(seed=0)
    try:
        frame = e.render()
    except Exception as exc:  # no OpenGL on this machine
        gl = os.environ.get("MUJOCO_GL")
        pytest.skip(f"offscreen rendering unavailable here (MUJOCO_GL={gl}): {exc}")
    assert frame.shape == (480, 640, 3) and frame.std() > 0
    e.close()


def test_registration_is_import_light():
    """Registering every id imports neither MuJoCo nor trimesh (asset work waits for make)."""
    code = (
        "import sys, gymnasium as gym; n = sum(k.startswith('DexBench/') for k in gym.registry); "
        "print(n, 'mujoco' in sys.modules, 'trimesh' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    count, mujoco_loaded, trimesh_loaded = out.stdout.split()
    assert int(count) >= 21
    assert mujoco_loaded == "False" and trimesh_loaded == "False"


def test_no_module_outside_the_env_core_reads_a_private_env_attribute():
    """The env's public views (`state`, `episode_reference`, `state_layout`, `step_count`,
    `pregrasp_mask`, `start_object_pos`, `episode_goal`, `hooks`) are the seam: a change inside
    `DexEnv` cannot silently break a family, the oracle, the evaluation or a test. Only the env core
    (`tasks/env.py` and the start draws in `tasks/starts.py`) reads its private state."""
    import re
    from pathlib import Path

    repo = Path(__file__).resolve().parent.parent
    core = {repo / "dexbench" / "tasks" / "env.py", repo / "dexbench" / "tasks" / "starts.py"}
    files = [*(repo / "dexbench").rglob("*.py"), *(repo / "tests").glob("*.py")]
    bad = [f"{p.relative_to(repo)}:{i}" for p in files if p not in core
           for i, line in enumerate(p.read_text().splitlines(), 1)
           if re.search(r"\b(env|u|self\.env)\._[a-z]", line)]
    assert not bad, bad


def test_no_family_subclasses_the_env():
    """Every family is `Family` data plus `FamilyHooks`: one `DexEnv` class runs them all."""
    import importlib
    import pkgutil

    import dexbench.tasks
    from dexbench.tasks.env import DexEnv

    for mod in pkgutil.iter_modules(dexbench.tasks.__path__):
        importlib.import_module(f"dexbench.tasks.{mod.name}")
    assert DexEnv.__subclasses__() == []


def test_public_views_are_read_only_copies_of_this_episode():
    env = gym.make("DexBench/Relocate-mustard-v2").unwrapped
    env.reset(seed=3)
    ref, lay = env.episode_reference(), env.state_layout
    assert ref.object_pos.shape[0] == env.horizon + 1 and not ref.object_pos.flags.writeable
    assert env.start_object_pos.shape == (1, 3) and env.step_count == 0
    assert env.pregrasp_mask.shape == (env.horizon + 1,) and not env.pregrasp_mask.flags.writeable
    a = lay.object_pos_qpos[0]
    np.testing.assert_array_equal(env.data.qpos[a], env.start_object_pos[0])
    with pytest.raises(ValueError):
        ref.goal[0, 0] = 1.0
    env.step(env.reference_actions[1])
    assert env.step_count == 1


def test_follow_adapts_replay_to_the_object_start():
    """`follow` (replay moved to where the object starts, then blended back to the goal) relocates
    the built-in mustard from start seeds where plain replay misses it; from the nominal start it
    is replay exactly."""
    from dexbench.evaluation.episode import run_episode
    from dexbench.policies.baselines import FollowReplayPolicy, ReplayPolicy

    env = gym.make(TASK).unwrapped
    for seed in (1, 2):  # shifted 3.4 / 2.4 cm and turned 0.4° / 7° (`env.start_draw`)
        replay = run_episode(env, ReplayPolicy(), seed)["metrics"]
        follow = run_episode(env, FollowReplayPolicy(), seed)["metrics"]
        assert (replay["success"], follow["success"]) == (0.0, 1.0), seed
    nominal = gym.make(TASK, start="nominal").unwrapped
    nominal.reset(seed=0)
    policy = FollowReplayPolicy()
    policy.reset({"env": nominal})
    np.testing.assert_array_equal(policy._actions, nominal.reference_actions)
    with pytest.raises(RuntimeError, match="privileged"):
        FollowReplayPolicy().reset({})


def test_follow_moves_each_hand_with_its_own_object():
    """Bimanual carry (two objects, each perturbed on its own): each hand follows its object, so
    `follow` carries the sugar boxes from start seeds where replay loses them."""
    from dexbench.evaluation.episode import run_episode
    from dexbench.policies.baselines import FollowReplayPolicy, ReplayPolicy

    env = gym.make("DexBench/Bimanual-sugar_box-carry-adroit-v2").unwrapped
    for seed in (1, 2):
        replay = run_episode(env, ReplayPolicy(), seed)["metrics"]
        follow = run_episode(env, FollowReplayPolicy(), seed)["metrics"]
        assert (replay["success"], follow["success"]) == (0.0, 1.0), seed
