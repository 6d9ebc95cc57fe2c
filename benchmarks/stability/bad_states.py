"""Count MuJoCo's bad-state warnings (BADQACC/BADQPOS/BADQVEL) under uniformly random actions.

    python benchmarks/stability/bad_states.py --tasks DexBench/Relocate-mustard-v2 \
        --scale 0.3 --episodes 20 [--dump DIR] [--set noslip_iterations=0 ...]

Each episode: reset(seed=i), then actions rng.uniform(-scale, scale) in absolute mode until the
episode ends (or --max-steps). An episode that ends with ``info["physics_error"]`` counts one
event; the warning counters tell which kind. ``--set`` changes `model.opt` fields (or the
whole-model helpers in `tweaks`) after the env is built, for one-factor-at-a-time experiments.
``--dump DIR``: per event, the state of the control step *before* it is saved, the event replayed
substep by substep and a JSON summary (contacts, penetration, object velocity, qacc, efc) written.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import gymnasium as gym
import mujoco
import numpy as np

import dexbench  # noqa: F401 (registers the ids)

BAD = (mujoco.mjtWarning.mjWARN_BADQACC, mujoco.mjtWarning.mjWARN_BADQPOS, mujoco.mjtWarning.mjWARN_BADQVEL)
FULL = mujoco.mjtState.mjSTATE_INTEGRATION


def apply_settings(env, settings: list[str]) -> None:
    """``name=value`` pairs: a `model.opt` field, or one of the tweaks below."""
    m = env.unwrapped.model
    for item in settings:
        name, value = item.split("=", 1)
        if name.startswith("tweak."):
            TWEAKS[name[6:]](env, float(value))
        elif name == "cone":
            m.opt.cone = {"elliptic": mujoco.mjtCone.mjCONE_ELLIPTIC,
                          "pyramidal": mujoco.mjtCone.mjCONE_PYRAMIDAL}[value]
        else:
            old = getattr(m.opt, name)
            setattr(m.opt, name, type(old)(float(value)) if not isinstance(old, int) else int(value))


def _object_dofs(env) -> np.ndarray:
    idx = env.unwrapped.index
    return np.array([a + i for a in idx.object_dof for i in range(6)])


def _tweak_object_inertia_floor(env, floor: float) -> None:
    """Principal inertia of each object ≥ floor · (largest principal inertia)."""
    m = env.unwrapped.model
    for b in env.unwrapped.index.object_body:
        inertia = m.body_inertia[b]
        m.body_inertia[b] = np.maximum(inertia, floor * inertia.max())


def _tweak_object_damping(env, value: float) -> None:
    m = env.unwrapped.model
    m.dof_damping[_object_dofs(env)] = value


def _tweak_hand_armature(env, factor: float) -> None:
    m, idx = env.unwrapped.model, env.unwrapped.index
    m.dof_armature[idx.robot_dof] *= factor


def _tweak_hand_armature_add(env, value: float) -> None:
    m, idx = env.unwrapped.model, env.unwrapped.index
    m.dof_armature[idx.robot_dof[6:]] += value


def _tweak_hand_damping(env, factor: float) -> None:
    m, idx = env.unwrapped.model, env.unwrapped.index
    m.dof_damping[idx.robot_dof] *= factor


def _tweak_gain(env, factor: float) -> None:
    """Scale the servo stiffness (gain and position bias) of every DexBench servo."""
    m, idx = env.unwrapped.model, env.unwrapped.index
    a = idx.actuators
    m.actuator_gainprm[a, 0] *= factor
    m.actuator_biasprm[a, 1] *= factor


def _tweak_object_margin(env, value: float) -> None:
    m, idx = env.unwrapped.model, env.unwrapped.index
    m.geom_margin[idx.geom_object >= 0] = value


def _tweak_object_solref(env, timeconst: float) -> None:
    m, idx = env.unwrapped.model, env.unwrapped.index
    m.geom_solref[idx.geom_object >= 0, 0] = timeconst


def _tweak_object_condim(env, value: float) -> None:
    m, idx = env.unwrapped.model, env.unwrapped.index
    m.geom_condim[idx.geom_object >= 0] = int(value)


def _tweak_object_mass(env, factor: float) -> None:
    m = env.unwrapped.model
    for b in env.unwrapped.index.object_body:
        m.body_mass[b] *= factor
        m.body_inertia[b] *= factor


def _arm_actuators(env) -> tuple[np.ndarray, np.ndarray]:
    """The arm / virtual-mount servos (slides, hinges): DexBench's stiff ones (kp ≥ 1000)."""
    m, idx = env.unwrapped.model, env.unwrapped.index
    a = idx.actuators[m.actuator_gainprm[idx.actuators, 0] >= 1000]
    jtype = m.jnt_type[m.actuator_trnid[a, 0]]
    return a[jtype == mujoco.mjtJoint.mjJNT_SLIDE], a[jtype == mujoco.mjtJoint.mjJNT_HINGE]


