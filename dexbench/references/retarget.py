"""Keypoint retargeting: human (MANO 21) or another hand's keypoints → a joint trajectory of any hand.

Objective per frame t (ViViDex-style), over the hand's independent joints x (coupled joints follow
``HandSpec.couplings``), within the joint limits:

    Σ_k w_k ‖p_k(q(x)) − target_k,t‖²  +  α ‖x − x_{t−1}‖²  [+ β Σ_k depth_k(q)²]

- robot keypoint k (``HandSpec.keypoints`` + ``aux_keypoints``) targets the mean of the MANO
  source points it lists (``Keypoint.mano``); targets that are NaN are left out. So a hand with
  fewer fingers ignores the missing ones (Allegro/LEAP: no little finger) and a gripper's second
  pad follows the centroid of the non-thumb fingertips (Robotiq, see its module);
- weights (*choice*): fingertips ``TIP_WEIGHT`` 1, the wrist/palm point ``WRIST_WEIGHT`` 0.25,
  intermediate joints ``AUX_WEIGHT`` 0.1; smoothness ``ALPHA`` = 1e-4 (m² per rad² or m²);
- the optional penetration term (``penetration=True``) pushes keypoints out of the objects' convex
  collision pieces (depth in m, weight ``PENETRATION_WEIGHT``); off by default because the
  DexYCB-derived references themselves put the fingertips 6–20 mm inside the objects;
- frame 0 starts from several mount orientations (arm/mount joints only, fingers at home), then
  every frame is warm-started from the previous solution; frames with no finite target hold.

A source whose hand side differs from the robot's is mirrored through the plane x = 0 first
(`mirrored`): a left hand follows the mirror image of a right-hand demonstration. Results are
cached on disk per (source keypoints, hand and its version, retargeter version, settings).
"""

from __future__ import annotations

import contextlib
import hashlib
import time
from dataclasses import dataclass, replace
from pathlib import Path

import mujoco
import numpy as np
from scipy.optimize import least_squares

from dexbench.assets.hands.spec import MANO_TIPS, MANO_WRIST, HandSpec
from dexbench.errors import ReferenceFormatError
from dexbench.geometry import mj_quat_to_mat
from dexbench.references.reference import Reference

RETARGET_VERSION = 1
TIP_WEIGHT = 1.0
WRIST_WEIGHT = 0.25
AUX_WEIGHT = 0.1
ALPHA = 1e-4
PENETRATION_WEIGHT = 10.0
MAX_NFEV = 60
#: MANO indices of the six keypoints of the DexYCB-derived Adroit data (palm, five fingertips).
ADROIT_DATA_MANO = (MANO_WRIST, *MANO_TIPS)


@dataclass
class RetargetResult:
    """Joint trajectory (T, nq) in ``HandSpec.joints`` order, tracked keypoints (T, M, 3) in world
    (m), per-fingertip error (T, M−1) in m (NaN where the target is unknown), solve time (s)."""

    qpos: np.ndarray
    keypoints: np.ndarray
    tip_error: np.ndarray
    seconds: float


def source_keypoints(ref: Reference, side: str | None = None) -> tuple[np.ndarray, str]:
    """The reference's demonstration keypoints as a (T, 21, 3) MANO array and its hand side.

    Human keypoints of ``side`` (or the first hand) are preferred; otherwise the DexYCB-derived
    Adroit keypoints (palm + fingertips) fill the wrist and tip rows. Unknown rows are NaN.
    """
    if ref.H:
        sides = list(ref.hand_sides)
        h = sides.index(side) if side in sides else 0
        kp = np.asarray(ref.human_keypoints[:, h], dtype=float)
        out_side = sides[h]
    elif "adroit" in ref.robot_keypoints:
        rk = ref.robot_keypoints["adroit"]
        kp = np.full((ref.T, 21, 3), np.nan)
        kp[:, list(ADROIT_DATA_MANO)] = rk[:, : len(ADROIT_DATA_MANO)]
        out_side = "right"
    else:
        raise ReferenceFormatError(
            f"reference {ref.meta.get('name', '')!r} has neither human nor Adroit keypoints: it can "
            "only be used with the hand it was recorded for (adroit)"
        )
    if not np.isfinite(kp).any():
        raise ReferenceFormatError(
            f"reference {ref.meta.get('name', '')!r}: every hand keypoint is NaN, nothing to "
            "retarget: re-import it with hand annotations or use a reference that has them"
        )
    return kp, out_side


