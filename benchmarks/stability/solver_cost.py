"""What drives the constraint-solver cost of one `mj_step` on a DexBench task: impratio, the
number of contacts (object margin, condim), islands, noslip, the cone, the integrator.

    python benchmarks/stability/solver_cost.py DexBench/Relocate-mustard-v2 --rounds 7

States: every control step of a replay of the task's reference (nominal start), so the contact
load is that of manipulation; each configuration replays the reference itself (a contact margin
changes where objects rest, so states from another configuration would be wrong). Each
configuration steps ``--reps`` times from every state; configurations are interleaved in a
shuffled order every round and the medians over rounds are reported. The machine these numbers
come from is shared and loaded: treat them as relative. The per-stage times use MuJoCo's
``data.timer`` (with a Python time callback, which adds a little to each stage); ``wall`` is
perf_counter around ``mj_step`` with no callback.
"""

from __future__ import annotations

import argparse
import json
import random
import time

import gymnasium as gym
import mujoco
import numpy as np

import dexbench  # noqa: F401

FULL = mujoco.mjtState.mjSTATE_INTEGRATION
STAGES = {"constraint": mujoco.mjtTimer.mjTIMER_CONSTRAINT,
          "collision": mujoco.mjtTimer.mjTIMER_POS_COLLISION, "noslip": mujoco.mjtTimer.mjTIMER_POS_PROJECT}


def configs(env) -> dict:
    """name → function(model) changing one factor."""
    obj = env.unwrapped.index.geom_object >= 0

    def opt(**kw):
        def f(m):
            for k, v in kw.items():
                setattr(m.opt, k, v)
        return f

    def margin0(m):
        m.geom_margin[obj] = 0.0

    def condim3(m):
        m.geom_condim[obj] = 3

    def no_island(m):
        m.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_ISLAND

    def no_warmstart(m):
        m.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_WARMSTART

    def no_frictionloss(m):  # the stock Adroit joints' frictionloss 0.001: one solver row per dof
        m.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_FRICTIONLOSS

    return {"base": lambda m: None, "impratio=1": opt(impratio=1.0), "impratio=300": opt(impratio=300.0),
            "noslip=0": opt(noslip_iterations=0), "pyramidal": opt(cone=mujoco.mjtCone.mjCONE_PYRAMIDAL),
            "no_island": no_island, "object_margin=0": margin0, "object_condim=3": condim3,
            "no_warmstart": no_warmstart, "no_frictionloss": no_frictionloss,
            "implicitfast": opt(integrator=mujoco.mjtIntegrator.mjINT_IMPLICITFAST)}


def replay_states(env) -> list[tuple[np.ndarray, np.ndarray]]:
    """(state, ctrl) at every control step of the nominal replay."""
    u = env.unwrapped
    env.reset()
    out = []
    for k in range(u.horizon):
        a = u.reference_actions[min(k + 1, u.horizon)]
        state = np.empty(mujoco.mj_stateSize(u.model, FULL))
        mujoco.mj_getState(u.model, u.data, state, FULL)
        out.append((state, u._control(a.astype(np.float64), k)))
        _, _, term, trunc, _ = env.step(a)
        if term or trunc:
            break
    return out


def measure(m: mujoco.MjModel, d: mujoco.MjData, states, act: np.ndarray, timers: bool, reps: int) -> dict:
    """Mean per-step wall time (µs), stage times (µs, with ``timers``) and constraint counts."""
    wall = 0.0
    stage = dict.fromkeys(STAGES, 0.0)
    ncon = nefc = niter = nisland = 0
    for state, ctrl in states * reps:
        mujoco.mj_setState(m, d, state, FULL)
        d.ctrl[act] = ctrl
        if timers:
            for t in range(len(d.timer)):
                d.timer[t].duration = 0.0
        t0 = time.perf_counter()
        mujoco.mj_step(m, d)
        wall += time.perf_counter() - t0
        if timers:
            for k, t in STAGES.items():
                stage[k] += d.timer[t].duration
        ncon += d.ncon
        nefc += d.nefc
        niter += int(d.solver_niter[0])
        nisland += int(d.nisland)
    n = len(states) * reps
    return {"wall_us": 1e6 * wall / n, **{f"{k}_us": 1e6 * v / n for k, v in stage.items()},
            "ncon": ncon / n, "nefc": nefc / n, "solver_niter": niter / n, "nisland": nisland / n}


def run(task: str, rounds: int, reps: int) -> dict[str, dict]:
    names = list(configs(gym.make(task)))
    models, states = {}, {}
    for name in names:  # each configuration replays the reference itself: its own states
        env = gym.make(task)
        configs(env)[name](env.unwrapped.model)
        states[name] = replay_states(env)
        u = env.unwrapped
        models[name] = (u.model, mujoco.MjData(u.model), u.index.actuators)
    rows: dict[str, list[dict]] = {name: [] for name in names}
    order, rng = list(names), random.Random(0)
    for _ in range(rounds):
        rng.shuffle(order)
        for name in order:
            m, d, act = models[name]
            rows[name].append(measure(m, d, states[name], act, timers=False, reps=reps))
        mujoco.set_mjcb_time(time.perf_counter)  # seconds
        try:
            for name in order:
                m, d, act = models[name]
                timed = measure(m, d, states[name], act, timers=True, reps=reps)
                rows[name][-1].update({k: v for k, v in timed.items() if k != "wall_us"})
        finally:
            mujoco.set_mjcb_time(None)
    return {name: {k: float(np.median([x[k] for x in rows[name]])) for k in rows[name][0]} for name in names}


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("tasks", nargs="+")
    p.add_argument("--rounds", type=int, default=7)
    p.add_argument("--reps", type=int, default=5, help="steps from every state per round")
    p.add_argument("--out")
    args = p.parse_args(argv)
    for task in args.tasks:
        med = run(task, args.rounds, args.reps)
        base = med["base"]["wall_us"]
        print(f"{task}: medians of {args.rounds} interleaved rounds (loaded shared machine: relative only)")
        for name, r in med.items():
            print(f"  {name:16s} wall {r['wall_us']:6.1f} µs ({r['wall_us'] / base:4.2f}×)  constraint "
                  f"{r['constraint_us']:5.1f}  collision {r['collision_us']:5.1f}  "
                  f"noslip {r['noslip_us']:5.1f}  "
                  f"ncon {r['ncon']:5.1f}  nefc {r['nefc']:5.1f}  iters {r['solver_niter']:4.1f}  "
                  f"islands {r['nisland']:3.1f}", flush=True)
            if args.out:
                with open(args.out, "a") as f:
                    f.write(json.dumps({"task": task, "config": name, **r}) + "\n")


if __name__ == "__main__":
    main()
