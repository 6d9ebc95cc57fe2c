"""Start states: the seeded start distribution of a task, and the settled (table-anchored) start.

Every magnitude lives here and is versioned by ``START_VERSION`` (part of every task's config,
hence of its fingerprint; see docs/VERSIONING.md). World frame, metres and radians (SPEC §2).

Start modes (``DexEnv(start=...)``, ``reset(options={"start": ...})``):

- ``"nominal"``: the reference's own start, always the same. ``reset(seed=None)`` gives it.
- ``"object"`` (**b**, the default and what every suite runs): each demonstration object (the
  family's ``tracked_objects`` leading ones) starts yawed by U(−``OBJECT_YAW``, ``OBJECT_YAW``)
  about the vertical through its origin and shifted by U(−``OBJECT_SHIFT``, ``OBJECT_SHIFT``) in
  x and in y. The reference (hand and object motion) and the goal do not move: a policy must
  adapt the demonstration, and open-loop replay cannot pass by construction. Magnitudes: ViViDex's
  augmentation curriculum (PAPERS.md A2 / C1, ``vividex_mujoco`` ``control.py``): rotation
  U(−π/12, π/12), shift U(−0.15, 0.15) · 0.25 = ±3.75 cm (ViViDex shifts y only; DexBench uses the
  same range for x, as ViViDex's SAPIEN release draws x and y from one square).
- ``"task"`` (**a**): a rigid motion of the whole task — object start, reference object poses,
  hand keypoints, goal and the reference joint targets — by a yaw U(−``TASK_YAW``, ``TASK_YAW``)
  about the vertical through object 0's start, then a shift U(−``TASK_SHIFT``, ``TASK_SHIFT``) in
  x and y (ViViDex's trajectory augmentation, same source and magnitudes). The joint targets are
  re-solved analytically (`transform_joints`): every supported hand but the Panda has a virtual
  6-DoF mount (3 slides, then 3 hinges about one pivot, on one body — Adroit's ARTx..ARRz, the
  Menagerie hands' ``mount_*``; two-hand models have one per hand), so the moved hand is the same
  finger joints on a moved mount: the pivot moves as a point, the mount rotation R becomes
  R_yaw · R, and the three hinge angles are R's intrinsic Euler angles about the hinge axes (the
  branch nearest the original angles). Exact: forward kinematics of the new joints is the moved
  keypoints (tests/test_starts.py). Hands without a mount (Panda) reject ``"task"``.
- ``"task+object"``: (a), then (b) on the moved task.

Draws come from the env's generator seeded by ``reset(seed=s)`` and nothing else, so a seed means
the same draw in every task (paired comparisons across tasks and hands; a suite's 10 seeds are 10
fixed perturbations). (a) is physically the nominal task moved, up to the virtual arm's
joint-space dynamics (its servos and damping act per Euler angle), so chaotic contact episodes can
end differently: replay on ``default`` scores 0.72 from the nominal start and 0.63 under (a)
(3 seeds per task), against 0.26 under (b) (seeds 0–9; Relocate 0.45 SR10, 0.34 SR3: for large
or forgiving objects the closing hand still catches an object 1–3 cm off; ±5 cm shifts only lower
Relocate to 0.37, so the magnitudes stay ViViDex's).

Draws that would not give a sound start are redrawn (up to ``MAX_DRAWS``, from the same seeded
generator, so a seed still fixes the start): an object start off the table top or touching the
hand or another object at the start pose, or (a) joint targets outside the joint ranges. If none
of ``MAX_DRAWS`` draws passes, the episode starts nominal (``env.start_draw["draws"]`` says how
many were tried; ``"fallback"`` that it happened).

Settled starts (`anchor_on_table`): the DexYCB-derived references (`ANCHORED_SOURCES`) are
human captures whose objects start up to 16 cm above the table or 2 cm into it. Their whole
demonstration (object poses, hand keypoints, the Adroit arm joints) is moved vertically so that
object 0's lowest collision point at frame 0 touches the table top (z = 0). After that some objects
still tip or roll when released (the captured orientation is not a resting one): `settle_check`
measures it (1 s on the table, hand held at its start pose) and flags the reference when the
object moves more than ``SETTLE_DRIFT`` or turns more than ``SETTLE_TURN``; flagged references are
left out of the suites and the task card says so.
"""

from __future__ import annotations

import functools
import math
import warnings
from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np

from dexbench.geometry import mj_quat_to_mat, quat_angle, quat_mul, yaw_quat