def mirrored(ref: Reference) -> Reference:
    """The reference reflected through the plane x = 0 (objects, keypoints; sides swapped).

    Rotations reflect as R' = M R M with M = diag(−1, 1, 1), i.e. (w, x, y, z) → (w, x, −y, −z).
    Object meshes are not mirrored: for chiral objects the mirrored task is an approximation.
    Cached robot joint trajectories are dropped (they belong to the unmirrored motion).
    """
    flip = np.array([-1.0, 1.0, 1.0])
    swap = {"right": "left", "left": "right"}
    if ref.H:
        human, sides = ref.human_keypoints * flip, tuple(swap[s] for s in ref.hand_sides)
    else:  # the Adroit data's palm + fingertips become a (mirrored) partial human hand
        kp, side = source_keypoints(ref)
        human, sides = (kp * flip)[:, None], (swap[side],)
    return replace(
        ref.copy(),
        object_pos=ref.object_pos * flip,
        object_quat=ref.object_quat * np.array([1.0, 1.0, -1.0, -1.0]),
        hand_sides=sides,
        human_keypoints=human,
        robot_qpos={},
        robot_keypoints={},
        contacts=None,
        meta={**ref.meta, "mirrored": True},
    )


class Retargeter:
    """Solves the keypoint objective for one hand (see the module docstring)."""

    def __init__(self, hand: HandSpec, alpha: float = ALPHA, penetration: bool = False) -> None:
        from dexbench.assets.scene import build_scene

        self.hand, self.alpha, self.penetration = hand, alpha, penetration
        self.model, self.index = build_scene(hand, [])
        self.data = mujoco.MjData(self.model)
        m, idx = self.model, self.index
        joints = list(hand.joints)
        free = [j for j in joints if j not in hand.couplings]
        self.free = free
        # q = C x: coupled joints follow their driver.
        C = np.zeros((len(joints), len(free)))
        for r, j in enumerate(joints):
            driver, ratio = hand.couplings.get(j, (j, 1.0))
            C[r, free.index(driver)] = ratio
        self.C = C
        jid = [m.joint(j).id for j in joints]
        lo = np.where(m.jnt_limited[jid], m.jnt_range[jid, 0], -np.inf)
        hi = np.where(m.jnt_limited[jid], m.jnt_range[jid, 1], np.inf)
        fidx = [joints.index(j) for j in free]
        self.lo, self.hi = lo[fidx], hi[fidx]
        self.home = np.clip(np.asarray(hand.home_qpos, float)[fidx], self.lo, self.hi)
        self.sites = np.concatenate([idx.keypoint_site, idx.aux_site]).astype(int)
        kps = hand.keypoints + hand.aux_keypoints
        self.mano = [kp.mano for kp in kps]
        n_track = len(hand.keypoints)
        self.weights = np.array([WRIST_WEIGHT if i == 0 else TIP_WEIGHT if i < n_track else AUX_WEIGHT
                                 for i in range(len(kps))])
        self.n_track = n_track
        self._jac = np.zeros((3, m.nv))

    # ------------------------------------------------------------------ kinematics
    def _fk(self, x: np.ndarray) -> None:
        d = self.data
        d.qpos[self.index.robot_qpos] = self.C @ x
        mujoco.mj_kinematics(self.model, d)
        mujoco.mj_comPos(self.model, d)

    def forward(self, qpos: np.ndarray) -> np.ndarray:
        """Tracked keypoints (T, M, 3) of a joint trajectory (T, nq)."""
        out = np.zeros((len(qpos), self.n_track, 3))
        for t, q in enumerate(qpos):
            self.data.qpos[self.index.robot_qpos] = q
            mujoco.mj_kinematics(self.model, self.data)
            out[t] = self.data.site_xpos[self.index.keypoint_site]
        return out

    def targets(self, source: np.ndarray) -> np.ndarray:
        """Per-frame targets (T, K, 3) of every robot keypoint from MANO source points (T, 21, 3)."""
        out = np.full((len(source), len(self.mano), 3), np.nan)
        for k, ids in enumerate(self.mano):
            pts = source[:, list(ids)]
            ok = np.isfinite(pts).all(axis=2)
            cnt = ok.sum(axis=1)
            total = np.where(ok[..., None], pts, 0.0).sum(axis=1)
            with np.errstate(invalid="ignore", divide="ignore"):
                out[:, k] = np.where(cnt[:, None] > 0, total / cnt[:, None], np.nan)
        return out

    # ------------------------------------------------------------------ one frame
    def _solve(self, x0: np.ndarray, target: np.ndarray, prev: np.ndarray, mask_vars=None,
               pieces=None) -> tuple[np.ndarray, float]:
        valid = np.isfinite(target).all(axis=1)
        ks = np.nonzero(valid)[0]
        sw = np.sqrt(self.weights[ks])[:, None]
        sa = np.sqrt(self.alpha)
        nv = len(x0)
        active = np.arange(nv) if mask_vars is None else np.asarray(mask_vars)
        dof = self.index.robot_dof

        def full(xa: np.ndarray) -> np.ndarray:
            x = x0.copy()
            x[active] = xa
            return x

        def residual(xa: np.ndarray) -> np.ndarray:
            x = full(xa)
            self._fk(x)
            p = self.data.site_xpos[self.sites[ks]]
            parts = [(sw * (p - target[ks])).ravel(), sa * (x - prev)[active]]
            if pieces is not None:
                parts.append(self._pen_residual(pieces)[0])
            return np.concatenate(parts)

        def jacobian(xa: np.ndarray) -> np.ndarray:
            x = full(xa)
            self._fk(x)
            rows = []
            for i, k in enumerate(ks):
                mujoco.mj_jacSite(self.model, self.data, self._jac, None, int(self.sites[k]))
                rows.append(sw[i, 0] * (self._jac[:, dof] @ self.C)[:, active])
            rows.append(sa * np.eye(nv)[active][:, active])
            if pieces is not None:
                rows.append(self._pen_residual(pieces)[1][:, active])
            return np.vstack(rows)

        lo, hi = self.lo[active], self.hi[active]
        start = np.clip(x0[active], lo + 1e-9, hi - 1e-9)
        sol = least_squares(residual, start, jac=jacobian, bounds=(lo, hi), method="trf",
                            max_nfev=MAX_NFEV, xtol=1e-8, ftol=1e-8)
        return full(sol.x), float(sol.cost)

    def _pen_residual(self, pieces) -> tuple[np.ndarray, np.ndarray]:
        """Penetration depth residuals (one per keypoint) and their Jacobian w.r.t. x."""
        d, dof = self.data, self.index.robot_dof
        sb = np.sqrt(PENETRATION_WEIGHT)
        res = np.zeros(len(self.sites))
        jac = np.zeros((len(self.sites), len(self.free)))
        for i, site in enumerate(self.sites):
            p = d.site_xpos[site]
            for normals, offsets in pieces:
                sd = normals @ p - offsets
                j = int(np.argmax(sd))
                if sd[j] < 0 and -sd[j] * sb > res[i]:
                    res[i] = -sd[j] * sb
                    mujoco.mj_jacSite(self.model, d, self._jac, None, int(site))
                    jac[i] = -sb * normals[j] @ (self._jac[:, dof] @ self.C)
        return res, jac

    def _initial(self, target: np.ndarray) -> np.ndarray:
        """Best frame-0 start: mount orientation from a small grid, fingers at home."""
        best, best_cost = self.home.copy(), np.inf
        mount = [i for i, j in enumerate(self.free) if j in self.hand.joints[:6]]
        rot = mount[3:6]
        grid = [(0.0, 0.0, 0.0)] + [(a, b, c) for a in (-1.57, 0.0, 1.57) for b in (-1.57, 0.0, 1.57)
                                    for c in (-1.57, 0.0, 1.57, 3.1) if (a, b, c) != (0, 0, 0)]
        for angles in grid:
            x0 = self.home.copy()
            if len(rot) == 3:
                x0[rot] = np.clip(angles, self.lo[rot], self.hi[rot])
            x, cost = self._solve(x0, target, x0, mask_vars=mount)
            if cost < best_cost:
                best, best_cost = x, cost
        return best

    # ------------------------------------------------------------------ trajectory
    def solve(self, source: np.ndarray, object_pieces=None) -> RetargetResult:
        """Retarget MANO source keypoints (T, 21, 3) (world, m, NaN = unknown).

        ``object_pieces``: per frame, a list of (normals (F, 3), offsets (F,)) half-spaces of the
        objects' convex pieces in world, used by the penetration term when enabled.
        """
        t0 = time.perf_counter()
        targets = self.targets(np.asarray(source, float))
        T = len(targets)
        xs = np.zeros((T, len(self.free)))
        first = next((t for t in range(T) if np.isfinite(targets[t]).all(axis=1).any()), None)
        if first is None:
            raise ReferenceFormatError("every keypoint target is NaN: nothing to retarget")
        x = self._initial(targets[first])
        for t in range(T):
            if np.isfinite(targets[t]).all(axis=1).any():
                pieces = object_pieces[t] if (self.penetration and object_pieces) else None
                x, _ = self._solve(x, targets[t], x, pieces=pieces)
            xs[t] = x
        qpos = xs @ self.C.T
        keypoints = self.forward(qpos)
        tip_err = np.linalg.norm(keypoints[:, 1:] - targets[:, 1 : self.n_track], axis=2)
        return RetargetResult(qpos, keypoints, tip_err, time.perf_counter() - t0)


