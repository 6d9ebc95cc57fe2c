"""`oracle`: a privileged sampling-based model-predictive tracker around the reference.

*Privileged*: it plans on copies of the simulator state (``task_info["env"]``, the `DexEnv`,
which the evaluator passes only to policies with ``privileged = True``), so it is a feasibility
witness and an upper baseline, never comparable to a state or vision policy.

Every control step it rolls out ``samples`` perturbed control sequences of ``horizon`` control
steps from the current state with `mujoco.rollout` (one thread per core) and scores them; sample
0 is always the unperturbed nominal plan. The nominal then moves to the samples' cost-weighted
mean (MPPI), or, on *physical* references (``meta["physical"]``: recorded in DexBench's physics,
so replaying them already succeeds), to the cheapest sample (predictive sampling: it changes
only for a strictly better plan). Plans are *offsets from the reference joint targets*
(`DexEnv.ref_targets`), so a zero plan is open-loop replay. Noise is low-dimensional
(shared/README "measured facts"):

- one value per arm actuator (virtual arm or mount, m / rad) and per palm/wrist actuator, at
  ``knots`` spline knots over the horizon (linear interpolation);
- one *synergy* value per finger at the same knots, along that finger's reference closure
  (its targets at the reference's most-closed frame minus frame 0): 1.0 = one whole closure.

Cost per planned control step (frame = the env's reference frame after that step):
``w_pos·‖x_o − x̂_o‖ (m) + w_rot·θ/π`` (the object pose error, first), ``+ w_tip·`` the mean
keypoint distance from the reference's with both expressed in their object's frame (the grasp
shape), ``+ w_joint·mean((q − q̂)²)``, ``+ w_flight·`` the fraction of physics steps in which the
object is off the table and accelerating within ``FLIGHT_TOLERANCE`` of gravity (touched by
nothing: without it the planner learns to throw the object along the reference), optionally
``+ w_grasp·(1 − grasp score)`` during manipulation, and ``+ w_reg·`` the mean squared plan offset
(fractions of the half control range), which breaks ties towards the reference. On physical
references only the object, flight and offset terms count (their keypoints are commanded, not
achieved, positions). The last planned step counts ``terminal_weight`` times.
"""

from __future__ import annotations

import math
import os
from dataclasses import asdict, dataclass, replace
from typing import Any

import mujoco
import numpy as np
from mujoco import rollout

from dexbench.assets.hands import LINK_GROUPS

_N_LINKS = len(LINK_GROUPS)  # contact codes 0..5 are hand link groups (6 = the table)
FLIGHT_TOLERANCE = 1.5  # m/s², |a − g| below which the object counts as in free flight
_STATE = mujoco.mjtState.mjSTATE_FULLPHYSICS


