"""TCDM/GRAB importer and GRAB object assets: tiny synthetic data always, the shared set when present."""

from __future__ import annotations

import io
import math
import os
import pickle
import time
import zipfile
from pathlib import Path

import numpy as np
import pytest
import trimesh

from dexbench.assets.objects import grab
from dexbench.assets.objects.grab import grab_objects, load_grab_object, object_com, parse_grab_name
from dexbench.assets.objects.loader import load_object
from dexbench.errors import AssetError, ReferenceFormatError
from dexbench.references import tcdm
from dexbench.references.reference import Reference
from dexbench.references.tcdm import (
    MOVE_POS_TOL,
    adroit_keypoints,
    discover_tcdm,
    load_tcdm,
    load_tcdm_cached,
    parse_name,
)

# ---------------------------------------------------------------------- tiny GRAB-like object
BOX_MM = (40.0, 20.0, 10.0)  # visual STL in millimetres, scaled by <mesh scale="0.001 ...">
DENSITY = 800.0  # kg/m³ set by the tiny common.xml's object_col class
GEOM_POS = (0.01, 0.0, 0.0)  # m
YAW = math.pi / 2  # geom euler "0 0 yaw": the box's long side ends up along y

COMMON_XML = f"""<mujoco><compiler angle="radian"/><default><default class="grab">
<geom type="mesh" rgba="1 1 1 1"/><default class="object_col"><geom density="{DENSITY}" condim="4"/>
</default></default></default></mujoco>"""
ASSETS_XML = """<mujocoinclude><asset>
<mesh name="box" file="../object_sim/box/box.stl" scale="0.001 0.001 0.001"/>
<mesh name="contact0" file="../object_sim/box/contact0.stl"/>
</asset></mujocoinclude>"""
BODY_XML = f"""<mujocoinclude>
<geom name="box_visual" mesh="box" pos="{GEOM_POS[0]} 0 0" euler="0 0 {YAW}"/>
<geom type="cylinder" size=".01 .002" pos="0 0 .01"/>
<geom name="box_contact0" mesh="contact0" class="object_col" pos="{GEOM_POS[0]} 0 0" euler="0 0 {YAW}"/>
</mujocoinclude>"""
OBJECT_XML = """<mujoco><include file="../common.xml"/><include file="assets.xml"/><worldbody>
<body name="object" pos="0 0 0.05" childclass="grab"><include file="body.xml"/></body>
</worldbody></mujoco>"""


def make_grab_root(tmp: Path, name: str = "box") -> Path:
    """A data root with ``tcdm_grab/objects/<name>/`` laid out like object_sim (no TCDM MJCF)."""
    objects = tmp / "tcdm_grab" / "objects"
    folder = objects / name
    folder.mkdir(parents=True, exist_ok=True)
    (objects / "common.xml").write_text(COMMON_XML)
    trimesh.creation.box(extents=BOX_MM).export(folder / "box.stl")
    trimesh.creation.box(extents=[v / 1000.0 for v in BOX_MM]).export(folder / "contact0.stl")
    (folder / "assets.xml").write_text(ASSETS_XML.replace("/box/", f"/{name}/"))
    (folder / "body.xml").write_text(BODY_XML)
    (folder / "object.xml").write_text(OBJECT_XML)
    return tmp


def test_grab_object_from_object_sim_xml(tmp_path: Path) -> None:
    root = make_grab_root(tmp_path)
    assert grab_objects(root) == ["box"]
    a = load_grab_object("box", root)
    assert a.id == "grab/box" and a.info.short == "grab_box" and a.info.ycb_name == "box"
    assert a.info.dexycb_index == 0
    # scale, pos and euler applied: 40 x 20 x 10 mm turned 90° about z, centred at x = 1 cm
    lo, hi = np.array(a.info.bounds_m)
    np.testing.assert_allclose(lo, [0.0, -0.02, -0.005], atol=1e-9)
    np.testing.assert_allclose(hi, [0.02, 0.02, 0.005], atol=1e-9)
    np.testing.assert_allclose(a.info.extents_m, [0.02, 0.04, 0.01], atol=1e-9)
    assert a.mass == pytest.approx(DENSITY * 0.04 * 0.02 * 0.01, rel=1e-6)
    assert a.rest_height == pytest.approx(0.005, abs=1e-9)
    np.testing.assert_allclose(object_com(a), GEOM_POS, atol=1e-9)
    assert len(a.collision_meshes) == 1
    piece = trimesh.load(a.collision_meshes[0], force="mesh")
    np.testing.assert_allclose(piece.bounds, [lo, hi], atol=1e-9)
    # the decorative cylinder is skipped, the importer says so
    manifest = grab.read_manifest(a.visual_mesh.parent)
    assert manifest["mjcf"] == "object_sim" and len(manifest["skipped_geoms"]) == 1
    assert manifest["densities"] == [DENSITY]