def _digest(*arrays: np.ndarray) -> str:
    h = hashlib.sha256()
    for a in arrays:
        h.update(np.ascontiguousarray(a, dtype=np.float64).tobytes())
    return h.hexdigest()[:32]


def _digest32(a: np.ndarray) -> str:
    """Digest of an array at float32 precision: equal for inputs that differ by a few ulps."""
    return hashlib.sha256(np.ascontiguousarray(a, dtype=np.float32).tobytes()).hexdigest()[:32]


def retarget_reference(ref: Reference, hand: HandSpec, penetration: bool = False,
                       shipped_as: str | None = None) -> RetargetResult:
    """Retarget ``ref`` onto ``hand`` (mirrored first if the sides differ); cached on disk.

    The joint trajectory is rounded to float32 (keypoints follow by forward kinematics), which is
    how shipped trajectories are stored. ``shipped_as``: the name of a built-in reference's
    shipped trajectory (``retarget/<shipped_as>-<hand>.npz``, `dexbench.assets.shipped`), used
    when it was made from the same source keypoints (at float32 precision) and settings.
    """
    from dexbench.assets import shipped
    from dexbench.assets.cache import build_once

    source, _ = source_keypoints(ref, hand.side)
    settings = _settings(hand)
    if shipped_as is not None and not penetration:
        path = shipped.lookup(shipped_retarget_name(shipped_as, hand.name),
                              _shipped_key(settings, source))
        if path is not None:
            with np.load(path, allow_pickle=False) as z:
                return _finish(hand, source, z["qpos"], 0.0)
    key = {**settings, "source": _digest(source),
           "objects": _digest(ref.object_pos, ref.object_quat) if penetration else None,
           "mujoco": mujoco.__version__}

    def build(folder: Path) -> dict:
        pieces = _object_pieces(ref) if penetration else None
        res = Retargeter(hand, penetration=penetration).solve(source, pieces)
        np.savez(folder / "retarget.npz", qpos=res.qpos.astype(np.float32), seconds=res.seconds)
        return {"hand": hand.name, "frames": len(res.qpos), "seconds": res.seconds}

    entry, _ = build_once("retarget", key, build)
    with np.load(entry / "retarget.npz", allow_pickle=False) as z:
        qpos32, seconds = z["qpos"], float(z["seconds"])
    if shipped_as is not None and _RECORDERS:
        _RECORDERS[-1](shipped_as, hand, ref, qpos32)
    return _finish(hand, source, qpos32, seconds)


