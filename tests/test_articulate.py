"""The Articulate family (TCDM's door_open): metrics by hand, the task on the shared data, its
witness (a non-teleporting scripted policy that opens the door) and what replay does."""

from __future__ import annotations

import math

import gymnasium as gym
import mujoco
import numpy as np
import pytest

from dexbench.metrics.articulate import HINGE_TOL, joint_metrics, tracked_point_metrics
from dexbench.registry import TASK_VERSION, list_tasks
from dexbench.task_id import TaskId

DOOR = str(TaskId("Articulate", "tcdm_door", "open", "adroit", TASK_VERSION))


def test_joint_metrics_by_hand():
    q_ref = np.zeros((4, 2))
    q = np.array([[0.0, 0.0], [0.1, 0.0], [0.2, 0.01], [0.1, 0.01]])  # a hinge, a slide
    m = joint_metrics(q, q_ref, np.array([True, False]), ("h", "s"))
    assert m["E_h_deg"] == pytest.approx(math.degrees(0.1)) and m["E_s_cm"] == pytest.approx(0.5)
    assert m["E_q_deg"] == m["E_h_deg"] and m["E_q_cm"] == m["E_s_cm"]
    assert m["E_q_final_deg"] == pytest.approx(math.degrees(0.1))
    assert m["articulate_success"] == 1.0  # mean 0.1 rad <= 0.1, 0.5 cm <= 1 cm
    assert joint_metrics(q, q_ref, np.array([True, False]), ("h", "s"), failed=True)[
        "articulate_success"] == 0.0
    # a horizon of 8 frames: the 4 missing pad with max(last error, cap) and fail the gate
    padded = joint_metrics(q, q_ref, np.array([True, False]), ("h", "s"), n_frames=8)
    assert padded["E_h_deg"] == pytest.approx(math.degrees((0.4 + 4 * math.pi) / 8))
    assert padded["E_s_cm"] == pytest.approx(100 * (0.02 + 4 * 0.25) / 8)
    assert padded["articulate_success"] == 0.0
    assert math.isnan(joint_metrics(q[:, :1], q_ref[:, :1], np.array([True]), ("h",))["E_q_cm"])
    # TCDM's handle score: the fraction of frames within 1 cm
    pos = np.array([[0.0, 0, 0], [0.005, 0, 0], [0.02, 0, 0], [0.0, 0.0, 0.0]])
    t = tracked_point_metrics(pos, np.zeros((4, 3)))
    assert t["tcdm_obj_success"] == 0.75 and t["E_t_cm"] == pytest.approx(0.625)


@pytest.fixture()
def door(data_root):
    if not (data_root / "tcdm_grab" / "object_mjcf" / "door.xml").is_file():
        pytest.skip(f"{data_root / 'tcdm_grab'} is absent: TCDM's door is not installed")
    return DOOR


def test_door_open_is_registered_builds_and_passes_the_env_checker(door):
    from gymnasium.utils.env_checker import check_env

    assert door in {e.id for e in list_tasks(family="Articulate")}
    assert not [e for e in list_tasks() if e.task.object == "tcdm_door" and e.id != door]
    env = gym.make(door)
    u = env.unwrapped
    check_env(u, skip_render_check=True)
    obs, info = env.reset(seed=0)
    assert u.object_mesh == "tcdm" and u.object_joint_names == ("door_hinge", "latch")
    assert u.index.object_qpos == [-1] and u.model.body(int(u.index.object_body[0])).name == \
        "object0/object"
    # the start: the reference's frame 0, door joints and handle included, whatever the seed
    np.testing.assert_allclose(info["object_pos"], u.reference.object_pos[0, 0], atol=1e-6)
    np.testing.assert_allclose([u.state.extra["q_rad/door_hinge"], u.state.extra["q_rad/latch"]],
                               u.ref_object_joints[0], atol=1e-4)
    obs2, _ = env.reset(seed=7)
    np.testing.assert_array_equal(obs, obs2)
    with pytest.raises(ValueError, match="draws its own start"):
        gym.make(door, start="task")
    env.close()


def _episode(env, policy) -> tuple[dict, list[tuple[bool, bool]]]:
    """Run ``policy(k) -> action`` to the end; the final info, and per step (info's success, the
    family's rule on the record so far)."""
    env.reset(seed=0)
    flags = []
    k = 0
    while True:
        _, _, term, trunc, info = env.step(policy(k))
        k += 1
        if term or trunc:
            return info, flags
        flags.append((info["is_success"], env.family.success_so_far(env.episode_record(False))))


