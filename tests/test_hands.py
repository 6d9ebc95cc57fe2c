"""Every supported hand: model, mount, actuation and a task that makes, resets and steps."""

from __future__ import annotations

import gymnasium as gym
import mujoco
import numpy as np
import pytest

from dexbench.assets.actuation import ActuatorMap
from dexbench.assets.hands import get_hand
from dexbench.assets.hands.spec import drop_sensors_and_actuators
from dexbench.assets.scene import build_scene
from dexbench.errors import AssetError, UnknownTaskError
from dexbench.registry import DEXTEROUS_HANDS as HAND_NAMES
from dexbench.task_id import parse_task_id
from dexbench.tasks.factory import load_task

MOUNTED = [h for h in HAND_NAMES if h not in ("adroit", "adroit_left")]


def _tid(hand: str) -> str:
    return "DexBench/Relocate-mustard-v2" if hand == "adroit" else f"DexBench/Relocate-mustard-{hand}-v2"


@pytest.mark.parametrize("hand", HAND_NAMES)
def test_every_hand_makes_resets_and_steps(hand):
    env = gym.make(_tid(hand))
    obs, info = env.reset(seed=0)
    u = env.unwrapped
    assert obs.shape == env.observation_space.shape and np.isfinite(obs).all()
    n_tips = len(u.hand.keypoints) - 1
    assert info["fingertip_pos"].shape == info["ref_fingertip_pos"].shape == (n_tips, 3)
    # At reset the robot stands at the retargeted start pose.
    assert np.abs(info["fingertip_pos"] - info["ref_fingertip_pos"]).max() < 2e-3
    for _ in range(5):
        obs, reward, term, trunc, info = env.step(env.action_space.sample())
        assert np.isfinite(obs).all() and np.isfinite(reward)
    env.close()


@pytest.mark.parametrize("hand", MOUNTED)
def test_mount_home_pose_is_palm_down_fingers_forward(hand):
    spec = get_hand(hand)
    model, index = build_scene(spec, [])
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    kp = data.site_xpos[index.keypoint_site]
    wrist, tips = kp[0], kp[1:]
    np.testing.assert_allclose(wrist, (0.0, -0.27, 0.2), atol=1e-9)
    forward = tips[1:].mean(axis=0) - wrist if len(tips) > 2 else tips.mean(axis=0) - wrist
    assert forward[1] > 0.08 and abs(forward[2]) < 0.03  # fingers point +y, level
    thumb_x = tips[0, 0] - tips[1:].mean(axis=0)[0]
    assert (thumb_x < 0) == (spec.side == "right")  # palm down: a right thumb is on −x
    # Mount rotations pivot about the wrist point.
    data.qpos[model.joint("mount_rz").qposadr[0]] = 0.7
    data.qpos[model.joint("mount_rx").qposadr[0]] = -0.4
    mujoco.mj_kinematics(model, data)
    np.testing.assert_allclose(data.site_xpos[index.keypoint_site[0]], wrist, atol=1e-9)


def test_robotiq_tendon_actuator_targets_are_hand_computed():
    hand = get_hand("robotiq")
    model, index = build_scene(hand, [])
    amap = ActuatorMap(model, index.robot_qpos, index.robot_dof, index.actuators)
    q = np.zeros(hand.nq)
    q[hand.joints.index("right_driver_joint")] = 0.4
    q[hand.joints.index("left_driver_joint")] = 0.4
    q[hand.joints.index("mount_y")] = 0.1
    ctrl = amap.static(q)
    # Mount servos: ctrl = joint target. Gripper: split tendon L = 0.5 (r + l) = 0.4 and the
    # actuator force 0.3137·ctrl − 100·L is zero at ctrl = 0.4 · 100 / 0.3137255 = 127.5.
    np.testing.assert_allclose(ctrl[:6], q[:6])
    np.testing.assert_allclose(ctrl[6], 0.4 * 100 / 0.3137255, rtol=1e-5)
    # And the physics agrees: holding that control settles the driver at 0.4 rad.
    data = mujoco.MjData(model)
    data.ctrl[index.actuators] = ctrl
    mujoco.mj_step(model, data, nstep=2000)
    assert abs(data.qpos[model.joint("right_driver_joint").qposadr[0]] - 0.4) < 0.02