@dataclass(frozen=True)
class OracleSettings:
    """Planner settings (recorded with every certificate)."""

    samples: int = 32  # rollouts per control step (sample 0 = the nominal plan)
    horizon: int = 8  # control steps planned ahead
    knots: int = 3  # spline knots over the horizon
    iterations: int = 1  # MPPI updates per control step
    arm_slide_sigma: float = 0.01  # m, std of arm/mount slide noise per knot
    arm_hinge_sigma: float = 0.05  # rad, std of arm/mount hinge noise per knot
    wrist_sigma: float = 0.1  # fraction of the half control range, palm/wrist actuators
    synergy_sigma: float = 0.25  # reference closures, per finger per knot
    #: "mppi": cost-weighted mean of the samples; "best": the cheapest sample (predictive
    #: sampling: the plan changes only for a strictly better one); "auto": "best" on physical
    #: references (replaying them already succeeds), else "mppi".
    mode: str = "auto"
    temperature: float = 0.1  # MPPI temperature, in units of the samples' cost spread ...
    min_temperature: float = 0.05  # ... but at least this (cost units): near-equal costs average
    w_pos: float = 30.0  # per m of object position error
    w_rot: float = 1.0  # per θ/π of object orientation error
    w_joint: float = 0.5  # per rad² (m²) of mean squared joint error
    w_flight: float = 5.0  # per fraction of physics steps in free flight
    w_tip: float = 20.0  # per m of mean keypoint error in the object frame (grasp shape)
    w_grasp: float = 5.0  # per manipulation step without thumb + two other links on the object
    # (5.0 chosen on the tuning split, docs/CERTIFY.md; v1 had 0.0)
    w_reg: float = 1.0  # per mean squared plan offset (fractions of the half control range)
    #: on references recorded in DexBench's physics (``meta["physical"]``, e.g. the built-in
    #: ones) the keypoints are commanded, not achieved, positions: track the object only —
    #: from the nominal start only (a perturbed start needs the hand terms).
    trust_physical: bool = True
    #: with an object-only start perturbation (``start="object"``), plan around the reference
    #: moved with the object's drawn start offset, faded back to the reference over the
    #: manipulation phase (`follow_object_start`): the grasp follows the object, the goal stays.
    follow_object_start: bool = True
    terminal_weight: float = 2.0
    seed: int = 0
    threads: int = 0  # 0: os.cpu_count()

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def _quat_angle(q: np.ndarray, qref: np.ndarray) -> np.ndarray:
    """Rotation angle (rad) between unit quaternions along the last axis."""
    dot = np.abs(np.sum(q * qref, axis=-1))
    return 2.0 * np.arccos(np.minimum(dot, 1.0))


def _to_frame(v: np.ndarray, quat: np.ndarray) -> np.ndarray:
    """Vectors ``v`` (..., M, 3) in world axes expressed in the frames of ``quat`` (..., 4)."""
    w, xyz = quat[..., None, :1], quat[..., None, 1:]
    # R(q)ᵀ v = v − 2w (xyz × v) + 2 xyz × (xyz × v), for unit q (the inverse rotation).
    t = 2.0 * np.cross(xyz, v)
    return v - w * t + np.cross(xyz, t)


def _actuator_groups(env: Any) -> tuple[np.ndarray, np.ndarray]:
    """Per actuator (action order): the driven joint's link group (-1 = arm/mount, no group)
    and whether that joint is a slide."""
    m, idx = env.model, env.index
    groups = np.full(len(idx.actuators), -1, dtype=int)
    slide = np.zeros(len(idx.actuators), dtype=bool)
    for i, a in enumerate(idx.actuators):
        joint = m.actuator_trnid[a, 0]
        if m.actuator_trntype[a] == mujoco.mjtTrn.mjTRN_TENDON:  # coupled finger joints
            joint = m.wrap_objid[m.tendon_adr[joint]]
        slide[i] = m.jnt_type[joint] == mujoco.mjtJoint.mjJNT_SLIDE
        groups[i] = env.hand.link_group(m.body(m.jnt_bodyid[joint]).name)
    return groups, slide


