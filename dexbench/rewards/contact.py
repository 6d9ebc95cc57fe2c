"""Contact rewards (SPEC §5): ``contact_force`` (ManipTrans), ``wrench_support`` (CHORD) and
``force_closure`` (GenHand / CHORD's fallback). Pure functions over arrays plus thin modules.

Grasp geometry (`dexbench.wrench`): point contacts with Coulomb friction, μ = 0.5, cones linearised
with d = 8 edges of unit normal force, torques about the object's centre of mass divided by its
bounding radius, support taken over 64 fixed unit directions plus the 12 ±axes of wrench space.
Forces are in N, positions in m, world frame.
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np

from dexbench.rewards.base import RewardModule, StepState, register_reward
from dexbench.wrench import MU, N_EDGES, ferrari_canny, primitive_wrenches, support, support_directions

FORCE_RAMP = (0.03, 0.01)  # m: w_f = clip((0.03 − d_f) / 0.01, 0, 1) (ManipTrans code, §C2)
BETA, V = 0.2, 1.0  # CHORD band half-width and temperature (*choice*, SPEC §5)
UNINTENDED_PENALTY = 0.1  # per finger touching where the reference does not (*choice*)
MISSED_PENALTY = 0.1  # per finger not touching where the reference does (*choice*)
SUPPORT_EPS = 1e-3  # support counted as positive above this (force-closure fallback, *choice*)


@lru_cache(maxsize=1)
def _directions() -> np.ndarray:
    return support_directions()


def contact_force_reward(link_forces: np.ndarray, tip_links: np.ndarray,
                         ref_tip_distance: np.ndarray) -> float:
    """ManipTrans: exp(−1 / (Σ_f ‖F_f‖·w_f + 1e−5)), F_f the contact force on fingertip f's link
    (N), w_f = clip((0.03 − d_f)/0.01, 0, 1) from the reference fingertip–object distance d_f."""
    w = np.clip((FORCE_RAMP[0] - np.asarray(ref_tip_distance)) / FORCE_RAMP[1], 0.0, 1.0)
    total = float((link_forces[np.asarray(tip_links)] * w).sum())
    return math.exp(-1.0 / (total + 1e-5))


def wrench_support_terms(sim_wrenches: np.ndarray, ref_wrenches: np.ndarray, sim_links: set,
                         ref_links: set, directions: np.ndarray) -> dict[str, float]:
    """CHORD: the robot's wrench support σ_r should lie within ±β of the reference's σ_h along
    every direction: r = exp(−(‖((1−β)σ_h − σ_r)₊‖² + ‖(σ_r − (1+β)σ_h)₊‖²)/v); minus penalties
    for fingers in contact where the reference has none and for reference contacts missed."""
    s_r = support(sim_wrenches, directions)
    s_h = support(ref_wrenches, directions)
    low = np.maximum((1 - BETA) * s_h - s_r, 0.0)
    high = np.maximum(s_r - (1 + BETA) * s_h, 0.0)
    return {
        "support": math.exp(-(float(low @ low) + float(high @ high)) / V),
        "unintended": -UNINTENDED_PENALTY * len(sim_links - ref_links),
        "missed": -MISSED_PENALTY * len(ref_links - sim_links),
    }


def force_closure_reward(sim_wrenches: np.ndarray, directions: np.ndarray) -> float:
    """CHORD's fallback r_fc: the fraction of directions with positive robot wrench support."""
    return float((support(sim_wrenches, directions) > SUPPORT_EPS).mean())


def _wrenches(contacts, ctx: StepState) -> np.ndarray:
    if contacts is None or not len(contacts):
        return np.zeros((0, 6))
    return primitive_wrenches(contacts.pos, contacts.normal, ctx.object_com, mu=MU, d=N_EDGES,
                              torque_scale=ctx.object_scale)


def _finger_links(contacts) -> set:
    return {int(x) for x in contacts.link if x > 0} if contacts is not None else set()


@register_reward("contact_force")
class ContactForceReward(RewardModule):
    """`contact_force_reward` on the fingertips (needs contacts and the reference contacts)."""

    needs = frozenset({"contacts", "ref_contacts"})

    def __call__(self, ctx: StepState) -> tuple[float, dict[str, float]]:
        c = ctx.contacts.on(0)
        forces = np.zeros(6)
        if len(c):
            vec = np.zeros((6, 3))
            np.add.at(vec, c.link, c.normal_force[:, None] * c.normal + c.friction_force)
            forces = np.linalg.norm(vec, axis=1)
        r = contact_force_reward(forces, ctx.tip_links, ctx.ref_tip_distance)
        return r, {"force": r}


@register_reward("wrench_support")
class WrenchSupportReward(RewardModule):
    """`wrench_support_terms` against the reference contacts at this frame."""

    needs = frozenset({"contacts", "ref_contacts"})

    def __call__(self, ctx: StepState) -> tuple[float, dict[str, float]]:
        sim, ref = ctx.contacts.on(0), ctx.ref_contacts
        terms = wrench_support_terms(_wrenches(sim, ctx), _wrenches(ref, ctx), _finger_links(sim),
                                     _finger_links(ref), _directions())
        return sum(terms.values()), terms


@register_reward("force_closure")
class ForceClosureReward(RewardModule):
    """`force_closure_reward`; ``use_q1=True`` scores the Ferrari–Canny Q1 instead (slower)."""

    needs = frozenset({"contacts"})

    def __init__(self, use_q1: bool = False) -> None:
        self.use_q1 = use_q1

    def __call__(self, ctx: StepState) -> tuple[float, dict[str, float]]:
        sim = ctx.contacts.on(0)
        if self.use_q1:
            q1 = ferrari_canny(sim.pos, sim.normal, MU, ctx.object_com,
                               torque_scale=ctx.object_scale) if len(sim) else 0.0
            return q1, {"q1": q1}
        r = force_closure_reward(_wrenches(sim, ctx), _directions())
        return r, {"closure": r}