START_VERSION = 1
START_MODES = ("nominal", "object", "task", "task+object")
DEFAULT_START = "object"
#: (b) object-only perturbation: ViViDex's curriculum rotation U(−π/12, π/12) (rad) and shift
#: U(−0.15, 0.15) · 0.25 (m), in x and in y.
OBJECT_YAW = math.pi / 12
OBJECT_SHIFT = 0.15 * 0.25
#: (a) rigid motion of the whole task: the same ViViDex magnitudes.
TASK_YAW = math.pi / 12
TASK_SHIFT = 0.15 * 0.25
MAX_DRAWS = 16  # rejected draws are redrawn this many times at most, then the start is nominal
TABLE_MARGIN = 0.02  # m: a perturbed object origin stays this far inside the table top's edge
#: Sources whose references are re-anchored on the table (reference ``meta["source"]``).
ANCHORED_SOURCES = ("dexycb_vividex", "dexycb")
SETTLE_CHECK_S = 1.0  # s of physics over which `settle_check` watches the released object
SETTLE_DRIFT = 0.01  # m: an object that moves more than this while settling is flagged
SETTLE_TURN = 10.0  # deg: ... or turns more than this


# ---------------------------------------------------------------------------- rigid motions
@dataclass(frozen=True)
class Rigid:
    """x ↦ Rz(yaw) (x − pivot) + pivot + shift (world, m, rad): a yaw about the vertical through
    ``pivot`` followed by a translation."""

    yaw: float = 0.0
    pivot: tuple[float, float, float] = (0.0, 0.0, 0.0)
    shift: tuple[float, float, float] = (0.0, 0.0, 0.0)

    @property
    def rot(self) -> np.ndarray:
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])

    @property
    def quat(self) -> np.ndarray:
        return yaw_quat(self.yaw)

    @property
    def identity(self) -> bool:
        return self.yaw == 0.0 and not any(self.shift)

    def points(self, p: np.ndarray) -> np.ndarray:
        """Moved points (..., 3)."""
        c = np.asarray(self.pivot, float)
        return (np.asarray(p, float) - c) @ self.rot.T + c + np.asarray(self.shift, float)

    def quats(self, q: np.ndarray) -> np.ndarray:
        """Moved orientations (..., 4) wxyz: q_yaw ⊗ q."""
        return quat_mul(self.quat, np.asarray(q, float))


# ---------------------------------------------------------------------------- virtual mounts
@dataclass(frozen=True)
class Mount:
    """A virtual 6-DoF mount in a robot's joint vector: columns of its three slides and three
    hinges; ``slide_axes`` / ``hinge_axes`` (3, 3): their world axes at q = 0 as columns (the
    hinge axes form a rotation K_h); ``pivot`` (3,): the hinges' common anchor at q = 0 (world, m);
    ``lo`` / ``hi`` (6,): joint ranges (m, rad; ±inf when unlimited)."""

    slides: tuple[int, int, int]
    hinges: tuple[int, int, int]
    slide_axes: np.ndarray
    hinge_axes: np.ndarray
    pivot: np.ndarray
    lo: np.ndarray
    hi: np.ndarray


class NoMountError(ValueError):
    """The hand has no virtual 6-DoF mount, so a rigid motion of the task cannot be re-solved."""


def find_mounts(model: mujoco.MjModel, qpos_adr: np.ndarray, dof_adr: np.ndarray) -> tuple[Mount, ...]:
    """Every virtual mount among the robot joints (columns of ``qpos_adr``): three slides then three
    hinges about one pivot, on one body. `NoMountError` when there is none."""
    jnt = [int(model.dof_jntid[a]) for a in dof_adr]
    data = mujoco.MjData(model)
    data.qpos[:] = model.qpos0
    data.qpos[np.asarray(qpos_adr)] = 0.0
    mujoco.mj_kinematics(model, data)
    slide, hinge = mujoco.mjtJoint.mjJNT_SLIDE, mujoco.mjtJoint.mjJNT_HINGE
    out, c = [], 0
    while c + 6 <= len(jnt):
        js = jnt[c:c + 6]
        types = [model.jnt_type[j] for j in js]
        same_body = len({int(model.jnt_bodyid[j]) for j in js}) == 1
        pivots = model.jnt_pos[js[3:]]
        if (types == [slide] * 3 + [hinge] * 3 and same_body and np.allclose(pivots, pivots[0])):
            Kh = data.xaxis[js[3:]].T.copy()
            if not (np.allclose(Kh.T @ Kh, np.eye(3), atol=1e-9) and np.linalg.det(Kh) > 0):
                raise NoMountError("a mount's hinge axes are not a right-handed orthonormal frame")
            limited = model.jnt_limited[js].astype(bool)
            out.append(Mount(tuple(range(c, c + 3)), tuple(range(c + 3, c + 6)),
                             data.xaxis[js[:3]].T.copy(), Kh, data.xanchor[js[3]].copy(),
                             np.where(limited, model.jnt_range[js, 0], -np.inf),
                             np.where(limited, model.jnt_range[js, 1], np.inf)))
            c += 6
        else:
            c += 1
    if not out:
        raise NoMountError("the hand has no virtual 6-DoF mount (3 slides + 3 hinges): a rigid "
                           "motion of the whole task (start='task') is not supported for it")
    return tuple(out)


