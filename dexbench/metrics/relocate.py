"""Relocate metrics (SPEC §6, ViViDex) as pure functions over an episode record.

All inputs are world-frame metres. ``object_pos`` (N, 3) and ``ref_object_pos`` (N, 3) are the
achieved and reference object positions of the N frames after reset (frame 0 = reset state);
``fingertips`` / ``ref_fingertips`` (N, 5, 3); ``manipulation`` (H,) marks the frames after the
pre-grasp phase over the whole horizon of H ≥ N frames (full-horizon scoring,
`dexbench.metrics.horizon`); ``goal`` (3,) is the final reference object position.

The headline success is ``SR10_contact`` (SPEC §4: "the headline needs thumb + ≥1 other finger in
contact"; ViViDex's SAPIEN ``is_success``, PAPERS.md A3); ``SR10`` / ``SR3`` without the contact
condition are reported beside it.
"""

from __future__ import annotations

import numpy as np

from dexbench.metrics.horizon import POSITION_CAP, pad_to_horizon
from dexbench.metrics.layout import grasp_contact

SR10_THRESHOLD = 0.10  # m
SR3_THRESHOLD = 0.03  # m
SR_O_THRESHOLD = 0.01  # m
SR_H_THRESHOLD = 0.05  # m


def success(final_object_pos: np.ndarray, goal: np.ndarray, threshold: float) -> bool:
    """Final object–goal distance below ``threshold`` (m)."""
    return bool(np.linalg.norm(np.asarray(final_object_pos) - np.asarray(goal)) < threshold)


def object_errors(object_pos: np.ndarray, ref_object_pos: np.ndarray) -> np.ndarray:
    """Per-frame object position error (m)."""
    return np.linalg.norm(np.asarray(object_pos) - np.asarray(ref_object_pos), axis=-1)


def hand_errors(fingertips: np.ndarray, ref_fingertips: np.ndarray) -> np.ndarray:
    """Per-frame mean fingertip distance to the reference (m)."""
    return np.linalg.norm(np.asarray(fingertips) - np.asarray(ref_fingertips), axis=-1).mean(-1)


def relocate_metrics(
    object_pos: np.ndarray,
    ref_object_pos: np.ndarray,
    fingertips: np.ndarray,
    ref_fingertips: np.ndarray,
    manipulation: np.ndarray,
    goal: np.ndarray,
    final_finger_contact: np.ndarray,
    failed: bool = False,
) -> dict[str, float]:
    """SR10, SR3 (with and without the contact condition), E_o/E_h (cm), SR_o, SR_h.

    ``object_pos`` … ``ref_fingertips`` hold the N valid frames; ``manipulation`` (H,) marks the
    manipulation frames of the whole horizon, H ≥ N frames. When H > N the episode ended early and
    frames N … H − 1 score max(the last valid frame's error, 0.25 m) (`dexbench.metrics.horizon`),
    so they are misses for SR_o / SR_h.

    E_o, E_h, SR_o, SR_h run over the manipulation frames only (ViViDex code, PAPERS.md A3: "the
    mean over frames of the manipulation phase"); E_h is the per-frame mean distance of the
    fingertips to their reference. NaN without manipulation frames.

    ``failed``: the episode ended early by a failure (SPEC §4: object > 0.25 m off its reference,
    or a physics error); it is never a success, wherever the object happened to be.
    """
    manipulation = np.asarray(manipulation, dtype=bool)
    horizon = len(manipulation)
    e_o = pad_to_horizon(object_errors(object_pos, ref_object_pos), horizon, POSITION_CAP)
    e_h = pad_to_horizon(hand_errors(fingertips, ref_fingertips), horizon, POSITION_CAP)
    e_o, e_h = e_o[manipulation], e_h[manipulation]
    final = np.asarray(object_pos)[-1]
    contact = bool(grasp_contact(final_finger_contact))
    sr10 = not failed and success(final, goal, SR10_THRESHOLD)
    sr3 = not failed and success(final, goal, SR3_THRESHOLD)

    def mean(x: np.ndarray) -> float:
        return float(x.mean()) if x.size else float("nan")

    return {
        "SR10": float(sr10),
        "SR3": float(sr3),
        "SR10_contact": float(sr10 and contact),
        "SR3_contact": float(sr3 and contact),
        "E_o_cm": 100.0 * mean(e_o),
        "E_h_cm": 100.0 * mean(e_h),
        "SR_o": mean(e_o <= SR_O_THRESHOLD),
        "SR_h": mean(e_h <= SR_H_THRESHOLD),
        "final_distance_cm": float(100.0 * np.linalg.norm(final - np.asarray(goal))),
    }


def relocate_success_now(final_object_pos: np.ndarray, goal: np.ndarray,
                         finger_contact: np.ndarray, failed: bool = False) -> bool:
    """The Relocate headline (``SR10_contact``) of the current frame: object within 10 cm of the
    goal, thumb + another finger touching it, no failure. On an episode's last frame it is the
    episode's ``SR10_contact``."""
    return (not failed) and success(final_object_pos, goal, SR10_THRESHOLD) and bool(
        grasp_contact(finger_contact))
