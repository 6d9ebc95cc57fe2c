"""A `dexbench.references.Reference` on disk: one ``.npz`` written without pickle (SPEC §3).

Strings are numpy unicode arrays, ``meta`` a JSON string, the per-hand robot arrays
``robot_qpos/<hand>``, ``robot_keypoints/<hand>`` and optionally ``robot_ctrl/<hand>``; optional
``object_joints/<joint>`` (an articulated object's joint trajectories, only when there are any);
optional contacts ``contacts_frame``, ``contacts_object``, ``contacts_point`` and ``contacts_normal``, and an
optional strictly increasing ``times`` array. `to_arrays` / `save` write it (``Reference.save``),
`from_arrays` / `load` read and validate it (``Reference.load``): a key of the wrong kind is a
one-line `ReferenceFormatError` naming the file and the key.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import numpy as np

from dexbench.references._io import Fail, failer, read_npz
from dexbench.references.validation import CONTACT_KEYS, SUPPORTED_FORMAT_VERSIONS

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
_PER_HAND = ("robot_qpos", "robot_keypoints", "robot_ctrl")
_PER_NAME = (*_PER_HAND, "object_joints")  # the ``<kind>/<name>`` keys


# ---------------------------------------------------------------------- write
def to_arrays(ref: Any) -> dict[str, np.ndarray]:
    """The npz key → array mapping of ``ref`` (a `Reference`) that `save` writes (no object
    arrays)."""
    arrays: dict[str, np.ndarray] = {
        "format_version": np.asarray(int(ref.format_version), dtype=np.int64),
        "fps": np.asarray(float(ref.fps), dtype=np.float64),
        "object_ids": _str_array(ref.object_ids),
        "object_pos": ref.object_pos,
        "object_quat": ref.object_quat,
        "hand_sides": _str_array(ref.hand_sides),
        "human_keypoints": ref.human_keypoints,
        "pregrasp_step": np.asarray(int(ref.pregrasp_step), dtype=np.int64),
        "meta": np.asarray(json.dumps(ref.meta, sort_keys=True)),
    }
    for kind in _PER_NAME:
        for hand, a in getattr(ref, kind).items():
            arrays[f"{kind}/{hand}"] = a
    if ref.contacts is not None:
        for key in CONTACT_KEYS:
            arrays[f"contacts_{key}"] = np.asarray(ref.contacts[key])
    if ref.frame_times is not None:
        arrays["times"] = ref.frame_times
    return arrays


def save(ref: Any, path: str | os.PathLike[str]) -> Path:
    """Validate ``ref``, then write it as a compressed ``.npz`` atomically (no pickle)."""
    path = Path(path)
    ref.validate(source=str(path))
    arrays = to_arrays(ref)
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


def _str_array(items: tuple[str, ...]) -> np.ndarray:
    return np.array(list(items), dtype=str) if items else np.zeros((0,), dtype="<U1")


# ---------------------------------------------------------------------- read
class _Arrays:
    """The arrays of one file, read by kind (each wrong kind a one-line failure)."""

    def __init__(self, data: dict[str, np.ndarray], fail: Fail) -> None:
        self.data, self.fail = data, fail

    def scalar(self, key: str, kinds: str) -> Any:
        a = self.data[key]
        if a.shape != () or a.dtype.kind not in kinds:
            self.fail(key, f"has shape {a.shape} dtype {a.dtype}, expected a scalar",
                      "re-import the reference")
        return a.item()

    def strings(self, key: str) -> tuple[str, ...]:
        a = self.data[key]
        if a.ndim != 1 or (a.size and a.dtype.kind != "U"):
            self.fail(key, f"has shape {a.shape} dtype {a.dtype}, expected a 1-D string array",
                      "re-import the reference")
        return tuple(str(s) for s in a)

    def numeric(self, key: str) -> np.ndarray:
        a = self.data[key]
        if a.dtype.kind not in "fiu":
            self.fail(key, f"has dtype {a.dtype}, expected numbers", "re-import the reference")
        return a


def _check_keys(data: dict[str, np.ndarray], fail: Fail) -> None:
    """A supported ``format_version`` (checked first: a newer file may lack the other keys),
    then every required key."""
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


def _meta(arrays: _Arrays) -> dict[str, Any]:
    meta_s = arrays.scalar("meta", "U")
    try:
        meta = json.loads(meta_s)
    except json.JSONDecodeError as exc:
        arrays.fail("meta", f"is not valid JSON ({exc.msg})", "re-import the reference")
    if not isinstance(meta, dict):
        arrays.fail("meta", "is not a JSON object", "re-import the reference")
    return meta


def _per_hand(arrays: _Arrays) -> dict[str, dict[str, np.ndarray]]:
    """``{"robot_qpos": {hand: array}, ..., "object_joints": {joint: array}}`` from the
    ``<kind>/<name>`` keys, in file order."""
    out: dict[str, dict[str, np.ndarray]] = {kind: {} for kind in _PER_NAME}
    for key in arrays.data:
        prefix, _, hand = key.partition("/")
        if prefix in out and hand:
            out[prefix][hand] = arrays.numeric(key)
    return out


def _contacts(arrays: _Arrays) -> dict[str, np.ndarray] | None:
    """The four contacts arrays, or None when the file has none."""
    present = [k for k in CONTACT_KEYS if f"contacts_{k}" in arrays.data]
    if not present:
        return None
    for k in CONTACT_KEYS:
        if k not in present:
            arrays.fail(f"contacts_{k}", "is missing while other contacts_* keys are present",
                        "store all four contacts arrays or none")
    return {k: arrays.numeric(f"contacts_{k}") for k in CONTACT_KEYS}


def from_arrays(cls: type, data: dict[str, np.ndarray], source: str = "<memory>") -> Any:
    """Build a ``cls`` (`Reference`) from npz-style arrays (see `to_arrays`) and validate it."""
    fail = failer(source)
    _check_keys(data, fail)
    arrays = _Arrays(data, fail)
    meta = _meta(arrays)
    hands = _per_hand(arrays)
    contacts = _contacts(arrays)
    ref = cls(
        object_ids=arrays.strings("object_ids"),
        object_pos=arrays.numeric("object_pos"),
        object_quat=arrays.numeric("object_quat"),
        fps=float(arrays.scalar("fps", "fiu")),
        hand_sides=arrays.strings("hand_sides"),
        human_keypoints=arrays.numeric("human_keypoints"),
        robot_qpos=hands["robot_qpos"],
        robot_keypoints=hands["robot_keypoints"],
        robot_ctrl=hands["robot_ctrl"],
        object_joints=hands["object_joints"],
        pregrasp_step=int(arrays.scalar("pregrasp_step", "iu")),
        meta=meta,
        format_version=int(arrays.scalar("format_version", "iu")),
        contacts=contacts,
        frame_times=arrays.numeric("times") if "times" in data else None,
    )
    return ref.validate(source=source)


def load(cls: type, path: str | os.PathLike[str]) -> Any:
    """Read and validate a reference ``.npz`` (``allow_pickle=False``) as a ``cls``."""
    return from_arrays(cls, read_npz(path), source=str(path))