def test_shadow_coupled_finger_actuator_is_the_joint_sum():
    hand = get_hand("shadow")
    model, index = build_scene(hand, [])
    amap = ActuatorMap(model, index.robot_qpos, index.robot_dof, index.actuators)
    q = np.zeros(hand.nq)
    q[hand.joints.index("rh_FFJ1")] = 0.3
    q[hand.joints.index("rh_FFJ2")] = 0.4
    ctrl = amap.static(q)
    ffj0 = list(index.actuators).index(model.actuator("rh_A_FFJ0").id)
    assert ctrl[ffj0] == pytest.approx(0.7)


def test_missing_model_is_a_one_line_error_with_the_fix(monkeypatch, tmp_path):
    monkeypatch.setenv("MENAGERIE_ROOT", str(tmp_path))
    with pytest.raises(AssetError) as err:
        get_hand("shadow").model()
    msg = str(err.value)
    assert "\n" not in msg and "MENAGERIE_ROOT" in msg and "shadow_hand" in msg


def test_unknown_hand_is_a_one_line_error_naming_the_hands():
    with pytest.raises(AssetError, match="choose one of adroit, adroit_left, shadow"):
        get_hand("inspire")
    with pytest.raises(UnknownTaskError, match="unknown hand 'inspire'"):
        parse_task_id("DexBench/Relocate-mustard-builtin-inspire-v2")
    with pytest.raises(UnknownTaskError, match="nor is 'inspire' a hand"):
        load_task("DexBench/Relocate-mustard-inspire-v2")


# ---------------------------------------------------------------- adroit_left: the mirror of adroit
S = np.array([-1.0, 1.0, 1.0])  # the reflection through the world plane x = 0


def _adroit_pair():
    out = []
    for name in ("adroit", "adroit_left"):
        hand = get_hand(name)
        model, index = build_scene(hand, [])
        out.append((hand, model, index, mujoco.MjData(model)))
    return out


def _mesh_world(model, data, g):
    m = model.geom_dataid[g]
    a, n = model.mesh_vertadr[m], model.mesh_vertnum[m]
    return model.mesh_vert[a:a + n] @ data.geom_xmat[g].reshape(3, 3).T + data.geom_xpos[g]


def _sites(index):
    return np.concatenate([index.keypoint_site, index.aux_site])


