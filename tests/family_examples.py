"""One example task id per family, shared by the family and score tests (the Bimanual one is the
Adroit pair, so the examples build on a machine without Menagerie models)."""

EXAMPLES = {
    "Relocate": "DexBench/Relocate-mustard-v2",
    "Track": "DexBench/Track-mustard-v2",
    "Grasp": "DexBench/Grasp-mustard-v2",
    "Pour": "DexBench/Pour-mustard-v2",
    "PlaceInside": "DexBench/PlaceInside-mustard-v2",
    "Bimanual": "DexBench/Bimanual-mustard-carry-adroit-v2",
    "Conveyor": "DexBench/Conveyor-mustard-v2",
}
