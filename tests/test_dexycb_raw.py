"""The raw DexYCB importer against a synthetic DexYCB-layout tree with known world-frame truth."""

from __future__ import annotations

import math
import shutil

import numpy as np
import pytest
from dexycb_tree import (
    FPS,
    GRASP_FRAME,
    LIFT_FRAME,
    MASTER,
    N_FRAMES,
    OTHER,
    SERIALS,
    write_tree,
)
from scipy.spatial.transform import Rotation

from dexbench.assets.objects.catalogue import by_dexycb_index
from dexbench.errors import AssetError, ReferenceFormatError
from dexbench.references.dexycb_raw import (
    CONTACT_MARGIN_M,
    discover_dexycb,
    import_dexycb,
    import_dexycb_report,
    load_dexycb_sequence,
)
from dexbench.references.reference import Reference

MM = 1e-3
DEG = 0.1


@pytest.fixture(scope="module")
def tree(tmp_path_factory):
    """(root, [SeqTruth, SeqTruth]) written once; tests must not modify it."""
    root = tmp_path_factory.mktemp("dexycb")
    return root, write_tree(root)


@pytest.fixture
def fresh(tmp_path):
    """A private tree that a test may break."""
    return tmp_path, write_tree(tmp_path)


def _rot_err_deg(quat_wxyz: np.ndarray, rot: np.ndarray) -> float:
    r = Rotation.from_quat(quat_wxyz, scalar_first=True)
    return float(np.degrees((r * Rotation.from_matrix(rot).inv()).magnitude()))


def _check_against_truth(ref: Reference, seq, times: np.ndarray, offset: np.ndarray) -> None:
    order = ref.meta["object_order"]
    for j, t in enumerate(times):
        pos, rot = seq.objects_at(float(t))
        np.testing.assert_allclose(ref.object_pos[j], pos[order] + offset, atol=MM, rtol=0)
        for k, o in enumerate(order):
            assert _rot_err_deg(ref.object_quat[j, k], rot[o]) < DEG, (j, k)
        kp = ref.human_keypoints[j, 0]
        if np.isfinite(kp).all():
            np.testing.assert_allclose(kp, seq.keypoints_at(float(t)) + offset, atol=MM, rtol=0)


def test_discover_sorted(tree, tmp_path):
    root, seqs = tree
    assert discover_dexycb(root) == sorted(s.seq_dir for s in seqs)
    assert discover_dexycb(tmp_path / "absent") == []


def test_by_dexycb_index():
    assert by_dexycb_index(5).id == "ycb/006_mustard_bottle"
    assert by_dexycb_index(1).id == "ycb/002_master_chef_can"
    with pytest.raises(AssetError):
        by_dexycb_index(0)


@pytest.mark.parametrize("which", [0, 1])
def test_exact_at_source_rate(tree, which):
    _, seqs = tree
    seq = seqs[which]
    ref = load_dexycb_sequence(seq.seq_dir, fps=FPS, recenter=False)
    assert ref.T == N_FRAMES and ref.fps == FPS
    assert ref.hand_sides == (seq.side,)
    assert ref.human_keypoints.shape == (N_FRAMES, 1, 21, 3)
    for f in range(N_FRAMES):
        assert np.isfinite(ref.human_keypoints[f]).all() == seq.hand_annotated(f), f
    _check_against_truth(ref, seq, np.arange(N_FRAMES) / FPS, np.zeros(3))
    assert ref.meta["world_offset_m"] == [0.0, 0.0, 0.0]
    # wxyz, unit, sign-continuous
    q = ref.object_quat
    assert np.allclose(np.linalg.norm(q, axis=-1), 1.0)
    assert (np.sum(q[1:] * q[:-1], axis=-1) > 0).all()


def test_quaternion_sign_continuity():
    from dexbench.references.dexycb_raw import _continuous

    q = Rotation.from_euler("z", np.linspace(150, 210, 7)[:, None], degrees=True).as_quat(scalar_first=True)
    q[[2, 5]] *= -1  # the same rotations, hemisphere flipped
    out = _continuous(-q)
    assert out[0, 0] >= 0 and (np.sum(out[1:] * out[:-1], axis=-1) > 0).all()
    assert np.allclose(np.abs(np.sum(out * q, axis=-1)), 1.0)


