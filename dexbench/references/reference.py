"""The DexBench reference: one demonstration in the on-disk format of SPEC §3.

Frames and units: positions in metres in the world frame (z up, table top z = 0), quaternions
MuJoCo order (w, x, y, z), time in seconds, one frame per control step (``fps``, 40 Hz default).
`Reference.validate` (which ``load`` runs; `dexbench.references.validation`) refuses non-finite
values (NaN marks an unknown keypoint) and positions or keypoints beyond `MAX_COORD_M` (other
units, or corrupt).

On disk a reference is one ``.npz`` written without pickle (`dexbench.references.npz`): strings
as numpy unicode arrays, ``meta`` as a JSON string, per-hand robot arrays as ``robot_qpos/<hand>``,
``robot_keypoints/<hand>`` and optionally ``robot_ctrl/<hand>``; optional joint trajectories of an
articulated object as ``object_joints/<joint>``; optional contacts as ``contacts_frame``,
``contacts_object``, ``contacts_point`` and ``contacts_normal``, an optional strictly increasing
``times`` array.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from dexbench.errors import ReferenceFormatError
from dexbench.references._io import read_npz  # noqa: F401 (re-exported)
from dexbench.references.npz import REQUIRED_KEYS  # noqa: F401 (re-exported)
from dexbench.references.npz import from_arrays as _from_arrays
from dexbench.references.npz import load as _load
from dexbench.references.npz import save as _save
from dexbench.references.npz import to_arrays as _to_arrays
from dexbench.references.validation import (  # noqa: F401 (re-exported)
    CONTACT_KEYS,
    FORMAT_VERSION,
    HAND_SIDES,
    MAX_COORD_M,
    N_HUMAN_KEYPOINTS,
    QUAT_NORM_TOL,
    SUPPORTED_FORMAT_VERSIONS,
)
from dexbench.references.validation import validate as _validate
from dexbench.timing import FPS

DEFAULT_FPS = FPS  # Hz, the control rate


def _empty_keypoints() -> np.ndarray:
    return np.zeros((0, 0, N_HUMAN_KEYPOINTS, 3))


@dataclass(eq=False)
class Reference:
    """One demonstration (SPEC §3). Arrays are float64; positions in m (world), quats wxyz.

    ``human_keypoints`` left at its default becomes (T, 0, 21, 3) (no human hands).
    ``frame_times`` (s, optional) is stored as ``times``; without it frame i is at i / fps.
    Use ``validate`` (``load`` does) before trusting a reference built by hand.
    """

    object_ids: tuple[str, ...]
    object_pos: np.ndarray
    object_quat: np.ndarray
    fps: float = DEFAULT_FPS
    hand_sides: tuple[str, ...] = ()
    human_keypoints: np.ndarray = field(default_factory=_empty_keypoints)
    robot_qpos: dict[str, np.ndarray] = field(default_factory=dict)
    robot_keypoints: dict[str, np.ndarray] = field(default_factory=dict)
    #: optional (T, nu) actuator controls (the model's units, action order) that produced this
    #: motion in DexBench's physics: frame k + 1 is the control held during step k, frame 0 the
    #: start hold. Certified references carry them; replay then commands exactly these.
    robot_ctrl: dict[str, np.ndarray] = field(default_factory=dict)
    pregrasp_step: int = 0
    meta: dict[str, Any] = field(default_factory=dict)
    format_version: int = FORMAT_VERSION
    contacts: dict[str, np.ndarray] | None = None
    frame_times: np.ndarray | None = None
    #: optional (T,) joint positions (rad for hinges, m for slides) of object 0's own joints, by the
    #: joint's name in the object's MJCF (an articulated object: TCDM's door, ``door_hinge`` and
    #: ``latch``); empty for free rigid objects, and then not written (their files are unchanged).
    object_joints: dict[str, np.ndarray] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if isinstance(self.object_ids, str):
            self.object_ids = (self.object_ids,)
        self.object_ids = tuple(str(s) for s in self.object_ids)
        if isinstance(self.hand_sides, str):
            self.hand_sides = (self.hand_sides,)
        self.hand_sides = tuple(str(s) for s in self.hand_sides)
        self.object_pos = np.asarray(self.object_pos, dtype=np.float64)
        self.object_quat = np.asarray(self.object_quat, dtype=np.float64)
        kp = np.asarray(self.human_keypoints, dtype=np.float64)
        if kp.size == 0 and not self.hand_sides and kp.ndim == 4 and kp.shape[1] == 0:
            kp = np.zeros((self.object_pos.shape[0] if self.object_pos.ndim else 0, 0,
                           N_HUMAN_KEYPOINTS, 3))
        self.human_keypoints = kp
        self.robot_qpos = {str(k): np.asarray(v, dtype=np.float64)
                           for k, v in self.robot_qpos.items()}
        self.robot_keypoints = {str(k): np.asarray(v, dtype=np.float64)
                                for k, v in self.robot_keypoints.items()}
        self.robot_ctrl = {str(k): np.asarray(v, dtype=np.float64)
                           for k, v in self.robot_ctrl.items()}
        self.object_joints = {str(k): np.asarray(v, dtype=np.float64)
                              for k, v in self.object_joints.items()}
        self.meta = dict(self.meta)
        if self.contacts is not None:
            self.contacts = {str(k): np.asarray(v) for k, v in self.contacts.items()}
        if self.frame_times is not None:
            self.frame_times = np.asarray(self.frame_times, dtype=np.float64)

    # ------------------------------------------------------------------ properties
    @property
    def T(self) -> int:  # noqa: N802 - the SPEC's name
        """Number of frames."""
        return int(self.object_pos.shape[0])

    @property
    def K(self) -> int:  # noqa: N802 - the SPEC's name
        """Number of objects."""
        return len(self.object_ids)

    @property
    def H(self) -> int:  # noqa: N802 - the SPEC's name
        """Number of human hands."""
        return len(self.hand_sides)

    @property
    def times(self) -> np.ndarray:
        """Frame times (s), shape (T,): ``frame_times`` if given, else arange(T) / fps."""
        if self.frame_times is not None:
            return self.frame_times
        return np.arange(self.T, dtype=np.float64) / float(self.fps)

    @property
    def duration(self) -> float:
        """Duration (s) = T / fps (each frame lasts one control step)."""
        return self.T / float(self.fps)

    @property
    def hands(self) -> tuple[str, ...]:
        """Robot hands with cached data (keys of ``robot_qpos`` and ``robot_keypoints``)."""
        return tuple(dict.fromkeys([*self.robot_qpos, *self.robot_keypoints]))

    # ------------------------------------------------------------------ validation
    def validate(self, source: str = "<memory>") -> Reference:
        """Check the SPEC §3 invariants (`dexbench.references.validation`); raise
        ReferenceFormatError naming ``source`` and the field.

        Returns ``self`` so that it chains.
        """
        return _validate(self, source)

    # ------------------------------------------------------------------ transforms
    def copy(self) -> Reference:
        """A deep copy (arrays copied)."""
        return dataclasses.replace(
            self,
            object_pos=self.object_pos.copy(),
            object_quat=self.object_quat.copy(),
            human_keypoints=self.human_keypoints.copy(),
            robot_qpos={k: v.copy() for k, v in self.robot_qpos.items()},
            robot_keypoints={k: v.copy() for k, v in self.robot_keypoints.items()},
            robot_ctrl={k: v.copy() for k, v in self.robot_ctrl.items()},
            object_joints={k: v.copy() for k, v in self.object_joints.items()},
            meta=json.loads(json.dumps(self.meta)),
            contacts=None if self.contacts is None
            else {k: v.copy() for k, v in self.contacts.items()},
            frame_times=None if self.frame_times is None else self.frame_times.copy(),
        )

    def normalize_quats(self, source: str = "<memory>") -> Reference:
        """A copy with unit ``object_quat`` (for importers); a zero/non-finite quat raises."""
        q = self.object_quat
        n = np.linalg.norm(q, axis=-1, keepdims=True)
        if not (np.isfinite(n).all() and (n > 1e-9).all()):
            raise ReferenceFormatError(
                f"{source}: object_quat has a zero or non-finite quaternion; "
                "fix the source poses before import"
            )
        out = self.copy()
        out.object_quat = q / n
        return out

    def slice(self, start: int | None = None, stop: int | None = None) -> Reference:
        """Frames [start, stop) (Python slice semantics), as a new reference.

        ``pregrasp_step`` is shifted and clipped into the slice; contacts outside are dropped.
        """
        idx = range(self.T)[slice(start, stop)]
        if len(idx) == 0:
            raise ReferenceFormatError(
                f"<memory>: slice({start}, {stop}) of a {self.T}-frame reference is empty; "
                "choose start < stop within the reference"
            )
        a, b = idx.start, idx.stop
        out = self.copy()
        out.object_pos = out.object_pos[a:b]
        out.object_quat = out.object_quat[a:b]
        out.human_keypoints = out.human_keypoints[a:b]
        out.robot_qpos = {k: v[a:b] for k, v in out.robot_qpos.items()}
        out.robot_keypoints = {k: v[a:b] for k, v in out.robot_keypoints.items()}
        out.robot_ctrl = {k: v[a:b] for k, v in out.robot_ctrl.items()}
        out.object_joints = {k: v[a:b] for k, v in out.object_joints.items()}
        out.pregrasp_step = int(min(max(int(self.pregrasp_step) - a, 0), b - a - 1))
        if out.frame_times is not None:
            out.frame_times = out.frame_times[a:b]
        if out.contacts is not None:
            keep = (out.contacts["frame"] >= a) & (out.contacts["frame"] < b)
            out.contacts = {k: v[keep] for k, v in out.contacts.items()}
            out.contacts["frame"] = out.contacts["frame"] - a
        return out

    def resample(self, fps_out: float) -> Reference:
        """See :func:`resample`."""
        return resample(self, fps_out)

    def equals(self, other: Reference) -> bool:
        """Exact equality of every field (NaN equal to NaN)."""

        def same(a: np.ndarray, b: np.ndarray) -> bool:
            a, b = np.asarray(a), np.asarray(b)
            if a.shape != b.shape:
                return False
            if a.dtype.kind in "fc" and b.dtype.kind in "fc":
                return bool(np.array_equal(a, b, equal_nan=True))
            return bool(np.array_equal(a, b))

        def same_dict(a: dict | None, b: dict | None) -> bool:
            if a is None or b is None:
                return a is b
            return a.keys() == b.keys() and all(same(a[k], b[k]) for k in a)

        return (
            self.object_ids == other.object_ids
            and float(self.fps) == float(other.fps)
            and self.hand_sides == other.hand_sides
            and same(self.object_pos, other.object_pos)
            and same(self.object_quat, other.object_quat)
            and same(self.human_keypoints, other.human_keypoints)
            and same_dict(self.robot_qpos, other.robot_qpos)
            and same_dict(self.robot_keypoints, other.robot_keypoints)
            and same_dict(self.robot_ctrl, other.robot_ctrl)
            and same_dict(self.object_joints, other.object_joints)
            and int(self.pregrasp_step) == int(other.pregrasp_step)
            and self.meta == other.meta
            and int(self.format_version) == int(other.format_version)
            and same_dict(self.contacts, other.contacts)
            and ((self.frame_times is None and other.frame_times is None)
                 or (self.frame_times is not None and other.frame_times is not None
                     and same(self.frame_times, other.frame_times)))
        )

    # ------------------------------------------------------------------ io
    def to_arrays(self) -> dict[str, np.ndarray]:
        """The npz key → array mapping written by ``save`` (no object arrays)."""
        return _to_arrays(self)

    def save(self, path: str | os.PathLike[str]) -> Path:
        """Validate, then write a compressed ``.npz`` atomically (no pickle). Returns the path."""
        return _save(self, path)

    @classmethod
    def from_arrays(cls, data: dict[str, np.ndarray], source: str = "<memory>") -> Reference:
        """Build and validate a reference from npz-style arrays (see ``to_arrays``)."""
        return _from_arrays(cls, data, source)

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> Reference:
        """Read and validate a reference ``.npz`` (``allow_pickle=False``)."""
        return _load(cls, path)


# ---------------------------------------------------------------------- resampling
def _interp_index(t_in: np.ndarray, t_out: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    i = np.clip(np.searchsorted(t_in, t_out, side="right") - 1, 0, len(t_in) - 2)
    w = (t_out - t_in[i]) / (t_in[i + 1] - t_in[i])
    return i, np.clip(w, 0.0, 1.0)


def _lerp(arr: np.ndarray, i: np.ndarray, w: np.ndarray) -> np.ndarray:
    wb = w.reshape((-1,) + (1,) * (arr.ndim - 1))
    a, b = arr[i], arr[i + 1]
    out = a * (1.0 - wb) + b * wb
    # exact hits keep the sample (and do not spread a neighbour's NaN)
    out = np.where(wb == 0.0, a, out)
    return np.where(wb == 1.0, b, out)


def resample(ref: Reference, fps_out: float) -> Reference:
    """Resample to ``fps_out`` Hz over the same time span [t_0, t_last].

    Linear for positions, keypoints, qpos and object joints; slerp (scipy) for quaternions. Output
    frame j is at t_0 + j / fps_out. ``pregrasp_step`` maps by time to the last output frame at or before it;
    contact frames map to the nearest output frame. ``frame_times`` is dropped (uniform output).
    """
    from scipy.spatial.transform import Rotation, Slerp

    fps_out = float(fps_out)
    if not (math.isfinite(fps_out) and fps_out > 0):
        raise ReferenceFormatError(f"<memory>: fps_out is {fps_out!r}; give a rate > 0 in Hz")
    ref.validate()
    t_in = ref.times
    t0 = float(t_in[0])
    span = float(t_in[-1]) - t0
    n_out = int(math.floor(span * fps_out + 1e-9)) + 1
    t_out = t0 + np.arange(n_out, dtype=np.float64) / fps_out
    out = ref.copy()
    out.fps = fps_out
    out.frame_times = None
    if ref.T == 1:
        return out

    i, w = _interp_index(t_in, t_out)
    out.object_pos = _lerp(ref.object_pos, i, w)
    out.human_keypoints = _lerp(ref.human_keypoints, i, w)
    out.robot_qpos = {k: _lerp(v, i, w) for k, v in ref.robot_qpos.items()}
    out.robot_keypoints = {k: _lerp(v, i, w) for k, v in ref.robot_keypoints.items()}
    out.robot_ctrl = {}  # controls belong to their own physics steps: they do not resample
    out.object_joints = {k: _lerp(v, i, w) for k, v in ref.object_joints.items()}
    quats = np.empty((n_out, ref.K, 4))
    t_clip = np.clip(t_out, t_in[0], t_in[-1])
    for k in range(ref.K):
        q_in = ref.object_quat[:, k]
        slerp = Slerp(t_in, Rotation.from_quat(q_in, scalar_first=True))
        q = slerp(t_clip).as_quat(scalar_first=True)
        # keep the hemisphere of the earlier input sample (continuity with the source)
        sign = np.where(np.sum(q * q_in[i], axis=-1) < 0, -1.0, 1.0)
        quats[:, k] = q * sign[:, None]
    out.object_quat = quats

    t_p = float(t_in[int(ref.pregrasp_step)])
    out.pregrasp_step = int(min(max(math.floor((t_p - t0) * fps_out + 1e-9), 0), n_out - 1))
    if out.contacts is not None and len(out.contacts["frame"]):
        tf = t_in[out.contacts["frame"]]
        out.contacts["frame"] = np.clip(np.rint((tf - t0) * fps_out), 0, n_out - 1).astype(
            np.int64
        )
    return out