def _tweak_arm_force(env, slide: float) -> None:
    """Force limit ±slide N on the arm slides and ±slide·40/300 N·m on its hinges (the mount's ratio)."""
    m = env.unwrapped.model
    for acts, f in zip(_arm_actuators(env), (slide, slide * 40.0 / 300.0), strict=True):
        m.actuator_forcelimited[acts] = 1
        m.actuator_forcerange[acts] = (-f, f)


def _tweak_arm_hinge_force(env, value: float) -> None:
    """Force limit ±value N·m on the arm hinges only (after arm_force)."""
    m = env.unwrapped.model
    acts = _arm_actuators(env)[1]
    m.actuator_forcelimited[acts] = 1
    m.actuator_forcerange[acts] = (-value, value)


def _tweak_arm_gain(env, factor: float) -> None:
    m = env.unwrapped.model
    for acts in _arm_actuators(env):
        m.actuator_gainprm[acts, 0] *= factor
        m.actuator_biasprm[acts, 1] *= factor


def _tweak_arm_damping(env, factor: float) -> None:
    m = env.unwrapped.model
    for acts in _arm_actuators(env):
        m.dof_damping[m.jnt_dofadr[m.actuator_trnid[acts, 0]]] *= factor


def _tweak_arm_armature(env, value: float) -> None:
    m = env.unwrapped.model
    for acts in _arm_actuators(env):
        m.dof_armature[m.jnt_dofadr[m.actuator_trnid[acts, 0]]] = value


def _tweak_substeps(env, factor: float) -> None:
    """timestep / factor, factor × the substeps: the same control rate."""
    u = env.unwrapped
    u.model.opt.timestep /= factor
    u.n_substeps = int(round(u.n_substeps * factor))


def _tweak_object_angular_damping(env, value: float) -> None:
    m = env.unwrapped.model
    for a in env.unwrapped.index.object_dof:
        m.dof_damping[a + 3 : a + 6] = value


TWEAKS = {name[len("_tweak_"):]: fn for name, fn in list(globals().items()) if name.startswith("_tweak_")}


def describe(m: mujoco.MjModel, d: mujoco.MjData, env) -> dict:
    """Contacts (geoms, distance), object velocity and qacc, the efc sizes and forces."""
    dofs = _object_dofs(env)
    con = []
    for i in range(d.ncon):
        c = d.contact[i]
        force = np.zeros(6)
        if c.efc_address >= 0:
            mujoco.mj_contactForce(m, d, i, force)
        con.append({"g1": m.geom(c.geom[0]).name, "g2": m.geom(c.geom[1]).name,
                    "b1": m.body(m.geom_bodyid[c.geom[0]]).name, "b2": m.body(m.geom_bodyid[c.geom[1]]).name,
                    "dist": float(c.dist), "dim": int(c.dim), "fn": float(force[0]),
                    "ft": float(np.linalg.norm(force[1:3]))})
    return {
        "time": float(d.time), "ncon": int(d.ncon), "nefc": int(d.nefc),
        "solver_niter": int(d.solver_niter[0]),
        "object_qvel": d.qvel[dofs].tolist(), "object_qacc": d.qacc[dofs].tolist(),
        "max_abs_qacc": float(np.abs(d.qacc).max()), "argmax_qacc": int(np.abs(d.qacc).argmax()),
        "max_abs_qvel": float(np.abs(d.qvel).max()), "argmax_qvel": int(np.abs(d.qvel).argmax()),
        "min_dist": float(min((c["dist"] for c in con), default=0.0)),
        "max_efc_force": float(np.abs(d.efc_force).max()) if d.nefc else 0.0,
        "contacts": con,
    }


def dump_event(env, state_before: np.ndarray, ctrl: np.ndarray, path: Path) -> dict:
    """Replay the control step from ``state_before`` substep by substep, recording each substep."""
    u = env.unwrapped
    m = u.model
    d = mujoco.MjData(m)
    mujoco.mj_setState(m, d, state_before, FULL)
    d.ctrl[u.index.actuators] = ctrl
    mujoco.mj_forward(m, d)
    subs = [describe(m, d, u)]
    for _ in range(u.n_substeps):
        before = [d.warning[w].number for w in BAD]
        mujoco.mj_step(m, d)
        mujoco.mj_forward(m, d) if [d.warning[w].number for w in BAD] == before else None
        subs.append(describe(m, d, u) | {"bad": [d.warning[w].number for w in BAD] != before})
        if subs[-1]["bad"]:
            break
    out = {"substeps": subs}
    path.write_text(json.dumps(out, indent=1))
    return out


