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

from dataclasses import dataclass

import numpy as np

from dexbench.metrics.track import (
    ADD_NUM_SAMPLES,
    ADD_THRESHOLDS,
    E_FT_THRESHOLD,
    E_R_THRESHOLD_DEG,
    E_T_THRESHOLD,
    rotation_errors_deg,
    track_errors,
    track_gate,
    track_metrics,
)
from dexbench.tasks.family import EpisodeRecord, Family, FamilyHooks, hand_reference_frozen


@dataclass(frozen=True)
class TrackConfig:
    """The constants that define a Track task (hashed into its fingerprint): ManipTrans' gate."""

    e_r_deg: float = E_R_THRESHOLD_DEG
    e_t_m: float = E_T_THRESHOLD
    e_ft_m: float = E_FT_THRESHOLD
    add_samples: int = ADD_NUM_SAMPLES
    add_thresholds_m: tuple[float, ...] = tuple(float(t) for t in ADD_THRESHOLDS)
    frozen_hand_gate: str = "object errors only (TCDM/GRAB pregrasp-only hand references)"


def _tips(rec: EpisodeRecord) -> tuple[np.ndarray, np.ndarray]:
    tips = rec.layout.tips
    return rec.keypoints[:, tips], rec.ref_keypoints[:, tips]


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


class TrackHooks(FamilyHooks):
    """``info["is_success"]`` in O(1) per step: running sums of the per-frame errors, the gate
    on their means (`track_step_success` on the record so far, up to float summation order).
    ``all_objects``: gate every object (Bimanual), else the first."""

    all_objects = False

    def __init__(self, env) -> None:
        super().__init__(env)
        self._n_objects = len(env.task.objects) if self.all_objects else 1
        self._gate_tips = not hand_reference_frozen(env.reference)
        self._sums, self._frames = np.zeros(3), 0

    def success(self, state) -> bool:
        if state.step == 0:
            self._sums[:], self._frames = 0.0, 0
        k, tips = slice(0, self._n_objects), state.keypoint_layout().tips
        dx = state.objects_pos[k] - state.ref_objects_pos[k]
        dt = state.keypoints[tips] - state.ref_keypoints[tips]
        self._sums += (rotation_errors_deg(state.objects_quat[k], state.ref_objects_quat[k]).mean(),
                       np.sqrt((dx * dx).sum(-1)).mean(), np.sqrt((dt * dt).sum(-1)).mean())
        self._frames += 1
        e_r, e_t, e_ft = self._sums / self._frames
        errors = {"E_r_deg": e_r, "E_t_cm": 100.0 * e_t, "E_j_cm": float("nan"),
                  "E_ft_cm": 100.0 * e_ft}
        return track_gate(errors, gate_fingertips=self._gate_tips)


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
    hooks=TrackHooks,
    config=TrackConfig(),
)
