"""Conveyor metrics (SPEC §4, PAPERS.md Source 004) as pure functions over an episode record.

Source 004's success rule [V]: "the manipulator holds the object with accuracy not worse than
2 cm and there are no collisions of links with the object". DexBench makes it concrete:

- **gripper point** (*choice*): the midpoint of the thumb tip and the centroid of the other
  fingertips (``gripper_point``). For a two-finger gripper (Panda, Robotiq) it is the mean of the
  two pad points; for a five-finger hand it is the centre of the thumb–fingers opposition
  (a plain mean of five tips would sit 4/5 of the way towards the fingers);
- a frame is **held** (`held`) when the object frame origin is within ``HOLD_RADIUS`` = 2 cm of
  the gripper point [V: 2 cm], the object is at least ``LIFT_MIN`` = 1 cm above its start height,
  i.e. off the belt (*choice*), and the thumb and at least one other finger touch it (*choice*);
- **success**: the last frame is held, the episode did not end by a failure, and no arm link
  (robot bodies outside the palm and finger link groups) touched the object before the first
  held frame [V: "no collisions of links with the object"; "before the grasp" is the *choice*
  of the task statement].

All positions are world-frame metres; times in s.
"""

from __future__ import annotations

import numpy as np

from dexbench.metrics.layout import grasp_contact
from dexbench.timing import CONTROL_DT

HOLD_RADIUS = 0.02  # m, Source 004 [V]
LIFT_MIN = 0.01  # m above the start height (the object rests on the belt at the start), *choice*


def gripper_point(fingertips: np.ndarray) -> np.ndarray:
    """(..., 3) gripper point of fingertips (..., F, 3), thumb first: midpoint of the thumb tip and
    the centroid of the other tips (= the mean of the tips for a two-finger gripper)."""
    tips = np.asarray(fingertips, dtype=float)
    if tips.shape[-2] < 2:
        return tips[..., 0, :]
    return 0.5 * (tips[..., 0, :] + tips[..., 1:, :].mean(axis=-2))


def held(object_pos: np.ndarray, gripper: np.ndarray, lift: np.ndarray,
         finger_contact: np.ndarray, radius: float = HOLD_RADIUS,
         lift_min: float = LIFT_MIN) -> np.ndarray:
    """(N,) frames where the object is held: origin within ``radius`` of the gripper point, lifted
    at least ``lift_min`` above its start, thumb + another finger in contact."""
    dist = np.linalg.norm(np.asarray(object_pos, float) - np.asarray(gripper, float), axis=-1)
    return (dist <= radius) & (np.asarray(lift, float) >= lift_min) & grasp_contact(finger_contact)


def conveyor_metrics(
    object_pos: np.ndarray,
    fingertips: np.ndarray,
    start_height: float,
    finger_contact: np.ndarray,
    arm_object_contact: np.ndarray,
    failed: bool = False,
    dt: float = CONTROL_DT,
) -> dict[str, float]:
    """Success and its parts for one episode of N frames (frame 0 = the reset state).

    ``object_pos`` (N, 3); ``fingertips`` (N, F, 3), thumb first; ``start_height`` (m) the object's
    z at reset; ``finger_contact`` (N, 6) link groups touching the object; ``arm_object_contact``
    (N,) an arm link touches the object; ``failed``: the episode ended by a failure.

    Returns ``conveyor_success`` (0/1), ``held_final`` (0/1), ``final_gripper_distance_cm``,
    ``grasp_step`` (first held frame, −1 if none), ``grasp_time_s`` (NaN if none),
    ``arm_collision_before_grasp`` (0/1), ``arm_object_contact_steps``, ``max_lift_cm``.
    """
    opos = np.asarray(object_pos, dtype=float)
    grip = gripper_point(fingertips)
    lift = opos[:, 2] - float(start_height)
    hold = held(opos, grip, lift, finger_contact)
    arm = np.asarray(arm_object_contact, dtype=bool)
    first = int(np.argmax(hold)) if hold.any() else -1
    before = arm[: first if first >= 0 else len(arm)]
    collision = bool(before.any())
    held_final = bool(hold[-1])
    ok = held_final and not collision and not failed
    return {
        "conveyor_success": float(ok),
        "held_final": float(held_final),
        "final_gripper_distance_cm": float(100.0 * np.linalg.norm(opos[-1] - grip[-1])),
        "grasp_step": float(first),
        "grasp_time_s": float(first * dt) if first >= 0 else float("nan"),
        "arm_collision_before_grasp": float(collision),
        "arm_object_contact_steps": float(arm.sum()),
        "max_lift_cm": float(100.0 * lift.max()),
    }
