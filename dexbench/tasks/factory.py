"""Build a `DexEnv` from a task id (the entry point of every registered id)."""

from __future__ import annotations

import importlib

from dexbench.assets.hands import get_hand
from dexbench.assets.objects import load_object
from dexbench.errors import UnknownTaskError
from dexbench.references import catalogue
from dexbench.references.retarget import for_hand
from dexbench.registry import RULES
from dexbench.task_id import parse_task_id
from dexbench.tasks.env import DexEnv, Task

#: family name → "module:attribute" of its `Family` (imported on first use).
FAMILY_MODULES = {
    "Relocate": "dexbench.tasks.relocate:RELOCATE",
    "Track": "dexbench.tasks.track:TRACK",
    "Grasp": "dexbench.tasks.grasp:GRASP",
    "Pour": "dexbench.tasks.pour:POUR",
    "PlaceInside": "dexbench.tasks.place_inside:PLACE_INSIDE",
    "Conveyor": "dexbench.tasks.conveyor:CONVEYOR",
    "Bimanual": "dexbench.tasks.bimanual:BIMANUAL",
}


def get_family(name: str):
    """The `Family` called ``name`` (`UnknownTaskError` listing the families)."""
    target = FAMILY_MODULES.get(name)
    if target is None:
        raise UnknownTaskError(f"unknown family {name!r}; families: {', '.join(FAMILY_MODULES)}")
    module, attr = target.split(":")
    return getattr(importlib.import_module(module), attr)


def load_task(task_id: str, object_mesh: str | None = None) -> Task:
    """Resolve a task id into its family, reference, hand and object assets.

    ``object_mesh``: ``procedural`` or ``ycb``; by default the mesh the reference source is defined
    with (`catalogue.SOURCE_MESH`: built-in → procedural, DexYCB-derived → ycb, a missing scan
    being an error).
    """
    tid = parse_task_id(task_id)
    family = get_family(tid.family)
    rule = RULES[family.name]
    synthetic = tid.reference in rule.synthetic
    entry = catalogue.find(tid.object, "builtin" if synthetic else tid.reference)
    hand = get_hand(tid.hand)
    if synthetic and tid.hand not in rule.hands:
        raise UnknownTaskError(f"{task_id!r}: {family.name} supports the hands "
                               f"{', '.join(rule.hands)}")
    if family.two_hands:
        from dexbench.assets.hands.bimanual import bimanual

        hand = bimanual(tid.hand)
    elif hand.name not in catalogue.hands_for(entry):
        raise UnknownTaskError(
            f"{task_id!r}: the {entry.source} reference {entry.name!r} has no hand keypoints to "
            f"retarget, so it exists only for {', '.join(catalogue.hands_for(entry))}"
        )
    if not rule.allows(entry.object, entry.source, tid.hand) or (rule.synthetic and not synthetic):
        raise UnknownTaskError(
            f"{task_id!r}: {family.name} is not defined for this object/source/hand "
            f"(`dexbench list --family {family.name}` shows its tasks)"
        )
    builtin = entry.source in (catalogue.BUILTIN, catalogue.BUILTIN_CARRY)
    mesh = object_mesh or catalogue.SOURCE_MESH.get(entry.source, "auto")
    reference = catalogue.load(entry, mesh=mesh)
    if entry.source == "certified":
        mesh = object_mesh or reference.meta.get("object_mesh", "ycb")
    objects = tuple(load_object(oid, mesh=mesh) for oid in reference.object_ids)
    shipped_as = f"{entry.name}-{entry.object}"
    if family.make_reference is not None:
        extra = {"name": tid.reference} if synthetic else {}
        made = family.make_reference(reference, objects, hand, **extra)
        reference, objects = made if isinstance(made, tuple) else (made, objects)
        shipped_as = f"{family.name.lower()}-{tid.reference}-{entry.object}"
    # Built-in tasks on the procedural meshes use the shipped joint trajectories of every hand.
    shipped = shipped_as if builtin and mesh == "procedural" else None
    return Task(str(tid), family, for_hand(reference, hand, shipped_as=shipped), hand, objects)


def make_env(task_id: str, object_mesh: str | None = None, **kwargs) -> DexEnv:
    """``gymnasium.make`` entry point: ``object_mesh`` picks the object meshes (`load_task`); the
    other ``kwargs`` go to `DexEnv` (reward, action_mode, ...)."""
    task = load_task(task_id, object_mesh=object_mesh)
    return (task.family.env_class or DexEnv)(task, **kwargs)