def follow_object_start(env: Any, ref: Any) -> Any:
    """The reference the planner follows when the episode's object start was perturbed alone
    (``env.start_draw``: one object yawed by ψ about its vertical and shifted by s): every frame
    f moved by the rigid motion (ψ, s)·(1 − w_f) — object poses and keypoints exactly, the joints
    and actuator targets as the blend (1 − w_f)·moved + w_f·reference of the fully moved solution
    (`DexEnv.moved_reference`) — with w_f = 0 through the pre-grasp phase, rising linearly to 1
    at the first frame where the reference object has reached its final position (within
    1 mm). So the hand reaches and grasps where the object is, and carries it to the unmoved
    goal. Unchanged without such a draw, for several perturbed objects, or for a hand without a
    virtual mount."""
    from dexbench.tasks.starts import NoMountError, Rigid

    draw = env.start_draw
    yaws = draw.get("object_yaw") or []
    if len(yaws) != 1 or draw.get("fallback"):
        return ref
    yaw, shift = float(yaws[0]), (*(float(v) for v in draw["object_shift"][0]), 0.0)
    pivot = (float(ref.object_pos[0, 0, 0]), float(ref.object_pos[0, 0, 1]), 0.0)
    try:
        moved = env.moved_reference(yaw, pivot, shift)
    except NoMountError:
        return ref
    pre = np.asarray(env.pregrasp_mask)
    p = int(np.flatnonzero(pre)[-1])
    final = ref.object_pos[-1, 0]
    arrived = np.flatnonzero(np.linalg.norm(ref.object_pos[:, 0] - final, axis=-1) < 1e-3)
    end = int(arrived[arrived > p][0]) if (arrived > p).any() else len(pre) - 1
    w = np.clip((np.arange(len(pre)) - p) / max(end - p, 1), 0.0, 1.0)
    pos, quat, kp = (np.array(a, dtype=float) for a in (ref.object_pos, ref.object_quat, ref.keypoints))
    for f, wf in enumerate(w):
        g = Rigid(yaw * (1.0 - wf), pivot, tuple(v * (1.0 - wf) for v in shift))
        pos[f], quat[f], kp[f] = g.points(pos[f]), g.quats(quat[f]), g.points(kp[f])
    blend = w[:, None]
    qpos = (1.0 - blend) * moved.qpos + blend * ref.qpos
    targets = (1.0 - blend) * moved.targets + blend * ref.targets
    return replace(ref, object_pos=pos, object_quat=quat, keypoints=kp, qpos=qpos, targets=targets,
                   actions=((1.0 - blend) * moved.actions + blend * ref.actions).astype(np.float32))


def follow_actions(env: Any) -> np.ndarray:
    """(horizon + 1, nu) float32 open-loop actions that replay this episode's reference adapted to
    where its objects start (the `follow` baseline). One perturbed object: the actions of
    `follow_object_start`. Several (Bimanual carry: one object per hand): each object's hand —
    the virtual mount whose pivot is nearest the object when its reference starts to move — is
    moved by that object's start motion (ψ_k, s_k), blended back as (1 − w) · moved + w · reference
    with w rising from 0 at that frame (or the pre-grasp's end, if later) to 1 where the object's
    reference reaches its final position; the other actuators replay the reference."""
    from dexbench.tasks import starts

    draw = env.start_draw
    yaws = draw.get("object_yaw") or []
    if len(yaws) <= 1 or draw.get("fallback"):
        return np.asarray(follow_object_start(env, env.episode_reference()).actions, np.float32)
    try:
        mounts = starts.find_mounts(env.model, env.index.robot_qpos, env.index.robot_dof)
    except starts.NoMountError:
        return np.asarray(env.reference_actions, np.float32)
    cur = starts.current_reference(env)
    pos, base = np.asarray(cur.object_pos), np.asarray(cur.actions, dtype=float)
    acts, frames = base.copy(), np.arange(len(base))
    p = int(np.flatnonzero(np.asarray(env.pregrasp_mask))[-1])
    for k, yaw in enumerate(yaws):
        moving = np.flatnonzero(np.linalg.norm(pos[:, k] - pos[0, k], axis=-1) > 0.01)
        lift = int(moving[0]) if len(moving) else p
        pivots = [mt.pivot + cur.qpos[lift, list(mt.slides)] @ mt.slide_axes.T for mt in mounts]
        mount = mounts[int(np.argmin([np.linalg.norm(c - pos[lift, k]) for c in pivots]))]
        g = starts.Rigid(float(yaw), (float(pos[0, k, 0]), float(pos[0, k, 1]), 0.0),
                         (*(float(v) for v in draw["object_shift"][k]), 0.0))
        moved = np.asarray(starts.moved_reference(env, cur, g, (mount,)).actions, dtype=float)
        cols = np.any(moved != base, axis=0)  # the actuators of this hand's mount
        begin = max(p, lift)
        arrived = np.flatnonzero(np.linalg.norm(pos[:, k] - pos[-1, k], axis=-1) < 1e-3)
        end = int(arrived[arrived > begin][0]) if (arrived > begin).any() else len(base) - 1
        w = np.clip((frames - begin) / max(end - begin, 1), 0.0, 1.0)[:, None]
        acts[:, cols] = (1.0 - w) * moved[:, cols] + w * base[:, cols]
    return acts.astype(np.float32)