def test_replaying_the_reference_hand_does_not_open_the_door(door):
    """The reference hand is only TCDM's pregrasp, held: replay holds it and the door stays shut
    (measured: door_hinge <= 0.6 deg, latch <= 5.4 deg; off track at step 113)."""
    from dexbench.tasks.factory import make_env

    env = make_env(door)
    info, flags = _episode(env, lambda k: env.reference_actions[min(k + 1, env.horizon)])
    rec = env.episode_record()
    assert info["terminated_reason"] == "off_track" and not info["is_success"]
    assert rec.extra["q_rad/door_hinge"].max() < math.radians(5)
    assert info["episode_metrics"]["E_q_deg"] > 45
    assert all(a == b for a, b in flags) and flags[0] == (True, True) and not flags[-1][0]


def test_the_reference_oracle_passes_and_the_per_step_rule_agrees(door):
    from dexbench.tasks.factory import make_env

    env = make_env(door, teleport_object=True)  # privileged: the door follows the reference
    info, flags = _episode(env, lambda k: env.reference_actions[min(k + 1, env.horizon)])
    m = info["episode_metrics"]
    assert info["is_success"] and m["articulate_success"] == 1.0 and m["E_q_deg"] < 1e-6
    assert m["tcdm_obj_success"] == 1.0 and all(a == b for a, b in flags)


def follow_handle(env, close: float) -> np.ndarray:
    """A scripted door-opening plan (joint targets per episode frame, (N, 30)): the arm carries the
    palm rigidly with the reference handle's motion (damped least squares on the 6 arm and 2 wrist
    joints), the fingers at the pregrasp plus ``close`` rad. It reads the episode reference (a
    public view), never teleports anything."""
    m = env.model
    d = mujoco.MjData(m)
    d.qpos[:] = env.data.qpos
    mujoco.mj_kinematics(m, d)
    palm = m.body("palm").id
    p0, r0 = d.xpos[palm].copy(), d.xmat[palm].reshape(3, 3).copy()
    ep = env.episode_reference()
    hp, hq = ep.object_pos[:, 0], ep.object_quat[:, 0]

    def mat(quat):
        out = np.zeros(9)
        mujoco.mju_quat2Mat(out, quat)
        return out.reshape(3, 3)

    qadr, dof = env.index.robot_qpos, env.index.robot_dof[:8]
    q = d.qpos[qadr].copy()
    jp, jr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
    plan = []
    for k in range(len(hp)):
        g = mat(hq[k]) @ mat(hq[0]).T
        p_goal, r_goal = hp[k] + g @ (p0 - hp[0]), g @ r0
        for _ in range(30):
            d.qpos[qadr] = q
            mujoco.mj_kinematics(m, d)
            mujoco.mj_comPos(m, d)
            re = r_goal @ d.xmat[palm].reshape(3, 3).T
            err = np.concatenate([p_goal - d.xpos[palm], 0.1 * np.array(
                [re[2, 1] - re[1, 2], re[0, 2] - re[2, 0], re[1, 0] - re[0, 1]])])
            mujoco.mj_jacBody(m, d, jp, jr, palm)
            jac = np.vstack([jp[:, dof], 0.2 * jr[:, dof]])
            step = np.linalg.solve(jac.T @ jac + 1e-6 * np.eye(8), jac.T @ err)
            q[:8] += step
            if np.abs(step).max() < 1e-8:
                break
        plan.append(q.copy())
    plan = np.array(plan)
    plan[:, 8:] += close
    return plan


def test_a_scripted_hand_that_follows_the_handle_opens_the_door(door):
    """The witness: a non-teleporting policy passes the task's own success rule (measured: fingers
    closed by 0.5, 0.6, 0.8 rad pass with E_q 2.3-3.1 deg; 0.45 and 1.0 fail)."""
    from dexbench.tasks.factory import make_env

    env = make_env(door)
    env.reset(seed=0)
    plan = follow_handle(env, close=0.6)
    info, flags = _episode(env, lambda k: np.clip(
        env.action_for_targets(plan[min(k + 1, len(plan) - 1)]), -1, 1))
    m = info["episode_metrics"]
    rec = env.episode_record()
    assert info["terminated_reason"] == "horizon" and info["is_success"], m
    assert m["E_q_deg"] < math.degrees(HINGE_TOL) and m["E_q_final_deg"] < 6
    assert rec.extra["q_rad/door_hinge"].max() > math.radians(60)  # the door is open
    assert rec.extra["q_rad/latch"].max() > math.radians(95)  # after the latch turned
    assert all(a == b for a, b in flags)
