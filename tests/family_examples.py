"""One example task id per family, shared by the family and score tests (the Bimanual one is the
Adroit pair, so the examples build on a machine without Menagerie models). Articulate's only
object is TCDM's door, so its example needs the shared data (`DATA_FAMILIES`): tests skip it,
with the reason, on a machine without DEXBENCH_DATA (`available`)."""

from dexbench.registry import TASK_VERSION
from dexbench.task_id import TaskId

EXAMPLES = {
    "Relocate": "DexBench/Relocate-mustard-v2",
    "Track": "DexBench/Track-mustard-v2",
    "Grasp": "DexBench/Grasp-mustard-v2",
    "Pour": "DexBench/Pour-mustard-v2",
    "PlaceInside": "DexBench/PlaceInside-mustard-v2",
    "Bimanual": "DexBench/Bimanual-mustard-carry-adroit-v2",
    "Conveyor": "DexBench/Conveyor-mustard-v2",
    "Articulate": str(TaskId("Articulate", "tcdm_door", "open", "adroit", TASK_VERSION)),
}
#: Families whose example needs the shared data (DEXBENCH_DATA with tcdm_grab/).
DATA_FAMILIES = ("Articulate",)


def missing_data(family: str) -> str | None:
    """Why ``family``'s example cannot be made here (one line), or None."""
    if family not in DATA_FAMILIES:
        return None
    from dexbench.paths import data_root

    root = data_root()
    if root is None or not (root / "tcdm_grab" / "object_mjcf" / "door.xml").is_file():
        return (f"{family}'s example {EXAMPLES[family]} needs the shared data: set DEXBENCH_DATA to "
                "a folder with tcdm_grab/ (TCDM's door)")
    return None


def available() -> dict[str, str]:
    """The examples this machine can make."""
    return {f: t for f, t in EXAMPLES.items() if missing_data(f) is None}
