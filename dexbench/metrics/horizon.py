"""Full-horizon scoring (SPEC §6): an episode that ends early is scored over its whole horizon.

Per-frame errors exist only for the frames an episode recorded. When it ends before its horizon —
the object went off track (> 0.25 m from its reference after the pre-grasp, SPEC §4), a physics
error, a family's own failure (Conveyor), or the evaluator stopped it (a policy error) — every
frame it did not reach is scored as::

    error(frame after the end) = max(error at the last valid frame, cap)

with ``cap`` = `POSITION_CAP` (0.25 m, the off-track distance ``dexbench.tasks.family.FAILURE_DISTANCE``)
for every position error (object, fingertips, ADD / ADD-S distances) and `ROTATION_CAP_DEG` (180°,
the largest rotation angle) for rotation errors. A distance of at least 0.25 m is a miss at every
ADD threshold (1–9 cm), the SR_o (1 cm) and SR_h (5 cm) thresholds, so those frames count as misses
everywhere.

Source and choice: no paper scores early ends. ViViDex and ManipTrans terminate training episodes
early (PAPERS.md A4, B2) but average their errors over the frames that ran, which rewards failing
early: a policy that drops the object at once averages only its few good frames. DexBench's rule
makes a frame not reached at least as bad as leaving the track, so an early end can never score
better than the same episode continued with the object standing still (the error then keeps
growing from the last frame's, or is already above the cap). "The last valid frame" after a
physics error is the frame before the blow-up: `DexEnv.step` does not record the restored start
state.
"""

from __future__ import annotations

import numpy as np

POSITION_CAP = 0.25  # m, = dexbench.tasks.family.FAILURE_DISTANCE (SPEC §4, ViViDex obj_com_term)
ROTATION_CAP_DEG = 180.0  # deg, the largest angle between two orientations


def pad_to_horizon(errors: np.ndarray, n_frames: int | None, cap: float) -> np.ndarray:
    """Per-frame ``errors`` (N, ...) of the N valid frames, padded to ``n_frames`` frames.

    Frames N … n_frames − 1 take max(``errors[-1]``, ``cap``) elementwise (so per-object or
    per-fingertip errors pad independently). ``n_frames`` None or ≤ N returns ``errors`` unchanged
    (as float): the episode reached its horizon, or the caller scores the episode so far.
    ``errors`` must have at least one frame (the reset frame is always recorded) when padding.
    """
    err = np.asarray(errors, dtype=float)
    missing = 0 if n_frames is None else int(n_frames) - len(err)
    if missing <= 0:
        return err
    if len(err) == 0:
        raise ValueError("cannot pad an episode without a valid frame")
    tail = np.broadcast_to(np.maximum(err[-1], cap), (missing, *err.shape[1:]))
    return np.concatenate([err, tail], axis=0)


def pad_mask(mask: np.ndarray, n_frames: int | None, full: np.ndarray | None = None) -> np.ndarray:
    """A per-frame boolean ``mask`` (N,) over the valid frames extended to ``n_frames``: from
    ``full`` (the mask over the whole horizon, when known) or else by repeating its last value."""
    m = np.asarray(mask, dtype=bool)
    if n_frames is None or int(n_frames) <= len(m):
        return m
    if full is not None:
        f = np.asarray(full, dtype=bool)
        if len(f) < int(n_frames):
            raise ValueError(f"the full mask has {len(f)} frames, the horizon {n_frames}")
        return np.concatenate([m, f[len(m):int(n_frames)]])
    return np.concatenate([m, np.full(int(n_frames) - len(m), m[-1] if len(m) else False)])