def test_object_order_and_meta(tree):
    _, (a, b) = tree
    ref = load_dexycb_sequence(a.seq_dir)
    assert ref.object_ids == ("ycb/006_mustard_bottle", "ycb/002_master_chef_can", "ycb/011_banana")
    m = ref.meta
    assert m["source"] == "dexycb" and m["license"] == "CC BY-NC 4.0 (DexYCB)"
    assert m["original_fps"] == 30 and m["serial"] == MASTER and m["extrinsics"] == a.extrinsics_id
    assert m["ycb_ids"] == [1, 5, 10] and m["ycb_grasp_ind"] == 1 and m["object_order"] == [1, 0, 2]
    assert m["subject"] == a.subject and m["sequence"] == a.sequence
    assert isinstance(m["notes"], str) and m["notes"]
    ref_b = load_dexycb_sequence(b.seq_dir)
    assert ref_b.object_ids == ("ycb/025_mug", "ycb/004_sugar_box")
    assert ref_b.hand_sides == ("left",)


def test_recenter(tree):
    _, seqs = tree
    for seq in seqs:
        raw = load_dexycb_sequence(seq.seq_dir, fps=FPS, recenter=False)
        ref = load_dexycb_sequence(seq.seq_dir, fps=FPS)
        x0, y0, _ = seq.objects_at(0.0)[0][seq.grasp_ind]
        offset = np.array([-x0, -y0, 0.0])
        np.testing.assert_allclose(ref.meta["world_offset_m"], offset, atol=1e-6)
        np.testing.assert_allclose(ref.object_pos[0, 0, :2], 0.0, atol=1e-6)
        rec = np.asarray(ref.meta["world_offset_m"])
        np.testing.assert_allclose(ref.object_pos, raw.object_pos + rec, atol=1e-9)
        np.testing.assert_allclose(ref.human_keypoints, raw.human_keypoints + rec, atol=1e-9)
        np.testing.assert_array_equal(ref.object_quat, raw.object_quat)
        _check_against_truth(ref, seq, np.arange(N_FRAMES) / FPS, offset)


@pytest.mark.parametrize("which", [0, 1])
def test_resampled_to_40hz(tree, which):
    _, seqs = tree
    seq = seqs[which]
    ref = load_dexycb_sequence(seq.seq_dir, recenter=False)
    assert ref.fps == 40.0
    assert ref.T == math.floor((N_FRAMES - 1) * 40 / 30) + 1  # same span, ≈ num_frames·40/30
    assert abs(ref.T - N_FRAMES * 40 / 30) <= 2
    times = np.arange(ref.T) / 40.0
    _check_against_truth(ref, seq, times, np.zeros(3))
    # keypoints: NaN exactly when an interpolation source sample is not annotated
    for j, t in enumerate(times):
        x = t * FPS
        i = int(math.floor(x + 1e-9))
        exact = abs(x - round(x)) < 1e-9
        known = seq.hand_annotated(round(x)) if exact else (
            seq.hand_annotated(i) and seq.hand_annotated(i + 1))
        assert np.isfinite(ref.human_keypoints[j]).all() == known, j


@pytest.mark.parametrize("fps", [30.0, 40.0])
def test_pregrasp_step(tree, fps):
    _, seqs = tree
    for seq in seqs:
        ref = load_dexycb_sequence(seq.seq_dir, fps=fps)
        t_p = ref.pregrasp_step / fps
        # before the truth's motion onset (and before the hand is at its grasp pose)
        assert t_p < LIFT_FRAME / FPS
        assert t_p <= GRASP_FRAME / FPS
        assert ref.meta["pregrasp_rule"] == "contact"
        # not absurdly early: at the last frame where every keypoint is outside the object's
        # bounding sphere grown by 3 cm there can be no contact, so pregrasp is at or after it
        g = seq.grasp_ind
        lo, hi = np.abs(np.asarray(by_dexycb_index(seq.ycb_ids[g]).bounds_m))
        radius = float(np.linalg.norm(np.maximum(lo, hi))) + CONTACT_MARGIN_M + 0.02
        far = [f for f in range(N_FRAMES) if np.linalg.norm(
            seq.keypoints_at(f / FPS) - seq.objects_at(f / FPS)[0][g], axis=1).min() > radius]
        assert far and far == list(range(len(far)))  # the hand approaches monotonically
        assert t_p >= far[-1] / FPS


