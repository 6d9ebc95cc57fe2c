"""What the reference readers share: the one-line failure, reading ``.npz`` / YAML files without
running anything from them, and the checks every importer makes on a source's arrays.

Every failure is a `ReferenceFormatError` of one line: ``<source>: <field> <problem>; <fix>``
(`failer`) or, for a file as a whole, ``<path>: <problem>; <fix>`` (`fail_at`).
"""

from __future__ import annotations

import os
import zipfile
import zlib
from collections.abc import Callable
from pathlib import Path
from typing import Any, NoReturn

import numpy as np

from dexbench import paths
from dexbench.errors import ReferenceFormatError

#: ``fail(field, problem, fix)``: raise the one-line `ReferenceFormatError` (see `failer`).
Fail = Callable[..., NoReturn]
#: What reading a damaged ``.npz`` raises (numpy, zipfile, zlib), turned into one-line errors.
NPZ_ERRORS = (OSError, ValueError, EOFError, zipfile.BadZipFile, zlib.error, KeyError,
              NotImplementedError, RuntimeError)


def failer(source: str, default_fix: str | None = None) -> Fail:
    """``fail(field, problem, fix=default_fix)`` raising ``<source>: <field> <problem>; <fix>``."""

    def fail(fld: str, problem: str, fix: str | None = default_fix) -> NoReturn:
        raise ReferenceFormatError(f"{source}: {fld} {problem}; {fix}")

    return fail


def fail_at(path: Path | str, problem: str, fix: str) -> NoReturn:
    """Raise ``<path>: <problem>; <fix>``, the problem folded onto one line."""
    problem = " ".join(str(problem).split())  # one line
    raise ReferenceFormatError(f"{path}: {problem}; {fix}")


# ---------------------------------------------------------------------- files
def read_npz(path: str | os.PathLike[str]) -> dict[str, np.ndarray]:
    """All arrays of an ``.npz`` (no pickle), or ReferenceFormatError if it cannot be read."""
    path = Path(path)
    if not path.is_file():
        raise ReferenceFormatError(
            f"{path}: no such reference file; check the path or re-import / re-download it"
        )
    cause = ""
    try:
        with open(path, "rb") as f:
            magic = f.read(4)
        if magic[:2] != b"PK":
            what = "a .npy array" if magic == b"\x93NUM" else (
                "an empty file" if not magic else f"starts with {magic!r}")
            raise ValueError(f"not a zip archive: {what}")
        data = np.load(path, allow_pickle=False)
        if not isinstance(data, np.lib.npyio.NpzFile):
            cause = "a .npy array, not an .npz archive"
        else:
            with data:
                return {k: data[k] for k in data.files}
    except NPZ_ERRORS as exc:
        kind = "zlib.error" if isinstance(exc, zlib.error) else type(exc).__name__
        cause = f"{kind}: {exc}".splitlines()[0]
    raise ReferenceFormatError(
        f"{path}: not a readable reference .npz ({cause}); re-import or re-download it"
    )


def read_yaml(path: Path, what: str) -> dict[str, Any]:
    """The mapping in a DexYCB YAML file (``what`` it is, for the message), read safely."""
    import yaml

    if not path.is_file():
        fail_at(path, f"is missing ({what})", "check the DexYCB root / calibration folder or "
                "re-extract the dataset archive")
    try:
        data = yaml.safe_load(path.read_text())
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as exc:
        fail_at(path, f"is not readable YAML ({type(exc).__name__}: {str(exc).splitlines()[0]})",
                "re-extract the file from the DexYCB archive")
    if not isinstance(data, dict):
        fail_at(path, f"holds a {type(data).__name__}, not a mapping ({what})",
                "re-extract the file from the DexYCB archive")
    return data


def source_dir(data_root: Path | str | None, subdir: tuple[str, ...]) -> Path | None:
    """``<data_root>/<subdir...>`` (default root: ``paths.data_root()``); None without a root."""
    root = paths.data_root() if data_root is None else Path(data_root)
    return None if root is None else root.joinpath(*subdir)


def npz_names(folder: Path | None) -> list[str]:
    """The ``.npz`` file names in ``folder``, sorted; [] when it is None or absent."""
    if folder is None:
        return []
    try:
        return sorted(e.name for e in os.scandir(folder) if e.name.endswith(".npz"))
    except (FileNotFoundError, NotADirectoryError):
        return []


# ---------------------------------------------------------------------- source arrays
def read_int(data: dict[str, np.ndarray], key: str, fail: Fail) -> int:
    """The integer scalar ``data[key]``; ``fail(field, problem)`` reports anything else."""
    a = data[key]
    if a.shape != () or a.dtype.kind not in "iu":
        fail(key, f"is {a!r}, expected an integer scalar")
    return int(a)


def read_substeps(data: dict[str, np.ndarray], fail: Fail) -> tuple[int, int]:
    """``SIM_SUBSTEPS`` and ``DATA_SUBSTEPS`` (positive) of a DexYCB-derived or TCDM file."""
    out = []
    for key in ("SIM_SUBSTEPS", "DATA_SUBSTEPS"):
        value = read_int(data, key, fail)
        if value <= 0:
            fail(key, f"is {value}, must be > 0")
        out.append(value)
    return out[0], out[1]


def check_numbers(key: str, a: np.ndarray, fail: Fail) -> None:
    """``data[key]`` holds finite numbers (else ``fail`` names the first bad frame)."""
    if a.dtype.kind not in "fiu":
        fail(key, f"has dtype {a.dtype}, expected numbers")
    if not np.isfinite(a).all():
        fail(key, f"has NaN/inf (first at frame {int(np.argwhere(~np.isfinite(a))[0][0])})")


def quat_norms(key: str, quat: np.ndarray, fail: Fail) -> np.ndarray:
    """The norms (T, 1) of quaternions (T, 4), none of them (near) zero (else ``fail``)."""
    norms = np.linalg.norm(quat, axis=-1, keepdims=True)
    if (norms < 1e-6).any():
        fail(key, f"has a zero quaternion at frame {int(np.argmax(norms[:, 0] < 1e-6))}")
    return norms
