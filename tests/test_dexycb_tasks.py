"""DexYCB-derived Relocate tasks on the shared data (skipped without it)."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from dexbench.registry import DEXTEROUS_HANDS as KNOWN_HANDS
from dexbench.registry import list_tasks


def test_forward_kinematics_matches_recorded_keypoints(data_root):
    """FK of robot_qpos[0] on DexBench's Adroit reproduces robot_jpos[0] within 3 mm (all files)."""
    from dexbench.assets.hands import get_hand
    from dexbench.assets.objects import load_object
    from dexbench.assets.scene import build_scene
    from dexbench.references.dexycb import discover_vividex, load_vividex_cached

    entries = discover_vividex(data_root)
    assert len(entries) == 310
    model, index = build_scene(get_hand("adroit"), [load_object("mustard")])
    data = mujoco.MjData(model)
    worst = 0.0
    for entry in entries:
        ref = load_vividex_cached(entry.path)
        data.qpos[index.robot_qpos] = ref.robot_qpos["adroit"][0]
        mujoco.mj_kinematics(model, data)
        err = np.linalg.norm(data.site_xpos[index.keypoint_site] - ref.robot_keypoints["adroit"][0], axis=1)
        worst = max(worst, float(err.max()))
    print(f"worst FK error over 310 references: {worst * 1000:.4f} mm")
    assert worst < 0.003


def test_registry_has_every_dexycb_reference(data_root):
    ids = [e.id for e in list_tasks(family="Relocate", source="dexycb", hand="adroit")]
    assert len(ids) == 310 and len(set(ids)) == 310
    every_hand = [e.id for e in list_tasks(family="Relocate", source="dexycb")]
    assert len(every_hand) == 310 * len(KNOWN_HANDS) == len(set(every_hand))


def test_one_dexycb_task_makes_and_steps(data_root):
    import gymnasium as gym

    entry = list_tasks(family="Relocate", obj="mug", source="dexycb")[0]
    env = gym.make(entry.id)
    obs, info = env.reset(seed=0)
    # The robot stands at the reference start pose (fingers may be pushed by the table).
    assert np.linalg.norm(info["palm_pos"] - env.unwrapped.ref_keypoints[0, 0]) < 0.01
    for _ in range(5):
        obs, *_ = env.step(env.action_space.sample())
    assert np.isfinite(obs).all()


@pytest.mark.slow
def test_all_dexycb_tasks_make_reset_step(data_root):
    import gymnasium as gym

    # Adroit: the data's own hand (other hands: the 200-id sample and the retargeting checks).
    ids = [e.id for e in list_tasks(family="Relocate", source="dexycb", hand="adroit")]
    assert len(ids) == 310
    for task_id in ids:
        env = gym.make(task_id)
        env.reset(seed=0)
        obs, reward, *_ = env.step(env.action_space.sample())
        assert np.isfinite(obs).all() and np.isfinite(reward), task_id
        env.close()
