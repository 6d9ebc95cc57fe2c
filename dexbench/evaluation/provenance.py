"""Where a result came from: this machine and its software (`describe`), and the task
definitions its episodes ran (`tasks_info`).

`describe` never fails: whatever cannot be found out (no git, no /proc/cpuinfo, a package that is
not installed) is None. Its keys:

- ``dexbench_version``; ``git_commit`` (``git rev-parse HEAD`` of the checkout dexbench is imported
  from, None for an installed copy) and ``git_dirty`` (tracked files modified; None without a
  commit);
- ``python``: ``{"version", "implementation"}``; ``packages``: `PACKAGES` → version or None;
- ``cpu``: ``{"model", "flags" (those of `SIMD_FLAGS` the CPU has, sorted), "machine", "count"}``;
- ``threads``: `THREAD_VARS` → the value in this (the evaluating) process's environment, or None
  (worker processes default the unset ones to 1: `dexbench.evaluation.parallel`);
- ``os``: ``platform.platform()``;
- ``tasks``: ``{task_id: {"fingerprint", "object_mesh"}}``, filled by `evaluate` from the episode
  records (`tasks_info`); None values until then.

``fingerprint`` (a hex sha256 of the task's inputs) and ``object_mesh`` (``"procedural"``,
``"ycb"`` or ``"grab"``) are read from the built env (`env_info`), so they travel with each
episode record from wherever the env was built.
"""

from __future__ import annotations

import os
import platform
import subprocess
from collections.abc import Iterable
from importlib import metadata
from pathlib import Path
from typing import Any

PACKAGES = ("mujoco", "numpy", "scipy", "trimesh", "coacd", "gymnasium", "gymnasium-robotics")
SIMD_FLAGS = ("sse4_2", "avx", "avx2", "avx512f", "fma", "neon", "asimd")
THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")
TASK_FIELDS = ("fingerprint", "object_mesh")
_GIT_TIMEOUT_S = 5.0


def describe(task_ids: Iterable[str] = ()) -> dict[str, Any]:
    """This machine and its software (module docstring), with a ``tasks`` block of Nones."""
    from dexbench import __version__

    commit, dirty = git_state()
    return {
        "dexbench_version": __version__,
        "git_commit": commit,
        "git_dirty": dirty,
        "python": {"version": platform.python_version(),
                   "implementation": platform.python_implementation()},
        "packages": package_versions(),
        "cpu": cpu_info(),
        "threads": {k: os.environ.get(k) for k in THREAD_VARS},
        "os": platform.platform(),
        "tasks": {tid: dict.fromkeys(TASK_FIELDS) for tid in task_ids},
    }


def package_versions(names: Iterable[str] = PACKAGES) -> dict[str, str | None]:
    """Installed version of each distribution (None when absent)."""
    out: dict[str, str | None] = {}
    for name in names:
        try:
            out[name] = metadata.version(name)
        except Exception:  # PackageNotFoundError, or broken metadata
            out[name] = None
    return out


def _git(root: Path, *args: str) -> str | None:
    """``git -C root ARGS`` stdout stripped, or None on any failure."""
    env = {**os.environ, "GIT_OPTIONAL_LOCKS": "0"}  # a status must not take the index lock
    try:
        proc = subprocess.run(["git", "-C", str(root), *args], capture_output=True, text=True,
                              timeout=_GIT_TIMEOUT_S, env=env)
    except Exception:  # no git, timeout, ...
        return None
    return proc.stdout.strip() if proc.returncode == 0 else None


def git_state(package_file: Path | None = None) -> tuple[str | None, bool | None]:
    """(commit, dirty) of the git work tree that tracks the dexbench package, (None, None)
    otherwise (an installed copy, even one inside some other work tree; no git)."""
    if package_file is None:
        import dexbench

        package_file = Path(dexbench.__file__)
    package_file = Path(package_file).resolve()
    root = package_file.parent
    if _git(root, "ls-files", "--error-unmatch", "--", package_file.name) is None:
        return None, None  # not a work tree, or the package is not tracked there
    commit = _git(root, "rev-parse", "HEAD")
    if commit is None:
        return None, None
    status = _git(root, "status", "--porcelain", "--untracked-files=no")
    return commit, (None if status is None else bool(status))


def _cpuinfo(path: Path = Path("/proc/cpuinfo")) -> dict[str, str]:
    """The first value of each key of /proc/cpuinfo (empty when unreadable)."""
    out: dict[str, str] = {}
    try:
        text = path.read_text(errors="replace")
    except OSError:
        return out
    for line in text.splitlines():
        key, sep, value = line.partition(":")
        if sep:
            out.setdefault(key.strip().lower(), value.strip())
    return out


def cpu_info(cpuinfo: Path = Path("/proc/cpuinfo")) -> dict[str, Any]:
    """``{"model", "flags", "machine", "count"}`` of this CPU (module docstring)."""
    info = _cpuinfo(cpuinfo)
    model = info.get("model name") or info.get("hardware") or info.get("model") \
        or platform.processor() or platform.machine() or None
    flags = set((info.get("flags") or info.get("features") or "").split())
    return {"model": model, "flags": sorted(f for f in SIMD_FLAGS if f in flags),
            "machine": platform.machine() or None, "count": os.cpu_count()}


def env_info(env: Any) -> dict[str, str | None]:
    """``{"fingerprint", "object_mesh"}`` of a built env (None where it has no such attribute,
    or computing it fails: describing a task never fails its episode)."""
    inner = getattr(env, "unwrapped", env)
    out: dict[str, str | None] = {}
    for key in TASK_FIELDS:
        try:
            value = getattr(inner, key, None)
        except Exception:  # e.g. a lazily computed fingerprint whose asset file went away
            value = None
        out[key] = None if value is None else str(value)
    return out


def tasks_info(records: Iterable[dict[str, Any]], task_ids: Iterable[str] = ()) -> dict[str, Any]:
    """``{task_id: {"fingerprint", "object_mesh"}}`` from episode records: per task, the first
    non-None value of each field (None when no record has one: a build error, a crash, an env
    without the attribute). ``task_ids`` are listed first, with Nones if no record has them."""
    out: dict[str, dict[str, str | None]] = {tid: dict.fromkeys(TASK_FIELDS) for tid in task_ids}
    for rec in records:
        block = out.setdefault(rec["task_id"], dict.fromkeys(TASK_FIELDS))
        for key in TASK_FIELDS:
            if block[key] is None and rec.get(key) is not None:
                block[key] = rec[key]
    return out
