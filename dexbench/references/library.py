"""Which references exist (cheap: file names and small index files only) and how to load one.

Sources:
- ``builtin``: the synthetic demonstrator, one per catalogue object, always available;
- ``builtin_carry``: the same grasps carried in two other directions (``builtin_far``,
  ``builtin_opposite``), for Relocate and Track;
- ``dexycb``: the DexYCB-derived Adroit trajectories under the data root (``dexycb_vividex``);
- ``tcdm``: the GRAB/TCDM object trajectories under the data root (``tcdm_grab``); Adroit only
  (they carry a pregrasp pose, no hand keypoints);
- ``tcdm_articulated``: those whose object is articulated (its MJCF's ``object`` body has no pose
  dofs: ``door_open``, object ``tcdm_door``), for the Articulate family only;
- imported ones: ``dexbench data import <format> <path>`` writes references plus an
  ``index.json`` into a folder under `dexbench.paths.imported_dirs` (e.g. ``dexycb_raw``).
"""

from __future__ import annotations

import json
import re
import warnings
from dataclasses import dataclass
from pathlib import Path

from dexbench import paths
from dexbench.errors import DexBenchError, UnknownTaskError
from dexbench.references.reference import Reference

BUILTIN = "builtin"
BUILTIN_CARRY = "builtin_carry"  # the built-in carry-direction variants
CARRY_NAMES = ("builtin_far", "builtin_opposite")  # = synthetic.CARRY_VARIANTS minus the canonical
#: Sources whose references carry hand keypoints (human or Adroit) and so retarget to every hand.
RETARGETABLE = ("builtin", "builtin_carry", "dexycb", "dexycb_raw")
INDEX_FILE = "index.json"
TCDM_ARTICULATED = "tcdm_articulated"  # = dexbench.registry.ARTICULATED_SOURCES (registry imports us)
_ID_PART = re.compile(r"^[A-Za-z0-9_]+$")  # what an id part may be (`dexbench.task_id`)
_SKIPPED: set[str] = set()


class SkippedReferenceWarning(UserWarning):
    """A data-root or imported file that cannot become a task: skipped, the others stay."""


def skip(where: object, reason: str) -> None:
    """Warn once (one line) that ``where`` is skipped for ``reason``; nothing else is lost."""
    key = f"{where}: {reason}"
    if key not in _SKIPPED:
        _SKIPPED.add(key)
        warnings.warn(f"DexBench skipped {where}: {reason}", SkippedReferenceWarning, stacklevel=3)


@dataclass(frozen=True)
class ReferenceEntry:
    """A reference known by name: object (catalogue short name), source, and where it lives."""

    object: str
    name: str
    source: str  # "builtin", "dexycb", "tcdm", "tcdm_articulated", "dexycb_raw"
    path: Path | None = None
    subject: int | None = None
    imported: bool = False  # a converted reference (`dexbench data import`), read as it is


def discover(data_root: Path | None | str = "auto") -> list[ReferenceEntry]:
    """Every reference: built-in ones, then the data root's, then imported ones (unique names)."""
    from dexbench.assets.objects.catalogue import lookup
    from dexbench.references import dexycb, tcdm

    root = paths.data_root() if data_root == "auto" else data_root
    out = _builtin_entries()
    for entry in dexycb.discover_vividex(root):
        try:
            short = lookup(entry.object_name).short
        except DexBenchError:
            skip(entry.path, f"unknown object {entry.object_name!r} (remove or rename the file)")
            continue
        out.append(ReferenceEntry(short, dexycb.reference_name(entry), "dexycb", entry.path,
                                  entry.subject))
    if root is not None:
        for entry in tcdm.discover_tcdm(root):
            try:
                articulated = entry.articulated
            except DexBenchError as exc:
                skip(entry.path, f"its object model cannot be read ({exc})")
                continue
            out.append(ReferenceEntry(f"tcdm_{entry.object}", entry.motion, TCDM_ARTICULATED,
                                      entry.path) if articulated else
                       ReferenceEntry(f"grab_{entry.object}", entry.motion, "tcdm", entry.path))
    out = [e for e in out if _valid_parts(e)]
    seen = {(e.object, e.name) for e in out}
    for entry in _imported():
        if (entry.object, entry.name) not in seen:
            seen.add((entry.object, entry.name))
            out.append(entry)
    return out


def _valid_parts(entry: ReferenceEntry) -> bool:
    """Whether the entry's object and name can be parts of a task id; warns and skips if not."""
    bad = [p for p in (entry.object, entry.name) if not _ID_PART.match(str(p))]
    if bad:
        skip(entry.path or entry.name, f"{bad[0]!r} cannot be part of a task id (letters, digits, _)")
    return not bad


def _imported() -> list[ReferenceEntry]:
    out = []
    for folder in paths.imported_dirs():
        for index in sorted(folder.glob(f"*/{INDEX_FILE}")):
            out.extend(_index_entries(index))
    return out


