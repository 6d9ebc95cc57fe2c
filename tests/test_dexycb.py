"""dexycb_vividex importer: synthetic files always, the shared data set when present."""

from __future__ import annotations

import os
import time
from pathlib import Path

import numpy as np
import pytest

from dexbench.errors import ReferenceFormatError
from dexbench.paths import data_root
from dexbench.references import (
    Reference,
    VividexEntry,
    discover_vividex,
    load_vividex,
    load_vividex_cached,
    parse_name,
    reference_name,
)

NAME = "ycb-006_mustard_bottle-20200709-subject-01-20200709_141754.npz"


def write_vividex(folder: Path, name: str = NAME, T: int = 20, **changes) -> Path:
    """A synthetic file in the dexycb_vividex layout (float32 arrays, int64 scalars)."""
    rng = np.random.default_rng(1)
    quat = rng.normal(size=(T, 4)).astype(np.float32)
    quat /= np.linalg.norm(quat, axis=1, keepdims=True)
    arrays = {
        "object_name": np.array("006_mustard_bottle"),
        "SIM_SUBSTEPS": np.array(10),
        "DATA_SUBSTEPS": np.array(1),
        "robot_qpos": rng.normal(size=(T, 30)).astype(np.float32),
        "robot_jpos": rng.normal(size=(T, 6, 3)).astype(np.float32),
        "object_translation": rng.normal(size=(T, 3)).astype(np.float32),
        "length": np.array(T),
        "object_orientation": quat,
        "pregrasp_step": np.array(7),
    }
    for key, value in changes.items():
        if value is None:
            arrays.pop(key)
        else:
            arrays[key] = value
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / name
    with open(path, "wb") as f:
        np.savez(f, **arrays)
    return path


def test_parse_name_and_reference_name() -> None:
    e = parse_name(Path("/x") / NAME)
    assert e == VividexEntry(Path("/x") / NAME, "006_mustard_bottle", "20200709", 1,
                             "20200709_141754")
    assert reference_name(e) == e.name == "s01_20200709_141754"
    assert e.object_id == "ycb/006_mustard_bottle"
    with pytest.raises(ReferenceFormatError, match="bad-name.npz"):
        parse_name("bad-name.npz")


def test_discover_synthetic(tmp_path: Path) -> None:
    folder = tmp_path / "dexycb_vividex" / "trajectories"
    write_vividex(folder)
    write_vividex(folder, "ycb-025_mug-20200813-subject-02-20200813_145418.npz")
    (folder / "README.txt").write_text("not a trajectory")
    entries = discover_vividex(tmp_path)
    assert [e.name for e in entries] == ["s01_20200709_141754", "s02_20200813_145418"]
    assert discover_vividex(tmp_path / "nowhere") == []
    assert discover_vividex(tmp_path / "dexycb_vividex") == []


def test_load_synthetic(tmp_path: Path) -> None:
    path = write_vividex(tmp_path)
    ref = load_vividex(path)
    assert isinstance(ref, Reference)
    assert ref.fps == pytest.approx(40.0)
    assert ref.object_ids == ("ycb/006_mustard_bottle",)
    assert ref.object_pos.shape == (20, 1, 3) and ref.object_pos.dtype == np.float64
    assert ref.object_quat.shape == (20, 1, 4)
    np.testing.assert_allclose(np.linalg.norm(ref.object_quat, axis=-1), 1.0, atol=1e-12)
    assert ref.hand_sides == () and ref.human_keypoints.shape == (20, 0, 21, 3)
    assert ref.robot_qpos["adroit"].shape == (20, 30)
    assert ref.robot_qpos["adroit"].dtype == np.float64
    assert ref.robot_keypoints["adroit"].shape == (20, 6, 3)
    assert ref.pregrasp_step == 7
    with np.load(path) as raw:
        np.testing.assert_array_equal(ref.robot_qpos["adroit"], raw["robot_qpos"])
        np.testing.assert_array_equal(ref.object_pos[:, 0], raw["object_translation"])
    m = ref.meta
    assert m["source"] == "dexycb_vividex" and m["subject"] == 1
    assert m["sequence"] == "20200709_141754" and m["date"] == "20200709"
    assert m["original_fps"] == pytest.approx(40.0) and "CC BY-NC" in m["license"]
    assert m["file"] == NAME
    # the converted reference survives the DexBench format round trip
    assert Reference.load(ref.save(tmp_path / "out.npz")).equals(ref)


def test_fps_from_substeps(tmp_path: Path) -> None:
    path = write_vividex(tmp_path, SIM_SUBSTEPS=np.array(20), DATA_SUBSTEPS=np.array(1))
    ref = load_vividex(path)
    assert ref.fps == pytest.approx(20.0)