def test_unannotated_frames(tree):
    _, (a, _) = tree
    ref = load_dexycb_sequence(a.seq_dir, fps=FPS, recenter=False)
    assert np.isnan(ref.human_keypoints[[0, 1, 2]]).all()
    assert np.isfinite(ref.human_keypoints[3:]).all()
    # grasped object (output column 0) blank in all cameras at 0 (held) and 20 (mid-lift: slerp/lerp)
    for f in (0, 20):
        pos, rot = a.objects_at(f / FPS)
        assert np.linalg.norm(ref.object_pos[f, 0] - pos[1]) < MM
        assert _rot_err_deg(ref.object_quat[f, 0], rot[1]) < DEG
    np.testing.assert_allclose(ref.object_pos[20, 0], 0.5 * (ref.object_pos[19, 0] + ref.object_pos[21, 0]),
                               atol=1e-9)
    assert ref.meta["interpolated_object_frames"] == {
        "ycb/006_mustard_bottle": 2, "ycb/002_master_chef_can": 0, "ycb/011_banana": 4}


def test_fallback_to_other_serial(fresh):
    _, (a, _) = fresh
    ref = load_dexycb_sequence(a.seq_dir, fps=FPS, recenter=False)
    # master has no labels file at 22, 23 and no hand at 25, no chef can at 10
    for f in (22, 23, 25):
        np.testing.assert_allclose(ref.human_keypoints[f, 0], a.keypoints_at(f / FPS), atol=MM, rtol=0)
    for f in (10, 22, 23):
        pos, _ = a.objects_at(f / FPS)
        np.testing.assert_allclose(ref.object_pos[f], pos[[1, 0, 2]], atol=MM, rtol=0)
    assert ref.meta["fallback_serials"] == {OTHER: 4}
    # without the other camera, frame 22 has no labels at all
    shutil.rmtree(a.seq_dir / OTHER)
    with pytest.raises(ReferenceFormatError, match=r"labels_000022\.npz"):
        load_dexycb_sequence(a.seq_dir)


def test_import_round_trip(tree, tmp_path):
    root, seqs = tree
    paths = import_dexycb(root, tmp_path / "out")
    assert [p.name for p in paths] == [f"{s.subject}__{s.sequence}.npz" for s in seqs]
    assert paths.failures == []
    for p, s in zip(paths, seqs, strict=True):
        loaded = Reference.load(p)
        assert loaded.equals(load_dexycb_sequence(s.seq_dir))
        assert loaded.fps == 40.0 and loaded.meta["source"] == "dexycb"


def test_import_reports_failures(fresh, tmp_path):
    root, (a, b) = fresh
    (a.seq_dir / "meta.yml").write_text("serials: [1\n")  # broken YAML
    paths, failures = import_dexycb_report(root, tmp_path / "out")
    assert [p.name for p in paths] == [f"{b.subject}__{b.sequence}.npz"]
    assert len(failures) == 1 and failures[0][0] == a.seq_dir
    assert str(a.seq_dir / "meta.yml") in failures[0][1]
    res = import_dexycb(root, tmp_path / "out2")
    assert len(res) == 1 and len(res.failures) == 1
    shutil.rmtree(b.seq_dir / MASTER)
    shutil.rmtree(b.seq_dir / OTHER)
    with pytest.raises(ReferenceFormatError, match="no DexYCB sequence imported, 2 failed"):
        import_dexycb(root, tmp_path / "out3")
    with pytest.raises(ReferenceFormatError, match="has no DexYCB sequences"):
        import_dexycb(tmp_path / "empty", tmp_path / "out4")