def test_grab_names_and_loader_dispatch(tmp_path: Path) -> None:
    root = make_grab_root(tmp_path)
    assert parse_grab_name("grab/hammer") == parse_grab_name("grab_hammer") == "hammer"
    assert parse_grab_name("mustard") is None and parse_grab_name("grab/Bad Name") is None
    a = load_object("grab/box", data_root=root)
    b = load_object("grab_box", data_root=root)
    assert a.id == b.id == "grab/box" and a.cache_key == b.cache_key
    with pytest.raises(AssetError, match="DEXBENCH_DATA"):
        load_object("grab/box", data_root=None)


def test_tcdm_mjcf_wins_over_object_sim(tmp_path: Path) -> None:
    """TCDM's object_mjcf/<name>.xml (the trajectories' frame) is preferred when present."""
    root = make_grab_root(tmp_path)
    mjcf = root / "tcdm_grab" / "object_mjcf"
    mjcf.mkdir()
    (mjcf / "box.xml").write_text(
        '<mujoco><asset><mesh name="c0" file="../meshes/objects/box/contact0.stl"/></asset>'
        '<worldbody><body name="object"><geom class="object_contact" mesh="c0"/></body></worldbody>'
        "</mujoco>")
    a = load_grab_object("box", root)
    np.testing.assert_allclose(a.info.extents_m, [0.04, 0.02, 0.01], atol=1e-9)  # untransformed
    assert a.mass == pytest.approx(grab.TCDM_CLASS_DENSITY * 0.04 * 0.02 * 0.01, rel=1e-6)
    assert load_grab_object("box", root, mjcf="object_sim").info.extents_m[1] == pytest.approx(0.04)


