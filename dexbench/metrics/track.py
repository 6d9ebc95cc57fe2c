"""Track metrics (SPEC §4 Track, §6): ManipTrans errors and gate, DexMachina ADD-AUC with ADD-S.

All positions are world-frame metres, quaternions are unit wxyz (MuJoCo order). For an episode of
N valid frames with K objects, J hand joints and F fingertips: ``object_pos`` (N, K, 3),
``object_quat`` (N, K, 4), ``joints`` (N, J, 3), ``fingertips`` (N, F, 3), each with a ``ref_*``
twin of the same shape. The caller chooses the frames (SPEC: Track follows the whole reference).

Full horizon (SPEC §6, `dexbench.metrics.horizon`): with ``n_frames`` > N (the episode ended
early) every per-frame error of frames N … n_frames − 1 is max(its value at the last valid frame,
cap): 180° for E_r, 0.25 m for E_t, E_j, E_ft and the ADD / ADD-S distances (so those frames miss
every ADD threshold).

ManipTrans (PAPERS.md B3): E_r = per-frame mean over objects of angle(q̂ · q⁻¹) (deg); E_t, E_j, E_ft
= per-frame means over objects / joints / fingertips of the position error (cm), averaged over the
frames. The paper writes squared norms but reports cm; like SPEC §6 ("plain distances") we use plain
Euclidean distances. Success (ManipTrans gate): E_r ≤ 30°, E_t ≤ 3 cm, E_j ≤ 8 cm, E_ft ≤ 6 cm and no
early failure. ``gate_fingertips=False`` (a reference whose hand is frozen at the pregrasp, TCDM/GRAB)
gates on the object errors E_r and E_t only, as TCDM scores its tasks (object tracking); E_j and
E_ft are still reported.

ADD-AUC (DexMachina, PAPERS.md Part C, C.1, `dexmachina/eval/compute_add.py`): per frame, ADD_t = mean
distance (m) between 500 fixed object-frame samples placed by the simulated and by the reference
pose; accuracy(thr) = fraction of frames with ADD_t < thr (strict) for thr = 1 … 9 cm;
AUC = trapezoid(accuracy, x = linspace(0, 1, n_thresholds)); mean over objects / parts.
For an object declared ``symmetric`` (a solid of revolution, `dexbench.assets.objects.catalogue`)
the per-frame distance is ADD-S (PoseCNN, Xiang et al. 2018; the BOP / YCB-Video "ADD(-S)"
convention): the mean over the simulated samples of the distance to the *closest* reference sample,
so spinning a can about its axis, which no shape measure can see, costs nothing.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from scipy.spatial import cKDTree

# rotation_errors_deg (this metric's public name) and quat_mul are re-exported from the geometry module.
from dexbench.geometry import quat_angles_deg as rotation_errors_deg
from dexbench.geometry import quat_mul, quat_to_mat  # noqa: F401 (quat_mul: re-exported)
from dexbench.metrics.horizon import POSITION_CAP, ROTATION_CAP_DEG, pad_to_horizon

E_R_THRESHOLD_DEG = 30.0  # deg, ManipTrans
E_T_THRESHOLD = 0.03  # m, ManipTrans
E_J_THRESHOLD = 0.08  # m, ManipTrans
E_FT_THRESHOLD = 0.06  # m, ManipTrans
ADD_NUM_SAMPLES = 500  # object-frame samples per object / part, DexMachina
# Exactly DexMachina's np.arange(0.01, 0.1, 0.01): 9 thresholds, 0.01 … 0.09 m.
ADD_THRESHOLDS = np.arange(0.01, 0.1, 0.01)


def _distances(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(N, P, 3) pairs → (N, P) Euclidean distances (m)."""
    return np.linalg.norm(np.asarray(a, dtype=float) - np.asarray(b, dtype=float), axis=-1)


