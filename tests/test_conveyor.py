"""Conveyor (PAPERS.md Source 004): a driven belt carries the object by friction; speed per reset;
Conveyor terminations; the success rule; the Panda; scripted Panda grasps (all objects: slow)."""

from __future__ import annotations

import json
import subprocess
import sys

import gymnasium as gym
import mujoco
import numpy as np
import pytest

from dexbench.assets.actuation import ActuatorMap
from dexbench.assets.hands.panda import BASE_POS
from dexbench.metrics.conveyor import HOLD_RADIUS, conveyor_metrics, gripper_point
from dexbench.registry import CONVEYOR_OBJECTS, list_tasks
from dexbench.rewards.conveyor import GRASP_BONUS, ConveyorReward
from dexbench.tasks import conveyor as cv

ADROIT_ID = "DexBench/Conveyor-mustard-v2"
PANDA_ID = "DexBench/Conveyor-tomato_soup_can-panda-v2"


@pytest.fixture(scope="module")
def adroit():
    env = gym.make(ADROIT_ID)
    yield env
    env.close()


@pytest.fixture(scope="module")
def panda():
    env = gym.make(PANDA_ID)
    yield env
    env.close()


def _hold(env, k):
    """Absolute action that holds the reference (home) pose."""
    u = env.unwrapped
    return u.reference_actions[min(k + 1, u.horizon)]


def _joint_action(env, deltas):
    """Absolute action whose servo targets are home + ``deltas`` (joint name -> rad or m)."""
    u = env.unwrapped
    q = u.episode_reference().start_qpos.copy()
    for name, dq in deltas.items():
        q[u.hand.joints.index(name)] += dq
    amap = ActuatorMap(u.model, u.index.robot_qpos, u.index.robot_dof, u.index.actuators)
    return u.action_for_targets(amap.static(q))


def _object_track(env, seed, steps):
    obs, info = env.reset(seed=seed)
    xs, obs_all = [info["object_pos"]], [obs]
    for k in range(steps):
        obs, _, term, trunc, info = env.step(_hold(env, k))
        xs.append(info["object_pos"])
        obs_all.append(obs)
        assert not (term or trunc)
    return info["belt_speed"], np.array(xs), np.array(obs_all)


# ------------------------------------------------------------------------------ registry, make
def test_registry_lists_conveyor_for_adroit_and_panda_only():
    tasks = list_tasks(family="Conveyor")
    assert {e.task.hand for e in tasks} == {"adroit", "panda"}
    assert {e.task.object for e in tasks} == set(CONVEYOR_OBJECTS)
    assert all(e.source == "builtin" for e in tasks)
    assert not list_tasks(family="Relocate", hand="panda")  # the Panda joins Conveyor only


@pytest.mark.parametrize("fixture", ["adroit", "panda"])
def test_makes_resets_steps_with_clean_spaces(fixture, request):
    env = request.getfixturevalue(fixture)
    u = env.unwrapped
    obs, info = env.reset(seed=0)
    assert obs.shape == env.observation_space.shape and obs.dtype == np.float32
    assert env.action_space.shape == (len(u.hand.servos),)  # the belt drive is not an action
    assert u.horizon == 560 and u.failure_distance == np.inf
    assert cv.SPEED_RANGE[0] <= info["belt_speed"] <= cv.SPEED_RANGE[1]
    env.action_space.seed(0)  # an unseeded sample made this test flaky
    for _ in range(3):
        obs, reward, term, trunc, info = env.step(env.action_space.sample())
        assert np.isfinite(obs).all() and np.isfinite(reward) and "belt_speed" in info
        assert set(info["reward_terms"]) >= {"conveyor/approach", "conveyor/grasp",
                                             "conveyor/belt_collision", "conveyor/arm_collision"}
    assert u.family.default_reward == "conveyor" and u.family.goal_text and u.family.success_text