def test_adroit_left_is_the_mirror_image_of_adroit():
    (rh, rm, ri, rd), (lh, lm, li, ld) = _adroit_pair()
    assert lh.side == "left" and lh.joints == rh.joints and rm.nbody == lm.nbody
    rj, lj = [rm.joint(j).id for j in rh.joints], [lm.joint(j).id for j in lh.joints]
    np.testing.assert_array_equal(lm.jnt_range[lj], rm.jnt_range[rj])
    np.testing.assert_array_equal(lm.jnt_limited[lj], rm.jnt_limited[rj])
    np.testing.assert_array_equal(lm.jnt_type[lj], rm.jnt_type[rj])
    assert [k.body for k in lh.keypoints + lh.aux_keypoints] == [
        k.body for k in rh.keypoints + rh.aux_keypoints]
    bodies = [(b, lm.body(rm.body(b).name).id) for b in range(1, rm.nbody)]
    geoms = [(g, lm.geom(rm.geom(g).name).id) for g in range(rm.ngeom) if rm.geom(g).name]
    assert len(geoms) == rm.ngeom == lm.ngeom  # every geom is named
    rng = np.random.default_rng(0)
    lo, hi = rm.jnt_range[rj].T
    worst = 0.0
    for q in [np.zeros(rh.nq), *rng.uniform(lo, hi, size=(4, rh.nq))]:
        rd.qpos[ri.robot_qpos], ld.qpos[li.robot_qpos] = q, q
        mujoco.mj_kinematics(rm, rd)
        mujoco.mj_kinematics(lm, ld)
        errors = [ld.site_xpos[_sites(li)] - S * rd.site_xpos[_sites(ri)]]  # every keypoint
        for b, c in bodies:  # body frames and centres of mass
            errors += [ld.xpos[c] - S * rd.xpos[b], ld.xipos[c] - S * rd.xipos[b],
                       ld.xmat[c].reshape(3, 3) - np.diag(S) @ rd.xmat[b].reshape(3, 3) @ np.diag(S)]
        for g, h in geoms:  # collision and visual geoms, meshes vertex by vertex
            errors.append(ld.geom_xpos[h] - S * rd.geom_xpos[g])
            if rm.geom_type[g] == mujoco.mjtGeom.mjGEOM_MESH:
                errors.append(_mesh_world(lm, ld, h) - S * _mesh_world(rm, rd, g))
            else:
                np.testing.assert_array_equal(lm.geom_size[h], rm.geom_size[g])
                assert (lm.geom_contype[h], lm.geom_conaffinity[h]) == (
                    rm.geom_contype[g], rm.geom_conaffinity[g])
        worst = max(worst, max(float(np.abs(e).max()) for e in errors))
    assert worst < 1e-9, worst
    # The forearm base is its own mirror image: both arms start from (0, -0.7, 0.2).
    np.testing.assert_allclose(lm.body_pos[lm.body("forearm").id], (0.0, -0.7, 0.2))
    # Mirrored meshes keep outward normals (positive volume) and the masses are the same.
    for k in range(lm.nmesh):
        v = lm.mesh_vert[lm.mesh_vertadr[k]:lm.mesh_vertadr[k] + lm.mesh_vertnum[k]]
        f = lm.mesh_face[lm.mesh_faceadr[k]:lm.mesh_faceadr[k] + lm.mesh_facenum[k]]
        assert np.einsum("ij,ij->i", v[f[:, 0]], np.cross(v[f[:, 1]], v[f[:, 2]])).sum() > 0
    np.testing.assert_allclose(lm.body_mass, rm.body_mass)


def test_adroit_left_actuators_move_its_joints_as_adroit_s():
    (rh, rm, ri, rd), (lh, lm, li, ld) = _adroit_pair()
    ra, la = ActuatorMap(rm, ri.robot_qpos, ri.robot_dof, ri.actuators), ActuatorMap(
        lm, li.robot_qpos, li.robot_dof, li.actuators)
    np.testing.assert_array_equal(la.lo, ra.lo)
    np.testing.assert_array_equal(la.hi, ra.hi)
    q0 = np.zeros(rh.nq)
    q0[rh.joints.index("ARTz")] = 0.2  # above the table
    target = q0.copy()
    for j, dq in (("ARTx", 0.05), ("ARRz", 0.3), ("WRJ0", 0.3), ("FFJ2", 0.5), ("THJ4", 0.4)):
        target[rh.joints.index(j)] += dq  # positive controls
    np.testing.assert_array_equal(la.static(target), ra.static(target))
    for model, index, data, amap in ((rm, ri, rd, ra), (lm, li, ld, la)):
        data.qpos[index.robot_qpos] = q0
        data.ctrl[index.actuators] = amap.static(target)
        mujoco.mj_step(model, data, nstep=200)
    qr, ql = rd.qpos[ri.robot_qpos], ld.qpos[li.robot_qpos]
    moved = np.abs(target - q0) > 0
    assert (np.sign(qr - q0)[moved] == 1).all() and (np.sign(ql - q0)[moved] == 1).all()
    np.testing.assert_allclose(ql, qr, atol=1e-6)  # the same motion, mirrored
    np.testing.assert_allclose(ld.site_xpos[li.keypoint_site], S * rd.site_xpos[ri.keypoint_site],
                               atol=1e-6)


