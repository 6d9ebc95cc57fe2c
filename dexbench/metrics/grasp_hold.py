"""Grasp family metrics (SPEC §4 Grasp, §6): GenHand-style lift-and-hold test, the hand's wrench
residual, penetration depth.

``object_pos`` (N, 3) is the object origin in the world frame (m, z up) at the N recorded frames,
``dt`` the time between frames (s; 0.025 at the default 40 Hz control rate), ``start_pos`` (3,) the
object's resting position at reset. Gravity (world −z) is the only disturbance, as in GenHand's
PyBullet protocol (PAPERS.md B.8: "held stably for 2 s" after a vertical lift).

Success: the object is at least ``lift_threshold`` (5 cm, SPEC §4) above its start height at every
frame of the final ``hold_seconds`` (2 s) of the episode, i.e. a contiguous run of lifted frames
ending at the last frame spans ≥ 2 s, and (*choice*: GenHand gives no stability threshold) it moves
no more than ``hold_tolerance`` (2 cm) from where it was at the start of that final 2 s window.
`hold_success` is that test alone, on the last 2 s of the frames given (the episode so far).

Full horizon (`dexbench.metrics.horizon`): an episode that ended before its horizon holds nothing
at its end (``hold_s`` 0) and its drift is at least the 0.25 m cap.
"""

from __future__ import annotations

import math

import numpy as np

from dexbench.metrics.horizon import POSITION_CAP

LIFT_THRESHOLD = 0.05  # m above the start height, SPEC §4 Grasp
HOLD_SECONDS = 2.0  # s, GenHand (PAPERS.md B.8)
HOLD_DRIFT = 0.02  # m, *choice*: max displacement during the final hold window
GRAVITY = 9.81  # m/s²
NO_SUPPORT = 1.0  # wrench residual of an object no contact supports: the whole weight unbalanced


def _hold_intervals(hold_seconds: float, dt: float) -> int:
    """Frame intervals that make up ``hold_seconds`` (a 1e-9 slack absorbs float error in dt)."""
    return max(1, math.ceil(hold_seconds / dt - 1e-9))


def hold_success(
    object_pos: np.ndarray,
    start_pos: np.ndarray,
    dt: float,
    lift_threshold: float = LIFT_THRESHOLD,
    hold_seconds: float = HOLD_SECONDS,
    hold_tolerance: float = HOLD_DRIFT,
    failed: bool = False,
) -> bool:
    """The hold test on the frames given: the last ceil(hold_seconds/dt) + 1 frames (≥ 2 s) are all
    ≥ ``lift_threshold`` above the start and stay within ``hold_tolerance`` of the first of them;
    never after a failure, never with fewer frames. Reads only those frames (cheap every step)."""
    pos = np.asarray(object_pos, dtype=float).reshape(-1, 3)
    need = _hold_intervals(hold_seconds, dt)
    if failed or len(pos) < need + 1:
        return False
    window = pos[-(need + 1):]
    lifted = window[:, 2] - float(np.asarray(start_pos, dtype=float)[2]) >= lift_threshold
    drift = float(np.linalg.norm(window - window[0], axis=-1).max())
    return bool(lifted.all() and drift <= hold_tolerance)


def grasp_hold_metrics(
    object_pos: np.ndarray,
    start_pos: np.ndarray,
    dt: float,
    lift_threshold: float = LIFT_THRESHOLD,
    hold_seconds: float = HOLD_SECONDS,
    hold_tolerance: float = HOLD_DRIFT,
    failed: bool = False,
    n_frames: int | None = None,
) -> dict[str, float]:
    """``grasp_success``, ``lift_cm`` (peak height above start), ``hold_s``, ``hold_drift_cm``.

    ``hold_s`` = (k − 1)·dt for the k contiguous frames ending at the last frame whose height above
    the start is ≥ ``lift_threshold``: the time between the first and the last of them (0 when the
    last frame is not lifted). ``hold_drift_cm`` = max 3-D distance of the object from its position
    at the start of the final ``hold_seconds`` window (the last ceil(hold_seconds/dt) + 1 frames, or
    all frames when the episode is shorter). ``failed`` (ended early) is never a success.
    ``n_frames`` > N (the episode ended before its horizon of ``n_frames`` frames): ``hold_s`` is 0
    and ``hold_drift_cm`` at least 25 cm (full horizon, module docstring).
    """
    pos = np.asarray(object_pos, dtype=float).reshape(-1, 3)
    height = pos[:, 2] - float(np.asarray(start_pos, dtype=float)[2])
    lifted = height >= lift_threshold
    # Frames in the run of lifted frames that ends at the last frame.
    k = int(np.argmin(lifted[::-1])) if not lifted.all() else len(lifted)
    hold_s = (k - 1) * dt if k > 0 else 0.0
    need = _hold_intervals(hold_seconds, dt)
    window = pos[-(need + 1) :]
    drift = float(np.linalg.norm(window - window[0], axis=-1).max())
    if n_frames is not None and int(n_frames) > len(pos):
        hold_s, drift = 0.0, max(drift, POSITION_CAP)
    ok = hold_success(pos, start_pos, dt, lift_threshold, hold_seconds, hold_tolerance, failed)
    return {
        "grasp_success": float(ok and hold_s > 0.0),
        "lift_cm": 100.0 * float(height.max()),
        "hold_s": float(hold_s),
        "hold_drift_cm": 100.0 * drift,
    }


