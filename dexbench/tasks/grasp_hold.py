"""Grasp (GenHand protocol): grasp, lift at least 5 cm and hold for 2 s under gravity.

The reference keeps the demonstration up to its lift, then lifts the object to ``LIFT_TO`` above
its start and holds it there for ``HOLD_FRAMES`` (2 s). Success: the object ends ≥ 5 cm above its
start, held for the last 2 s without drifting more than 2 cm; ``info["is_success"]`` every step:
the same test on the last 2 s so far (`dexbench.metrics.grasp_hold.hold_success`).

Grasp quality at the last frame, from the hand–object contacts only (the table's support does not
count): ``wrench_residual`` — the net wrench of the hand's contacts plus gravity, normalised by m·g
and the bounding radius, capped at 1.0 = no support (an untouched object scores 1.0, the worst;
``wrench_residual_raw`` uncapped; contact torques include torsional friction); ``Q1`` — the
Ferrari–Canny ε of the hand's contact points and normals (`dexbench.wrench.ferrari_canny`: hard
fingers, the contacts' own sliding μ, 8 cone edges, torques over the bounding radius; 0 without
force closure or contact); ``penetration_final_mm`` / ``penetration_max_mm`` — the deepest
hand–object penetration (from MuJoCo contact ``dist`` < 0, in mm) at the last valid frame and over
the episode. After a physics error the live state is the restored start, not the episode's:
the residual is 1.0 and Q1 0 (the worst values). Default reward: ``position``.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from dexbench.contacts import hand_object_contacts
from dexbench.metrics.grasp_hold import (
    HOLD_DRIFT,
    HOLD_SECONDS,
    LIFT_THRESHOLD,
    NO_SUPPORT,
    grasp_hold_metrics,
    hold_success,
    penetration_metrics,
    support_residual,
    wrench_residual,
)
from dexbench.references.segments import append_object_motion, lift_frame, moves
from dexbench.tasks.family import EpisodeRecord, Family, FamilyHooks
from dexbench.wrench import ferrari_canny

LIFT_TO = 0.10  # m above the start, *choice*
LIFT_FRAMES = 20
HOLD_FRAMES = 88  # 2.2 s at 40 Hz: the 2 s window plus a margin


@dataclass(frozen=True)
class GraspConfig:
    """The constants that define a Grasp task (hashed into its fingerprint)."""

    lift_to_m: float = LIFT_TO
    frames: tuple[int, int] = (LIFT_FRAMES, HOLD_FRAMES)
    lift_threshold_m: float = LIFT_THRESHOLD
    hold_s: float = HOLD_SECONDS
    hold_drift_m: float = HOLD_DRIFT
    wrench: str = "hand contacts only, capped at 1 (no support)"


def grasp_reference(base, objects, hand):
    """The demonstration up to its lift, then a vertical lift to LIFT_TO and a 2 s hold."""
    cut = lift_frame(base)
    start = base.object_pos[0, 0]
    top = np.array([*base.object_pos[cut, 0, :2], start[2] + LIFT_TO])
    q = base.object_quat[cut, 0]
    pos, quat = moves(base.object_pos[cut, 0], q, [(top, q, LIFT_FRAMES), (top, q, HOLD_FRAMES)])
    return append_object_motion(base, cut, pos, quat, "grasp: lift and hold 2 s")


def grasp_episode_metrics(rec: EpisodeRecord) -> dict[str, float]:
    out = grasp_hold_metrics(rec.object_pos[:, 0], rec.start_object_pos[0], rec.dt,
                             failed=rec.failed, n_frames=rec.horizon_frames)
    out.update(penetration_metrics(rec.hand_penetration))
    return out


def grasp_step_success(rec: EpisodeRecord) -> bool:
    """Held ≥ 5 cm up, drifting < 2 cm, for the last 2 s so far, no failure (`hold_success`)."""
    return hold_success(rec.object_pos[:, 0], rec.start_object_pos[0], rec.dt, failed=rec.failed)


def hand_contact_wrench(env, k: int = 0) -> np.ndarray:
    """Net wrench (6,) of the hand's contacts on object ``k`` now: force (N) and torque about its
    COM (N·m), world frame; contacts with the table or anything else are left out. The torque
    includes the contacts' torsional / rolling friction torques (condim 4/6: `mj_contactForce`'s
    last three components), which a soft-finger pinch relies on."""
    m, d, idx = env.model, env.data, env.index
    body = int(idx.object_body[k])
    com = d.xipos[body]
    total = np.zeros(6)
    f6 = np.zeros(6)
    for i in range(d.ncon):
        c = d.contact[i]
        g1, g2 = int(c.geom[0]), int(c.geom[1])
        if idx.geom_object[g2] == k and idx.geom_link[g1] >= 0:
            sign = 1.0  # MuJoCo's contact force acts on geom2's body
        elif idx.geom_object[g1] == k and idx.geom_link[g2] >= 0:
            sign = -1.0
        else:
            continue
        mujoco.mj_contactForce(m, d, i, f6)
        frame = c.frame.reshape(3, 3)
        force, torque = sign * (frame.T @ f6[:3]), sign * (frame.T @ f6[3:])
        total[:3] += force
        total[3:] += np.cross(c.pos - com, force) + torque
    return total


def hand_q1(env, k: int = 0) -> float:
    """Ferrari–Canny Q1 of the hand's contacts on object ``k`` now (0 without contact): hard-finger
    point contacts at MuJoCo's contact points and normals, with the smallest sliding friction
    coefficient MuJoCo uses for them (Adroit on the objects: 1.0), torques over the object's
    bounding radius (`dexbench.wrench.ferrari_canny`)."""
    m, d, idx = env.model, env.data, env.index
    c = hand_object_contacts(m, d, idx.geom_link, idx.geom_object).on(k)
    if len(c) == 0:
        return 0.0
    mu = min(float(d.contact[i].friction[0]) for i in range(d.ncon)
             if _hand_on(idx, d.contact[i].geom, k))
    return ferrari_canny(c.pos, c.normal, d.xipos[int(idx.object_body[k])], mu=mu,
                         torque_scale=float(env.task.objects[k].bounding_radius))


def _hand_on(idx, geom, k: int) -> bool:
    g1, g2 = int(geom[0]), int(geom[1])
    return bool((idx.geom_object[g2] == k and idx.geom_link[g1] >= 0)
                or (idx.geom_object[g1] == k and idx.geom_link[g2] >= 0))


def grasp_final_metrics(env) -> dict[str, float]:
    """``wrench_residual`` (capped), ``wrench_residual_raw`` and ``Q1`` at the last frame."""
    if env.episode_record().physics_error:  # the live state is the restored start state
        return {"wrench_residual": NO_SUPPORT, "wrench_residual_raw": float("nan"), "Q1": 0.0}
    asset = env.task.objects[0]
    w = hand_contact_wrench(env)
    return {
        "wrench_residual": support_residual(w, asset.mass, torque_scale=asset.bounding_radius),
        "wrench_residual_raw": wrench_residual(w, asset.mass, torque_scale=asset.bounding_radius),
        "Q1": hand_q1(env),
    }


class GraspHooks(FamilyHooks):
    """Grasp quality from the live simulation at the episode's end (`grasp_final_metrics`)."""

    def final_metrics(self) -> dict[str, float]:
        return grasp_final_metrics(self.env)


GRASP = Family(
    name="Grasp",
    goal_text="grasp the object, lift it at least 5 cm and hold it for 2 s under gravity",
    success_text="object >= 5 cm above its start for the last 2 s, drifting < 2 cm; "
    "hand-only wrench_residual (1 = no support), Q1 and penetration reported at the end",
    default_reward="position",
    metrics=grasp_episode_metrics,
    success_key="grasp_success",
    make_reference=grasp_reference,
    hooks=GraspHooks,
    config=GraspConfig(),
    step_success=grasp_step_success,
    records_penetration=True,
)