@pytest.mark.parametrize(
    "field, change",
    [
        ("robot_qpos", {"robot_qpos": None}),
        ("robot_jpos", {"robot_jpos": None}),
        ("object_orientation", {"object_orientation": None}),
        ("pregrasp_step", {"pregrasp_step": None}),
        ("SIM_SUBSTEPS", {"SIM_SUBSTEPS": None}),
        ("robot_qpos", {"robot_qpos": np.zeros((20, 24), np.float32)}),
        ("robot_jpos", {"robot_jpos": np.zeros((20, 5, 3), np.float32)}),
        ("object_translation", {"object_translation": np.zeros((19, 3), np.float32)}),
        ("object_orientation", {"object_orientation": np.zeros((20, 3), np.float32)}),
        ("object_orientation", {"object_orientation": np.zeros((20, 4), np.float32)}),
        ("length", {"length": np.array(21)}),
        ("pregrasp_step", {"pregrasp_step": np.array(20)}),
        ("object_name", {"object_name": np.array("025_mug")}),
        ("DATA_SUBSTEPS", {"DATA_SUBSTEPS": np.array(0)}),
        ("object_translation", {"object_translation": np.full((20, 3), np.nan, np.float32)}),
    ],
)
def test_load_errors(tmp_path: Path, field: str, change: dict) -> None:
    path = write_vividex(tmp_path, **change)
    with pytest.raises(ReferenceFormatError) as info:
        load_vividex(path)
    assert NAME in str(info.value) and field in str(info.value), str(info.value)


def test_nan_qpos_rejected(tmp_path: Path) -> None:
    q = np.zeros((20, 30), np.float32)
    q[5, 3] = np.nan
    with pytest.raises(ReferenceFormatError, match="robot_qpos"):
        load_vividex(write_vividex(tmp_path, robot_qpos=q))


def test_truncated(tmp_path: Path) -> None:
    path = write_vividex(tmp_path)
    path.write_bytes(path.read_bytes()[:500])
    with pytest.raises(ReferenceFormatError, match="not a readable reference"):
        load_vividex(path)


def test_cached(tmp_path: Path) -> None:
    path = write_vividex(tmp_path)
    a = load_vividex_cached(path)
    b = load_vividex_cached(path)
    assert a is not b and a.equals(b)
    a.object_pos[:] = 0.0  # copies: the cache is not affected
    assert load_vividex_cached(path).equals(b)
    write_vividex(tmp_path, T=25)
    st = path.stat()
    os.utime(path, ns=(st.st_atime_ns, st.st_mtime_ns + 10**9))
    assert load_vividex_cached(path).T == 25


# ---------------------------------------------------------------------- shared data
def _shared_folder() -> Path:
    root = data_root()
    if root is None:
        pytest.skip("no data root (set DEXBENCH_DATA or place shared/data beside the checkout)")
    folder = root / "dexycb_vividex" / "trajectories"
    if not folder.is_dir():
        pytest.skip(f"{folder} is absent: the dexycb_vividex data set is not installed")
    return root


def test_shared_discover() -> None:
    root = _shared_folder()
    t0 = time.perf_counter()
    entries = discover_vividex(root)
    dt = time.perf_counter() - t0
    print(f"discover: {len(entries)} dexycb_vividex entries in {dt * 1e3:.1f} ms")
    assert len(entries) == 310
    names = [e.name for e in entries]
    assert len(set(names)) == len(names)
    assert all(n.replace("_", "").isalnum() and n == n.lower() for n in names)
    assert {e.subject for e in entries} == set(range(1, 9))


@pytest.mark.slow  # reads every shared DexYCB-derived file
def test_shared_all_import() -> None:
    root = _shared_folder()
    entries = discover_vividex(root)
    t0 = time.perf_counter()
    refs = [load_vividex(e.path) for e in entries]
    print(f"imported {len(refs)} files in {time.perf_counter() - t0:.2f} s")
    for e, ref in zip(entries, refs, strict=True):
        assert ref.fps == pytest.approx(40.0)
        assert ref.object_ids == (e.object_id,)
        assert ref.robot_qpos["adroit"].shape == (ref.T, 30)
        assert ref.robot_keypoints["adroit"].shape == (ref.T, 6, 3)
        assert ref.meta["sequence"] == e.sequence
    T = np.array([r.T for r in refs])
    p = np.array([r.pregrasp_step for r in refs])
    print(f"T min/median/max {T.min()}/{np.median(T):g}/{T.max()}; "
          f"pregrasp_step {p.min()}/{np.median(p):g}/{p.max()}")
