"""Probe: can a scripted Adroit hand witness Conveyor? (issue "Every suite task provably solvable")

    python benchmarks/certification/conveyor_adroit_probe.py OBJECT [--lead 4] [--x-start -0.1]

The script replays the built-in Relocate reference's joint targets of the same object in the
moving object's frame: the Adroit arm slides are world-aligned (ARTx = −x, ARTy = +z, ARTz = +y,
measured), so the reference's arm targets are shifted by the object's offset from its Relocate
start (predicted ``lead`` control steps ahead at the drawn belt speed). The hand holds the
reference's first frame until the object reaches ``x_start``, then plays the reference up to 10
frames after its relocate cut and holds that; the shift stops following the object once it is
2 cm above the belt. Prints each seed's end and the conveyor metrics.

Measured (tasks v2, seeds 0–2): tomato_soup_can is grasped, lifted 13 cm and held to the end in
3 of 3 seeds, but its origin stays 4.2–4.4 cm from the thumb–fingers midpoint, outside the 2 cm
hold radius, so none succeeds; mustard, sugar_box, potted_meat_can and foam_brick are pushed off
or lost: the belt turns them (longer side along the belt) away from the reference's grasp yaw,
which this shift does not follow.
"""

from __future__ import annotations

import argparse

import gymnasium as gym
import numpy as np

import dexbench  # noqa: F401 (registers the ids)


def run(obj: str, lead: float, x_start: float, seeds: int) -> list[dict]:
    rel = gym.make(f"DexBench/Relocate-{obj}-v2").unwrapped
    rel.reset()
    ref_ctrl, ref_obj = rel.ref_targets.copy(), rel.state.object_pos.copy()
    cut = rel.reference.meta["relocate_cut"]["frame"]
    last = min((cut if cut is not None else len(ref_ctrl) - 1) + 10, len(ref_ctrl) - 1)
    conv = gym.make(f"DexBench/Conveyor-{obj}-v2").unwrapped
    out = []
    for seed in range(seeds):
        _, info = conv.reset(seed=seed)
        v, z0 = info["belt_speed"], info["object_pos"][2]
        t0, delta, lifted = None, np.zeros(3), False
        for k in range(conv.horizon):
            ahead = info["object_pos"] + np.array([v * lead * conv.control_dt, 0.0, 0.0])
            if t0 is None and ahead[0] >= x_start:
                t0 = k
            if not lifted:
                delta = ahead - ref_obj
                lifted = info["object_pos"][2] > z0 + 0.02
            c = ref_ctrl[0 if t0 is None else min(k - t0, last)].copy()
            c[:3] += np.array([-delta[0], delta[2], delta[1]])  # world x, y, z -> ARTx, ARTy, ARTz
            _, _, term, trunc, info = conv.step(conv.action_for_targets(c))
            if term or trunc:
                break
        m = info["episode_metrics"]
        out.append({"seed": seed, "belt_speed": round(v, 4), "end": info["terminated_reason"],
                    **{key: round(float(m[key]), 3) for key in ("conveyor_success", "held_final",
                       "final_gripper_distance_cm", "max_lift_cm")}})
        print(out[-1])
    return out


if __name__ == "__main__":
    ap = argparse.ArgumentParser()
    ap.add_argument("object")
    ap.add_argument("--lead", type=float, default=4.0)
    ap.add_argument("--x-start", type=float, default=-0.1)
    ap.add_argument("--seeds", type=int, default=3)
    a = ap.parse_args()
    run(a.object, a.lead, a.x_start, a.seeds)