@pytest.mark.filterwarnings("ignore:.*Box observation space m")  # DexEnv's unbounded Box
def test_check_env_is_clean(panda):
    from gymnasium.utils.env_checker import check_env

    check_env(panda.unwrapped, skip_render_check=True)


def test_panda_model_mount_and_home():
    from dexbench.assets.hands import get_hand
    from dexbench.assets.scene import build_scene

    hand = get_hand("panda")
    model, index = build_scene(hand, [])
    assert model.nu == len(hand.joints) == 9
    assert [model.actuator_forcerange[a, 1] for a in index.actuators] == [87] * 4 + [12] * 3 + [70] * 2
    data = mujoco.MjData(model)
    data.qpos[index.robot_qpos] = hand.home_qpos
    mujoco.mj_kinematics(model, data)
    kp = data.site_xpos[index.keypoint_site]
    np.testing.assert_allclose(gripper_point(kp[1:]), (0.0, -0.20, 0.30), atol=2e-3)
    assert abs(kp[1, 1] - kp[2, 1]) == pytest.approx(0.082, abs=2e-3)  # jaws 8.2 cm apart, across y
    np.testing.assert_allclose(data.xpos[model.body("panda0_link0").id], BASE_POS, atol=1e-12)
    hand_z = data.xmat[model.body("panda0_link7").id].reshape(3, 3)[:, 2]
    assert hand_z[2] < -0.9999  # pointing down
    assert hand.link_group("panda0_leftfinger") == 1 and hand.link_group("panda0_rightfinger") == 2
    assert hand.link_group("panda0_link7") == 0 and hand.link_group("panda0_link3") == -1


# ------------------------------------------------------------------------------ the belt
@pytest.mark.parametrize("fixture", ["adroit", "panda"])
def test_object_rides_at_the_belt_speed(fixture, request):
    env = request.getfixturevalue(fixture)
    speed, xs, _ = _object_track(env, seed=3, steps=160)  # 4 s, robot held at home
    v = np.diff(xs[:, 0]) / env.unwrapped.control_dt
    rel = np.abs(v / speed - 1.0)
    print(f"{fixture}: belt {speed:.4f} m/s, object speed error max {rel.max():.2%}")
    assert rel.max() < 0.05
    assert np.ptp(xs[:, 1]) < 1e-3 and np.ptp(xs[:, 2]) < 2e-3  # no sideways or vertical drift
    assert xs[0, 0] == pytest.approx(cv.START_X, abs=0.01)  # starts at the region's entry edge
    # The episode's reference is the belt motion actually drawn.
    u = env.unwrapped
    np.testing.assert_allclose(u.episode_reference().object_pos[160, 0],
                               xs[0] + [speed * 4.0, 0.0, 0.0], atol=1e-9)


# Two objects in the fast suite, every one in the slow step.
@pytest.mark.parametrize("obj", [o if i < 2 else pytest.param(o, marks=pytest.mark.slow)
                                 for i, o in enumerate(CONVEYOR_OBJECTS)])
def test_every_object_rides_at_both_extreme_speeds(obj):
    env = gym.make(f"DexBench/Conveyor-{obj}-panda-v2")
    u = env.unwrapped
    for speed in cv.SPEED_RANGE:
        _, info = env.reset(seed=0, options={"belt_speed": speed})
        xs = [info["object_pos"]]
        for k in range(120):
            *_, info = env.step(_hold(env, k))
            xs.append(info["object_pos"])
        v = np.diff(np.array(xs)[:, 0]) / u.control_dt
        # Measured, first step included: <= 0.3 % on the procedural meshes, <= 1.2 % on the YCB
        # scans (sugar box). Set down upright instead of on its rest facet (`cv.rest_tilt`), the
        # procedural banana rolled and ran 6.7 % slow in the first step.
        assert np.abs(v / speed - 1.0).max() < 0.05, (obj, speed)
    env.close()


