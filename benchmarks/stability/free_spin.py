"""A free body with a task object's mass and inertia, spinning in empty space (no gravity, no
contacts): how many 0.0025 s steps until MuJoCo reports a bad QACC, per integrator and initial
spin. Shows the numerical mechanism of DexBench's bad-state warnings: explicit Euler integrates
the gyroscopic term ω × Iω explicitly, which adds energy each step (about (ω·dt)² relative), so an
anisotropic body spinning at ≳ 100 rad/s diverges within a fraction of a second.

    python benchmarks/stability/free_spin.py DexBench/Relocate-mustard-v2 DexBench/Relocate-large_marker-v2
"""

from __future__ import annotations

import sys

import gymnasium as gym
import mujoco
import numpy as np

import dexbench  # noqa: F401
from dexbench.timing import TIMESTEP

XML = """<mujoco><option timestep="{dt}" gravity="0 0 0" integrator="{integrator}"/><worldbody>
<body><freejoint/><inertial pos="0 0 0" mass="{mass}" diaginertia="{i0} {i1} {i2}"/></body>
</worldbody></mujoco>"""
SPINS = (25, 50, 100, 200)
STEPS = 400  # 1 s


def steps_to_blowup(mass: float, inertia: np.ndarray, integrator: str, spin: float,
                    seed: int = 0) -> int | None:
    m = mujoco.MjModel.from_xml_string(XML.format(dt=TIMESTEP, integrator=integrator, mass=mass,
                                                  i0=inertia[0], i1=inertia[1], i2=inertia[2]))
    d = mujoco.MjData(m)
    w = np.random.default_rng(seed).normal(size=3)
    d.qvel[3:] = spin * w / np.linalg.norm(w)
    for k in range(STEPS):
        mujoco.mj_step(m, d)
        if d.warning[mujoco.mjtWarning.mjWARN_BADQACC].number:
            return k + 1
    return None


def main(tasks: list[str]) -> None:
    mujoco.set_mju_user_warning(lambda msg: None)
    for task in tasks:
        u = gym.make(task).unwrapped
        b = u.index.object_body[0]
        mass, inertia = float(u.model.body_mass[b]), u.model.body_inertia[b].copy()
        print(f"{task}: mass {mass:.3f} kg, principal inertia {np.round(inertia * 1e4, 3)} ×1e-4 kg·m²")
        for integrator in ("Euler", "implicitfast"):
            cells = []
            for spin in SPINS:
                n = [steps_to_blowup(mass, inertia, integrator, spin, s) for s in range(5)]
                bad = [x for x in n if x is not None]
                cells.append(f"{spin} rad/s: {len(bad)}/5 diverge" + (f" (median step {int(np.median(bad))})"
                                                                     if bad else ""))
            print(f"  {integrator:12s} " + "; ".join(cells))


if __name__ == "__main__":
    main(sys.argv[1:] or ["DexBench/Relocate-mustard-v2"])
