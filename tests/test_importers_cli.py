"""`dexbench data import`, imported references as tasks on every hand, `list --hand`, `info`."""

from __future__ import annotations

import json

import gymnasium as gym
import numpy as np
import pytest

from dexbench.cli import main
from dexbench.registry import DEXTEROUS_HANDS as KNOWN_HANDS
from dexbench.registry import list_tasks, register_all
from tests.dexycb_tree import write_tree


@pytest.fixture()
def imported(tmp_path, monkeypatch):
    """A raw DexYCB tree imported with the CLI into a folder registered via DEXBENCH_IMPORTED."""
    root = tmp_path / "dexycb"
    write_tree(root)
    out = tmp_path / "imported" / "dexycb"
    assert main(["data", "import", "dexycb", str(root), "--out", str(out)]) == 0
    monkeypatch.setenv("DEXBENCH_IMPORTED", str(tmp_path / "imported"))
    return out


def test_imported_dexycb_references_are_tasks_on_every_hand(imported, capsys):
    tasks = list_tasks(family="Relocate", source="dexycb_raw")
    refs = {(e.task.object, e.task.reference) for e in tasks}
    assert len(refs) == 2 and len(tasks) == 2 * len(KNOWN_HANDS)
    assert {e.task.hand for e in tasks} == set(KNOWN_HANDS)
    register_all()
    for hand in ("shadow", "adroit"):
        entry = next(e for e in tasks if e.task.hand == hand)
        # The test tree has no YCB scans; the mesh kind is not what this test is about.
        env = gym.make(entry.id, object_mesh="procedural")
        obs, info = env.reset(seed=0)
        assert np.abs(info["fingertip_pos"] - info["ref_fingertip_pos"]).max() < 2e-3
        for _ in range(3):
            obs, *_ = env.step(env.action_space.sample())
        assert np.isfinite(obs).all()
        env.close()


def test_import_of_a_missing_folder_fails_cleanly(tmp_path, capsys):
    assert main(["data", "import", "dexycb", str(tmp_path / "nope")]) == 2
    err = capsys.readouterr().err
    assert "does not exist" in err and "\n" == err[-1] and err.count("\n") == 1


def test_list_filters_by_hand(capsys):
    assert main(["list", "--family", "Relocate", "--source", "builtin", "--hand", "robotiq",
                 "--count"]) == 0
    assert capsys.readouterr().out.strip() == "21"
    assert main(["list", "--family", "Relocate", "--source", "builtin", "--hand", "allegro_left"]) == 0
    ids = capsys.readouterr().out.split()
    assert len(ids) == 21 and all(i.endswith("-allegro_left-v2") for i in ids)


def test_info_prints_the_task_card(capsys):
    from dexbench.assets.hands import get_hand

    get_hand("allegro").model()  # skips (conftest) when the Menagerie model cannot be had here
    assert main(["info", "DexBench/Relocate-mustard-allegro-v2"]) == 0
    out = capsys.readouterr().out
    for field in ("family", "object", "source", "hand", "horizon", "action size",
                  "observation size", "success", "fingertips"):
        assert field in out
    assert "allegro (right; MuJoCo Menagerie wonik_allegro" in out
    assert "thumb, index, middle, ring" in out and "action size       22" in out
    assert "object mesh       procedural" in out and "fingerprint" in out


def test_tcdm_import_with_shared_data(data_root, tmp_path, capsys):
    out = tmp_path / "tcdm"
    assert main(["data", "import", "tcdm", str(data_root / "tcdm_grab"), "--out", str(out)]) == 0
    text = capsys.readouterr()
    assert "imported 36 references" in text.out and "(0 failed)" in text.out
    assert len(list(out.glob("*.npz"))) == 36 and (out / "index.json").is_file()
    rows = json.loads((out / "index.json").read_text())["references"]
    door = next(r for r in rows if r["file"] == "door_open.npz")  # the articulated door
    assert (door["object"], door["name"], door["source"]) == ("tcdm_door", "open", "tcdm_articulated")


def test_unseen_dexycb_derived_files_import_and_run(data_root, tmp_path, monkeypatch, capsys):
    """A DexYCB-derived (ViViDex-format) file of a subject and date DexBench has never seen,
    imported from a folder outside the data root, registers as Relocate tasks and runs: the
    importer reads the format, not the shared folder's list of files."""
    import shutil

    src = sorted((data_root / "dexycb_vividex" / "trajectories").glob("ycb-006_mustard_bottle-*"))[0]
    folder = tmp_path / "unseen" / "trajectories"
    folder.mkdir(parents=True)
    name = "ycb-006_mustard_bottle-20211224-subject-09-20211224_101500.npz"
    shutil.copy(src, folder / name)
    out = tmp_path / "imported" / "vividex"
    assert main(["data", "import", "vividex", str(folder.parent), "--out", str(out)]) == 0
    assert "imported 1 references" in capsys.readouterr().out
    monkeypatch.setenv("DEXBENCH_IMPORTED", str(tmp_path / "imported"))
    monkeypatch.setenv("DEXBENCH_CACHE", str(tmp_path / "cache"))
    (task,) = [e for e in list_tasks(family="Relocate", hand="adroit")
               if e.task.reference == "s09_20211224_101500"]
    assert task.subject == 9
    register_all()
    env = gym.make(task.id)
    obs, info = env.reset(seed=0)
    for a in env.unwrapped.reference_actions[1:6]:
        obs, *_ = env.step(a)
    assert np.isfinite(obs).all()
    env.close()