def test_belt_moves_the_object_only_by_friction():
    env = gym.make(ADROIT_ID)
    u = env.unwrapped
    ridden = _object_track(env, seed=3, steps=80)[1]  # 2 s with friction: it rides
    m = u.model
    m.geom_friction[u.hooks.belt_geom] = 0.0
    m.geom_friction[np.flatnonzero(u.index.geom_object == 0)] = 0.0
    speed, xs, _ = _object_track(env, seed=3, steps=80)
    belt_moved = speed * 2.0
    assert ridden[-1, 0] - ridden[0, 0] == pytest.approx(belt_moved, rel=0.02)
    assert abs(xs[-1, 0] - xs[0, 0]) < 0.05 * belt_moved  # frictionless: it stays behind
    assert abs(u.data.qvel[u.hooks.belt_dof] - speed) < 1e-3  # while the belt runs on
    env.close()


@pytest.mark.slow  # 2.5 s; the fast bit-identity checks are in test_env.py and test_vector.py
def test_same_seed_same_speed_and_trajectory_bit_for_bit(panda):
    s1, x1, o1 = _object_track(panda, seed=11, steps=40)
    s2, x2, o2 = _object_track(panda, seed=11, steps=40)
    assert s1 == s2 and np.array_equal(x1, x2) and np.array_equal(o1, o2)
    speeds = {_object_track(panda, seed=s, steps=0)[0] for s in range(6)}
    assert len(speeds) == 6
    assert all(cv.SPEED_RANGE[0] <= v <= cv.SPEED_RANGE[1] for v in speeds)
    # ... and in a fresh process.
    code = (
        "import json, gymnasium as gym, numpy as np\n"
        f"env = gym.make({PANDA_ID!r}); u = env.unwrapped\n"
        "o, i = env.reset(seed=11); xs = [i['object_pos'].tolist()]\n"
        "for k in range(40):\n"
        "    o, r, te, tr, i = env.step(u.reference_actions[k + 1]); xs.append(i['object_pos'].tolist())\n"
        "print(json.dumps({'speed': i['belt_speed'], 'xs': [[x.hex() for x in p] for p in xs]}))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    got = json.loads(out.stdout.strip().splitlines()[-1])
    assert got["speed"] == s1
    assert np.array_equal(np.array([[float.fromhex(h) for h in p] for p in got["xs"]]), x1)


def test_belt_speed_option(adroit):
    _, info = adroit.reset(seed=0, options={"belt_speed": 0.06})
    assert info["belt_speed"] == 0.06
    with pytest.raises(ValueError, match="belt_speed"):
        adroit.reset(options={"belt_speed": -1.0})


# ------------------------------------------------------------------------------ terminations
@pytest.mark.parametrize(("fixture", "deltas", "max_steps"), [
    ("adroit", {"ARTz": 0.27, "ARTy": -0.3}, 40),  # palm forward over the belt, then down
    ("panda", {"panda_joint2": 1.5, "panda_joint4": 0.6, "panda_joint6": -1.8}, 120),  # lean over
])
def test_arm_touching_the_belt_terminates(fixture, deltas, max_steps, request):
    env = request.getfixturevalue(fixture)
    env.reset(seed=0)
    action = _joint_action(env, deltas)
    for _ in range(max_steps):
        obs, reward, term, trunc, info = env.step(action)
        if term or trunc:
            break
    assert term and not trunc and info["terminated_reason"] == "arm_belt_contact"
    assert info["arm_belt_contact"] and info["reward_terms"]["conveyor/belt_collision"] < 0
    assert info["episode_metrics"]["conveyor_success"] == 0.0


def test_unheld_object_leaving_the_region_terminates(adroit):
    adroit.reset(seed=0, options={"belt_speed": 0.083})
    for k in range(560):
        _, _, term, trunc, info = adroit.step(_hold(adroit, k))
        if term or trunc:
            break
    assert term and info["terminated_reason"] == "object_left_region"
    assert info["object_pos"][0] > cv.REGION_X1
    assert k * 0.025 == pytest.approx((cv.REGION_X1 - cv.START_X) / 0.083, abs=0.3)


# ------------------------------------------------------------------------------ success, reward
def _episode(n=20, grasp_at=10, offset=0.0, arm_contact_at=None):
    """A hand-made episode: the object rides, is grasped at ``grasp_at`` and lifted 5 cm; the
    gripper point sits ``offset`` (m) beside the object centre from then on."""
    obj = np.zeros((n, 3))
    obj[:, 0] = np.linspace(-0.3, 0.0, n)
    obj[:, 2] = 0.1
    obj[grasp_at:, 2] = 0.15
    grip = obj.copy()
    grip[:grasp_at, 2] += 0.2  # above, before the grasp
    grip[grasp_at:, 1] += offset
    tips = np.stack([grip + [0.0, 0.04, 0.0], grip - [0.0, 0.04, 0.0]], axis=1)  # two pads
    fc = np.zeros((n, 6), dtype=bool)
    fc[grasp_at:, 1:3] = True
    arm = np.zeros(n, dtype=bool)
    if arm_contact_at is not None:
        arm[arm_contact_at] = True
    return obj, tips, 0.1, fc, arm


def test_success_rule_hand_made_cases():
    ok = conveyor_metrics(*_episode())
    assert ok["conveyor_success"] == 1.0 and ok["grasp_step"] == 10
    assert ok["final_gripper_distance_cm"] == pytest.approx(0.0)
    near = conveyor_metrics(*_episode(offset=0.025))  # 2.5 cm off: a near miss
    assert near["conveyor_success"] == 0.0 and near["final_gripper_distance_cm"] == pytest.approx(2.5)
    assert conveyor_metrics(*_episode(offset=0.8 * HOLD_RADIUS))["conveyor_success"] == 1.0
    hit = conveyor_metrics(*_episode(arm_contact_at=5))  # an arm link hit the object first
    assert hit["conveyor_success"] == 0.0 and hit["arm_collision_before_grasp"] == 1.0
    after = conveyor_metrics(*_episode(arm_contact_at=15))  # contact after the grasp is allowed
    assert after["conveyor_success"] == 1.0
    assert conveyor_metrics(*_episode(), failed=True)["conveyor_success"] == 0.0
    # Five-finger hand: the gripper point is the thumb / fingers midpoint.
    tips = np.array([[0.0, -0.03, 0.0]] + [[0.0, 0.03, 0.0]] * 4)
    np.testing.assert_allclose(gripper_point(tips), 0.0, atol=1e-12)


def test_reward_terms_follow_source_004():
    from dexbench.rewards.base import StepState

    def ctx(step, obj_z, grip_z, contact):
        tips = np.array([[0.0, 0.04, grip_z], [0.0, -0.04, grip_z]])
        fc = np.array([False, contact, contact, False, False, False])
        return StepState(step, step, True, np.array([0.0, 0.0, obj_z]), np.array([1.0, 0, 0, 0]),
                           np.zeros(3), np.array([1.0, 0, 0, 0]), np.vstack([tips[:1], tips]),
                           np.zeros((3, 3)), fc, obj_z - 0.1, 0.0, False)

    r = ConveyorReward()
    r.reset(ctx(0, 0.1, 0.3, False))
    _, t = r(ctx(1, 0.1, 0.25, False))
    assert t["approach"] == pytest.approx(1000 * 0.05) and t["grasp"] == 0.0
    _, t = r(ctx(2, 0.12, 0.12, True))  # held: bonus + time left, once
    assert t["grasp"] == GRASP_BONUS and t["time"] == pytest.approx(0.5 * 558) and t["hold"] > 0
    _, t = r(ctx(3, 0.12, 0.12, True))
    assert t["grasp"] == 0.0 and t["hold"] > 0
    assert t["belt_collision"] == 0.0 and t["arm_collision"] == 0.0  # plain context: no flags


# ------------------------------------------------------------------------------ scripted grasp
class PandaGrasp:
    """Scripted Panda: wait over the belt with open jaws, close on the arriving object, lift."""

    def __init__(self, env):
        self.u = env.unwrapped
        m = self.u.model
        self.l7 = m.body("panda0_link7").id
        self.pads = self.u.index.keypoint_site[1:]
        self.dofs = self.u.index.robot_dof[:7]
        self.amap = ActuatorMap(m, self.u.index.robot_qpos, self.u.index.robot_dof, self.u.index.actuators)

    def reset(self):
        self.R = self.u.data.xmat[self.l7].reshape(3, 3).copy()
        self.closed_at = None

    def _ik(self, target):
        m, d = self.u.model, self.u.data
        jp, jr, J = np.zeros((3, m.nv)), np.zeros((3, m.nv)), np.zeros((3, m.nv))
        for s in self.pads:
            mujoco.mj_jacSite(m, d, jp, None, s)
            J += jp / len(self.pads)
        mujoco.mj_jacBody(m, d, None, jr, self.l7)
        R = d.xmat[self.l7].reshape(3, 3)
        err = np.concatenate([target - d.site_xpos[self.pads].mean(0),
                              0.5 * sum(np.cross(R[:, i], self.R[:, i]) for i in range(3))])
        A = np.vstack([J[:, self.dofs], jr[:, self.dofs]])
        return d.qpos[self.u.index.robot_qpos[:7]] + A.T @ np.linalg.solve(A @ A.T + 1e-4 * np.eye(6), err)

    def act(self, info):
        k, obj, v, g = info["step"], info["object_pos"], info["belt_speed"], info["gripper_pos"]
        fingers = 0.04  # m per finger: wide open
        if self.closed_at is None:
            if obj[0] < -0.12:  # hover over x = 0, then descend to the object's height
                high = (0.0 - obj[0]) / v > 2.5
                target = np.array([0.0, 0.0, obj[2] + (0.15 if high else 0.0)])
            else:
                target = np.array([max(obj[0], 0.0), 0.0, obj[2]])
                if abs(obj[0] - g[0]) < 0.004 and abs(obj[2] - g[2]) < 0.01:
                    self.closed_at, self.x0, self.z0 = k, obj[0], obj[2]
        if self.closed_at is not None:
            fingers = 0.0
            t = (k - self.closed_at) * 0.025
            target = np.array([self.x0 + v * min(t, 0.6), 0.0, self.z0 + min(0.1, max(0.0, t - 0.6) * 0.1)])
        q = np.concatenate([self._ik(target), [fingers, fingers]])
        return self.u.action_for_targets(self.amap.static(q))


def _scripted_episode(env, seed=0):
    policy = PandaGrasp(env)
    obs, info = env.reset(seed=seed)
    policy.reset()
    total = 0.0
    for _ in range(560):
        obs, reward, term, trunc, info = env.step(policy.act(info))
        total += reward
        if term or trunc:
            break
    return term, trunc, info["episode_metrics"], total


def test_scripted_panda_grasp_succeeds(panda):
    term, trunc, metrics, total = _scripted_episode(panda)
    print(metrics, total)
    assert trunc and not term and metrics["conveyor_success"] == 1.0
    assert metrics["final_gripper_distance_cm"] < 2.0 and metrics["max_lift_cm"] > 5.0
    assert total > GRASP_BONUS


@pytest.mark.slow
@pytest.mark.parametrize("obj", CONVEYOR_OBJECTS)
@pytest.mark.parametrize("seed", [1, 2])
def test_scripted_panda_grasps_every_object(obj, seed):
    env = gym.make(f"DexBench/Conveyor-{obj}-panda-v2")
    term, trunc, metrics, _ = _scripted_episode(env, seed)
    assert trunc and not term and metrics["conveyor_success"] == 1.0, (obj, seed, metrics)
    env.close()