def test_adroit_left_reproduces_a_mirrored_adroit_reference_exactly():
    from dexbench.references import library
    from dexbench.references.retarget import Retargeter, for_hand

    ref = library.load(library.find("mustard", "builtin"))
    assert "adroit" in ref.robot_qpos and not ref.H
    left = for_hand(ref, get_hand("adroit_left"))
    assert left.hand_sides == ("left",) and list(left.robot_qpos) == ["adroit_left"]
    q = left.robot_qpos["adroit_left"]
    np.testing.assert_array_equal(q, ref.robot_qpos["adroit"])  # the same joint values...
    fk_left = Retargeter(get_hand("adroit_left")).forward(q)
    fk_right = Retargeter(get_hand("adroit")).forward(q)
    assert np.abs(fk_left - S * fk_right).max() < 1e-9  # ...are the mirror-image motion
    np.testing.assert_array_equal(left.robot_keypoints["adroit_left"],
                                  S * ref.robot_keypoints["adroit"])
    np.testing.assert_array_equal(left.object_pos, S * ref.object_pos)


def test_bimanual_adroit_pair_builds_without_menagerie(monkeypatch):
    import dexbench.assets.hands.mount as mount
    from dexbench.assets.hands.bimanual import PREFIX, bimanual

    def no_menagerie(*args, **kwargs):
        raise AssertionError("the Adroit pair must not need a Menagerie model")

    monkeypatch.setattr(mount, "menagerie_xml", no_menagerie)
    pair = bimanual("adroit")
    adroit = get_hand("adroit")
    assert pair.joints == adroit.joints + tuple(PREFIX + j for j in adroit.joints)
    assert [p.name for p in pair.parts] == ["adroit", "adroit_left"]
    model, index = build_scene(pair, [])
    assert len(index.keypoint_site) == 12 and model.nu == len(pair.servos) == 60
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    kp = data.site_xpos[index.keypoint_site]
    np.testing.assert_allclose(kp[6:], S * kp[:6], atol=1e-12)  # the left hand mirrors the right
    for root in ("forearm", "L_forearm"):
        np.testing.assert_allclose(data.xpos[model.body(root).id], (0.0, -0.7, 0.2), atol=1e-12)


def test_offline_menagerie_miss_is_immediate_and_names_the_fix(monkeypatch, tmp_path):
    """With no MENAGERIE_ROOT, no cached copy and DEXBENCH_OFFLINE=1, a Menagerie hand fails at
    once (no download, no retries) with one line saying what to set."""
    import time

    from dexbench.assets.hands import mount
    from dexbench.errors import MenagerieUnavailable

    monkeypatch.setattr(mount, "menagerie_root", lambda: None)
    monkeypatch.setenv("MENAGERIE_CACHE_DIR", str(tmp_path))
    monkeypatch.setenv("DEXBENCH_OFFLINE", "1")
    t0 = time.perf_counter()
    with pytest.raises(MenagerieUnavailable) as err:
        get_hand("leap").model()
    assert time.perf_counter() - t0 < 1.0
    msg = str(err.value)
    assert "\n" not in msg and "MENAGERIE_ROOT" in msg and "leap_hand" in msg
    assert "DEXBENCH_OFFLINE" in msg


def test_a_failed_download_is_not_retried_in_the_same_process(monkeypatch, tmp_path):
    import mujoco_menagerie

    from dexbench.assets.hands import mount
    from dexbench.errors import MenagerieUnavailable

    calls = []

    def no_network(self, entry=None, cache=None):
        calls.append(entry)
        raise OSError("Name or service not known")

    monkeypatch.setattr(mount, "menagerie_root", lambda: None)
    monkeypatch.setattr(mount, "_DOWNLOAD_FAILED", {})
    monkeypatch.setenv("MENAGERIE_CACHE_DIR", str(tmp_path))
    monkeypatch.delenv("DEXBENCH_OFFLINE", raising=False)
    monkeypatch.setattr(type(mujoco_menagerie.get("robotiq_2f85")), "xml", no_network)
    for _ in range(3):
        with pytest.raises(MenagerieUnavailable, match="download failed"):
            get_hand("robotiq").model()
    assert len(calls) == 1


