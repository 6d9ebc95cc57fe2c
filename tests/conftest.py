"""Shared test fixtures: an isolated-but-persistent cache and the optional shared data root."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

# One cache for the whole test session (procedural meshes and built-in references are built once).
os.environ.setdefault("DEXBENCH_CACHE", str(Path(__file__).resolve().parent.parent / ".test-cache"))
os.environ.setdefault("MUJOCO_GL", "egl")


@pytest.fixture(scope="session")
def data_root():
    """The shared data root, or skip (with the reason) when this machine has none."""
    from dexbench.paths import data_root as find

    root = find()
    if root is None:
        pytest.skip("shared data absent: set DEXBENCH_DATA to a folder laid out like shared/data")
    return root


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    """A test that reaches a Menagerie hand model this machine cannot have (no MENAGERIE_ROOT, no
    cached copy, no download) is skipped with the model's one-line reason, not failed."""
    outcome = yield
    report = outcome.get_result()
    if call.excinfo is None or report.outcome != "failed":
        return
    from dexbench.errors import MenagerieUnavailable

    if call.excinfo.errisinstance(MenagerieUnavailable):
        report.outcome = "skipped"
        report.longrepr = (str(item.path), item.location[1] or 0,
                           f"Skipped: {str(call.excinfo.value).splitlines()[0]}")


@pytest.fixture
def data_root_without_scans(data_root, monkeypatch, tmp_path):
    """A data root holding the DexYCB-derived references but no YCB scans (set as DEXBENCH_DATA)."""
    from dexbench.assets.objects import loader

    root = tmp_path / "data"
    root.mkdir()
    (root / "dexycb_vividex").symlink_to(data_root / "dexycb_vividex")
    monkeypatch.setenv("DEXBENCH_DATA", str(root))
    loader.clear_memory_cache()
    return root
