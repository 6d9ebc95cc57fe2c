"""The task fingerprint: a hash of everything a task is made from, never of a compiled model.

Inputs, each hashed in a fixed order (sha256):
1. the scene's MJCF text as DexBench generates it (``MjSpec.to_xml()``), with every ``file=``
   attribute replaced by the sha256 of that file's bytes and the asset-folder attributes dropped,
   so the text does not depend on where the package or the cache lives;
2. the reference arrays (`Reference.to_arrays`): names, shapes, dtypes and values, floats at
   float32 precision (*choice*: a derived reference computed on another CPU may differ in its last
   bits of float64; that is not a different task);
3. the task config: id, family, hand (name and version), object mesh kind, horizon, the family's
   config (`Family.config_dict`: its thresholds, windows and constants) and the env options that
   change an episode (reward spec, action mode, start mode and the start distribution's version,
   `dexbench.tasks.starts`).

``FINGERPRINT_VERSION`` is the recipe's version: changing what is hashed changes every fingerprint
without changing any task (docs/VERSIONING.md).

Two runs whose fingerprints differ ran different tasks; results are then not compared.
"""

from __future__ import annotations

import functools
import hashlib
import json
import re
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from dexbench.assets.cache import sha256_file
from dexbench.references.reference import Reference

FINGERPRINT_VERSION = 2  # 2: the family config (`Family.config_dict`) is hashed too
_FILE_ATTR = re.compile(r'\bfile="([^"]*)"')
_DIR_ATTR = re.compile(r'\s(?:meshdir|texturedir|assetdir)="[^"]*"')


@functools.lru_cache(maxsize=4096)
def _file_sha(path: str, size: int, mtime_ns: int) -> str:
    return sha256_file(path)


def file_sha256(path: Path) -> str:
    """sha256 of a file's bytes (memoised per path, size and mtime); ``missing`` when absent."""
    try:
        st = path.stat()
    except OSError:
        return "missing"
    return _file_sha(str(path), st.st_size, st.st_mtime_ns)


def _asset_files(spec: mujoco.MjSpec) -> dict[str, Path]:
    """``file`` attribute value → resolved path, for the spec's meshes, textures and height fields."""
    base = Path(spec.modelfiledir or ".")
    out: dict[str, Path] = {}
    groups = ((spec.meshes, spec.meshdir), (spec.hfields, spec.meshdir),
              (spec.textures, spec.texturedir))
    for elements, folder in groups:
        for element in elements:
            name = element.file
            if not name or name in out:
                continue
            candidates = [Path(name)] if Path(name).is_absolute() else [
                base / (folder or "") / name, base / name]
            out[name] = next((c for c in candidates if c.is_file()), candidates[0])
    return out


def scene_text(spec: mujoco.MjSpec) -> str:
    """The spec's MJCF with file paths replaced by content hashes (location-independent)."""
    files = {name: file_sha256(path) for name, path in _asset_files(spec).items()}
    xml = _DIR_ATTR.sub("", spec.to_xml())
    return _FILE_ATTR.sub(lambda m: f'file="sha256:{files.get(m.group(1), "unresolved")}"', xml)


def _update_arrays(h: Any, arrays: Mapping[str, np.ndarray]) -> None:
    for name in sorted(arrays):
        a = np.asarray(arrays[name])
        if a.dtype.kind == "f":
            a = a.astype(np.float32)
        elif a.dtype.kind == "U":
            a = np.asarray([str(x) for x in a.ravel()] if a.ndim else str(a))
        h.update(f"{name}|{a.dtype.str}|{a.shape}|".encode())
        h.update(a.tobytes() if a.dtype.kind != "U" else json.dumps(a.tolist()).encode())


def task_fingerprint(spec: mujoco.MjSpec, reference: Reference, config: Mapping[str, Any]) -> str:
    """Hex sha256 of a task's scene, reference and config (see the module doc)."""
    h = hashlib.sha256(f"dexbench-task-fingerprint-v{FINGERPRINT_VERSION}\n".encode())
    h.update(scene_text(spec).encode())
    _update_arrays(h, reference.to_arrays())
    h.update(json.dumps(dict(config), sort_keys=True, default=str).encode())
    return h.hexdigest()
