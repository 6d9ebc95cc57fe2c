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
