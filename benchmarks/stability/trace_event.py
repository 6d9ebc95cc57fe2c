"""Trace one random-action episode substep by substep: the object's speed, spin, contacts with
the object (which geoms, penetration, normal force) and the largest qacc, to find where a
bad-state warning starts.

    python benchmarks/stability/trace_event.py DexBench/Relocate-mustard-v2 --scale 0.3 --episode 1
"""

from __future__ import annotations

import argparse

import gymnasium as gym
import mujoco
import numpy as np

import dexbench  # noqa: F401

BAD = (mujoco.mjtWarning.mjWARN_BADQACC, mujoco.mjtWarning.mjWARN_BADQPOS, mujoco.mjtWarning.mjWARN_BADQVEL)


def main(argv=None) -> None:
    p = argparse.ArgumentParser()
    p.add_argument("task")
    p.add_argument("--scale", type=float, default=0.3)
    p.add_argument("--episode", type=int, default=0)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--no-fail", action="store_true")
    p.add_argument("--min-spin", type=float, default=30.0, help="print substeps from this |ω| on (rad/s)")
    args = p.parse_args(argv)
    env = gym.make(args.task)
    u = env.unwrapped
    if args.no_fail:
        u.failure_distance = float("inf")
    m, d = u.model, u.data
    ep = args.episode
    env.reset(seed=args.seed + ep)
    rng = np.random.default_rng(10_000 + args.seed + ep)
    dofs = np.array([a + i for a in u.index.object_dof for i in range(6)])
    obj_geom = u.index.geom_object >= 0
    b = u.index.object_body[0]
    print("object mass", m.body_mass[b], "inertia", m.body_inertia[b], "pieces",
          int(obj_geom.sum()), "margin", m.geom_margin[obj_geom][:1])
    for k in range(10_000):
        a = rng.uniform(-args.scale, args.scale, env.action_space.shape)
        d.ctrl[u.index.actuators] = u._control(np.clip(a, -1, 1), k)
        for s in range(u.n_substeps):
            n0 = [d.warning[w].number for w in BAD]
            mujoco.mj_step(m, d)
            bad = [d.warning[w].number for w in BAD] != n0
            mujoco.mj_forward(m, d) if not bad else None
            v = d.qvel[dofs]
            w = float(np.linalg.norm(v[3:]))
            if w > args.min_spin or bad:
                con = []
                for i in range(d.ncon):
                    c = d.contact[i]
                    if obj_geom[c.geom[0]] or obj_geom[c.geom[1]]:
                        f = np.zeros(6)
                        mujoco.mj_contactForce(m, d, i, f)
                        con.append(f"{m.geom(c.geom[0]).name}/{m.geom(c.geom[1]).name}"
                                   f" d={c.dist * 1e3:.1f}mm fn={f[0]:.3g}")
                print(f"k={k} s={s} t={d.time:.4f} |v|={np.linalg.norm(v[:3]):.3g} |w|={w:.3g} "
                      f"qacc_max={np.abs(d.qacc).max():.3g}@{np.abs(d.qacc).argmax()} ncon={d.ncon} "
                      f"obj: {'; '.join(con)}{' BAD' if bad else ''}")
            if bad:
                return
        u._k = k + 1
    print("no event")


if __name__ == "__main__":
    main()