def _nearest(angles: np.ndarray, ref: np.ndarray) -> np.ndarray:
    """``angles`` shifted by multiples of 2π to lie nearest ``ref``."""
    return angles + 2 * np.pi * np.round((ref - angles) / (2 * np.pi))


def transform_joints(q: np.ndarray, mounts: tuple[Mount, ...], g: Rigid) -> np.ndarray:
    """Joint trajectory (N, nq) of the same hand moved rigidly by ``g``: only mount joints change.

    Pivot P = P0 + K_s s moves as a point, s' = K_s⁻¹ (g(P) − P0). The mount rotation is
    K_h · Rx(θ1) Ry(θ2) Rz(θ3) · K_hᵀ · R0 (MuJoCo composes a body's joints in order about its
    local axes), so the moved angles are the intrinsic XYZ Euler angles of (K_hᵀ R_g K_h) · H(θ),
    taking of the two Euler branches (and 2π shifts) the one nearest the original angles.
    """
    from scipy.spatial.transform import Rotation

    q = np.array(q, dtype=float, copy=True)
    if g.identity:
        return q
    R = g.rot
    for mt in mounts:
        s, th = q[:, list(mt.slides)], q[:, list(mt.hinges)]
        P = mt.pivot + s @ mt.slide_axes.T
        q[:, list(mt.slides)] = (g.points(P) - mt.pivot) @ np.linalg.inv(mt.slide_axes).T
        M = mt.hinge_axes.T @ R @ mt.hinge_axes
        H = Rotation.from_matrix(M[None] @ Rotation.from_euler("XYZ", th).as_matrix())
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)  # gimbal lock: either branch is exact
            a = H.as_euler("XYZ")
        b = np.stack([a[:, 0] + np.pi, np.pi - a[:, 1], a[:, 2] + np.pi], axis=1)
        a, b = _nearest(a, th), _nearest(b, th)
        pick_b = ((b - th) ** 2).sum(axis=1) < ((a - th) ** 2).sum(axis=1)
        q[:, list(mt.hinges)] = np.where(pick_b[:, None], b, a)
    return q


def within_ranges(q: np.ndarray, mounts: tuple[Mount, ...]) -> bool:
    """Whether every mount joint of ``q`` (N, nq) lies in its range."""
    for mt in mounts:
        v = q[:, list(mt.slides + mt.hinges)]
        if (v < mt.lo - 1e-9).any() or (v > mt.hi + 1e-9).any():
            return False
    return True


@functools.lru_cache(maxsize=16)
def hand_mounts(hand_name: str) -> tuple[Mount, ...]:
    """The mounts of a hand alone (its own compiled model, no objects), cached per process."""
    from dexbench.assets.hands import get_hand
    from dexbench.assets.scene import build_scene

    model, index = build_scene(get_hand(hand_name), [])
    return find_mounts(model, index.robot_qpos, index.robot_dof)


# ---------------------------------------------------------------------------- draws
def draw_task(rng: np.random.Generator, pivot: np.ndarray) -> Rigid:
    """(a): yaw U(±TASK_YAW) about the vertical through ``pivot``, then shift U(±TASK_SHIFT) in x, y."""
    yaw = float(rng.uniform(-TASK_YAW, TASK_YAW))
    dx, dy = (float(v) for v in rng.uniform(-TASK_SHIFT, TASK_SHIFT, 2))
    return Rigid(yaw, (float(pivot[0]), float(pivot[1]), 0.0), (dx, dy, 0.0))


def draw_object(rng: np.random.Generator, pos: np.ndarray) -> Rigid:
    """(b): one object's start motion: yaw U(±OBJECT_YAW) about its own vertical, shift
    U(±OBJECT_SHIFT) in x and y."""
    yaw = float(rng.uniform(-OBJECT_YAW, OBJECT_YAW))
    dx, dy = (float(v) for v in rng.uniform(-OBJECT_SHIFT, OBJECT_SHIFT, 2))
    return Rigid(yaw, (float(pos[0]), float(pos[1]), 0.0), (dx, dy, 0.0))


