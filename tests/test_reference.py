"""Reference type: round trip, validation errors, resample, slice (synthetic data only)."""

from __future__ import annotations

import json
import zipfile
from pathlib import Path

import numpy as np
import pytest

from dexbench.errors import ReferenceFormatError
from dexbench.references import Reference, resample


def quat_z(angle: np.ndarray | float) -> np.ndarray:
    """wxyz quaternion(s) of a rotation about world z by ``angle`` rad."""
    a = np.asarray(angle, dtype=np.float64)
    return np.stack([np.cos(a / 2), np.zeros_like(a), np.zeros_like(a), np.sin(a / 2)], axis=-1)


def make_ref(T: int = 12, K: int = 1, H: int = 1, contacts: bool = True) -> Reference:
    rng = np.random.default_rng(0)
    angles = np.linspace(0, 1.0, T)
    kp = rng.normal(size=(T, H, 21, 3))
    if H:
        kp[3, 0, 5] = np.nan  # unknown keypoint
    c = None
    if contacts:
        c = {
            "frame": np.array([4, 5, 5, 9], dtype=np.int64),
            "object": np.zeros(4, dtype=np.int64),
            "point": rng.normal(size=(4, 3)),
            "normal": rng.normal(size=(4, 3)),
        }
    return Reference(
        object_ids=tuple(f"ycb/00{k}_thing" for k in range(K)),
        object_pos=rng.normal(size=(T, K, 3)),
        object_quat=np.repeat(quat_z(angles)[:, None, :], K, axis=1),
        fps=40.0,
        hand_sides=("right", "left")[:H],
        human_keypoints=kp,
        robot_qpos={"adroit": rng.normal(size=(T, 30))},
        robot_keypoints={"adroit": rng.normal(size=(T, 6, 3))},
        pregrasp_step=4,
        meta={"source": "test", "subject": 1, "sequence": "x", "license": "MIT",
              "original_fps": 40, "notes": ""},
        contacts=c,
    )


def test_properties() -> None:
    ref = make_ref(T=10, K=2)
    assert (ref.T, ref.K, ref.H) == (10, 2, 1)
    assert ref.duration == pytest.approx(0.25)
    np.testing.assert_allclose(ref.times, np.arange(10) / 40.0)
    assert ref.validate() is ref


def test_default_human_keypoints_shape() -> None:
    ref = Reference(("ycb/x",), np.zeros((5, 1, 3)), np.tile([1.0, 0, 0, 0], (5, 1, 1)))
    assert ref.human_keypoints.shape == (5, 0, 21, 3)
    ref.validate()


@pytest.mark.parametrize("H", [0, 1, 2])
def test_round_trip(tmp_path: Path, H: int) -> None:
    ref = make_ref(H=H, contacts=H == 1)
    path = ref.save(tmp_path / "ref.npz")
    back = Reference.load(path)
    assert back.equals(ref)
    assert back.human_keypoints.shape == (ref.T, H, 21, 3)
    with np.load(path, allow_pickle=False) as data:  # no pickle needed
        assert "robot_qpos/adroit" in data.files and "robot_keypoints/adroit" in data.files
        assert data["object_ids"].dtype.kind == "U"
        assert json.loads(str(data["meta"]))["source"] == "test"


def test_round_trip_times(tmp_path: Path) -> None:
    ref = make_ref(contacts=False)
    ref.frame_times = np.cumsum(np.full(ref.T, 0.03))
    back = Reference.load(ref.save(tmp_path / "t.npz"))
    assert back.equals(ref)
    np.testing.assert_allclose(back.times, ref.frame_times)


def _assert_error(fn, *needles: str) -> str:
    with pytest.raises(ReferenceFormatError) as info:
        fn()
    msg = str(info.value)
    assert "\n" not in msg
    for needle in needles:
        assert needle in msg, (needle, msg)
    return msg


def _save_raw(path: Path, arrays: dict[str, np.ndarray]) -> Path:
    with open(path, "wb") as f:
        np.savez(f, **arrays)
    return path


def _mutated_file(tmp_path: Path, name: str, **changes: np.ndarray | None) -> Path:
    arrays = make_ref().to_arrays()
    for key, value in changes.items():
        key = key.replace("__", "/")
        if value is None:
            arrays.pop(key)
        else:
            arrays[key] = value
    return _save_raw(tmp_path / name, arrays)


