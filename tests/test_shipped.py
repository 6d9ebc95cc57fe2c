"""Shipped built-in task data, object mesh kinds and task fingerprints (issue: tasks are the same
everywhere)."""

from __future__ import annotations

import random
import shutil

import gymnasium as gym
import pytest

import dexbench.registry
from dexbench.assets import shipped
from dexbench.errors import AssetError

dexbench.registry.register_all()

ADROIT_SAMPLE = ("DexBench/Relocate-mustard-v2", "DexBench/Track-mug-builtin_far-v2",
                 "DexBench/Grasp-sugar_box-v2", "DexBench/Pour-mug-v2",
                 "DexBench/PlaceInside-tomato_soup_can-v2", "DexBench/Conveyor-mustard-v2")


def _no_local_computation(monkeypatch):
    """Make every step that used to run on each machine fail: coacd, the demonstrator's physics
    and the retargeting optimiser."""
    from dexbench.assets.objects import loader
    from dexbench.references import retarget, synthetic

    def forbidden(*args, **kwargs):
        raise AssertionError("computed locally instead of loading the shipped data")

    monkeypatch.setattr(loader, "_build_procedural_entry", forbidden)
    monkeypatch.setattr(synthetic, "demonstrate", forbidden)
    monkeypatch.setattr(retarget.Retargeter, "solve", forbidden)


def _fresh_caches(monkeypatch, tmp_path):
    from dexbench.assets.objects import loader
    from dexbench.references import synthetic

    monkeypatch.setenv("DEXBENCH_CACHE", str(tmp_path / "cache"))
    loader.clear_memory_cache()
    synthetic._cached.cache_clear()
    synthetic._load_shipped.cache_clear()


def test_every_shipped_file_matches_its_hash_and_is_listed():
    files = shipped.manifest()["files"]
    assert files, "no shipped data: run python -m dexbench.tasks.ship --write"
    on_disk = {p.relative_to(shipped.SHIPPED_DIR).as_posix()
               for p in shipped.SHIPPED_DIR.rglob("*") if p.is_file()} - {shipped.MANIFEST_NAME}
    assert on_disk == set(files)
    for rel, entry in files.items():
        assert shipped.sha256_file(shipped.SHIPPED_DIR / rel) == entry["sha256"], rel
    assert shipped.manifest()["built_with"]["mujoco"]


def test_shipped_objects_and_references_are_current():
    """A stale entry (its key differs from what the code asks for) would be silently recomputed on
    every machine: rebuild with `python -m dexbench.tasks.ship --write`."""
    from dataclasses import replace

    from dexbench.assets.objects.catalogue import OBJECTS
    from dexbench.assets.objects.loader import load_object, procedural_key
    from dexbench.references import synthetic

    for info in OBJECTS:
        assert shipped.lookup_dir(f"objects/{info.ycb_name}", procedural_key(info)) is not None, info
        asset = load_object(info.short, mesh="procedural")
        assert str(asset.visual_mesh).startswith(str(shipped.SHIPPED_DIR))
        assert asset.inertia is not None
        for variant, angle in synthetic.CARRY_VARIANTS.items():
            grasp = synthetic.grasp_for(info.short, "procedural")
            grasp = replace(grasp, goal_angle=grasp.goal_angle + angle) if angle else grasp
            key = synthetic.reference_key(info.short, grasp, asset)
            assert shipped.lookup(synthetic.shipped_name(info.short, variant), key), (info, variant)


def test_builtin_adroit_tasks_build_from_shipped_data_alone(monkeypatch, tmp_path):
    _fresh_caches(monkeypatch, tmp_path)
    _no_local_computation(monkeypatch)
    for tid in ADROIT_SAMPLE:
        env = gym.make(tid).unwrapped
        assert env.object_mesh == "procedural"
        env.reset(seed=0)
        env.step(env.action_space.sample() * 0)
        env.close()


def test_a_corrupt_shipped_file_is_a_one_line_error_naming_it(monkeypatch, tmp_path):
    copy = tmp_path / "shipped"
    shutil.copytree(shipped.SHIPPED_DIR, copy)
    monkeypatch.setattr(shipped, "SHIPPED_DIR", copy)
    shipped.clear()
    _fresh_caches(monkeypatch, tmp_path)
    piece = copy / "objects" / "006_mustard_bottle" / "collision_00.stl"
    data = bytearray(piece.read_bytes())
    data[100] ^= 0xFF
    piece.write_bytes(bytes(data))
    from dexbench.assets.objects import load_object

    with pytest.raises(AssetError) as err:
        load_object("mustard", mesh="procedural")
    msg = str(err.value)
    assert "\n" not in msg and str(piece) in msg and "corrupt" in msg and "reinstall" in msg
    shipped.clear()


