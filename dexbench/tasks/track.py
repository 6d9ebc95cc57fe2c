"""Track (ManipTrans, CHORD, DexMachina): follow the whole reference, object and hand.

Metrics: E_r (deg), E_t (cm), E_j (cm; NaN — DexBench tracks wrist and fingertips, not
intermediate joints), E_ft (cm) and the ManipTrans gate (E_r ≤ 30°, E_t ≤ 3 cm, E_ft ≤ 6 cm),
plus ADD-AUC over the objects' 500 fixed surface samples (ADD-S for the catalogue's symmetric
objects), all over the whole horizon (an early end scores its missing frames as failures,
`dexbench.metrics.horizon`). A reference whose hand is only the pregrasp pose held throughout
(TCDM/GRAB: ``meta["hand_reference"] == "pregrasp_only"``) is gated on E_r and E_t only, as TCDM
scores object tracking; E_ft is still reported. ``info["is_success"]`` every step: the gate on the
means over the frames so far. Horizon: the reference length. Default reward: ``tracking``.
"""

from __future__ import annotations

import numpy as np

from dexbench.metrics.track import track_errors, track_gate, track_metrics
from dexbench.tasks.family import EpisodeRecord, Family


def _tips(rec: EpisodeRecord) -> tuple[np.ndarray, np.ndarray]:
    wrists = _wrists(rec.keypoints.shape[1], rec.n_hands)
    return np.delete(rec.keypoints, wrists, axis=1), np.delete(rec.ref_keypoints, wrists, axis=1)


def track_episode_metrics(rec: EpisodeRecord, n_objects: int = 1) -> dict[str, float]:
    """SPEC §6 tracking metrics over the first ``n_objects`` objects and every fingertip."""
    k = slice(0, n_objects)
    tips, ref_tips = _tips(rec)
    sym = list(rec.object_symmetric[k]) if rec.object_symmetric else None
    return track_metrics(
        rec.object_pos[:, k], rec.object_quat[:, k], rec.ref_object_pos[:, k],
        rec.ref_object_quat[:, k], None, None, tips, ref_tips, failed=rec.failed,
        object_points=list(rec.object_points[k]) if rec.object_points else None,
        n_frames=rec.horizon_frames, symmetric=sym,
        gate_fingertips=not rec.hand_reference_frozen,
    )


def track_step_success(rec: EpisodeRecord, n_objects: int = 1) -> bool:
    """The gate on the error means over the frames recorded so far (`track_gate`)."""
    k = slice(0, n_objects)
    tips, ref_tips = _tips(rec)
    errors = track_errors(rec.object_pos[:, k], rec.object_quat[:, k], rec.ref_object_pos[:, k],
                          rec.ref_object_quat[:, k], None, None, tips, ref_tips,
                          rec.horizon_frames)
    return track_gate(errors, rec.failed, gate_fingertips=not rec.hand_reference_frozen)


def _wrists(m: int, n_hands: int) -> list[int]:
    """Indices of the wrist keypoints of ``n_hands`` hands stacked in ``m`` keypoints."""
    return [h * (m // n_hands) for h in range(n_hands)]


TRACK = Family(
    name="Track",
    goal_text="follow the whole reference: object pose and fingertips, frame by frame",
    success_text="ManipTrans gate: mean E_r <= 30 deg, E_t <= 3 cm, E_ft <= 6 cm (E_j when "
    "joints are tracked; object errors only when the reference hand is frozen at the pregrasp, "
    "TCDM/GRAB), over the whole horizon, no early failure; ADD_AUC (ADD-S for symmetric objects) "
    "reported",
    default_reward="tracking",
    metrics=track_episode_metrics,
    success_key="track_success",
    step_success=track_step_success,
)
