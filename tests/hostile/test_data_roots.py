"""Hostile data roots: a file that cannot become a task is skipped with one warning line and
never costs the other ids (issue 14 item 6)."""

from __future__ import annotations

import json
import warnings

import pytest

from dexbench.references import library

REAL = "ycb-006_mustard_bottle-20200709-subject-01-20200709_143211.npz"


def _traj(root):  # noqa: N802 - reads as a path constant
    return root / "data" / "dexycb_vividex" / "trajectories"


@pytest.fixture
def root(tmp_path, monkeypatch):
    """A data root with one well-named DexYCB-derived file (names are all discovery reads)."""
    folder = tmp_path / "data" / "dexycb_vividex" / "trajectories"
    folder.mkdir(parents=True)
    (folder / REAL).write_bytes(b"")
    monkeypatch.setenv("DEXBENCH_DATA", str(tmp_path / "data"))
    monkeypatch.setenv("DEXBENCH_IMPORTED", str(tmp_path / "imported"))
    monkeypatch.setattr(library, "_SKIPPED", set())
    return tmp_path


def _discover():
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        refs = library.discover()
    return refs, [str(w.message) for w in caught
                  if issubclass(w.category, library.SkippedReferenceWarning)]


def test_a_file_for_an_unknown_object_is_skipped_with_one_line(root):
    stray = _traj(root) / "ycb-999_rocket-20200709-subject-01-20200709_143211.npz"
    stray.write_bytes(b"")
    refs, warned = _discover()
    assert any(r.source == "dexycb" and r.object == "mustard" for r in refs)
    assert any(r.source == "builtin" for r in refs)
    assert len(warned) == 1 and "999_rocket" in warned[0] and "\n" not in warned[0]
    assert "remove or rename" in warned[0]


def test_registration_survives_a_stray_file(root):
    from dexbench.registry import iter_tasks

    (_traj(root) / "ycb-999_rocket-20200709-subject-01-20200709_143211.npz").write_bytes(b"")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", library.SkippedReferenceWarning)
        ids = [e.id for e in iter_tasks()]
    assert "DexBench/Relocate-mustard-v2" in ids
    assert "DexBench/Relocate-mustard-s01_20200709_143211-v2" in ids


def _index(root, rows):
    folder = root / "imported" / "mine"
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "index.json").write_text(json.dumps({"format_version": 1, "references": rows}))
    return folder


GOOD = {"object": "mustard", "name": "mine_1", "source": "dexycb_raw", "file": "mine_1.npz"}


@pytest.mark.parametrize("row, reason", [
    ({**GOOD, "file": "../../outside.npz"}, "lies outside"),
    ({**GOOD, "file": "/etc/passwd"}, "lies outside"),
    ({**GOOD, "name": "bad-name"}, "letters, digits and _"),
    ({**GOOD, "object": "mustard/../x"}, "letters, digits and _"),
    ({k: v for k, v in GOOD.items() if k != "file"}, "lacks object/name/source/file"),
    ("not a row", "lacks object/name/source/file"),
])
def test_imported_index_rows_are_validated(root, row, reason):
    _index(root, [GOOD, row])
    refs, warned = _discover()
    mine = [r for r in refs if r.source == "dexycb_raw"]
    assert [r.name for r in mine] == ["mine_1"]  # the good row stays
    assert len(warned) == 1 and reason in warned[0] and "\n" not in warned[0]


@pytest.mark.parametrize("text", ["{not json", json.dumps({"references": "x"}), json.dumps([1, 2]),
                                  json.dumps({"nothing": []})])
def test_a_damaged_index_is_skipped_with_one_line(root, text):
    folder = _index(root, [GOOD])
    (folder / "index.json").write_text(text)
    refs, warned = _discover()
    assert not [r for r in refs if r.source == "dexycb_raw"]
    assert any(r.source == "dexycb" for r in refs)
    assert len(warned) == 1 and "unreadable index" in warned[0]


def test_each_skip_warns_once(root):
    (_traj(root) / "ycb-999_rocket-20200709-subject-01-20200709_143211.npz").write_bytes(b"")
    assert len(_discover()[1]) == 1
    assert _discover()[1] == []