def on_table(pos: np.ndarray) -> bool:
    """Whether an object origin (3,) lies over the table top, ``TABLE_MARGIN`` inside its edge."""
    from dexbench.assets.scene import TABLE_HALF

    return bool(abs(pos[0]) <= TABLE_HALF[0] - TABLE_MARGIN
                and abs(pos[1]) <= TABLE_HALF[1] - TABLE_MARGIN)


def describe(start: str) -> str:
    """One line on a start mode's distribution (for the task card)."""
    yaw_o, yaw_t = math.degrees(OBJECT_YAW), math.degrees(TASK_YAW)
    obj = (f"object yaw U(±{yaw_o:.0f}°) and x, y shift U(±{100 * OBJECT_SHIFT:.2f} cm), "
           "reference and goal fixed")
    task = (f"whole task yawed U(±{yaw_t:.0f}°) about the object start and shifted "
            f"U(±{100 * TASK_SHIFT:.2f} cm) in x, y, joints re-solved")
    text = {"nominal": "nominal (the reference's own start, whatever the seed)",
            "object": f"(b) {obj}", "task": f"(a) {task}", "task+object": f"(a) {task}; then (b) {obj}"}
    if start not in text:
        return start
    seeded = "" if start == "nominal" else "; reset(seed=None) gives the nominal start"
    return f"{start}: {text[start]}{seeded} (start distribution v{START_VERSION})"


# ---------------------------------------------------------------------------- settled starts
@functools.lru_cache(maxsize=256)
def _collision_vertices(paths: tuple[str, ...]) -> np.ndarray:
    import trimesh

    return np.concatenate([np.asarray(trimesh.load(p, force="mesh").vertices, float) for p in paths])


def lowest_point(asset: Any, pos: np.ndarray, quat: np.ndarray) -> float:
    """World z (m) of the lowest collision vertex of ``asset`` (an ObjectAsset) at pose (pos, quat)."""
    v = _collision_vertices(tuple(str(p) for p in asset.collision_meshes))
    return float((v @ mj_quat_to_mat(quat)[2]).min() + pos[2])


def anchor_on_table(ref: Any, asset: Any) -> Any:
    """``ref`` moved vertically so that object 0's lowest collision point at frame 0 is on the
    table top (z = 0): every object pose, human and robot keypoint, and the mount joints of every
    cached robot joint trajectory (`transform_joints`). The offset (m, + = up) is kept in
    ``meta["anchor_dz"]``; the reference is returned unchanged if its source is not anchored."""
    from dexbench.references.reference import Reference

    if ref.meta.get("source") not in ANCHORED_SOURCES or "anchor_dz" in ref.meta:
        return ref
    dz = -lowest_point(asset, ref.object_pos[0, 0], ref.object_quat[0, 0])
    g = Rigid(shift=(0.0, 0.0, dz))
    out: Reference = ref.copy()
    out.object_pos = g.points(ref.object_pos)
    if ref.H:
        out.human_keypoints = g.points(ref.human_keypoints)  # NaN stays NaN
    out.robot_keypoints = {h: g.points(kp) for h, kp in ref.robot_keypoints.items()}
    out.robot_qpos = {h: transform_joints(q, hand_mounts(h), g) for h, q in ref.robot_qpos.items()}
    out.robot_ctrl = {}
    out.meta["anchor_dz"] = float(dz)
    return out


def settle_check(env: Any) -> dict[str, Any]:
    """How object 0 settles from the nominal start: after `DexEnv.reset` (which settles 0.1 s), the
    physics runs on to ``SETTLE_CHECK_S`` with the hand held at its start pose. Returns the
    object's displacement ``drift_cm`` and turn ``turn_deg`` from the reference start, and
    ``rests``: both within ``SETTLE_DRIFT`` / ``SETTLE_TURN``. Leaves the env mid-reset: call
    ``reset`` before using it again."""
    from dexbench.assets.play import SETTLE_STEPS

    env.reset(seed=None, options={"start": "nominal"})
    m, d = env.model, env.data
    steps = max(0, round(SETTLE_CHECK_S / m.opt.timestep) - SETTLE_STEPS)
    mujoco.mj_step(m, d, nstep=steps)
    a = env.index.object_qpos[0]
    p0, q0 = env._ep_ref_pos[0, 0], env._ep_ref_quat[0, 0]
    drift = float(np.linalg.norm(d.qpos[a:a + 3] - p0))
    turn = math.degrees(quat_angle(d.qpos[a + 3:a + 7], q0))
    return {"drift_cm": 100 * drift, "turn_deg": turn,
            "rests": drift <= SETTLE_DRIFT and turn <= SETTLE_TURN,
            "anchor_dz_cm": 100 * float(env.reference.meta.get("anchor_dz", 0.0))}