#: Callbacks ``(shipped_as, hand, ref, qpos32)`` told of every built-in trajectory computed here
#: (the shipped-data builder, `dexbench.tasks.ship`, records them).
_RECORDERS: list = []


@contextlib.contextmanager
def recording(callback):
    """Within the block, ``callback`` sees every built-in trajectory not served from shipped data."""
    _RECORDERS.append(callback)
    try:
        yield
    finally:
        _RECORDERS.remove(callback)


def shipped_retarget_name(shipped_as: str, hand: str) -> str:
    """The shipped file of a built-in reference's trajectory for ``hand``."""
    return f"retarget/{shipped_as}-{hand}.npz"


def _settings(hand: HandSpec) -> dict:
    """The retargeter settings a trajectory depends on (part of every cache and shipped key)."""
    return {"kind": "retarget", "version": RETARGET_VERSION, "hand": hand.name,
            "hand_version": hand.version, "alpha": ALPHA,
            "weights": (TIP_WEIGHT, WRIST_WEIGHT, AUX_WEIGHT)}


def _shipped_key(settings: dict, source: np.ndarray) -> dict:
    return {**settings, "source32": _digest32(source)}


def shipped_retarget_key(ref: Reference, hand: HandSpec) -> dict:
    """What a shipped trajectory was made from (the builder writes it beside the file; the lookup
    in `retarget_reference` asks for the same key)."""
    return _shipped_key(_settings(hand), source_keypoints(ref, hand.side)[0])


