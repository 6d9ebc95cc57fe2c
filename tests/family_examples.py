"""One example task id per family, shared by the family and score tests (the Bimanual one is the
Adroit pair, so the examples build on a machine without Menagerie models)."""

EXAMPLES = {
    "Relocate": "DexBench/Relocate-mustard-v1",
    "Track": "DexBench/Track-mustard-v1",
    "Grasp": "DexBench/Grasp-mustard-v1",
    "Pour": "DexBench/Pour-mustard-v1",
    "PlaceInside": "DexBench/PlaceInside-mustard-v1",
    "Bimanual": "DexBench/Bimanual-mustard-carry-adroit-v1",
    "Conveyor": "DexBench/Conveyor-mustard-v1",
}