def test_shipped_data_off_recomputes_the_same_task(monkeypatch, tmp_path):
    """The builder's own check: with the shipped data off, this machine recomputes identical
    bytes for a built-in Adroit task (the data CI tested is what this code makes)."""
    fp = gym.make("DexBench/Relocate-banana-v2").unwrapped.fingerprint
    _fresh_caches(monkeypatch, tmp_path)
    monkeypatch.setenv("DEXBENCH_SHIPPED", "0")
    env = gym.make("DexBench/Relocate-banana-v2").unwrapped
    assert env.fingerprint == fp, (
        "built-in data recomputed here differs from the shipped data: coacd or the demonstrator "
        "is not reproducible on this machine (the shipped data is what every machine uses)")


def test_fingerprint_is_the_same_with_and_without_a_data_root(monkeypatch, tmp_path):
    rng = random.Random(0)
    ids = [e.id for e in dexbench.registry.iter_tasks()
           if e.source in ("builtin", "builtin_carry") and e.task.hand == "adroit"]
    sample = list(ADROIT_SAMPLE) + rng.sample(ids, 4)
    with_root = {t: gym.make(t).unwrapped.fingerprint for t in sample}
    _fresh_caches(monkeypatch, tmp_path)
    monkeypatch.setenv("DEXBENCH_DATA", "")
    without = {t: gym.make(t).unwrapped.fingerprint for t in sample}
    assert with_root == without


def test_fingerprint_changes_with_what_defines_the_task():
    base = gym.make("DexBench/Relocate-mustard-v2").unwrapped
    again = gym.make("DexBench/Relocate-mustard-v2").unwrapped
    assert base.fingerprint == again.fingerprint and len(base.fingerprint) == 64
    assert gym.make("DexBench/Relocate-mustard-v2", reward="tracking").unwrapped.fingerprint \
        != base.fingerprint
    assert gym.make("DexBench/Relocate-mustard-builtin_far-v2").unwrapped.fingerprint \
        != base.fingerprint
    from dexbench.tasks.fingerprint import task_fingerprint

    ref = base.reference.copy()
    ref.object_pos = ref.object_pos.copy()
    ref.object_pos[-1, 0, 0] += 1e-4  # 0.1 mm on the goal
    spec = base.task.hand.model()
    assert task_fingerprint(spec, ref, base.task_config()) != task_fingerprint(
        spec, base.reference, base.task_config())


def test_builtin_tasks_can_ask_for_the_scanned_meshes(data_root):
    env = gym.make("DexBench/Relocate-mustard-v2", object_mesh="ycb").unwrapped
    assert env.object_mesh == "ycb"
    assert env.fingerprint != gym.make("DexBench/Relocate-mustard-v2").unwrapped.fingerprint


def test_a_dexycb_task_without_its_scan_is_an_error_not_a_fallback(data_root_without_scans):
    from dexbench.tasks.factory import make_env

    with pytest.raises(AssetError) as err:
        make_env("DexBench/Relocate-mustard-s01_20200709_143211-v2")
    msg = str(err.value)
    assert "\n" not in msg and "YCB scan" in msg and "DEXBENCH_DATA" in msg


@pytest.mark.slow
def test_every_builtin_pip_hand_id_has_one_fingerprint_with_and_without_data(data_root, monkeypatch,
                                                                              tmp_path):
    """Every built-in id on the hands that ship with pip packages, and a seeded sample of 24 on
    the Menagerie hands, build the same task (fingerprint) with the shared data and without it;
    the built-in ones from the shipped data alone."""
    from dexbench.errors import MenagerieUnavailable
    from dexbench.registry import PIP_HANDS, iter_tasks
    from dexbench.tasks.factory import make_env

    builtin = [e for e in iter_tasks() if e.source in ("builtin", "builtin_carry")]
    pip_ids = [e.id for e in builtin if e.task.hand in PIP_HANDS]
    others = [e.id for e in builtin if e.task.hand not in PIP_HANDS]
    ids = pip_ids + random.Random(0).sample(others, 24)

    def fingerprints() -> dict[str, str]:
        out = {}
        for tid in ids:
            try:
                env = make_env(tid)
            except MenagerieUnavailable:
                continue
            out[tid] = env.fingerprint
            env.close()
        return out

    with_root = fingerprints()
    _fresh_caches(monkeypatch, tmp_path)
    _no_local_computation(monkeypatch)
    monkeypatch.setenv("DEXBENCH_DATA", "")
    without = fingerprints()
    assert len(with_root) >= len(pip_ids)
    differ = [t for t in with_root if with_root[t] != without.get(t)]
    assert not differ, f"{len(differ)} ids change with the data root, e.g. {differ[0]}"


def test_grab_track_tasks_use_the_grab_meshes(data_root):
    env = gym.make("DexBench/Track-grab_hammer-use1-v2").unwrapped
    assert env.object_mesh == "grab" and len(env.fingerprint) == 64
    env.reset(seed=0)
    env.step(env.action_space.sample() * 0)
