"""References: demonstrations in the DexBench format (SPEC §3) and their importers."""

from dexbench.references.dexycb import (
    VividexEntry,
    discover_vividex,
    load_vividex,
    load_vividex_cached,
    parse_name,
    reference_name,
)
from dexbench.references.reference import (
    DEFAULT_FPS,
    FORMAT_VERSION,
    HAND_SIDES,
    QUAT_NORM_TOL,
    Reference,
    read_npz,
    resample,
)

__all__ = [
    "DEFAULT_FPS",
    "FORMAT_VERSION",
    "HAND_SIDES",
    "QUAT_NORM_TOL",
    "Reference",
    "VividexEntry",
    "discover_vividex",
    "load_vividex",
    "load_vividex_cached",
    "parse_name",
    "read_npz",
    "reference_name",
    "resample",
]