def _index_entries(index: Path) -> list[ReferenceEntry]:
    """The valid rows of one imported ``index.json``: object, name and source are id parts, the
    file lies inside the index's folder. A damaged index or row is skipped with one warning
    (`dexbench data import` rewrites it)."""
    try:
        rows = json.loads(index.read_text())["references"]
        if not isinstance(rows, list):
            raise TypeError("'references' is not a list")
    except (OSError, ValueError, KeyError, TypeError) as exc:
        skip(index, f"unreadable index ({type(exc).__name__}); re-run `dexbench data import`")
        return []
    folder = index.parent.resolve()
    out = []
    for i, row in enumerate(rows):
        try:
            fields = [str(row[k]) for k in ("object", "name", "source", "file")]
        except (KeyError, TypeError):
            skip(index, f"row {i} lacks object/name/source/file")
            continue
        path = (index.parent / fields[3]).resolve()
        if folder not in path.parents:
            skip(index, f"row {i}: file {fields[3]!r} lies outside {folder}")
            continue
        if not all(_ID_PART.match(f) for f in fields[:3]):
            skip(index, f"row {i}: object, name and source must be letters, digits and _")
            continue
        subject = row.get("subject")
        out.append(ReferenceEntry(fields[0], fields[1], fields[2], index.parent / fields[3],
                                  subject=subject if type(subject) is int else None,
                                  imported=True))
    return out


def write_index(folder: Path, rows: list[dict]) -> Path:
    """Write ``folder/index.json`` listing imported references (file, object, name, source, and
    the DexYCB subject where there is one)."""
    path = folder / INDEX_FILE
    tmp = path.with_name(f".{INDEX_FILE}.tmp")
    tmp.write_text(json.dumps({"format_version": 1, "references": rows}, indent=1) + "\n")
    tmp.replace(path)  # readers never see a half-written index
    return path


#: The object mesh each reference source is defined with (`dexbench.assets.objects.load_object`):
#: built-in references are made on DexBench's procedural meshes, human demonstrations on the
#: real scans (certified references record their own in ``meta["object_mesh"]``).
SOURCE_MESH = {BUILTIN: "procedural", BUILTIN_CARRY: "procedural", "dexycb": "ycb",
               "dexycb_raw": "ycb", "tcdm": "grab", TCDM_ARTICULATED: "auto", "certified": "ycb"}


def _builtin_entries() -> list[ReferenceEntry]:
    """The built-in references (no data needed): each object's canonical one, then its carry
    variants."""
    from dexbench.assets.objects.catalogue import OBJECTS

    return ([ReferenceEntry(info.short, BUILTIN, BUILTIN) for info in OBJECTS]
            + [ReferenceEntry(info.short, name, BUILTIN_CARRY) for name in CARRY_NAMES
               for info in OBJECTS])


def hands_for(entry: ReferenceEntry) -> tuple[str, ...]:
    """The hands a reference can be retargeted to: every hand when it has keypoints, else Adroit
    (families narrow this further, see `dexbench.registry.RULES`)."""
    from dexbench.task_id import KNOWN_HANDS

    return KNOWN_HANDS if entry.source in RETARGETABLE else ("adroit",)


def find(object_short: str, name: str) -> ReferenceEntry:
    """The entry for (object, reference name), or `UnknownTaskError` saying what exists."""
    for entry in _builtin_entries():  # `discover` lists these first and always: no data scan
        if entry.object == object_short and entry.name == name:
            return entry
    for entry in discover():
        if entry.object == object_short and entry.name == name:
            return entry
    from dexbench.task_id import KNOWN_HANDS

    raise UnknownTaskError(
        f"no reference {name!r} for object {object_short!r} (nor is {name!r} a hand: "
        f"{', '.join(KNOWN_HANDS)}): `dexbench list --object {object_short}` shows the available "
        "ones (DexYCB-derived and GRAB ones need DEXBENCH_DATA)"
    )


def load(entry: ReferenceEntry, mesh: str = "procedural") -> Reference:
    """Load the reference of ``entry`` (built-ins: the shipped one for ``mesh="procedural"``, else
    generated on the ``mesh`` kind of object; see `dexbench.references.synthetic`); an imported
    entry is already a DexBench reference, whatever its source."""
    if entry.imported:
        return Reference.load(entry.path)
    if entry.source in (BUILTIN, BUILTIN_CARRY):
        from dexbench.references.synthetic import builtin_reference

        return builtin_reference(entry.object, entry.name, mesh=mesh)
    if entry.source == "dexycb":
        from dexbench.references.dexycb import load_vividex_cached

        return load_vividex_cached(entry.path)
    if entry.source in ("tcdm", TCDM_ARTICULATED):
        from dexbench.references.tcdm import load_tcdm_cached

        return load_tcdm_cached(entry.path)
    return Reference.load(entry.path)