def _finish(hand: HandSpec, source: np.ndarray, qpos32: np.ndarray, seconds: float) -> RetargetResult:
    """A result from a float32 joint trajectory: keypoints by forward kinematics, tip errors."""
    rt = _retargeter(hand)
    qpos = np.asarray(qpos32, dtype=np.float32).astype(np.float64)
    keypoints = rt.forward(qpos)
    targets = rt.targets(np.asarray(source, float))
    tip_err = np.linalg.norm(keypoints[:, 1:] - targets[:, 1 : rt.n_track], axis=2)
    return RetargetResult(qpos, keypoints, tip_err, seconds)


_RETARGETERS: dict[tuple[str, int], Retargeter] = {}


def _retargeter(hand: HandSpec) -> Retargeter:
    """One `Retargeter` per hand (name, version) in this process (its model is built once)."""
    key = (hand.name, hand.version)
    if key not in _RETARGETERS:
        _RETARGETERS[key] = Retargeter(hand)
    return _RETARGETERS[key]


def _object_pieces(ref: Reference) -> list:
    """Per frame, the half-spaces of every object's convex collision pieces in world."""
    import trimesh

    from dexbench.assets.objects import load_object

    local = []
    for oid in ref.object_ids:
        for path in load_object(oid).collision_meshes:
            hull = trimesh.load(str(path), force="mesh").convex_hull
            n = np.asarray(hull.face_normals)
            local.append((n, np.einsum("ij,ij->i", n, hull.triangles[:, 0])))
    out = []
    for t in range(ref.T):
        frame = []
        k = 0
        for o, oid in enumerate(ref.object_ids):
            R, p = mj_quat_to_mat(ref.object_quat[t, o]), ref.object_pos[t, o]
            for _ in load_object(oid).collision_meshes:
                n, off = local[k]
                nw = n @ R.T
                frame.append((nw, off + nw @ p))
                k += 1
        out.append(frame)
    return out