def test_grab_second_load_reads_manifest_only(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    root = make_grab_root(tmp_path)
    first = load_grab_object("box", root)
    grab.clear_memory_cache()

    def no_build(*args, **kwargs):
        raise AssertionError("rebuilt a cached asset")

    monkeypatch.setattr(grab, "_build", no_build)
    monkeypatch.setattr(grab.trimesh, "load", no_build)
    again = load_grab_object("box", root)
    assert again.cache_key == first.cache_key and again.mass == first.mass
    np.testing.assert_array_equal(again.surface_points, first.surface_points)


def test_grab_missing_pieces_are_clear_errors(tmp_path: Path) -> None:
    root = make_grab_root(tmp_path)
    with pytest.raises(AssetError, match=r"objects/nothere.*DEXBENCH_DATA"):
        load_grab_object("nothere", root)
    with pytest.raises(AssetError, match="DEXBENCH_DATA"):
        load_grab_object("box", tmp_path / "elsewhere")
    (root / "tcdm_grab" / "objects" / "box" / "contact0.stl").unlink()
    with pytest.raises(AssetError, match=r"missing mesh .*contact0\.stl"):
        load_grab_object("box", root)
    (root / "tcdm_grab" / "objects" / "box" / "body.xml").write_text("<mujocoinclude><geom")
    with pytest.raises(AssetError, match=r"cannot parse .*body\.xml"):
        load_grab_object("box", root)


# ---------------------------------------------------------------------- tiny TCDM trajectory
SRC_T = 20  # frames at TCDM's 25 Hz
STILL = 4  # the object rests for frames 0..4, then rises 2 mm per source frame
QPOS = np.linspace(-0.2, 0.9, 30)


def _s0(n_obj: int = 6) -> dict:
    pos = np.concatenate([QPOS, np.zeros(n_obj)])
    return {"initialized": {"position": pos * 0.5, "velocity": np.zeros_like(pos)},
            "motion_planned": {"position": pos.copy(), "velocity": pos.copy(),
                               "actions": np.zeros((40, 30), np.float32)}}


def _arrays(T: int = SRC_T, length: int | None = None) -> dict[str, np.ndarray]:
    """A box at yaw 90° whose COM (TCDM's object_translation) rests at z = 5 mm, then lifts."""
    frames = np.arange(T)
    z = 0.005 + 0.002 * np.maximum(frames - STILL, 0)
    trans = np.stack([np.full(T, 0.1), np.zeros(T), z], axis=1)
    quat = np.tile([math.cos(YAW / 2), 0.0, 0.0, math.sin(YAW / 2)], (T, 1))
    return {"object_translation": trans, "object_orientation": quat,
            "length": np.array(T if length is None else length), "SIM_SUBSTEPS": np.array(10),
            "DATA_SUBSTEPS": np.array(1)}


def _npy(array: np.ndarray) -> bytes:
    buf = io.BytesIO()
    np.lib.format.write_array(buf, array, allow_pickle=True)
    return buf.getvalue()


def write_tcdm(folder: Path, name: str = "box_lift.npz", s0: object | None = None,
               s0_raw: bytes | None = None, **arrays: np.ndarray | None) -> Path:
    """A file in TCDM's layout: numeric arrays plus ``s_0`` = a pickled object array."""
    data = _arrays()
    for k, v in arrays.items():
        if v is None:
            data.pop(k)
        else:
            data[k] = v
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / name
    with zipfile.ZipFile(path, "w") as zf:
        for k, v in data.items():
            zf.writestr(f"{k}.npy", _npy(np.asarray(v)))
        if s0_raw is None:
            s0_raw = _npy(np.array(_s0() if s0 is None else s0, dtype=object))
        zf.writestr("s_0.npy", s0_raw)
    return path


def test_tiny_trajectory_round_trip(tmp_path: Path) -> None:
    root = make_grab_root(tmp_path)
    path = write_tcdm(root / "tcdm_grab" / "trajectories", length=np.array(18))
    assert [e.task for e in discover_tcdm(root)] == ["box_lift"]
    e = parse_name(path)
    assert (e.task, e.object, e.motion, e.object_id, e.articulated) == \
        ("box_lift", "box", "lift", "grab/box", False)

    ref = load_tcdm(path, root)
    # 25 Hz (10 × 0.004 s) resampled to 40 Hz over the TCDM length (18 of 20 frames)
    assert ref.fps == 40.0 and ref.meta["original_fps"] == pytest.approx(25.0)
    assert ref.T == math.floor(17 * 40 / 25) + 1 and ref.meta["length"] == 18
    assert ref.object_ids == ("grab/box",)
    # object_translation is the COM: the origin sits at COM − R·com = (0.1, −0.01, 0.005)
    np.testing.assert_allclose(ref.object_pos[0, 0], [0.1, -0.01, 0.005], atol=1e-12)
    np.testing.assert_allclose(ref.object_quat[:, 0], [[math.cos(YAW / 2), 0, 0, math.sin(YAW / 2)]]
                               * ref.T, atol=1e-12)
    # it rests on the table: lowest collision vertex at z = 0 at frame 0
    asset = load_grab_object("box", root)
    v = trimesh.load(asset.collision_meshes[0], force="mesh").vertices
    c, s = math.cos(YAW), math.sin(YAW)
    lowest = (v @ np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]).T + ref.object_pos[0, 0])[:, 2].min()
    assert lowest == pytest.approx(0.0, abs=1e-9)
    # the object leaves frame 0 by > 5 mm after t = 0.16 + 0.005 / 0.05 s = 0.26 s: frame 10 at 40 Hz
    rise = ref.object_pos[:, 0, 2] - ref.object_pos[0, 0, 2]
    assert rise[10] <= MOVE_POS_TOL < rise[11]
    assert ref.pregrasp_step == 10
    # the hand: the motion_planned pregrasp held at every frame, keypoints = its FK
    np.testing.assert_array_equal(ref.robot_qpos["adroit"], np.tile(QPOS, (ref.T, 1)))
    kp = adroit_keypoints(QPOS)
    assert kp.shape == (6, 3) and np.isfinite(kp).all()
    np.testing.assert_allclose(ref.robot_keypoints["adroit"], np.tile(kp, (ref.T, 1, 1)))
    assert not np.allclose(kp, adroit_keypoints(np.zeros(30)))  # FK depends on qpos
    m = ref.meta
    assert m["hand_reference"] == "pregrasp_only" and m["source"] == "tcdm_grab"
    assert m["task"] == "box_lift" and "research only" in m["license"] and m["notes"]
    assert m["s0_keys"] == ["initialized", "motion_planned"]
    assert Reference.load(ref.save(tmp_path / "out.npz")).equals(ref)
    # fps=None keeps TCDM's rate and frames; initialized is another pregrasp choice
    raw = load_tcdm(path, root, fps=None)
    assert raw.fps == pytest.approx(25.0) and raw.T == 18 and raw.pregrasp_step == 6
    half = load_tcdm(path, root, fps=None, pregrasp_key="initialized")
    np.testing.assert_allclose(half.robot_qpos["adroit"][0], QPOS * 0.5)


class _Evil:
    def __reduce__(self):
        return (os.system, ("touch pwned_by_pickle",))