def _mean_distance(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(N, P, 3) pairs → (N,) per-frame mean Euclidean distance (m)."""
    return _distances(a, b).mean(-1)


def add_per_frame(
    points: np.ndarray, pos: np.ndarray, quat: np.ndarray, ref_pos: np.ndarray, ref_quat: np.ndarray
) -> np.ndarray:
    """ADD_t (m) for one rigid object: (P, 3) object-frame samples, (N, 3) positions, (N, 4) quats.

    Each sample is placed in the world by the simulated pose (R(q)·p + x) and by the reference pose;
    ADD_t is the mean of their Euclidean distances over the P samples. Returns (N,).
    """
    pts = np.asarray(points, dtype=float)
    sim = np.einsum("nij,pj->npi", quat_to_mat(quat), pts) + np.asarray(pos, dtype=float)[:, None]
    ref = np.einsum("nij,pj->npi", quat_to_mat(ref_quat), pts) + np.asarray(ref_pos, dtype=float)[:, None]
    return _mean_distance(sim, ref)


def add_s_per_frame(
    points: np.ndarray, pos: np.ndarray, quat: np.ndarray, ref_pos: np.ndarray, ref_quat: np.ndarray
) -> np.ndarray:
    """ADD-S_t (m) for one rigid object: (P, 3) object-frame samples, (N, 3) positions, (N, 4) quats.

    ADD-S_t = mean over the samples p_i placed by the simulated pose of the distance to the closest
    sample placed by the reference pose, min_j ‖(R p_i + x) − (R̂ p_j + x̂)‖ (PoseCNN's ADD-S). The
    distance is rigid-invariant, so each simulated sample is mapped into the reference object frame,
    R̂ᵀ(R p_i + x − x̂), and matched against the fixed samples with one k-d tree. Returns (N,).
    """
    pts = np.asarray(points, dtype=float)
    rel = np.einsum("nji,njk,pk->npi", quat_to_mat(ref_quat), quat_to_mat(quat), pts)
    shift = np.einsum("nji,nj->ni", quat_to_mat(ref_quat),
                      np.asarray(pos, dtype=float) - np.asarray(ref_pos, dtype=float))
    query = rel + shift[:, None]
    dist, _ = cKDTree(pts).query(query.reshape(-1, 3))
    return dist.reshape(len(query), len(pts)).mean(axis=1)


def add_auc(add: np.ndarray, thresholds: np.ndarray = ADD_THRESHOLDS) -> float:
    """DexMachina ADD-AUC in [0, 1] of per-frame ADD values (m), PAPERS.md C.1.

    accuracy(thr) = fraction of frames with ADD_t < thr (strict); AUC = trapezoid of accuracy over
    x = linspace(0, 1, len(thresholds)), i.e. the thresholds' *indices* mapped uniformly to [0, 1]
    (the same as (thr − thr_min)/(thr_max − thr_min) for the default evenly spaced thresholds).
    """
    add = np.asarray(add, dtype=float).reshape(-1)
    thr = np.asarray(thresholds, dtype=float)
    if add.size == 0:
        return float("nan")
    accuracy = (add[None, :] < thr[:, None]).mean(axis=1)
    return float(np.trapezoid(accuracy, x=np.linspace(0.0, 1.0, thr.size)))


def object_distances(
    points_per_object: Sequence[np.ndarray],
    pos: np.ndarray,
    quat: np.ndarray,
    ref_pos: np.ndarray,
    ref_quat: np.ndarray,
    symmetric: Sequence[bool] | None = None,
    n_frames: int | None = None,
) -> list[np.ndarray]:
    """Per object, the per-frame ADD (or ADD-S where ``symmetric[k]``) distances (m), padded to
    ``n_frames`` with the 0.25 m cap (full horizon). ``pos`` (N, K, 3), ``quat`` (N, K, 4), one
    (P, 3) sample set per object."""
    pos, quat = np.asarray(pos, dtype=float), np.asarray(quat, dtype=float)
    ref_pos, ref_quat = np.asarray(ref_pos, dtype=float), np.asarray(ref_quat, dtype=float)
    if len(points_per_object) != pos.shape[1]:
        raise ValueError(f"{len(points_per_object)} sample sets for {pos.shape[1]} objects")
    sym = [False] * len(points_per_object) if symmetric is None else [bool(x) for x in symmetric]
    if len(sym) != len(points_per_object):
        raise ValueError(f"{len(sym)} symmetry flags for {len(points_per_object)} objects")
    out = []
    for k, p in enumerate(points_per_object):
        per_frame = add_s_per_frame if sym[k] else add_per_frame
        d = per_frame(p, pos[:, k], quat[:, k], ref_pos[:, k], ref_quat[:, k])
        out.append(pad_to_horizon(d, n_frames, POSITION_CAP))
    return out


def add_auc_multi(
    points_per_object: Sequence[np.ndarray],
    pos: np.ndarray,
    quat: np.ndarray,
    ref_pos: np.ndarray,
    ref_quat: np.ndarray,
    thresholds: np.ndarray = ADD_THRESHOLDS,
    symmetric: Sequence[bool] | None = None,
    n_frames: int | None = None,
) -> float:
    """Mean over the K objects of their ADD-AUC; ``pos`` (N, K, 3), ``quat`` (N, K, 4), one (P, 3)
    sample set per object (as DexMachina averages over parts); ADD-S for the ``symmetric`` ones."""
    dists = object_distances(points_per_object, pos, quat, ref_pos, ref_quat, symmetric, n_frames)
    return float(np.mean([add_auc(d, thresholds) for d in dists]))


def sample_points(vertices: np.ndarray, n: int = ADD_NUM_SAMPLES, seed: int = 0) -> np.ndarray:
    """A fixed (seeded) choice of ``n`` mesh vertices (object frame, m), as DexMachina samples 500
    vertices per part; without replacement when the mesh has enough vertices."""
    v = np.asarray(vertices, dtype=float)
    idx = np.random.default_rng(seed).choice(len(v), size=n, replace=len(v) < n)
    return v[idx]


def track_errors(
    object_pos: np.ndarray,
    object_quat: np.ndarray,
    ref_object_pos: np.ndarray,
    ref_object_quat: np.ndarray,
    joints: np.ndarray | None,
    ref_joints: np.ndarray | None,
    fingertips: np.ndarray,
    ref_fingertips: np.ndarray,
    n_frames: int | None = None,
) -> dict[str, float]:
    """ManipTrans E_r (deg), E_t, E_j, E_ft (cm) over the whole horizon of ``n_frames`` (None: the
    N given frames). ``joints`` None: ``E_j_cm`` is NaN."""
    e_r = pad_to_horizon(rotation_errors_deg(object_quat, ref_object_quat), n_frames, ROTATION_CAP_DEG)
    e_t = pad_to_horizon(_distances(object_pos, ref_object_pos), n_frames, POSITION_CAP)
    e_ft = pad_to_horizon(_distances(fingertips, ref_fingertips), n_frames, POSITION_CAP)
    if joints is None:
        e_j = float("nan")
    else:
        if ref_joints is None:
            raise ValueError("joints given without ref_joints")
        e_j = float(pad_to_horizon(_distances(joints, ref_joints), n_frames, POSITION_CAP).mean())
    return {
        "E_r_deg": float(e_r.mean(-1).mean()),
        "E_t_cm": 100.0 * float(e_t.mean(-1).mean()),
        "E_j_cm": 100.0 * e_j,
        "E_ft_cm": 100.0 * float(e_ft.mean(-1).mean()),
    }


def track_gate(errors: dict[str, float], failed: bool = False, gate_fingertips: bool = True) -> bool:
    """The ManipTrans gate on `track_errors` output: E_r ≤ 30°, E_t ≤ 3 cm and, with
    ``gate_fingertips``, E_ft ≤ 6 cm and E_j ≤ 8 cm (E_j only when finite); never after a failure."""
    ok = (not failed and errors["E_r_deg"] <= E_R_THRESHOLD_DEG
          and errors["E_t_cm"] <= 100.0 * E_T_THRESHOLD)
    if gate_fingertips:
        e_j = errors["E_j_cm"]
        ok = ok and errors["E_ft_cm"] <= 100.0 * E_FT_THRESHOLD and (
            math.isnan(e_j) or e_j <= 100.0 * E_J_THRESHOLD)
    return bool(ok)


def track_metrics(
    object_pos: np.ndarray,
    object_quat: np.ndarray,
    ref_object_pos: np.ndarray,
    ref_object_quat: np.ndarray,
    joints: np.ndarray | None,
    ref_joints: np.ndarray | None,
    fingertips: np.ndarray,
    ref_fingertips: np.ndarray,
    failed: bool = False,
    object_points: Sequence[np.ndarray] | None = None,
    n_frames: int | None = None,
    symmetric: Sequence[bool] | None = None,
    gate_fingertips: bool = True,
) -> dict[str, float]:
    """E_r (deg), E_t, E_j, E_ft (cm), the ManipTrans ``track_success`` gate and ``ADD_AUC``.

    ``joints`` None (no joint correspondence for this hand): ``E_j_cm`` is NaN and is left out of the
    gate. ``object_points``: one (P, 3) object-frame sample set per object for ADD; without it
    ``ADD_AUC``, ``ADD_cm`` and ``ADD_S`` are NaN. ``symmetric``: per object, score it with ADD-S.
    ``n_frames``: frames of the whole horizon (full-horizon scoring); ``failed`` (ended early) is
    never a success. ``gate_fingertips``: see the module docstring.

    Keys: ``E_r_deg``, ``E_t_cm``, ``E_j_cm``, ``E_ft_cm``, ``track_success`` (0/1), ``ADD_AUC``
    (of ADD, or ADD-S for symmetric objects), ``ADD_cm`` (mean of the same per-frame distances,
    cm), ``ADD_S`` (fraction of the objects scored with ADD-S: 0 = plain ADD throughout),
    ``track_gate_fingertips`` (1 when E_ft / E_j are part of the gate).
    """
    errors = track_errors(object_pos, object_quat, ref_object_pos, ref_object_quat, joints,
                          ref_joints, fingertips, ref_fingertips, n_frames)
    ok = track_gate(errors, failed, gate_fingertips)
    auc = add_cm = add_s = float("nan")
    if object_points is not None:
        sym = [False] * len(object_points) if symmetric is None else [bool(x) for x in symmetric]
        dists = object_distances(object_points, object_pos, object_quat, ref_object_pos,
                                 ref_object_quat, sym, n_frames)
        auc = float(np.mean([add_auc(d) for d in dists]))
        add_cm = 100.0 * float(np.mean([d.mean() for d in dists]))
        add_s = float(np.mean(sym)) if sym else float("nan")
    return {
        **errors,
        "track_success": float(ok),
        "ADD_AUC": auc,
        "ADD_cm": add_cm,
        "ADD_S": add_s,
        "track_gate_fingertips": float(gate_fingertips),
    }
