"""The DexBench reference: one demonstration in the on-disk format of SPEC §3.

Frames and units: positions in metres in the world frame (z up, table top z = 0), quaternions
MuJoCo order (w, x, y, z), time in seconds, one frame per control step (``fps``, 40 Hz default).
`Reference.validate` (which ``load`` runs) refuses non-finite values (NaN marks an unknown
keypoint) and positions or keypoints beyond `MAX_COORD_M` (other units, or corrupt).

On disk a reference is one ``.npz`` written without pickle: strings as numpy unicode arrays,
``meta`` as a JSON string, per-hand robot arrays as ``robot_qpos/<hand>``,
``robot_keypoints/<hand>`` and optionally ``robot_ctrl/<hand>``; optional contacts as
``contacts_frame``, ``contacts_object``,
``contacts_point`` and ``contacts_normal``, an optional strictly increasing ``times`` array.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import re
import zipfile
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NoReturn

import numpy as np

from dexbench.errors import ReferenceFormatError
from dexbench.timing import FPS

FORMAT_VERSION = 1
SUPPORTED_FORMAT_VERSIONS = (1,)
DEFAULT_FPS = FPS  # Hz, the control rate
HAND_SIDES = ("right", "left")
QUAT_NORM_TOL = 1e-3
#: The largest |coordinate| (m) of a position or keypoint: a scene is a table top, so a
#: reference beyond this is in other units or corrupt (positions x 1e30 would score E_o ~1e31 cm).
MAX_COORD_M = 10.0
N_HUMAN_KEYPOINTS = 21
CONTACT_KEYS = ("frame", "object", "point", "normal")

REQUIRED_KEYS = (
    "format_version",
    "fps",
    "object_ids",
    "object_pos",
    "object_quat",
    "hand_sides",
    "human_keypoints",
    "pregrasp_step",
    "meta",
)
_HAND_NAME = re.compile(r"^[A-Za-z0-9_]+$")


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
        """Check the SPEC §3 invariants; raise ReferenceFormatError naming ``source`` and the field.

        Returns ``self`` so that it chains.
        """

        def fail(fld: str, problem: str, fix: str) -> NoReturn:
            raise ReferenceFormatError(f"{source}: {fld} {problem}; {fix}")

        if not isinstance(self.format_version, (int, np.integer)) or isinstance(
            self.format_version, bool
        ) or int(self.format_version) not in SUPPORTED_FORMAT_VERSIONS:
            fail("format_version", f"is {self.format_version!r}, not one of "
                 f"{SUPPORTED_FORMAT_VERSIONS}", "upgrade dexbench or re-import the reference")
        try:
            fps = float(self.fps)
        except (TypeError, ValueError):
            fps = float("nan")
        if not (math.isfinite(fps) and fps > 0):
            fail("fps", f"is {self.fps!r}, must be a finite number > 0",
                 "set the control rate in Hz (DexBench default 40)")

        pos, quat = self.object_pos, self.object_quat
        if pos.ndim != 3 or pos.shape[2] != 3:
            fail("object_pos", f"has shape {pos.shape}, expected (T, K, 3)",
                 "store one xyz position per frame and object")
        T, K = pos.shape[0], self.K
        if T < 1:
            fail("object_pos", "has 0 frames", "a reference needs at least one frame")
        if K < 1:
            fail("object_ids", "is empty", "name at least one object, e.g. ycb/006_mustard_bottle")
        for i, oid in enumerate(self.object_ids):
            if not oid or any(c.isspace() for c in oid):
                fail("object_ids", f"entry {i} ({oid!r}) is empty or has white space",
                     "use canonical ids such as ycb/006_mustard_bottle")
        if pos.shape[1] != K:
            fail("object_pos", f"has K={pos.shape[1]} objects but object_ids has {K}",
                 "give one id per object column")
        if quat.shape != (T, K, 4):
            fail("object_quat", f"has shape {quat.shape}, expected (T, K, 4) = {(T, K, 4)}",
                 "store one wxyz quaternion per frame and object, same T and K as object_pos")
        for name, arr in (("object_pos", pos), ("object_quat", quat)):
            bad = ~np.isfinite(arr)
            if bad.any():
                frame = int(np.argwhere(bad)[0][0])
                fail(name, f"has NaN/inf (first at frame {frame})",
                     "fill or trim the missing frames before import")
        _check_bound("object_pos", pos, fail)
        norms = np.linalg.norm(quat, axis=-1)
        err = np.abs(norms - 1.0)
        if (err > QUAT_NORM_TOL).any():
            t, k = (int(x) for x in np.unravel_index(int(np.argmax(err)), err.shape))
            fail("object_quat", f"is not unit (norm {norms[t, k]:.6g} at frame {t}, object {k}; "
                 f"tolerance {QUAT_NORM_TOL:g})",
                 "call Reference.normalize_quats() in the importer")

        for i, side in enumerate(self.hand_sides):
            if side not in HAND_SIDES:
                fail("hand_sides", f"entry {i} is {side!r}, not one of {HAND_SIDES}",
                     "name each human hand 'right' or 'left'")
        if len(set(self.hand_sides)) != len(self.hand_sides):
            fail("hand_sides", f"repeats a side {self.hand_sides}", "list each hand once")
        H = self.H
        kp = self.human_keypoints
        if kp.shape != (T, H, N_HUMAN_KEYPOINTS, 3):
            fail("human_keypoints", f"has shape {kp.shape}, expected (T, H, 21, 3) = "
                 f"{(T, H, N_HUMAN_KEYPOINTS, 3)}", "one MANO 21-joint set per frame and hand "
                 "(use shape (T, 0, 21, 3) when there are no human hands)")
        if np.isinf(kp).any():
            fail("human_keypoints", "has inf", "use NaN for unknown keypoints")
        _check_bound("human_keypoints", kp, fail)

        for hand, q in self.robot_qpos.items():
            fld = f"robot_qpos/{hand}"
            if not _HAND_NAME.match(hand):
                fail(fld, "has a hand name outside [A-Za-z0-9_]", "rename the hand, e.g. 'adroit'")
            if q.ndim != 2 or q.shape[0] != T or q.shape[1] < 1:
                fail(fld, f"has shape {q.shape}, expected (T, nq) with T={T}",
                     "store one joint vector per frame (resample the retargeting to the reference)")
            bad = ~np.isfinite(q)
            if bad.any():
                fail(fld, f"has NaN/inf (first at frame {int(np.argwhere(bad)[0][0])})",
                     "re-run the retargeting or drop this hand's entry")
        for hand, kpr in self.robot_keypoints.items():
            fld = f"robot_keypoints/{hand}"
            if not _HAND_NAME.match(hand):
                fail(fld, "has a hand name outside [A-Za-z0-9_]", "rename the hand, e.g. 'adroit'")
            if kpr.ndim != 3 or kpr.shape[0] != T or kpr.shape[2] != 3:
                fail(fld, f"has shape {kpr.shape}, expected (T, M, 3) with T={T}",
                     "store palm + fingertip positions per frame")
            if np.isinf(kpr).any():
                fail(fld, "has inf", "use NaN for unknown keypoints")
            _check_bound(fld, kpr, fail)
        for hand, u in self.robot_ctrl.items():
            fld = f"robot_ctrl/{hand}"
            if not _HAND_NAME.match(hand):
                fail(fld, "has a hand name outside [A-Za-z0-9_]", "rename the hand, e.g. 'adroit'")
            if u.ndim != 2 or u.shape[0] != T or u.shape[1] < 1:
                fail(fld, f"has shape {u.shape}, expected (T, nu) with T={T}",
                     "store one control vector per frame")
            if not np.isfinite(u).all():
                fail(fld, "has NaN/inf", "re-certify the reference or drop this hand's entry")

        p = self.pregrasp_step
        if isinstance(p, bool) or not isinstance(p, (int, np.integer)):
            fail("pregrasp_step", f"is {p!r}, not an integer", "give a frame index")
        if not 0 <= int(p) <= T - 1:
            fail("pregrasp_step", f"is {p}, outside [0, T-1] = [0, {T - 1}]",
                 "clip it to the reference or re-import")

        if not isinstance(self.meta, dict):
            fail("meta", f"is a {type(self.meta).__name__}, not a dict", "store a JSON object")
        try:
            json.dumps(self.meta, allow_nan=False)
        except (TypeError, ValueError) as exc:
            fail("meta", f"is not JSON-serialisable ({exc})",
                 "keep only str/int/float/bool/None/list/dict values")

        if self.frame_times is not None:
            t = self.frame_times
            if t.shape != (T,):
                fail("times", f"has shape {t.shape}, expected (T,) = ({T},)", "one time per frame")
            if not np.isfinite(t).all():
                fail("times", "has NaN/inf", "drop the times array or fill it")
            if T > 1 and not (np.diff(t) > 0).all():
                i = int(np.argmax(~(np.diff(t) > 0)))
                fail("times", f"is not strictly increasing (frame {i + 1})",
                     "sort or de-duplicate frames, or resample to a uniform rate")

        if self.contacts is not None:
            self._validate_contacts(T, K, fail)
        return self

    def _validate_contacts(self, T: int, K: int, fail: Any) -> None:
        c = self.contacts or {}
        for key in CONTACT_KEYS:
            if key not in c:
                fail(f"contacts_{key}", "is missing", "give all of contacts_frame, "
                     "contacts_object, contacts_point, contacts_normal or none")
        extra = sorted(set(c) - set(CONTACT_KEYS))
        if extra:
            fail(f"contacts_{extra[0]}", "is not a contacts field",
                 f"use only {', '.join('contacts_' + k for k in CONTACT_KEYS)}")
        frame, obj, point, normal = (c[k] for k in CONTACT_KEYS)
        n = frame.shape[0] if frame.ndim == 1 else -1
        for key, arr, shape in (("frame", frame, (n,)), ("object", obj, (n,)),
                                ("point", point, (n, 3)), ("normal", normal, (n, 3))):
            if n < 0 or arr.shape != shape:
                want = shape if n >= 0 else "(N,)"
                fail(f"contacts_{key}", f"has shape {arr.shape}, expected {want}",
                     "store one row per contact (N rows in all four arrays)")
        for key, arr, hi in (("frame", frame, T), ("object", obj, K)):
            if n and (arr.dtype.kind not in "iu"):
                fail(f"contacts_{key}", f"has dtype {arr.dtype}, expected integers",
                     "store indices")
            if n and ((arr < 0).any() or (arr >= hi).any()):
                fail(f"contacts_{key}", f"has an index outside [0, {hi - 1}]",
                     "drop contacts outside the reference")
        for key, arr in (("point", point), ("normal", normal)):
            if not np.isfinite(arr).all():
                fail(f"contacts_{key}", "has NaN/inf", "drop those contacts")
        _check_bound("contacts_point", point, fail)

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
        arrays: dict[str, np.ndarray] = {
            "format_version": np.asarray(int(self.format_version), dtype=np.int64),
            "fps": np.asarray(float(self.fps), dtype=np.float64),
            "object_ids": _str_array(self.object_ids),
            "object_pos": self.object_pos,
            "object_quat": self.object_quat,
            "hand_sides": _str_array(self.hand_sides),
            "human_keypoints": self.human_keypoints,
            "pregrasp_step": np.asarray(int(self.pregrasp_step), dtype=np.int64),
            "meta": np.asarray(json.dumps(self.meta, sort_keys=True)),
        }
        for hand, q in self.robot_qpos.items():
            arrays[f"robot_qpos/{hand}"] = q
        for hand, kp in self.robot_keypoints.items():
            arrays[f"robot_keypoints/{hand}"] = kp
        for hand, u in self.robot_ctrl.items():
            arrays[f"robot_ctrl/{hand}"] = u
        if self.contacts is not None:
            for key in CONTACT_KEYS:
                arrays[f"contacts_{key}"] = np.asarray(self.contacts[key])
        if self.frame_times is not None:
            arrays["times"] = self.frame_times
        return arrays

    def save(self, path: str | os.PathLike[str]) -> Path:
        """Validate, then write a compressed ``.npz`` atomically (no pickle). Returns the path."""
        path = Path(path)
        self.validate(source=str(path))
        arrays = self.to_arrays()
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
        try:
            with open(tmp, "wb") as f:
                np.savez_compressed(f, allow_pickle=False, **arrays)
            os.replace(tmp, path)
        finally:
            if tmp.exists():
                tmp.unlink()
        return path

    @classmethod
    def from_arrays(cls, data: dict[str, np.ndarray], source: str = "<memory>") -> Reference:
        """Build and validate a reference from npz-style arrays (see ``to_arrays``)."""

        def fail(fld: str, problem: str, fix: str) -> NoReturn:
            raise ReferenceFormatError(f"{source}: {fld} {problem}; {fix}")

        if "format_version" in data:
            fv = data["format_version"]
            if fv.shape != () or fv.dtype.kind not in "iu":
                fail("format_version", f"is {fv!r}, not an integer scalar",
                     "re-import the reference")
            if int(fv) not in SUPPORTED_FORMAT_VERSIONS:
                fail("format_version", f"is {int(fv)}, not one of {SUPPORTED_FORMAT_VERSIONS}",
                     "upgrade dexbench or re-import the reference")
        for key in REQUIRED_KEYS:
            if key not in data:
                fail(key, "is missing (required key)", "re-import or re-download the reference")

        def scalar(key: str, kinds: str) -> Any:
            a = data[key]
            if a.shape != () or a.dtype.kind not in kinds:
                fail(key, f"has shape {a.shape} dtype {a.dtype}, expected a scalar",
                     "re-import the reference")
            return a.item()

        def strings(key: str) -> tuple[str, ...]:
            a = data[key]
            if a.ndim != 1 or (a.size and a.dtype.kind != "U"):
                fail(key, f"has shape {a.shape} dtype {a.dtype}, expected a 1-D string array",
                     "re-import the reference")
            return tuple(str(s) for s in a)

        def numeric(key: str) -> np.ndarray:
            a = data[key]
            if a.dtype.kind not in "fiu":
                fail(key, f"has dtype {a.dtype}, expected numbers", "re-import the reference")
            return a

        meta_s = scalar("meta", "U")
        try:
            meta = json.loads(meta_s)
        except json.JSONDecodeError as exc:
            fail("meta", f"is not valid JSON ({exc.msg})", "re-import the reference")
        if not isinstance(meta, dict):
            fail("meta", "is not a JSON object", "re-import the reference")

        robot_qpos: dict[str, np.ndarray] = {}
        robot_keypoints: dict[str, np.ndarray] = {}
        robot_ctrl: dict[str, np.ndarray] = {}
        for key in data:
            prefix, _, hand = key.partition("/")
            if prefix == "robot_qpos" and hand:
                robot_qpos[hand] = numeric(key)
            elif prefix == "robot_keypoints" and hand:
                robot_keypoints[hand] = numeric(key)
            elif prefix == "robot_ctrl" and hand:
                robot_ctrl[hand] = numeric(key)
        contacts = None
        present = [k for k in CONTACT_KEYS if f"contacts_{k}" in data]
        if present:
            for k in CONTACT_KEYS:
                if k not in present:
                    fail(f"contacts_{k}", "is missing while other contacts_* keys are present",
                         "store all four contacts arrays or none")
            contacts = {k: numeric(f"contacts_{k}") for k in CONTACT_KEYS}

        ref = cls(
            object_ids=strings("object_ids"),
            object_pos=numeric("object_pos"),
            object_quat=numeric("object_quat"),
            fps=float(scalar("fps", "fiu")),
            hand_sides=strings("hand_sides"),
            human_keypoints=numeric("human_keypoints"),
            robot_qpos=robot_qpos,
            robot_keypoints=robot_keypoints,
            robot_ctrl=robot_ctrl,
            pregrasp_step=int(scalar("pregrasp_step", "iu")),
            meta=meta,
            format_version=int(scalar("format_version", "iu")),
            contacts=contacts,
            frame_times=numeric("times") if "times" in data else None,
        )
        return ref.validate(source=source)

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> Reference:
        """Read and validate a reference ``.npz`` (``allow_pickle=False``)."""
        return cls.from_arrays(read_npz(path), source=str(path))


def read_npz(path: str | os.PathLike[str]) -> dict[str, np.ndarray]:
    """All arrays of an ``.npz`` (no pickle), or ReferenceFormatError if it cannot be read."""
    path = Path(path)
    if not path.is_file():
        raise ReferenceFormatError(
            f"{path}: no such reference file; check the path or re-import / re-download it"
        )
    cause = ""
    try:
        with open(path, "rb") as f:
            magic = f.read(4)
        if magic[:2] != b"PK":
            what = "a .npy array" if magic == b"\x93NUM" else (
                "an empty file" if not magic else f"starts with {magic!r}")
            raise ValueError(f"not a zip archive: {what}")
        data = np.load(path, allow_pickle=False)
        if not isinstance(data, np.lib.npyio.NpzFile):
            cause = "a .npy array, not an .npz archive"
        else:
            with data:
                return {k: data[k] for k in data.files}
    except (OSError, ValueError, EOFError, zipfile.BadZipFile, zlib.error, KeyError,
            NotImplementedError, RuntimeError) as exc:
        kind = "zlib.error" if isinstance(exc, zlib.error) else type(exc).__name__
        cause = f"{kind}: {exc}".splitlines()[0]
    raise ReferenceFormatError(
        f"{path}: not a readable reference .npz ({cause}); re-import or re-download it"
    )


def _check_bound(fld: str, arr: np.ndarray, fail: Any) -> None:
    """``fail`` when a (non-NaN) coordinate of ``arr`` is beyond `MAX_COORD_M`."""
    if arr.size == 0:
        return
    with np.errstate(invalid="ignore"):
        far = np.abs(arr) > MAX_COORD_M  # NaN compares False: unknown keypoints pass
    if far.any():
        where = tuple(int(i) for i in np.argwhere(far)[0])
        fail(fld, f"has a coordinate {float(arr[where]):.3g} m beyond +-{MAX_COORD_M:g} m (first at "
             f"index {list(where)})", "store metres in the world frame (table top z = 0)")


def _str_array(items: tuple[str, ...]) -> np.ndarray:
    return np.array(list(items), dtype=str) if items else np.zeros((0,), dtype="<U1")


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

    Linear for positions, keypoints and qpos; slerp (scipy) for quaternions. Output frame j is at
    t_0 + j / fps_out. ``pregrasp_step`` maps by time to the last output frame at or before it;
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