def _one_line_naming(exc: pytest.ExceptionInfo, path) -> None:
    msg = str(exc.value)
    assert "\n" not in msg and str(path) in msg and ";" in msg


def test_error_missing_meta(fresh):
    _, (a, _) = fresh
    (a.seq_dir / "meta.yml").unlink()
    with pytest.raises(ReferenceFormatError) as exc:
        load_dexycb_sequence(a.seq_dir)
    _one_line_naming(exc, a.seq_dir / "meta.yml")


def test_error_corrupt_labels(fresh):
    _, (a, _) = fresh
    bad = a.seq_dir / MASTER / "labels_000003.npz"
    bad.write_bytes(b"PK\x03\x04 this is not a real archive")
    with pytest.raises(ReferenceFormatError) as exc:
        load_dexycb_sequence(a.seq_dir)
    _one_line_naming(exc, bad)
    bad.write_bytes(b"")
    with pytest.raises(ReferenceFormatError) as exc:
        load_dexycb_sequence(a.seq_dir)
    _one_line_naming(exc, bad)


def test_error_missing_extrinsics(fresh):
    root, (a, _) = fresh
    ext = root / "calibration" / f"extrinsics_{a.extrinsics_id}" / "extrinsics.yml"
    ext.unlink()
    with pytest.raises(ReferenceFormatError) as exc:
        load_dexycb_sequence(a.seq_dir)
    _one_line_naming(exc, ext)


def test_error_extrinsics_without_serial(fresh):
    import yaml

    root, (a, _) = fresh
    ext = root / "calibration" / f"extrinsics_{a.extrinsics_id}" / "extrinsics.yml"
    data = yaml.safe_load(ext.read_text())
    del data["extrinsics"][OTHER]
    ext.write_text(yaml.safe_dump(data))
    with pytest.raises(ReferenceFormatError, match=OTHER) as exc:
        load_dexycb_sequence(a.seq_dir)
    _one_line_naming(exc, ext)


def test_error_wrong_shape_and_never_annotated(fresh):
    _, (a, b) = fresh
    path = a.seq_dir / MASTER / "labels_000004.npz"
    with np.load(path) as d:
        arrays = dict(d)
    arrays["pose_y"] = arrays["pose_y"][:2]
    np.savez_compressed(path, **arrays)
    with pytest.raises(ReferenceFormatError, match="pose_y has shape") as exc:
        load_dexycb_sequence(a.seq_dir)
    _one_line_naming(exc, path)
    # blank the sugar box (object 0 of b) in every camera and frame
    for s in SERIALS:
        for p in sorted((b.seq_dir / s).glob("labels_*.npz")):
            with np.load(p) as d:
                arrays = dict(d)
            arrays["pose_y"][0] = 0.0
            np.savez_compressed(p, **arrays)
    with pytest.raises(ReferenceFormatError, match="ycb/004_sugar_box.*never annotated"):
        load_dexycb_sequence(b.seq_dir)


def test_error_bad_meta_values(fresh):
    import yaml

    _, (a, _) = fresh
    meta_path = a.seq_dir / "meta.yml"
    meta = yaml.safe_load(meta_path.read_text())
    for key, value, pattern in (("ycb_ids", [1, 99, 10], "ycb_ids has 99"),
                                ("ycb_grasp_ind", 3, "ycb_grasp_ind is 3"),
                                ("mano_sides", ["middle"], "mano_sides")):
        meta_path.write_text(yaml.safe_dump({**meta, key: value}))
        with pytest.raises(ReferenceFormatError, match=pattern) as exc:
            load_dexycb_sequence(a.seq_dir)
        _one_line_naming(exc, meta_path)
    del meta["num_frames"]
    meta_path.write_text(yaml.safe_dump(meta))
    with pytest.raises(ReferenceFormatError, match="num_frames"):
        load_dexycb_sequence(a.seq_dir)