@pytest.mark.parametrize(
    "field, change",
    [
        ("object_pos", {"object_pos": np.zeros((12, 1, 2))}),
        ("object_quat", {"object_quat": np.tile([1.0, 0, 0, 0], (11, 1, 1))}),
        ("object_pos", {"object_pos": np.zeros((12, 2, 3))}),  # K mismatch
        ("human_keypoints", {"human_keypoints": np.zeros((12, 1, 20, 3))}),
        ("robot_qpos/adroit", {"robot_qpos__adroit": np.zeros((11, 30))}),
        ("robot_keypoints/adroit", {"robot_keypoints__adroit": np.zeros((12, 6, 2))}),
        ("hand_sides", {"hand_sides": np.array(["middle"])}),
        ("fps", {"fps": np.asarray(0.0)}),
        ("fps", {"fps": np.asarray(-40.0)}),
        ("format_version", {"format_version": np.asarray(7)}),
        ("pregrasp_step", {"pregrasp_step": np.asarray(12)}),
        ("pregrasp_step", {"pregrasp_step": np.asarray(-1)}),
        ("times", {"times": np.array([0.0, 0.1, 0.1] + [0.2 + i for i in range(9)])}),
        ("contacts_frame", {"contacts_frame": np.array([4, 5, 5, 12])}),
        ("contacts_normal", {"contacts_normal": None}),
        ("meta", {"meta": np.asarray("{not json")}),
    ],
)
def test_validation_errors(tmp_path: Path, field: str, change: dict) -> None:
    path = _mutated_file(tmp_path, "bad_ref.npz", **change)
    _assert_error(lambda: Reference.load(path), "bad_ref.npz", field)


@pytest.mark.parametrize("key", ["object_pos", "robot_qpos/adroit"])
def test_nan_rejected(tmp_path: Path, key: str) -> None:
    arrays = make_ref().to_arrays()
    arr = arrays[key].copy()
    arr[3, 0] = np.nan
    arrays[key] = arr
    path = _save_raw(tmp_path / "nan_ref.npz", arrays)
    _assert_error(lambda: Reference.load(path), "nan_ref.npz", key, "NaN")


def test_inf_quat_rejected(tmp_path: Path) -> None:
    arrays = make_ref().to_arrays()
    q = arrays["object_quat"].copy()
    q[2, 0, 1] = np.inf
    arrays["object_quat"] = q
    path = _save_raw(tmp_path / "inf_ref.npz", arrays)
    _assert_error(lambda: Reference.load(path), "inf_ref.npz", "object_quat")


def test_non_unit_quaternion(tmp_path: Path) -> None:
    arrays = make_ref().to_arrays()
    arrays["object_quat"] = arrays["object_quat"] * 1.01
    path = _save_raw(tmp_path / "quat_ref.npz", arrays)
    msg = _assert_error(lambda: Reference.load(path), "quat_ref.npz", "object_quat", "unit")
    assert "normalize_quats" in msg
    # within tolerance is accepted; normalize_quats repairs larger errors
    ref = make_ref()
    ref.object_quat = ref.object_quat * (1 + 5e-4)
    ref.validate()
    ref.object_quat = ref.object_quat * 1.5
    fixed = ref.normalize_quats().validate()
    np.testing.assert_allclose(np.linalg.norm(fixed.object_quat, axis=-1), 1.0)


@pytest.mark.parametrize("key", ["object_pos", "object_ids", "meta", "pregrasp_step", "fps"])
def test_missing_key(tmp_path: Path, key: str) -> None:
    path = _mutated_file(tmp_path, "missing_ref.npz", **{key: None})
    _assert_error(lambda: Reference.load(path), "missing_ref.npz", key, "missing")


@pytest.mark.parametrize("keep", [0.5, 0.9, 0.98])
def test_truncated_file(tmp_path: Path, keep: float) -> None:
    path = make_ref().save(tmp_path / "cut_ref.npz")
    raw = path.read_bytes()
    path.write_bytes(raw[: int(len(raw) * keep)])
    _assert_error(lambda: Reference.load(path), "cut_ref.npz", "not a readable reference .npz",
                  "re-download")


def test_corrupt_member(tmp_path: Path) -> None:
    """Central directory intact but a member's compressed bytes garbled."""
    path = make_ref().save(tmp_path / "garbled_ref.npz")
    raw = bytearray(path.read_bytes())
    with zipfile.ZipFile(path) as zf:
        info = zf.getinfo("object_pos.npy")
    start = info.header_offset + 30 + len(info.filename) + 16
    raw[start:start + 64] = bytes(64)
    path.write_bytes(bytes(raw))
    _assert_error(lambda: Reference.load(path), "garbled_ref.npz", "not a readable reference")


def test_not_a_zip(tmp_path: Path) -> None:
    path = tmp_path / "text_ref.npz"
    path.write_text("this is not an npz file\n")
    _assert_error(lambda: Reference.load(path), "text_ref.npz", "not a readable reference .npz")
    npy = tmp_path / "array_ref.npz"
    with open(npy, "wb") as f:
        np.save(f, np.zeros(3))
    _assert_error(lambda: Reference.load(npy), "array_ref.npz", "not a readable reference .npz")
    _assert_error(lambda: Reference.load(tmp_path / "absent.npz"), "absent.npz")


def test_pickled_object_array_rejected(tmp_path: Path) -> None:
    arrays = make_ref().to_arrays()
    arrays["meta"] = np.array({"a": 1}, dtype=object)
    path = _save_raw(tmp_path / "pickle_ref.npz", arrays)
    _assert_error(lambda: Reference.load(path), "pickle_ref.npz")


def test_validate_in_memory_names_source() -> None:
    ref = make_ref()
    ref.pregrasp_step = 99
    _assert_error(lambda: ref.validate("mine.npz"), "mine.npz", "pregrasp_step")
    ref = make_ref()
    ref.fps = float("nan")
    _assert_error(lambda: ref.validate(), "<memory>", "fps")