def for_hand(ref: Reference, hand: HandSpec, shipped_as: str | None = None) -> Reference:
    """``ref`` with ``robot_qpos`` / ``robot_keypoints`` for ``hand`` (retargeted when missing).

    A demonstration of the other side is mirrored first (the returned reference is the mirrored
    one, so objects and goals match what the hand does). ``shipped_as``: see `retarget_reference`.
    """
    if hand.name in ref.robot_qpos and hand.name in ref.robot_keypoints:
        return ref
    if hand.parts:  # two hands: each follows the demonstration hand of its side
        results = [retarget_reference(ref, part, shipped_as=shipped_as) for part in hand.parts]
        out = ref.copy()
        out.robot_qpos = {**out.robot_qpos, hand.name: np.concatenate([r.qpos for r in results], 1)}
        out.robot_keypoints = {**out.robot_keypoints,
                               hand.name: np.concatenate([r.keypoints for r in results], 1)}
        return out
    _, side = source_keypoints(ref, hand.side)
    if side != hand.side:
        from dexbench.assets.hands.adroit import MIRROR_OF

        twin = MIRROR_OF.get(hand.name)
        flipped = mirrored(ref)
        if twin in ref.robot_qpos and twin in ref.robot_keypoints:
            # ``hand`` is the exact mirror image of ``twin`` (FK(hand, q) = S · FK(twin, q)): the
            # twin's own joint trajectory reproduces the mirrored demonstration, no solve needed.
            flipped.robot_qpos = {hand.name: ref.robot_qpos[twin].copy()}
            flipped.robot_keypoints = {hand.name: ref.robot_keypoints[twin] * np.array([-1.0, 1, 1])}
            return flipped
        ref = flipped
    res = retarget_reference(ref, hand, shipped_as=shipped_as)
    out = ref.copy()
    out.robot_qpos = {**out.robot_qpos, hand.name: res.qpos}
    out.robot_keypoints = {**out.robot_keypoints, hand.name: res.keypoints}
    return out


# ---------------------------------------------------------------------------- quality report
def quality_report(hands: list[str], source: str = "dexycb", limit: int | None = None) -> dict:
    """Fingertip error after retargeting (mm: mean, p95) and solve time per frame (ms), per hand,
    over every reference of ``source`` (or ``limit`` evenly spread ones); cached, so an
    interrupted report resumes."""
    from dexbench.assets.hands import get_hand
    from dexbench.references import library

    entries = [e for e in library.discover() if e.source == source]
    if limit is not None:  # an evenly spread sample
        entries = entries[:: max(1, len(entries) // limit)][:limit]
    out = {}
    for name in hands:
        hand = get_hand(name)
        errors, seconds, frames, per_ref = [], 0.0, 0, {}
        for entry in entries:
            ref = library.load(entry)
            _, side = source_keypoints(ref, hand.side)
            res = retarget_reference(mirrored(ref) if side != hand.side else ref, hand)
            errors.append(res.tip_error)
            seconds += res.seconds
            frames += len(res.qpos)
            per_ref[f"{entry.object}-{entry.name}"] = float(np.nanmean(res.tip_error) * 1000)
        err = np.concatenate(errors) * 1000 if errors else np.zeros((0, 1))
        out[name] = {
            "references": len(entries), "frames": frames, "fingers": list(hand.fingers),
            "tip_error_mean_mm": float(np.nanmean(err)) if err.size else None,
            "tip_error_p95_mm": float(np.nanpercentile(err, 95)) if err.size else None,
            "per_finger_mean_mm": np.nanmean(err, axis=0).round(2).tolist() if err.size else [],
            "ms_per_frame": 1000 * seconds / max(frames, 1),
            "worst_references_mm": dict(sorted(per_ref.items(), key=lambda kv: -kv[1])[:5]),
        }
    return out


def main(argv: list[str] | None = None) -> None:
    import argparse
    import json

    from dexbench.task_id import DEXTEROUS_HANDS

    parser = argparse.ArgumentParser(description="retargeting quality over a reference source")
    parser.add_argument("--hands", nargs="*", default=list(DEXTEROUS_HANDS))
    parser.add_argument("--source", default="dexycb")
    parser.add_argument("--limit", type=int, default=None)
    parser.add_argument("--json", default=None)
    args = parser.parse_args(argv)
    report = {}
    for hand in args.hands:  # one hand at a time, so partial results are written as they come
        report.update(quality_report([hand], args.source, args.limit))
        print(hand, json.dumps(report[hand]), flush=True)
        if args.json:
            Path(args.json).write_text(json.dumps(report, indent=1) + "\n")


if __name__ == "__main__":
    main()
