"""Which references exist (cheap: file names only) and how to load one by name.

Sources: ``builtin`` (the synthetic demonstrator, every object, always available) and
``dexycb`` (the DexYCB-derived Adroit trajectories under the data root, one reference per file).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from dexbench import paths
from dexbench.errors import UnknownTaskError
from dexbench.references.reference import Reference

BUILTIN = "builtin"


@dataclass(frozen=True)
class ReferenceEntry:
    """A reference known by name: object (catalogue short name), source, and where it lives."""

    object: str
    name: str
    source: str  # "builtin" or "dexycb"
    path: Path | None = None
    subject: int | None = None


def discover(data_root: Path | None | str = "auto") -> list[ReferenceEntry]:
    """Every reference: built-in ones for each catalogue object, then the data root's."""
    from dexbench.assets.objects.catalogue import OBJECTS, lookup
    from dexbench.references import vividex

    root = paths.data_root() if data_root == "auto" else data_root
    out = [ReferenceEntry(info.short, BUILTIN, BUILTIN) for info in OBJECTS]
    for entry in vividex.discover(root):
        out.append(ReferenceEntry(lookup(entry.object_name).short, vividex.reference_name(entry),
                                  "dexycb", entry.path, entry.subject))
    return out


def find(object_short: str, name: str) -> ReferenceEntry:
    """The entry for (object, reference name), or `UnknownTaskError` saying what exists."""
    for entry in discover():
        if entry.object == object_short and entry.name == name:
            return entry
    raise UnknownTaskError(
        f"no reference {name!r} for object {object_short!r}: `dexbench list --object "
        f"{object_short}` shows the available ones (DexYCB-derived ones need DEXBENCH_DATA)"
    )


def load(entry: ReferenceEntry) -> Reference:
    """Load (or generate, for built-ins) the reference of ``entry``."""
    if entry.source == BUILTIN:
        from dexbench.references.synthetic import builtin_reference

        return builtin_reference(entry.object)
    from dexbench.references.vividex import load_vividex_cached

    return load_vividex_cached(entry.path)