class OraclePolicy:
    """Privileged MPPI tracker (see the module docstring). ``OraclePolicy(samples=64)`` etc.
    overrides `OracleSettings` fields."""

    privileged = True

    def __init__(self, settings: OracleSettings | None = None, **overrides: Any) -> None:
        self.settings = replace(settings or OracleSettings(), **overrides)
        threads = self.settings.threads or os.cpu_count() or 1
        self._pool = rollout.Rollout(nthread=threads)
        self._threads = threads
        self.env: Any = None

    # ------------------------------------------------------------------ episode setup
    def reset(self, task_info: dict[str, Any]) -> None:
        """Take the environment (privileged) and build the noise basis for this task."""
        env = task_info.get("env")
        if env is None:
            raise RuntimeError(
                "the oracle is privileged: it needs task_info['env'] (the DexEnv), which the "
                "evaluator passes to in-process policies with privileged = True; it cannot run "
                "behind a policy server"
            )
        if env.action_mode != "absolute":
            raise ValueError(f"{env.task_id}: the oracle plans absolute actions; use "
                             "action_mode='absolute'")
        if not len(env.state_layout.object_pos_qpos):
            raise ValueError(f"{env.task_id}: the oracle plans on free objects' states; this task's "
                             "object is articulated (no free joint), which it does not model")
        self.env = env
        s = self.settings
        self._rng = np.random.default_rng([s.seed, int(task_info.get("seed") or 0)])
        # Public, read-only views: this episode's reference and where things sit in the state.
        self._ref, self._layout = env.episode_reference(), env.state_layout
        self._pregrasp, self._start_opos = env.pregrasp_mask, env.start_object_pos
        if s.follow_object_start:
            self._ref = follow_object_start(env, self._ref)
        self._lo, self._hi = self._layout.ctrl_lo, self._layout.ctrl_hi
        self._mid, self._half = (self._hi + self._lo) / 2.0, (self._hi - self._lo) / 2.0
        self._ref_u = self._ref.targets  # (horizon + 1, nu)
        self._basis = self._noise_basis(env)
        self._allocate(env)
        self._choose_terms(env)

    def _noise_basis(self, env: Any) -> np.ndarray:
        """(D, nu): one row per noise dimension, its std included — individual noise on the arm
        and the palm/wrist (control units per knot), and one finger synergy per link group along
        the reference closure."""
        s = self.settings
        nu = len(env.index.actuators)
        groups, slide = _actuator_groups(env)
        arm = groups < 0
        sigma = np.zeros(nu)
        sigma[arm & slide] = s.arm_slide_sigma
        sigma[arm & ~slide] = s.arm_hinge_sigma
        wrist = groups == 0
        sigma[wrist] = s.wrist_sigma * self._half[wrist]
        individual = np.flatnonzero(arm | wrist)
        basis = [np.eye(nu)[i] * sigma[i] for i in individual]
        ref = self._ref_u
        for g in range(1, len(LINK_GROUPS)):
            sel = groups == g
            if not sel.any():
                continue
            span = np.where(sel, ref - ref[0], 0.0)
            f = int(np.argmax(np.linalg.norm(span, axis=1)))
            d = span[f]
            if np.linalg.norm(d) < 1e-6:
                d = np.where(sel, 0.5 * self._half, 0.0)
            basis.append(d * s.synergy_sigma)
        return np.asarray(basis)

    def _allocate(self, env: Any) -> None:
        """Rollout scratch data, the knot interpolation and the plan and state buffers."""
        s, m = self.settings, env.model
        self._datas = [mujoco.MjData(m) for _ in range(self._threads)]
        self._kin = mujoco.MjData(m)
        self._models = [m] * s.samples
        t = np.linspace(0.0, 1.0, s.horizon)
        kt = np.linspace(0.0, 1.0, s.knots)
        # (H, knots) linear interpolation weights from knots to control steps.
        self._interp = np.stack([np.interp(t, kt, np.eye(s.knots)[j]) for j in range(s.knots)], 1)
        self._plan = np.zeros((s.horizon, len(env.index.actuators)))  # offsets from the targets
        self._k = 0
        self._full_ctrl = np.zeros((s.samples, s.horizon * env.n_substeps, m.nu))
        nstate = mujoco.mj_stateSize(m, _STATE)
        self._states = np.zeros((s.samples, s.horizon * env.n_substeps, nstate))
        self._state0 = np.zeros(nstate)
        self._qpos = slice(1, 1 + m.nq)
        self._qvel = slice(1 + m.nq, 1 + m.nq + m.nv)
        self._gravity = m.opt.gravity.copy()
        self.last_cost = math.nan

    def _choose_terms(self, env: Any) -> None:
        """The cost weights and the planning mode. A physical reference replays exactly only from
        its nominal start: once the start is perturbed the hand must be kept on the (moved)
        reference by the joint and grasp terms."""
        s = self.settings
        draw = env.start_draw
        perturbed = bool(draw.get("object_yaw") or draw.get("task_yaw") is not None)
        physical = (bool(env.reference.meta.get("physical", False)) and s.trust_physical
                    and not perturbed)
        self._w_joint = 0.0 if physical else s.w_joint
        self._w_tip = 0.0 if physical else s.w_tip
        self._w_grasp = 0.0 if physical else s.w_grasp
        self._mode = s.mode if s.mode != "auto" else "best" if physical else "mppi"
        if self._mode not in ("best", "mppi"):
            raise ValueError(f"oracle mode={s.mode!r}: use 'auto', 'mppi' or 'best'")

    # ------------------------------------------------------------------ planning
    def _targets(self, k: int) -> np.ndarray:
        """(H, nu) reference targets for the steps k .. k+H−1 (frames k+1 ..)."""
        n = len(self._ref_u)
        frames = np.minimum(np.arange(k + 1, k + 1 + self.settings.horizon), n - 1)
        return self._ref_u[frames]

    def _costs(self, k: int, plans: np.ndarray) -> np.ndarray:
        """(N,) cost of each rollout in ``self._states`` (``plans``: their (N, H, nu) offsets)."""
        env, s, ref, lay = self.env, self.settings, self._ref, self._layout
        ns, H = env.n_substeps, s.horizon
        states = self._states
        last = states[:, ns - 1 :: ns]  # (N, H, nstate): the state after each control step
        qpos = last[..., self._qpos]
        frames = np.minimum(np.arange(k + 1, k + 1 + H), env.horizon)
        opos = qpos[..., lay.object_pos_qpos[0]]
        oquat = qpos[..., lay.object_quat_qpos[0]]
        ref_pos = ref.object_pos[frames, 0]
        ref_quat = ref.object_quat[frames, 0]
        cost = s.w_pos * np.linalg.norm(opos - ref_pos, axis=-1)
        cost += s.w_rot * _quat_angle(oquat, ref_quat) / math.pi
        q = qpos[..., env.index.robot_qpos]
        qref = ref.qpos[frames]  # this episode's joints (moved with a "task" start)
        if self._w_joint:
            cost += self._w_joint * np.mean((q - qref) ** 2, axis=-1)
        if self._w_tip or self._w_grasp:
            tips, grasp = self._hand_terms(qpos, opos, oquat, frames)
            cost += self._w_tip * tips
            cost += self._w_grasp * np.where(self._pregrasp[frames], 0.0, 1.0 - grasp)
        cost += s.w_reg * np.mean((plans / self._half) ** 2, axis=-1)
        # Free flight: object acceleration ≈ gravity while it is off the table.
        vel = states[..., self._qvel][..., lay.object_vel_qvel[:3]]  # (N, H·ns, 3)
        prev = np.concatenate((np.broadcast_to(self._v0, (len(vel), 1, 3)), vel[:, :-1]), axis=1)
        acc = (vel - prev) / env.model.opt.timestep
        z = states[..., self._qpos][..., lay.object_pos_qpos[0][2]]
        off_table = z > self._start_opos[0, 2] + 0.005
        flight = (np.linalg.norm(acc - self._gravity, axis=-1) < FLIGHT_TOLERANCE) & off_table
        cost += s.w_flight * flight.reshape(len(vel), H, ns).mean(axis=-1)
        cost[:, -1] *= s.terminal_weight
        return cost.sum(axis=1)

    def _hand_terms(self, qpos: np.ndarray, opos: np.ndarray, oquat: np.ndarray,
                    frames: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(N, H) keypoint error and grasp score of every planned state.

        Keypoint error: mean distance (m) of the keypoints from the reference's, both expressed
        in their object's frame (the grasp shape, whatever the object has done). Grasp score:
        0.5 · thumb on the object + 0.25 per other link group on it (at most two), from
        `mujoco.mj_collision` at that state (1 = a thumb-opposed grasp)."""
        env, m, d = self.env, self.env.model, self._kin
        sites = env.index.keypoint_site
        on_obj, code = self._layout.geom_on_object0, self._layout.geom_contact_code
        N, H = qpos.shape[:2]
        kp = np.empty((N, H, len(sites), 3))
        grasp = np.zeros((N, H))
        for n in range(N):
            for h in range(H):
                d.qpos[:] = qpos[n, h]
                mujoco.mj_kinematics(m, d)
                kp[n, h] = d.site_xpos[sites]
                if self._w_grasp:
                    mujoco.mj_collision(m, d)
                    if d.ncon:
                        g = d.contact.geom[: d.ncon]
                        other = np.where(on_obj[g[:, 0]], code[g[:, 1]],
                                         np.where(on_obj[g[:, 1]], code[g[:, 0]], -1))
                        links = set(other[(other >= 0) & (other < _N_LINKS)].tolist())
                        thumb = 1 in links
                        grasp[n, h] = 0.5 * thumb + 0.25 * min(len(links) - thumb, 2)
        rel = _to_frame(kp - opos[:, :, None], oquat)
        ref = self._ref
        ref_rel = _to_frame(ref.keypoints[frames] - ref.object_pos[frames, 0][:, None],
                            ref.object_quat[frames, 0])
        return np.linalg.norm(rel - ref_rel, axis=-1).mean(axis=-1), grasp

    def act(self, obs: np.ndarray) -> np.ndarray:
        """The next action (float32, absolute mode) after ``iterations`` MPPI updates."""
        if self.env is None:
            raise RuntimeError("OraclePolicy.act before reset(task_info)")
        env, s = self.env, self.settings
        m, d = env.model, env.data
        k = env.step_count
        mujoco.mj_getState(m, d, self._state0, _STATE)
        self._v0 = d.qvel[self._layout.object_vel_qvel[:3]].copy()
        base = self._targets(k)
        full = self._full_ctrl
        full[:] = d.ctrl
        act_idx = env.index.actuators
        for _ in range(s.iterations):
            eps = self._rng.standard_normal((s.samples, s.knots, len(self._basis)))
            eps[0] = 0.0
            noise = np.einsum("hk,nkd,du->nhu", self._interp, eps, self._basis)
            plans = self._plan[None] + noise
            ctrl = np.clip(base[None] + plans, self._lo, self._hi)
            full[:, :, act_idx] = np.repeat(ctrl, env.n_substeps, axis=1)
            self._pool.rollout(self._models, self._datas, self._state0, full,
                               initial_warmstart=d.qacc_warmstart, state=self._states)
            costs = self._costs(k, ctrl - base[None])
            if self._mode == "best":
                self._plan = ctrl[int(np.argmin(costs))] - base
            else:
                lam = max(s.temperature * float(costs.max() - costs.min()), s.min_temperature)
                w = np.exp(-(costs - costs.min()) / lam)
                self._plan = np.einsum("n,nhu->hu", w / w.sum(), ctrl) - base
            self.last_cost = float(costs[0])
        u = np.clip(base[0] + self._plan[0], self._lo, self._hi)
        action = np.clip((u - self._mid) / self._half, -1.0, 1.0).astype(np.float32)
        # Receding horizon: shift the plan by one step, repeating its last offset.
        self._plan = np.concatenate((self._plan[1:], self._plan[-1:]), axis=0)
        return action
