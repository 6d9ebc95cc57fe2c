"""Build a `DexEnv` from a task id (the entry point of every registered id)."""

from __future__ import annotations

import importlib

from dexbench.assets.hands import get_hand
from dexbench.assets.objects import load_object
from dexbench.errors import UnknownTaskError
from dexbench.references import library
from dexbench.references.retarget import for_hand
from dexbench.registry import RULES, TASK_VERSION
from dexbench.task_id import parse_task_id
from dexbench.tasks import starts
from dexbench.tasks.env import DexEnv, Task
from dexbench.tasks.options import check_env_options

#: family name → "module:attribute" of its `Family` (imported on first use).
FAMILY_MODULES = {
    "Relocate": "dexbench.tasks.relocate:RELOCATE",
    "Track": "dexbench.tasks.track:TRACK",
    "Grasp": "dexbench.tasks.grasp_hold:GRASP",
    "Pour": "dexbench.tasks.pour:POUR",
    "PlaceInside": "dexbench.tasks.place_inside:PLACE_INSIDE",
    "Conveyor": "dexbench.tasks.conveyor:CONVEYOR",
    "Bimanual": "dexbench.tasks.bimanual:BIMANUAL",
    "Articulate": "dexbench.tasks.articulate:ARTICULATE",
}


def get_family(name: str):
    """The `Family` called ``name`` (`UnknownTaskError` listing the families)."""
    target = FAMILY_MODULES.get(name)
    if target is None:
        raise UnknownTaskError(f"unknown family {name!r}; families: {', '.join(FAMILY_MODULES)}")
    module, attr = target.split(":")
    return getattr(importlib.import_module(module), attr)


def load_task(task_id: str, object_mesh: str | None = None, reference_cut: bool = True) -> Task:
    """Resolve a task id into its family, reference, hand and object assets.

    ``object_mesh``: ``procedural`` or ``ycb``; by default the mesh the reference source is defined
    with (`library.SOURCE_MESH`: built-in → procedural, DexYCB-derived → ycb, a missing scan
    being an error). The steps: the library reference (`library.load`); DexYCB-derived ones
    re-anchored on the table (`starts.anchor_on_table`); the family's own reference
    (``make_reference``); retargeted to the hand (`for_hand`, shipped for built-in tasks); then
    the family's cut (``cut_reference``, Relocate's 0.1 m rise; ``reference_cut=False`` skips it).
    """
    tid = parse_task_id(task_id)
    if tid.version != TASK_VERSION:
        raise UnknownTaskError(
            f"{task_id!r}: DexBench tasks are v{TASK_VERSION}; v{tid.version} is not loadable "
            f"any more (write -v{TASK_VERSION}; what changed: docs/VERSIONING.md)")
    family = get_family(tid.family)
    rule = RULES[family.name]
    synthetic = tid.reference in rule.synthetic
    entry = library.find(tid.object, "builtin" if synthetic else tid.reference)
    hand = get_hand(tid.hand)
    if synthetic and tid.hand not in rule.hands:
        raise UnknownTaskError(f"{task_id!r}: {family.name} supports the hands "
                               f"{', '.join(rule.hands)}")
    if family.two_hands:
        from dexbench.assets.hands.bimanual import bimanual

        hand = bimanual(tid.hand)
    elif hand.name not in library.hands_for(entry):
        raise UnknownTaskError(
            f"{task_id!r}: the {entry.source} reference {entry.name!r} has no hand keypoints to "
            f"retarget, so it exists only for {', '.join(library.hands_for(entry))}"
        )
    if not rule.allows(entry.object, entry.source, tid.hand) or (rule.synthetic and not synthetic):
        raise UnknownTaskError(
            f"{task_id!r}: {family.name} is not defined for this object/source/hand "
            f"(`dexbench list --family {family.name}` shows its tasks)"
        )
    builtin = entry.source in (library.BUILTIN, library.BUILTIN_CARRY)
    mesh = object_mesh or library.SOURCE_MESH.get(entry.source, "auto")
    reference = library.load(entry, mesh=mesh)
    if entry.source == "certified":
        mesh = object_mesh or reference.meta.get("object_mesh", "ycb")
    objects = tuple(load_object(oid, mesh=mesh) for oid in reference.object_ids)
    reference = starts.anchor_on_table(reference, objects[0])  # DexYCB-derived only
    shipped_as = f"{entry.name}-{entry.object}"
    if family.make_reference is not None:
        extra = {"name": tid.reference} if synthetic else {}
        made = family.make_reference(reference, objects, hand, **extra)
        reference, objects = made if isinstance(made, tuple) else (made, objects)
        shipped_as = f"{family.name.lower()}-{tid.reference}-{entry.object}"
    # Built-in tasks on the procedural meshes use the shipped joint trajectories of every hand.
    shipped = shipped_as if builtin and mesh == "procedural" else None
    reference = for_hand(reference, hand, shipped_as=shipped)
    if family.cut_reference is not None and reference_cut:
        reference = family.cut_reference(reference)  # after for_hand: shipped data stays valid
    return Task(str(tid), family, reference, hand, objects)


def make_env(task_id: str, object_mesh: str | None = None, reference_cut: bool = True,
             **kwargs) -> DexEnv:
    """``gymnasium.make`` entry point: ``object_mesh`` and ``reference_cut`` go to `load_task`;
    the other ``kwargs`` to `DexEnv` (reward, action_mode, start, ...). Boolean options must be
    bools and a reward spec non-empty (`dexbench.tasks.options`: one-line `EnvOptionError` /
    `DexBenchError` otherwise)."""
    return make_envs(task_id, 1, object_mesh=object_mesh, reference_cut=reference_cut, **kwargs)[0]


def make_envs(task_id: str, n: int, object_mesh: str | None = None, reference_cut: bool = True,
              **kwargs) -> list[DexEnv]:
    """``n`` independent envs of one task (the task is loaded once): `make_env`'s options."""
    kwargs = check_env_options({**kwargs, "reference_cut": reference_cut})
    reference_cut = kwargs.pop("reference_cut")
    task = load_task(task_id, object_mesh=object_mesh, reference_cut=reference_cut)
    return [DexEnv(task, **kwargs) for _ in range(n)]