def test_save_refuses_invalid(tmp_path: Path) -> None:
    ref = make_ref()
    ref.object_pos[0, 0, 0] = np.nan
    _assert_error(lambda: ref.save(tmp_path / "x.npz"), "x.npz", "object_pos")
    assert not list(tmp_path.iterdir())


def test_resample_slerp_midpoints() -> None:
    """A 90° rotation about z over 2 frames at 2× the rate gives a 45° midpoint."""
    ref = Reference(
        object_ids=("ycb/x",),
        object_pos=np.array([[[0.0, 0, 0]], [[1.0, 2.0, 0]]]),
        object_quat=quat_z(np.array([0.0, np.pi / 2]))[:, None, :],
        fps=10.0,
        robot_qpos={"adroit": np.array([[0.0, 1.0], [1.0, 3.0]])},
        pregrasp_step=1,
    )
    out = resample(ref, 20.0)
    assert out.T == 3 and out.fps == 20.0
    np.testing.assert_allclose(out.object_quat[:, 0], quat_z(np.array([0, np.pi / 4, np.pi / 2])),
                               atol=1e-12)
    np.testing.assert_allclose(out.object_pos[1, 0], [0.5, 1.0, 0.0])
    np.testing.assert_allclose(out.robot_qpos["adroit"][1], [0.5, 2.0])
    assert out.pregrasp_step == 2  # t = 0.1 s → frame 2 at 20 Hz
    out.validate()


def test_resample_longer_rotation() -> None:
    T = 9
    angles = np.linspace(0, 2.0, T)
    ref = Reference(("ycb/x",), np.zeros((T, 1, 3)), quat_z(angles)[:, None, :], fps=30.0,
                    pregrasp_step=4)
    out = ref.resample(40.0)
    t = out.times
    assert out.T == int(np.floor((T - 1) / 30.0 * 40.0 + 1e-9)) + 1
    expected = quat_z(np.interp(t, ref.times, angles))
    np.testing.assert_allclose(out.object_quat[:, 0], expected, atol=1e-12)
    assert out.times[out.pregrasp_step] <= ref.times[4] + 1e-12
    assert out.times[min(out.pregrasp_step + 1, out.T - 1)] > ref.times[4] - 1e-12


def test_resample_full_reference() -> None:
    ref = make_ref(T=30)
    out = resample(ref, 30.0)
    out.validate()
    assert out.T == int(np.floor(29 / 40 * 30 + 1e-9)) + 1
    assert out.human_keypoints.shape == (out.T, 1, 21, 3)
    assert out.contacts is not None
    assert out.contacts["frame"].max() < out.T
    same = resample(ref, 40.0)
    np.testing.assert_allclose(same.object_pos, ref.object_pos, atol=1e-12)
    np.testing.assert_allclose(same.object_quat, ref.object_quat, atol=1e-12)
    assert same.pregrasp_step == ref.pregrasp_step


def test_slice() -> None:
    ref = make_ref(T=12)
    part = ref.slice(3, 10)
    part.validate()
    assert part.T == 7
    np.testing.assert_array_equal(part.object_pos, ref.object_pos[3:10])
    np.testing.assert_array_equal(part.robot_qpos["adroit"], ref.robot_qpos["adroit"][3:10])
    assert part.pregrasp_step == 1
    assert part.contacts is not None
    np.testing.assert_array_equal(part.contacts["frame"], [1, 2, 2, 6])
    assert ref.slice(6).pregrasp_step == 0
    assert ref.slice(None, -2).T == 10
    with pytest.raises(ReferenceFormatError):
        ref.slice(5, 5)


def test_object_joints_round_trip_resample_slice_and_checks(tmp_path: Path) -> None:
    """An articulated object's joint trajectories: written only when present, carried through
    copy/slice/resample (linear), checked on load."""
    ref = make_ref(T=5, H=0, contacts=False)
    assert not any(k.startswith("object_joints/") for k in ref.to_arrays())  # free objects
    ref.object_joints = {"door_hinge": np.linspace(0.0, 0.4, 5), "latch": np.zeros(5)}
    back = Reference.load(ref.save(tmp_path / "a.npz"))
    assert back.equals(ref) and set(back.object_joints) == {"door_hinge", "latch"}
    np.testing.assert_allclose(ref.slice(1, 3).object_joints["door_hinge"], [0.1, 0.2])
    up = ref.resample(2 * ref.fps)
    assert up.T == 9
    np.testing.assert_allclose(up.object_joints["door_hinge"], np.linspace(0.0, 0.4, 9))
    bad = ref.copy()
    bad.object_joints = {"door_hinge": np.zeros(4)}
    _assert_error(lambda: bad.validate(source="x.npz"), "x.npz: object_joints/door_hinge has shape (4,)",
                  "expected (T,) = (5,)")
    bad.object_joints = {"latch": np.array([0.0, np.nan, 0, 0, 0])}
    _assert_error(lambda: bad.validate(), "object_joints/latch has NaN/inf (first at frame 1)")
