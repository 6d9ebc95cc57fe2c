"""Replay a task's reference actions (absolute mode, nominal start and seeded starts) and report
the headline success plus the peak servo forces of the arm / mount joints, to see whether a
force limit binds on a reference and whether a physics change alters replay.

    python benchmarks/stability/replay_forces.py DexBench/Relocate-mustard-v2 ... \
        [--seeds 0 1 2] [--set tweak.arm_force=300 ...]
"""

from __future__ import annotations

import argparse
import json

import gymnasium as gym
import mujoco
import numpy as np

import dexbench  # noqa: F401

try:
    from bad_states import apply_settings
except ImportError:  # run as a module from the repository root
    from benchmarks.stability.bad_states import apply_settings


def replay(env, seed: int | None) -> tuple[dict, np.ndarray]:
    """One replay episode; its final info and the per-arm-servo peak |force| over every substep."""
    u = env.unwrapped
    m, d = u.model, u.data
    arm = u.index.actuators[m.actuator_gainprm[u.index.actuators, 0] >= 1000]
    env.reset(seed=seed)
    actions = u.reference_actions  # this episode's (moved with a seeded start)
    peak = np.zeros(len(arm))
    info: dict = {}
    substeps = u.n_substeps
    u.n_substeps = 1  # step the physics one substep at a time through the env's own _advance
    try:
        for k in range(u.horizon):
            ctrl = u._control(u._checked_action(actions[min(k + 1, len(actions) - 1)]), k)
            for _ in range(substeps):
                if u._advance(ctrl) is not None:
                    return {"terminated_reason": "physics_error", "is_success": False}, peak
                peak = np.maximum(peak, np.abs(d.actuator_force[arm]))
                u._k -= 1
            u._k += 1
            u._read()
            ctx = u._step_state(u._k)
            u._record(u._k)
            reason = u.hooks.failure(ctx)
            if reason is not None:
                info = {"terminated_reason": reason}
                break
        metrics = u.episode_metrics()
        info.update({"is_success": bool(metrics.get(u.family.success_key) == 1.0),
                     "metrics": {k: round(float(v), 4) for k, v in metrics.items()
                                 if isinstance(v, (int, float))}})
        info.setdefault("terminated_reason", "horizon")
    finally:
        u.n_substeps = substeps
    return info, peak


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("tasks", nargs="+")
    p.add_argument("--seeds", type=int, nargs="*", default=[], help="seeded starts besides the nominal one")
    p.add_argument("--set", nargs="*", default=[], dest="settings")
    p.add_argument("--out")
    args = p.parse_args(argv)
    for task in args.tasks:
        env = gym.make(task)
        apply_settings(env, args.settings)
        m, u = env.unwrapped.model, env.unwrapped
        arm = u.index.actuators[m.actuator_gainprm[u.index.actuators, 0] >= 1000]
        slide = m.jnt_type[m.actuator_trnid[arm, 0]] == mujoco.mjtJoint.mjJNT_SLIDE
        for seed in [None, *args.seeds]:
            info, peak = replay(env, seed)
            row = {"task": task, "settings": args.settings, "seed": seed,
                   "success": info.get("is_success"), "reason": info.get("terminated_reason"),
                   "slide_peak_N": round(float(peak[slide].max()), 1),
                   "hinge_peak_Nm": round(float(peak[~slide].max()), 1), "metrics": info.get("metrics")}
            print(json.dumps(row), flush=True)
            if args.out:
                with open(args.out, "a") as f:
                    f.write(json.dumps(row) + "\n")


if __name__ == "__main__":
    main()
