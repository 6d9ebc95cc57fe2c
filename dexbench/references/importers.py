"""``dexbench data import <format> <path> --out <dir>``: convert a dataset into DexBench references.

Formats: ``dexycb`` (the raw DexYCB layout, `dexbench.references.dexycb_raw`), ``tcdm`` (TCDM/GRAB
trajectories, `dexbench.references.tcdm`) and ``vividex`` (the DexYCB-derived Adroit files,
`dexbench.references.dexycb`). Each reference becomes ``<out>/<item>.npz`` and ``<out>/index.json``
lists them; folders under `dexbench.paths.imported_dirs` (default ``<cache>/imported/<format>``)
are registered as tasks. A file that fails is reported and the others still import.
"""

from __future__ import annotations

import re
from collections.abc import Callable
from pathlib import Path

from dexbench import paths
from dexbench.errors import DexBenchError, ReferenceFormatError
from dexbench.references.library import write_index
from dexbench.references.reference import Reference

FORMATS = ("dexycb", "tcdm", "vividex")
SOURCE = {"dexycb": "dexycb_raw", "tcdm": "tcdm", "vividex": "dexycb"}
ARTICULATED_SOURCE = "tcdm_articulated"  # a TCDM reference whose object is articulated (the door)


def default_out(fmt: str) -> Path:
    """Where imports go by default (registered automatically): ``<cache>/imported/<format>``."""
    return paths.cache_dir() / "imported" / fmt


def _sources(fmt: str, path: Path) -> list[tuple[str, str, Callable[[], Reference]]]:
    """(file stem, reference name, loader) for every item of the dataset at ``path``."""
    if fmt == "dexycb":
        from dexbench.references.dexycb_raw import discover_dexycb, load_dexycb_sequence

        seqs = discover_dexycb(path)
        return [(f"{s.parent.name}_{s.name}",) * 2 + (lambda s=s: load_dexycb_sequence(s),)
                for s in seqs]
    if fmt == "tcdm":
        from dexbench.references.tcdm import load_tcdm, parse_name

        folder = path / "trajectories" if (path / "trajectories").is_dir() else path
        root = folder.parent.parent if folder.name == "trajectories" else "auto"
        files = sorted(folder.glob("*.npz"))
        return [(f.stem, parse_name(f).motion, lambda f=f: load_tcdm(f, data_root=root))
                for f in files]
    if fmt == "vividex":
        from dexbench.references.dexycb import load_vividex, parse_name, reference_name

        folder = path / "trajectories" if (path / "trajectories").is_dir() else path
        return [(f.stem, reference_name(parse_name(f)), lambda f=f: load_vividex(f))
                for f in sorted(folder.glob("*.npz"))]
    raise ReferenceFormatError(f"unknown import format {fmt!r}: choose one of {', '.join(FORMATS)}")


def _object_short(object_id: str) -> str:
    from dexbench.assets.objects.catalogue import lookup

    kind, _, name = object_id.partition("/")
    if kind in ("grab", "tcdm"):  # a GRAB mesh, or a TCDM object model (the door)
        return f"{kind}_{name}"
    return lookup(object_id).short


def import_references(fmt: str, path: Path, out: Path | None = None
                      ) -> tuple[list[Path], list[tuple[str, str]]]:
    """Import every reference of ``path``; returns (written files, [(item, error)])."""
    path = Path(path)
    if not path.exists():
        raise ReferenceFormatError(f"{path} does not exist: pass the dataset folder to import")
    out = Path(out) if out is not None else default_out(fmt)
    out.mkdir(parents=True, exist_ok=True)
    written, failures, rows = [], [], []
    for stem, name, load in _sources(fmt, path):
        safe = re.sub(r"[^A-Za-z0-9_]", "_", name)
        try:
            ref = load()
            source = ARTICULATED_SOURCE if ref.meta.get("articulated") else SOURCE[fmt]
            row = {"file": re.sub(r"[^A-Za-z0-9_.-]", "_", stem) + ".npz",
                   "object": _object_short(ref.object_ids[0]), "name": safe, "source": source}
            if isinstance(ref.meta.get("subject"), int):  # DexYCB: the suites split by subject
                row["subject"] = ref.meta["subject"]
            file = ref.save(out / row["file"])
        except (DexBenchError, OSError, ValueError) as exc:
            failures.append((name, str(exc)))
            continue
        written.append(file)
        rows.append(row)
    if rows:
        write_index(out, rows)
    return written, failures