def run(task: str, scale: float, episodes: int, seed0: int, settings: list[str], max_steps: int,
        dump: Path | None, start: str | None, no_fail: bool = False) -> dict:
    env = gym.make(task, **({"start": start} if start else {}))
    apply_settings(env, settings)
    u = env.unwrapped
    if no_fail:  # run to the horizon: more steps per episode with the hand near the object
        u.failure_distance = float("inf")
    shape = env.action_space.shape
    steps = events = 0
    kinds = {w.name: 0 for w in BAD}
    where = []
    spins, speeds = [], []  # per episode: the object's peak |ω| (rad/s), the wrist's peak speed (m/s)
    odof = _object_dofs(env)[3:6]
    wrist = u.keypoint_layout.wrists[0]
    t0 = time.perf_counter()
    for ep in range(episodes):
        env.reset(seed=seed0 + ep)
        rng = np.random.default_rng(10_000 + seed0 + ep)
        state = np.empty(mujoco.mj_stateSize(u.model, FULL))
        spin = speed = 0.0
        last = u.data.site_xpos[u.index.keypoint_site[wrist]].copy()
        for k in range(max_steps):
            a = rng.uniform(-scale, scale, shape)
            if dump is not None:
                mujoco.mj_getState(u.model, u.data, state, FULL)
            before = [u.data.warning[w].number for w in BAD]
            _, _, term, trunc, info = env.step(a)
            steps += 1
            now = u.data.site_xpos[u.index.keypoint_site[wrist]]
            if "physics_error" not in info:
                spin = max(spin, float(np.linalg.norm(u.data.qvel[odof])))
                speed = max(speed, float(np.linalg.norm(now - last)) / u.control_dt)
            last = now.copy()
            if "physics_error" in info:
                events += 1
                after = [u.data.warning[w].number for w in BAD]
                for w, b0, b1 in zip(BAD, before, after, strict=True):
                    kinds[w.name] += int(b1 > b0)
                adr = int(u.data.warning[BAD[0]].lastinfo)
                where.append({"episode": ep, "step": k + 1, "qacc_dof": adr})
                if dump is not None:
                    dump.mkdir(parents=True, exist_ok=True)
                    name = f"{task.split('/')[-1]}_s{scale}_ep{ep}_k{k + 1}.json"
                    ctrl = u._control(np.clip(a, -1, 1), k)
                    dump_event(env, state.copy(), ctrl, dump / name)
            if term or trunc:
                break
        spins.append(spin)
        speeds.append(speed)
    env.close()
    return {"task": task, "scale": scale, "settings": settings, "no_fail": no_fail, "episodes": episodes,
            "steps": steps, "events": events, "per_10k": 1e4 * events / max(steps, 1), "kinds": kinds,
            "where": where, "spin_p50_p99_max": np.percentile(spins, [50, 99, 100]).round(1).tolist(),
            "wrist_speed_p50_p99_max": np.percentile(speeds, [50, 99, 100]).round(2).tolist(),
            "seconds": round(time.perf_counter() - t0, 1)}


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--tasks", nargs="+", required=True)
    p.add_argument("--scale", type=float, nargs="+", default=[0.3, 1.0])
    p.add_argument("--episodes", type=int, default=10)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--max-steps", type=int, default=10_000)
    p.add_argument("--set", nargs="*", default=[], dest="settings")
    p.add_argument("--dump", type=Path)
    p.add_argument("--start")
    p.add_argument("--no-fail", action="store_true", help="no off-track failure: run to the horizon")
    p.add_argument("--out", type=Path, help="append one JSON line per (task, scale)")
    args = p.parse_args(argv)
    for task in args.tasks:
        for scale in args.scale:
            r = run(task, scale, args.episodes, args.seed, args.settings, args.max_steps, args.dump,
                    args.start, args.no_fail)
            line = json.dumps(r)
            print(f"{task} ±{scale} {' '.join(args.settings)}: {r['events']} events / {r['steps']} steps "
                  f"= {r['per_10k']:.1f} per 10k {r['kinds']} |ω| p50/p99/max {r['spin_p50_p99_max']}, "
                  f"wrist speed {r['wrist_speed_p50_p99_max']} ({r['seconds']} s)", flush=True)
            if args.out:
                with args.out.open("a") as f:
                    f.write(line + "\n")


if __name__ == "__main__":
    sys.exit(main())