def test_s0_code_is_refused(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """s_0 is parsed, never unpickled: a pickle that calls os.system is a one-line error naming the
    file and the global, and nothing ran (tests/hostile/test_tcdm_pickle.py has the full corpus)."""
    monkeypatch.chdir(tmp_path)
    payload = pickle.dumps(_Evil(), protocol=3)
    root = make_grab_root(tmp_path)
    header = io.BytesIO()
    np.lib.format.write_array_header_1_0(header, {"descr": "|O", "fortran_order": False, "shape": ()})
    path = write_tcdm(root / "tcdm_grab" / "trajectories", s0_raw=header.getvalue() + payload)
    with pytest.raises(ReferenceFormatError,
                       match=r"box_lift\.npz: s_0 is not plain data \(global (posix|os|nt)\.system") as info:
        load_tcdm(path, root)
    assert "\n" not in str(info.value)
    assert not (tmp_path / "pwned_by_pickle").exists()


@pytest.mark.parametrize(
    "change, match",
    [
        ({"object_orientation": None}, "object_orientation is missing"),
        ({"s_0_missing": True}, "s_0 is missing"),
        ({"object_translation": np.zeros((SRC_T, 2))}, "object_translation has shape"),
        ({"object_orientation": np.zeros((SRC_T, 4))}, "zero quaternion"),
        ({"length": np.array(SRC_T + 1)}, "length is 21"),
        ({"SIM_SUBSTEPS": np.array(0)}, "SIM_SUBSTEPS is 0"),
        ({"s0": {"initialized": {}}}, "no 'motion_planned' state"),
        ({"s0": "states"}, "s_0 is a str, not a dict"),
        # np.array([1, 2, 3], dtype=object) is a 1-d object array: only np.save's 0-d wrapper is read
        ({"s0": [1, 2, 3]}, r"s_0 is not plain data \(an object-dtype array of shape \(3,\)"),
        ({"s0": {"motion_planned": {"position": np.zeros(12)}}}, r"shape \(12,\)"),
    ],
)
def test_format_errors(tmp_path: Path, change: dict, match: str) -> None:
    root = make_grab_root(tmp_path)
    folder = root / "tcdm_grab" / "trajectories"
    if change.pop("s_0_missing", False):
        path = folder / "box_lift.npz"
        folder.mkdir(parents=True)
        np.savez(path, **_arrays())
    else:
        path = write_tcdm(folder, s0=change.pop("s0", None), **change)
    with pytest.raises(ReferenceFormatError, match=match) as info:
        load_tcdm(path, root)
    assert "box_lift.npz" in str(info.value) and "\n" not in str(info.value)


def test_corrupt_and_missing_files(tmp_path: Path) -> None:
    root = make_grab_root(tmp_path)
    folder = root / "tcdm_grab" / "trajectories"
    path = write_tcdm(folder)
    path.write_bytes(path.read_bytes()[:300])
    with pytest.raises(ReferenceFormatError, match=r"box_lift\.npz: not a readable TCDM \.npz"):
        load_tcdm(path, root)
    with pytest.raises(ReferenceFormatError, match="no such TCDM trajectory"):
        load_tcdm(folder / "nope_lift.npz", root)
    with pytest.raises(ReferenceFormatError, match="file name"):
        load_tcdm(folder / "Bad-Name.npz", root)
    # truncated pickle stream inside a valid zip
    good = _npy(np.array(_s0(), dtype=object))
    bad = write_tcdm(folder, name="box_pass1.npz", s0_raw=good[: len(good) // 2])
    with pytest.raises(ReferenceFormatError, match="corrupt pickle"):
        load_tcdm(bad, root)
    # the object has no folder: an AssetError naming the file and the fix
    other = write_tcdm(folder, name="kettle_pour1.npz")
    with pytest.raises(AssetError, match=r"kettle_pour1\.npz.*objects/kettle.*DEXBENCH_DATA"):
        load_tcdm(other, root)


def test_cached_import(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    root = make_grab_root(tmp_path)
    path = write_tcdm(root / "tcdm_grab" / "trajectories")
    a = load_tcdm_cached(path, root)
    assert a.equals(load_tcdm(path, root))

    def fail(*args, **kwargs):
        raise AssertionError("converted again")

    monkeypatch.setattr(tcdm, "load_tcdm", fail)
    b = load_tcdm_cached(path, root)
    assert a is not b and a.equals(b)
    monkeypatch.undo()
    write_tcdm(path.parent, object_translation=_arrays()["object_translation"] + [0.0, 0.05, 0.0])
    c = load_tcdm_cached(path, root)  # new content hash: converted again
    np.testing.assert_allclose(c.object_pos[0, 0] - a.object_pos[0, 0], [0.0, 0.05, 0.0], atol=1e-12)


# ---------------------------------------------------------------------- shared data
N_FILES = 36


def _tcdm_root(data_root: Path) -> Path:
    if not (data_root / "tcdm_grab" / "trajectories").is_dir():
        pytest.skip(f"{data_root / 'tcdm_grab'} is absent: the TCDM/GRAB data set is not installed")
    return data_root


def _frame0_numbers(ref: Reference, asset) -> tuple[float, np.ndarray]:
    """Lowest collision point z (m) at frame 0 and the fingertips' distances (m) to the nearest
    of the asset's fixed surface samples."""
    from scipy.spatial.transform import Rotation

    rot = Rotation.from_quat(ref.object_quat[0, 0], scalar_first=True).as_matrix()
    lowest = min(float((trimesh.load(p, force="mesh").vertices @ rot.T)[:, 2].min())
                 for p in asset.collision_meshes) + float(ref.object_pos[0, 0, 2])
    surface = asset.surface_points @ rot.T + ref.object_pos[0, 0]
    tips = ref.robot_keypoints["adroit"][0, 1:]
    return lowest, np.linalg.norm(tips[:, None] - surface[None], axis=-1).min(axis=1)


def test_shared_discover(data_root: Path) -> None:
    root = _tcdm_root(data_root)
    entries = discover_tcdm(root)
    assert len(entries) == N_FILES
    objects = set(grab_objects(root))
    for e in entries:
        assert e.task == e.path.stem and e.task == f"{e.object}_{e.motion}"
        # the part before the first "_" names an object folder (the door is TCDM's own model)
        assert e.articulated == (e.object not in objects) == (e.object == "door"), e.task
    assert {"alarmclock_lift", "door_open", "hammer_use1", "duck_lift"} <= {e.task for e in entries}


@pytest.mark.slow  # imports every shared TCDM file
def test_shared_all_import(data_root: Path) -> None:
    root = _tcdm_root(data_root)
    t0 = time.perf_counter()
    lows, tips = [], []
    for e in discover_tcdm(root):
        ref = load_tcdm(e.path, root)
        ref.validate(source=str(e.path))
        assert ref.fps == 40.0 and ref.meta["original_fps"] == pytest.approx(25.0)
        assert ref.object_ids == (e.object_id,)
        assert ref.robot_qpos["adroit"].shape == (ref.T, 30)
        assert ref.robot_keypoints["adroit"].shape == (ref.T, 6, 3)
        assert ref.meta["hand_reference"] == "pregrasp_only"
        assert 0 <= ref.pregrasp_step < ref.T // 4
        if e.articulated:
            assert ref.meta["articulated"] and e.object_id == "tcdm/door"
            with pytest.raises(AssetError):
                load_grab_object("door", root)
            continue
        low, d = _frame0_numbers(ref, load_grab_object(e.object, root))
        lows.append(low)
        tips.append(d)
        # TCDM's frame is DexBench's: the object rests on z = 0 and the pregrasp hand is near it
        assert abs(low) < 0.004, (e.task, low)
        assert d.min() < 0.06, (e.task, d)
    tips_a = np.array(tips)
    print(f"\nimported {N_FILES} in {time.perf_counter() - t0:.1f} s; frame-0 lowest point z "
          f"{min(lows) * 1e3:.1f}..{max(lows) * 1e3:.1f} mm; closest fingertip to the surface "
          f"{tips_a.min(1).min() * 100:.1f}..{tips_a.min(1).max() * 100:.1f} cm")


def _compile_and_step(task: str, root: Path, steps: int = 20) -> None:
    import mujoco

    from dexbench.assets.hands import get_hand
    from dexbench.assets.scene import build_scene

    path = root / "tcdm_grab" / "trajectories" / f"{task}.npz"
    ref = load_tcdm_cached(path, root)
    asset = load_object(ref.object_ids[0], data_root=root)
    model, index = build_scene(get_hand("adroit"), [asset])
    data = mujoco.MjData(model)
    data.qpos[index.robot_qpos] = ref.robot_qpos["adroit"][0]
    a = index.object_qpos[0]
    data.qpos[a : a + 3] = ref.object_pos[0, 0]
    data.qpos[a + 3 : a + 7] = ref.object_quat[0, 0]
    mujoco.mj_kinematics(model, data)
    # DexBench's body COM (xipos) is TCDM's object_translation
    with np.load(path, allow_pickle=False) as raw:
        np.testing.assert_allclose(data.xipos[index.object_body[0]], raw["object_translation"][0],
                                   atol=1e-6)
    np.testing.assert_allclose(data.site_xpos[index.keypoint_site], ref.robot_keypoints["adroit"][0],
                               atol=1e-9)
    data.ctrl[index.actuators[: len(index.robot_qpos)]] = ref.robot_qpos["adroit"][0]
    mujoco.mj_step(model, data, nstep=steps)
    assert np.isfinite(data.qpos).all() and np.isfinite(data.qvel).all(), task
    assert model.body_mass[index.object_body[0]] == pytest.approx(asset.mass)


def test_shared_one_compiles_and_steps(data_root: Path) -> None:
    _compile_and_step("hammer_use1", _tcdm_root(data_root))


@pytest.mark.slow  # every shared file (8 s); one of them compiles in the fast suite
def test_shared_all_compile_and_step(data_root: Path) -> None:
    root = _tcdm_root(data_root)
    tasks = [e.task for e in discover_tcdm(root) if not e.articulated]
    assert len(tasks) == N_FILES - 1
    t0 = time.perf_counter()
    for task in tasks:
        _compile_and_step(task, root)
    print(f"\ncompiled and stepped {len(tasks)} GRAB objects with the Adroit in "
          f"{time.perf_counter() - t0:.1f} s")


def test_the_articulated_door_compiles_and_steps_with_the_adroit(data_root):
    """door_open's object is TCDM's articulated door: it compiles in the Adroit scene, takes the
    s_0 door state, steps, and its handle point starts where the reference says."""
    import mujoco

    from dexbench.assets.hands import get_hand
    from dexbench.assets.scene import build_scene
    from dexbench.references.tcdm import discover_tcdm, door_scene, load_tcdm

    entry = next(e for e in discover_tcdm(data_root) if e.object == "door")
    ref = load_tcdm(entry.path, data_root=data_root)
    model, index = build_scene(get_hand("adroit"), [], extras=door_scene(data_root))
    data = mujoco.MjData(model)
    data.qpos[index.robot_qpos] = ref.robot_qpos["adroit"][0]
    for name, value in ref.meta["object_dofs"].items():
        data.qpos[model.joint(f"door/{name}").qposadr[0]] = value
    mujoco.mj_forward(model, data)
    handle = data.xpos[model.body("door/object").id]
    # s_0's door state is the planner's pregrasp, not exactly reference frame 0 (1.4 cm here).
    assert np.linalg.norm(handle - ref.object_pos[0, 0]) < 0.02
    mujoco.mj_step(model, data, nstep=20)
    assert np.isfinite(data.qpos).all() and np.isfinite(data.qvel).all()


# ---------------------------------------------------------------------- object joint layouts
POSE_JOINTS = "".join(
    f'<joint name="OBJ{n}" type="{"slide" if n[0] == "T" else "hinge"}" axis="{a}" class="freejoint"/>'
    for n, a in (("Tx", "1 0 0"), ("Ty", "0 1 0"), ("Tz", "0 0 1"), ("Rx", "1 0 0"), ("Ry", "0 1 0"),
                 ("Rz", "0 0 1")))
LID = ('<body name="lid" pos="0 0 0.005"><joint name="lid_hinge" axis="1 0 0" range="0 1.5"/>'
       '<geom type="box" size=".02 .01 .001"/></body>')


def _box_mjcf(root: Path, extra: str = "") -> Path:
    """TCDM's object_mjcf/box.xml for the tiny box: the six pose dofs (and ``extra`` bodies)."""
    folder = root / "tcdm_grab" / "object_mjcf"
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / "box.xml"
    path.write_text('<mujoco><asset><mesh name="c0" file="../meshes/objects/box/contact0.stl"/></asset>'
                    f'<worldbody><body name="object">{POSE_JOINTS}'
                    f'<geom class="object_contact" mesh="c0"/>{extra}</body></worldbody></mujoco>')
    return path


def _s0_extra(value: float) -> dict:
    """``_s0()`` with one more object value (a seventh object joint): 37 numbers."""
    s0 = _s0()
    for key in ("initialized", "motion_planned"):
        s0[key]["position"] = np.append(s0[key]["position"], value)
        s0[key]["velocity"] = np.append(s0[key]["velocity"], 0.0)
    return s0


def test_the_joint_layout_is_read_from_the_object_mjcf(tmp_path: Path) -> None:
    from dexbench.assets.objects.articulated import STANDARD_LAYOUT, joint_layout, mjcf_joints

    root = make_grab_root(tmp_path)
    assert joint_layout("box", root) is STANDARD_LAYOUT and STANDARD_LAYOUT.nq == 6
    layout = mjcf_joints(_box_mjcf(root, LID))
    assert [j.name for j in layout.joints][6:] == ["lid_hinge"] and layout.nq == 7
    assert layout.pose == tuple(range(6)) and not layout.articulated and not layout.standard
    assert [j.name for j in layout.extra] == ["lid_hinge"]
    # MuJoCo's qpos order: a body's own joints first (even written after a child body), then
    # its children depth first; a ball joint holds 4 values, a free joint 7
    other = tmp_path / "other.xml"
    other.write_text('<mujoco><worldbody><body name="base"><body name="a"><joint name="a1"/>'
                     '<body name="object"><joint name="b1" type="ball"/></body></body>'
                     '<joint name="base1" type="slide"/></body>'
                     '<body name="loose"><freejoint name="f"/></body></worldbody></mujoco>')
    layout = mjcf_joints(other)
    assert [j.name for j in layout.joints] == ["base1", "a1", "b1", "f"] and layout.nq == 13
    assert layout.articulated  # "object" has no pose dofs: moved by the joints above it


def test_a_37_value_state_with_an_extra_object_joint_imports(tmp_path: Path,
                                                             monkeypatch: pytest.MonkeyPatch) -> None:
    """The issue's case: one more object dof than TCDM's six; the MJCF says so; it imports, its
    extra value is kept, and its task registers and builds."""
    from dexbench.registry import TASK_VERSION, list_tasks
    from dexbench.task_id import TaskId
    from dexbench.tasks.factory import make_env

    plain = make_grab_root(tmp_path / "plain")
    _box_mjcf(plain)
    six = load_tcdm(write_tcdm(plain / "tcdm_grab" / "trajectories"), plain)
    root = make_grab_root(tmp_path / "lid")
    _box_mjcf(root, LID)
    path = write_tcdm(root / "tcdm_grab" / "trajectories", s0=_s0_extra(0.3))
    ref = load_tcdm(path, root)
    assert ref.object_ids == ("grab/box",) and not ref.object_joints
    np.testing.assert_array_equal(ref.object_pos, six.object_pos)
    np.testing.assert_array_equal(ref.robot_qpos["adroit"], six.robot_qpos["adroit"])
    assert ref.meta["object_dofs"] == {"lid_hinge": 0.3}
    assert ref.meta["object_layout"].startswith("7 object dofs (OBJTx,")
    assert ref.meta["s0_object_pos"] == six.meta["s0_object_pos"]
    assert "not simulated" in ref.meta["notes"]
    # registered from the data root, and built
    monkeypatch.setenv("DEXBENCH_DATA", str(root))
    monkeypatch.setenv("DEXBENCH_IMPORTED", "")
    tid = str(TaskId("Track", "grab_box", "lift", "adroit", TASK_VERSION))
    assert tid in {e.id for e in list_tasks(source="tcdm")}
    env = make_env(tid)
    obs, _ = env.reset(seed=0)
    for k in range(3):
        obs, *_ = env.step(env.reference_actions[k + 1])
    assert np.isfinite(obs).all() and env.reference.meta["object_dofs"] == {"lid_hinge": 0.3}


def test_an_imported_37_value_reference_from_elsewhere_is_a_task(tmp_path: Path,
                                                                 monkeypatch: pytest.MonkeyPatch) -> None:
    """`dexbench data import tcdm` of a folder that is not the data root: the converted reference
    registers and builds (it is read as a DexBench reference, not as a TCDM file)."""
    import json

    from dexbench.cli import main

    elsewhere = make_grab_root(tmp_path / "elsewhere")
    _box_mjcf(elsewhere, LID)
    write_tcdm(elsewhere / "tcdm_grab" / "trajectories", name="box_open.npz", s0=_s0_extra(0.2))
    out = tmp_path / "imported" / "tcdm"
    assert main(["data", "import", "tcdm", str(elsewhere / "tcdm_grab"), "--out", str(out)]) == 0
    row = json.loads((out / "index.json").read_text())["references"][0]
    assert (row["object"], row["name"], row["source"]) == ("grab_box", "open", "tcdm")
    objects_only = make_grab_root(tmp_path / "objects")  # the meshes, no trajectories
    _box_mjcf(objects_only, LID)
    monkeypatch.setenv("DEXBENCH_DATA", str(objects_only))
    monkeypatch.setenv("DEXBENCH_IMPORTED", str(tmp_path / "imported"))
    _assert_track_task_runs("grab_box", "open", {"lid_hinge": 0.2})


def _assert_track_task_runs(obj: str, name: str, object_dofs: dict[str, float]) -> None:
    """The imported reference registers as a Track task that builds, steps, and keeps the
    object's extra joint values."""
    from dexbench.registry import TASK_VERSION, list_tasks
    from dexbench.task_id import TaskId
    from dexbench.tasks.factory import make_env

    tid = str(TaskId("Track", obj, name, "adroit", TASK_VERSION))
    assert tid in {e.id for e in list_tasks(source="tcdm")}
    env = make_env(tid)
    env.reset(seed=0)
    obs, *_ = env.step(env.reference_actions[1])
    assert np.isfinite(obs).all() and env.reference.meta["object_dofs"] == object_dofs


def test_a_length_that_disagrees_with_the_mjcf_names_the_field_and_why(tmp_path: Path) -> None:
    root = make_grab_root(tmp_path)
    folder = root / "tcdm_grab" / "trajectories"
    path = write_tcdm(folder, s0=_s0_extra(0.3))
    with pytest.raises(ReferenceFormatError) as info:  # no MJCF: TCDM's standard six
        load_tcdm(path, root)
    msg = str(info.value)
    assert msg.startswith(f"{path}: s_0['motion_planned']['position'] has shape (37,), expected (36,): "
                          "30 Adroit joints + 6 object dofs (OBJTx, OBJTy, OBJTz, OBJRx, OBJRy, "
                          "OBJRz) from TCDM's standard free-object joints")
    assert "another object model" in msg and "re-download" not in msg and "\n" not in msg
    mjcf = _box_mjcf(root, LID)
    with pytest.raises(ReferenceFormatError) as info:  # the MJCF has 7, the file 36
        load_tcdm(write_tcdm(folder), root)
    assert f"has shape (36,), expected (37,): 30 Adroit joints + 7 object dofs (OBJTx, OBJTy, " \
           f"OBJTz, OBJRx, OBJRy, OBJRz, lid_hinge) from {mjcf}" in str(info.value)
    assert "re-download" not in str(info.value)
    # a genuinely broken state still says so
    bad = write_tcdm(folder, s0={"motion_planned": {"position": np.zeros((37, 2))}})
    with pytest.raises(ReferenceFormatError, match=r"shape \(37, 2\) .* expected a vector of numbers"
                       r" \(MuJoCo qpos\); re-download"):
        load_tcdm(bad, root)


def _shared_hammer_with_a_claw(data_root: Path, tmp: Path, value: float) -> Path:
    """A data root laid out like tcdm_grab whose hammer MJCF has one more hinge (a child body)
    and whose hammer_use1 trajectory (the shared one's arrays) has 37 state values."""
    from dexbench.references.pickle_data import read_npy_data

    src = data_root / "tcdm_grab"
    dst = tmp / "tcdm_grab"
    (dst / "object_mjcf").mkdir(parents=True)
    (dst / "objects").symlink_to(src / "objects")
    xml = (src / "object_mjcf" / "hammer.xml").read_text()
    claw = ('<body name="claw" pos="0 0 0.02"><joint name="claw_hinge" axis="0 1 0"/>'
            '<geom type="sphere" size="0.005" mass="0.01"/></body>')
    assert xml.count("</body>") == 1
    (dst / "object_mjcf" / "hammer.xml").write_text(xml.replace("</body>", claw + "</body>"))
    with zipfile.ZipFile(src / "trajectories" / "hammer_use1.npz") as zf:
        s0 = read_npy_data(zf.read("s_0.npy"), "s_0", "")
    for state in s0.values():
        for key in ("position", "velocity"):
            state[key] = np.append(state[key], value)
    with np.load(src / "trajectories" / "hammer_use1.npz", allow_pickle=False) as raw:
        arrays = {k: raw[k] for k in raw.files if k != "s_0"}
    return write_tcdm(dst / "trajectories", name="hammer_use1.npz", s0=s0, **arrays)


def test_a_shared_trajectory_with_a_37_dof_object_imports_and_its_task_builds(
        data_root: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:

    shared = _tcdm_root(data_root)
    path = _shared_hammer_with_a_claw(shared, tmp_path, 0.25)
    ref = load_tcdm(path, tmp_path)
    orig = load_tcdm(shared / "tcdm_grab" / "trajectories" / "hammer_use1.npz", shared)
    np.testing.assert_array_equal(ref.object_pos, orig.object_pos)
    np.testing.assert_array_equal(ref.robot_qpos["adroit"], orig.robot_qpos["adroit"])
    assert ref.meta["object_dofs"] == {"claw_hinge": 0.25}
    assert ref.meta["s0_object_pos"] == orig.meta["s0_object_pos"]
    monkeypatch.setenv("DEXBENCH_DATA", str(tmp_path))
    monkeypatch.setenv("DEXBENCH_IMPORTED", "")
    _assert_track_task_runs("grab_hammer", "use1", {"claw_hinge": 0.25})


# ---------------------------------------------------------------------- the door's joints
def test_the_door_reference_holds_its_joint_angles(data_root: Path, tmp_path: Path) -> None:
    import mujoco

    from dexbench.assets.objects.articulated import load_articulated

    root = _tcdm_root(data_root)
    ref = load_tcdm(root / "tcdm_grab" / "trajectories" / "door_open.npz", root)
    assert ref.object_ids == ("tcdm/door",) and set(ref.object_joints) == {"door_hinge", "latch"}
    hinge, latch = ref.object_joints["door_hinge"], ref.object_joints["latch"]
    assert hinge.shape == latch.shape == (ref.T,)
    assert 0 <= hinge.min() and hinge.max() == pytest.approx(1.107, abs=2e-3)  # opens ~63°
    assert 0 <= latch.min() and latch.max() <= 1.8  # the latch turns to its 1.8 rad limit
    fit = ref.meta["object_joint_fit"]
    assert fit["pos_mm_max"] < 0.5 and fit["rot_deg_max"] < 0.1
    # forward kinematics of the joints is the handle trajectory
    door = load_articulated("door", root)
    model = door.spec().compile()
    d = mujoco.MjData(model)
    for t in range(0, ref.T, 10):
        d.qpos[:] = [hinge[t], latch[t]]
        mujoco.mj_kinematics(model, d)
        np.testing.assert_allclose(d.xpos[model.body("object").id], ref.object_pos[t, 0], atol=5e-4)
    assert Reference.load(ref.save(tmp_path / "door.npz")).equals(ref)
    # a trajectory the door cannot follow is the file's fault, said in one line
    with np.load(root / "tcdm_grab" / "trajectories" / "door_open.npz", allow_pickle=False) as raw:
        arrays = {k: raw[k] for k in raw.files if k != "s_0"}
    with zipfile.ZipFile(root / "tcdm_grab" / "trajectories" / "door_open.npz") as zf:
        s0_raw = zf.read("s_0.npy")
    bad = tmp_path / "bad"
    (bad / "tcdm_grab").mkdir(parents=True)
    (bad / "tcdm_grab" / "object_mjcf").symlink_to(root / "tcdm_grab" / "object_mjcf")
    arrays["object_translation"] = arrays["object_translation"] + [0.0, 0.0, 0.05]
    path = write_tcdm(bad / "tcdm_grab" / "trajectories", name="door_open.npz", s0_raw=s0_raw,
                      **arrays)
    with pytest.raises(ReferenceFormatError, match=r"door_open\.npz: object_translation/"
                       r"object_orientation at frame \d+ is .*expected within 5 mm") as info:
        load_tcdm(path, bad)
    assert "\n" not in str(info.value)
