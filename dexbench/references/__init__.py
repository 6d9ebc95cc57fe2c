"""References: demonstrations in the DexBench format (SPEC §3) and their importers."""

from dexbench.references.reference import (
    DEFAULT_FPS,
    FORMAT_VERSION,
    HAND_SIDES,
    QUAT_NORM_TOL,
    Reference,
    read_npz,
    resample,
)
from dexbench.references.vividex import (
    VividexEntry,
    discover,
    load_vividex,
    load_vividex_cached,
    parse_name,
    reference_name,
)

__all__ = [
    "DEFAULT_FPS",
    "FORMAT_VERSION",
    "HAND_SIDES",
    "QUAT_NORM_TOL",
    "Reference",
    "VividexEntry",
    "discover",
    "load_vividex",
    "load_vividex_cached",
    "parse_name",
    "read_npz",
    "reference_name",
    "resample",
]