def net_wrench(points: np.ndarray, forces: np.ndarray, center: np.ndarray) -> np.ndarray:
    """(6,) net wrench of contact forces on a body: Σ f (N) and Σ (p − c) × f (N·m) about
    ``center``; ``points`` / ``forces`` (C, 3), world frame. Zeros with no contact."""
    p = np.asarray(points, dtype=float).reshape(-1, 3)
    f = np.asarray(forces, dtype=float).reshape(-1, 3)
    if len(p) == 0:
        return np.zeros(6)
    torque = np.cross(p - np.asarray(center, dtype=float), f)
    return np.concatenate([f.sum(axis=0), torque.sum(axis=0)])


def penetration_metrics(depth: np.ndarray | None) -> dict[str, float]:
    """``penetration_final_mm`` (last frame) and ``penetration_max_mm`` (over the frames) of
    per-frame hand–object penetration depths ``depth`` (m, ≥ 0: −min contact ``dist``, 0 without
    penetration), reported in mm; NaN when not recorded."""
    if depth is None or len(depth) == 0:
        return {"penetration_final_mm": float("nan"), "penetration_max_mm": float("nan")}
    d = 1000.0 * np.asarray(depth, dtype=float)
    return {"penetration_final_mm": float(d[-1]), "penetration_max_mm": float(d.max())}


def wrench_residual(
    total_contact_wrench: np.ndarray,
    object_mass: float,
    *,
    torque_scale: float,
    gravity: float = GRAVITY,
) -> float:
    """Normalised magnitude of the net wrench left on the object: contacts + gravity.

    ``total_contact_wrench``: (6,) world-frame (force N, torque N·m about the object COM) summed over
    the contacts, or (C, 6) per-contact wrenches, which are summed. Gravity adds (0, 0, −m·g) and no
    torque about the COM. Residual = ‖(f/(m·g), τ/(m·g·torque_scale))‖, so 0 is static equilibrium
    and 1 is an unbalanced force of m·g; ``torque_scale`` (m) is the object's bounding radius
    (*choice*, as in SPEC §5 wrench_support). This is a simplified GenHand residual (PAPERS.md B.7)
    of the *measured* net wrench; the min over friction-cone weights, min_{w ≥ 0, Σw = 1} ‖G·E·w‖,
    belongs to the grasp-analysis module. The Grasp family passes the hand–object contacts only
    (`support_residual`): the table's support is not the grasp's.
    """
    w = np.asarray(total_contact_wrench, dtype=float).reshape(-1, 6).sum(axis=0)
    mg = float(object_mass) * gravity
    force = w[:3] + np.array([0.0, 0.0, -mg])
    torque = w[3:]
    return float(np.linalg.norm(np.concatenate([force / mg, torque / (mg * torque_scale)])))


def support_residual(
    hand_wrench: np.ndarray,
    object_mass: float,
    *,
    torque_scale: float,
    gravity: float = GRAVITY,
) -> float:
    """`wrench_residual` of the hand's contacts alone, capped at `NO_SUPPORT` (1.0).

    1.0 is an object no hand contact supports (an untouched object, whatever the table does), so
    it is the worst score: a hand pushing the object harder than gravity (raw residual > 1) does
    not score worse than no hand (*choice*; the raw value is reported beside it).
    """
    return min(NO_SUPPORT, wrench_residual(hand_wrench, object_mass, torque_scale=torque_scale,
                                           gravity=gravity))
