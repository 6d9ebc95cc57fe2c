"""Built-in task data shipped inside the package (``dexbench/shipped/``), content-hashed.

Everything that defines a built-in task and used to be computed on each machine is computed once,
by ``python -m dexbench.tasks.ship --write``, and shipped, so every machine loads the bytes CI
tested instead of re-running coacd, the demonstrator's physics or the retargeting optimiser
(whose floating-point results depend on the CPU and BLAS):

- ``objects/<ycb_name>/``: the procedural object assets (visual mesh, convex pieces from coacd,
  surface samples, mass and inertia in ``manifest.json``);
- ``references/<variant>-<object>.npz``: the built-in demonstrator's references (the played joint
  trajectory and the object motion the physics produced);
- ``retarget/<derivation>-<object>-<hand>.npz``: the joint trajectories the built-in references
  retarget to, for every hand (float32 ``qpos``; keypoints follow by forward kinematics).

``MANIFEST.json`` lists every file with its sha256 and the *key* it was built for (the generator
versions and parameters, never a library version). A file is used only when its key equals the
key the running code asks for; a stale one is ignored (the data is then computed here, and a test
fails in CI until the data is rebuilt). A file whose bytes do not match its hash is an error
naming the file and the fix. ``DEXBENCH_SHIPPED=0`` turns the shipped data off (the builder uses
it to compute fresh data).
"""

from __future__ import annotations

import functools
import json
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from dexbench.assets.cache import sha256_file
from dexbench.errors import AssetError

SHIPPED_DIR = Path(__file__).resolve().parent.parent / "shipped"
MANIFEST_NAME = "MANIFEST.json"
FORMAT_VERSION = 1
_FIX = "reinstall dexbench (pip install --force-reinstall dexbench) or restore the file from git"


def enabled() -> bool:
    """Whether shipped data is used (``DEXBENCH_SHIPPED=0`` turns it off)."""
    return os.environ.get("DEXBENCH_SHIPPED", "1").strip() not in ("0", "false", "no", "off")


def canonical(key: Mapping[str, Any]) -> str:
    """The canonical JSON text of a key (sorted, compact): what keys are compared by."""
    return json.dumps(key, sort_keys=True, separators=(",", ":"), default=str)


@functools.lru_cache(maxsize=1)
def manifest() -> dict[str, Any]:
    """The shipped manifest (``{"files": {}}`` when nothing is shipped)."""
    path = SHIPPED_DIR / MANIFEST_NAME
    if not path.is_file():
        return {"format": FORMAT_VERSION, "files": {}}
    try:
        data = json.loads(path.read_text())
        if not isinstance(data.get("files"), dict):
            raise ValueError("no 'files' table")
    except (OSError, ValueError, AttributeError) as exc:
        raise AssetError(f"shipped data manifest {path} is unreadable ({exc}): {_FIX}") from None
    return data


@functools.lru_cache(maxsize=4096)
def _verified(rel: str, size: int, mtime_ns: int) -> str:
    """Hash-check one shipped file (once per process and file version)."""
    entry = manifest()["files"][rel]
    digest = sha256_file(SHIPPED_DIR / rel)
    if digest != entry["sha256"]:
        raise AssetError(f"shipped data file {SHIPPED_DIR / rel} is corrupt (sha256 {digest[:12]}…, "
                         f"expected {entry['sha256'][:12]}…): {_FIX}")
    return digest


def lookup(rel: str, key: Mapping[str, Any]) -> Path | None:
    """The shipped file ``rel`` (relative to ``dexbench/shipped``) when it was built for ``key``.

    None when shipped data is off, the file is not shipped, or it was built for another key
    (stale). Raises `AssetError` naming the file when it is missing or its bytes are corrupt.
    """
    if not enabled():
        return None
    entry = manifest()["files"].get(rel)
    if entry is None or entry.get("key") != canonical(key):
        return None
    path = SHIPPED_DIR / rel
    try:
        st = path.stat()
    except OSError:
        raise AssetError(f"shipped data file {path} is missing: {_FIX}") from None
    _verified(rel, st.st_size, st.st_mtime_ns)
    return path


def lookup_dir(rel: str, key: Mapping[str, Any]) -> Path | None:
    """A shipped folder ``rel`` (its files listed as ``rel/<name>``) built for ``key``: every file
    is hash-checked. None as in `lookup`."""
    if not enabled():
        return None
    files = [f for f in manifest()["files"] if f.startswith(rel.rstrip("/") + "/")]
    if not files:
        return None
    for f in files:
        if lookup(f, key) is None:
            return None
    return SHIPPED_DIR / rel


def file_digest(rel: str) -> str | None:
    """The recorded sha256 of a shipped file (None when not shipped)."""
    entry = manifest()["files"].get(rel)
    return None if entry is None else str(entry["sha256"])


def clear() -> None:
    """Forget the manifest and verified files (after the builder rewrote them)."""
    manifest.cache_clear()
    _verified.cache_clear()