# ---------------------------------------------------------------------------- episode references
@dataclass
class EpisodeReference:
    """What one episode follows, per episode frame (N = horizon + 1): object poses (N, K, 3/4),
    keypoints (N, M, 3), goal (K, 3), joints (N, nq), actuator targets (N, nu) and the replay
    actions that command them (float32), the start joints (nq,) and the controls holding them."""

    object_pos: np.ndarray
    object_quat: np.ndarray
    keypoints: np.ndarray
    goal: np.ndarray
    qpos: np.ndarray
    targets: np.ndarray
    actions: np.ndarray
    start_qpos: np.ndarray
    start_ctrl: np.ndarray


def nominal_reference(env: Any) -> EpisodeReference:
    """The env's nominal episode reference (as `DexEnv._prepare_reference` built it), copied."""
    q = env.reference.robot_qpos[env.hand.name][env._frames]
    return EpisodeReference(env.ref_object_pos.copy(), env.ref_object_quat.copy(),
                            env.ref_keypoints.copy(), env.goal.copy(), np.array(q, float),
                            env.ref_targets.copy(), env.reference_actions.copy(),
                            env._start_qpos.copy(), env._start_ctrl.copy())


def current_reference(env: Any) -> EpisodeReference:
    """What the env's current episode follows (as `set_episode_reference` or a family's own
    ``_initial_state`` left it), not copied."""
    return EpisodeReference(env._ep_ref_pos, env._ep_ref_quat, env._ep_ref_kp, env._ep_goal,
                            env._ep_ref_qpos, env.ref_targets, env.reference_actions,
                            env._start_qpos, env._start_ctrl)


def set_episode_reference(env: Any, ep: EpisodeReference) -> None:
    """Make ``ep`` what the env's episode follows (observations, rewards, metrics, replay actions,
    residual base, start pose)."""
    env._ep_ref_pos, env._ep_ref_quat, env._ep_ref_kp = ep.object_pos, ep.object_quat, ep.keypoints
    env._ep_goal, env._ep_ref_qpos = ep.goal, ep.qpos
    env.ref_targets, env.reference_actions = ep.targets, ep.actions
    env._start_qpos, env._start_ctrl = ep.start_qpos, ep.start_ctrl


def moved_reference(env: Any, nominal: EpisodeReference, g: Rigid,
                    mounts: tuple[Mount, ...]) -> EpisodeReference:
    """``nominal`` moved rigidly by ``g``: poses, keypoints and goal moved, joints re-solved
    (`transform_joints`) and the actuator targets recomputed from them exactly as
    `DexEnv._prepare_reference` does (velocity feed-forward, float32 replay actions; a certified
    reference's recorded controls are not kept: they belong to the unmoved motion)."""
    from dexbench.assets.actuation import ActuatorMap
    from dexbench.assets.play import clip_to_ranges

    m, idx = env.model, env.index
    amap = getattr(env, "_start_amap", None)
    if amap is None:
        amap = env._start_amap = ActuatorMap(m, idx.robot_qpos, idx.robot_dof, idx.actuators)
    q = transform_joints(nominal.qpos, mounts, g)
    frames = env._frames
    actions = amap.actions(amap.tracking(q, env.control_dt, frames == frames[-1]))
    targets = amap.controls(actions)
    start = clip_to_ranges(m, idx.robot_dof, q[0])
    return EpisodeReference(g.points(nominal.object_pos), g.quats(nominal.object_quat),
                            g.points(nominal.keypoints), g.points(nominal.goal), q, targets,
                            actions, start, amap.static(start))


def object_start_clear(env: Any, objects: list[int]) -> bool:
    """Whether the objects ``objects`` at their current ``env.data`` poses touch nothing but the
    table (no penetrating contact with the hand, the arm or another object) and lie over it."""
    m, d, idx = env.model, env.data, env.index
    mujoco.mj_fwdPosition(m, d)
    bodies = {int(idx.object_body[k]) for k in objects}
    for k in objects:
        a = idx.object_qpos[k]
        if a >= 0 and not on_table(d.qpos[a:a + 3]):
            return False
    for i in range(d.ncon):
        c = d.contact[i]
        if c.dist >= 0.0:
            continue
        b1, b2 = int(m.geom_bodyid[c.geom1]), int(m.geom_bodyid[c.geom2])
        if (b1 in bodies) != (b2 in bodies) and idx.table_geom not in (c.geom1, c.geom2):
            return False
        if b1 in bodies and b2 in bodies and b1 != b2:
            return False
    return True
