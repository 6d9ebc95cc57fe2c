"""Synthetic reference segments: keep a demonstration's approach, grasp and lift, then append a
scripted object motion (carry, tilt, lower, hold) that the hand follows rigidly — as ViViDex builds
its pour and place-inside references from relocate demonstrations.

All positions are world-frame metres, quaternions wxyz, one frame per control step. The hand
keypoints (human MANO keypoints and any robot keypoints) move with the first object during the
appended segment, so the hand keeps its grasp; cached robot joint trajectories are dropped (the
hand is retargeted to the new keypoints).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from dexbench.geometry import mj_quat_to_mat, slerp
from dexbench.references.reference import Reference

LIFT_CUT = 0.04  # m: the demonstration is cut where the object first rises this far (*choice*)
CUT_FALLBACK = 30  # frames after the pre-grasp phase when the object never rises that far


def lift_frame(ref: Reference, height: float = LIFT_CUT) -> int:
    """First frame after the pre-grasp phase at which object 0 is ``height`` above its start."""
    z = ref.object_pos[:, 0, 2] - ref.object_pos[0, 0, 2]
    after = np.nonzero(z[ref.pregrasp_step + 1:] >= height)[0]
    if after.size:
        return int(ref.pregrasp_step + 1 + after[0])
    return min(ref.T - 1, ref.pregrasp_step + CUT_FALLBACK)


def _smooth(n: int) -> np.ndarray:
    s = np.arange(1, n + 1) / n
    return s * s * (3.0 - 2.0 * s)


def moves(start_pos: np.ndarray, start_quat: np.ndarray,
          waypoints: list[tuple[np.ndarray, np.ndarray, int]]) -> tuple[np.ndarray, np.ndarray]:
    """Object poses along smooth moves: each waypoint (pos, quat, frames) is reached in that many
    frames (smoothstep in time; linear position, slerp rotation). Returns (F, 3), (F, 4)."""
    pos, quat = [], []
    p0, q0 = np.asarray(start_pos, float), np.asarray(start_quat, float)
    for p1, q1, n in waypoints:
        p1, q1 = np.asarray(p1, float), np.asarray(q1, float)
        for s in _smooth(n):
            pos.append(p0 + s * (p1 - p0))
            quat.append(slerp(q0, q1, float(s)))
        p0, q0 = p1, q1
    return np.array(pos), np.array(quat)


def _rigid(points: np.ndarray, p0: np.ndarray, R0: np.ndarray, p1: np.ndarray, R1: np.ndarray):
    """Points (..., 3) carried by the rigid motion that takes pose (p0, R0) to (p1, R1)."""
    return (points - p0) @ R0 @ R1.T + p1


def append_object_motion(ref: Reference, cut: int, pos: np.ndarray, quat: np.ndarray,
                         note: str) -> Reference:
    """``ref`` up to frame ``cut`` (inclusive), then object 0 at the poses (F, 3)/(F, 4) with the
    hand carried rigidly; other objects hold their pose at ``cut``."""
    keep = slice(0, cut + 1)
    F = len(pos)
    p0, R0 = ref.object_pos[cut, 0], mj_quat_to_mat(ref.object_quat[cut, 0])
    mats = mj_quat_to_mat(quat)

    def carried(points: np.ndarray) -> np.ndarray:  # points (T, ..., 3) → appended (F, ..., 3)
        last = points[cut]
        return np.stack([_rigid(last, p0, R0, pos[f], mats[f]) for f in range(F)])

    obj_pos = np.concatenate([ref.object_pos[keep], np.repeat(ref.object_pos[cut:cut + 1], F, 0)])
    obj_quat = np.concatenate([ref.object_quat[keep], np.repeat(ref.object_quat[cut:cut + 1], F, 0)])
    obj_pos[cut + 1:, 0], obj_quat[cut + 1:, 0] = pos, quat
    human = ref.human_keypoints
    if ref.H:
        human = np.concatenate([human[keep], carried(human)])
    else:
        human = np.zeros((cut + 1 + F, 0, 21, 3))
    robot_kp = {h: np.concatenate([kp[keep], carried(kp)]) for h, kp in ref.robot_keypoints.items()}
    return replace(
        ref.copy(), object_pos=obj_pos, object_quat=obj_quat, human_keypoints=human,
        robot_qpos={}, robot_keypoints=robot_kp, contacts=None, frame_times=None,
        meta={**ref.meta, "segment": note, "segment_from_frame": cut},
    ).validate(f"{ref.meta.get('name', 'reference')}+{note}")