def test_list_marks_and_filters_the_ids_that_need_menagerie(capsys):
    from dexbench.cli import main

    assert main(["list", "--family", "Bimanual", "--object", "mug", "--mark"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert "DexBench/Bimanual-mug-carry-adroit-v2" in lines
    assert "DexBench/Bimanual-mug-carry-shadow-v2  [menagerie]" in lines
    assert main(["list", "--menagerie", "no", "--source", "builtin"]) == 0
    pip_only = capsys.readouterr().out.split()
    assert pip_only and all(t.endswith(("-v2",)) and not any(
        h in t for h in ("shadow", "allegro", "leap", "robotiq")) for t in pip_only)


def test_drop_sensors_and_actuators_leaves_none():
    """Adroit and Panda share this one step: their own drives and sensors go, the rest stays."""
    spec = mujoco.MjSpec.from_string(
        "<mujoco><worldbody><body><joint name='j'/><geom size='.1'/></body></worldbody>"
        "<actuator><motor joint='j'/></actuator><sensor><jointpos joint='j'/></sensor></mujoco>")
    drop_sensors_and_actuators(spec)
    model = spec.compile()
    assert (model.nu, model.nsensor, model.njnt) == (0, 0, 1)


def test_one_tracking_and_one_action_scaling():
    """`ActuatorMap.tracking` (the env's and the start draws' reference targets) is `targets`
    with central-difference velocities, zero on held frames; `actions` and `controls` invert."""
    hand = get_hand("adroit")
    model, index = build_scene(hand, [])
    amap = ActuatorMap(model, index.robot_qpos, index.robot_dof, index.actuators)
    rng = np.random.default_rng(0)
    q = np.cumsum(rng.normal(0.0, 0.01, (6, hand.nq)), axis=0)
    hold = np.array([False] * 4 + [True] * 2)
    qdot = np.gradient(q, axis=0) / 0.025
    qdot[hold] = 0.0
    np.testing.assert_array_equal(amap.tracking(q, 0.025, hold), amap.targets(q, qdot))
    a = rng.uniform(-1, 1, len(index.actuators))
    np.testing.assert_allclose(amap.actions(amap.controls(a)), a, atol=1e-6)
    np.testing.assert_allclose(amap.controls(np.ones_like(a)), amap.hi, rtol=1e-12)


def test_the_rates_are_the_envs():
    """One place for the rates (`dexbench.timing`): the model's timestep, the env's substeps and
    control step, and a reference's frame rate all come from it."""
    import gymnasium as gym

    from dexbench.timing import CONTROL_DT, CONTROL_HZ, FPS, N_SUBSTEPS, TIMESTEP

    env = gym.make("DexBench/Relocate-mustard-v2").unwrapped
    assert (env.model.opt.timestep, env.n_substeps, env.control_dt) == (TIMESTEP, N_SUBSTEPS,
                                                                        CONTROL_DT)
    assert 1.0 / CONTROL_DT == CONTROL_HZ == FPS == env.reference.fps


@pytest.mark.parametrize("hand", ["adroit", "adroit_left"])
def test_arm_servos_are_force_limited_and_full_range_random_actions_stay_finite(hand):
    # Unlimited, Adroit's stiff arm servos (kp 5000 / 1500) flung the hand at up to ~200 m/s under
    # random targets and spun the object past ~100 rad/s, where MuJoCo's explicit Euler step of
    # its gyroscopic term diverges (bad QACC). Every arm / mount servo has a force limit now.
    env = gym.make(_tid(hand))
    u = env.unwrapped
    m, acts = u.model, u.index.actuators
    arm = acts[m.actuator_gainprm[acts, 0] >= 1000]
    assert len(arm) == 6 and m.actuator_forcelimited[arm].all()
    assert (m.actuator_forcerange[arm, 1] <= 300).all()
    u.failure_distance = float("inf")  # keep the hand and object busy to the horizon
    rng = np.random.default_rng(1)
    for seed in range(3):
        env.reset(seed=seed)
        for _ in range(u.horizon):
            _, _, term, trunc, info = env.step(rng.uniform(-1, 1, env.action_space.shape))
            assert "physics_error" not in info, info["physics_error"]
            if term or trunc:
                break
    env.close()
