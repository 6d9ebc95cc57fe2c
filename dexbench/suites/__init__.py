"""Suites: named, versioned lists of tasks scored together, as checked-in JSON manifests.

A manifest (``dexbench/suites/<name>.json``) holds ``name``, ``version``, ``description``,
``requires`` (``"pip"``: nothing but the pip-installed dependencies — no data root, no Menagerie
model; ``"none"``: the same, older spelling; or ``"DEXBENCH_DATA"``), ``seed`` and ``episodes``
(per task) and ``tasks``: task ids. ``splits`` names subsets (seen/unseen objects or subjects)
as lists of ids. An optional ``"require_certified": true`` makes `check_available` refuse the
suite unless every task has a published oracle certificate of success
(`dexbench.certify.certificate_for`).
`write_manifests` regenerates them from the registry (``python -m dexbench.suites --write``, with
the shared data present; ``write_manifests(names=...)`` only the named ones); a changed task list
means a new suite ``version``.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

from dexbench.errors import UnknownTaskError

SUITE_DIR = Path(__file__).parent
#: ViViDex's five DexYCB objects (PAPERS.md Part D).
VIVIDEX_OBJECTS = ("mustard", "tomato_soup_can", "sugar_box", "extra_large_clamp", "mug")
#: DexYCB subjects seen in training for the subject split (*choice*: 01–06 seen, 07–08 unseen).
SEEN_SUBJECTS = (1, 2, 3, 4, 5, 6)


@dataclass(frozen=True)
class Suite:
    """A loaded manifest."""

    name: str
    version: int
    description: str
    requires: str
    seed: int
    episodes: int
    tasks: tuple[str, ...]
    splits: dict[str, tuple[str, ...]] = field(default_factory=dict)
    require_certified: bool = False
    #: task id → a caveat (e.g. a task whose outcome flips under a 1e-9 start perturbation)
    notes: dict[str, str] = field(default_factory=dict)

    def split(self, name: str | None) -> tuple[str, ...]:
        """The task ids of a split (all tasks for None)."""
        if name is None:
            return self.tasks
        if name not in self.splits:
            raise UnknownTaskError(f"suite {self.name!r} has no split {name!r}: choose one of "
                                   f"{', '.join(self.splits) or '(none)'}")
        return self.splits[name]


def suite_names() -> tuple[str, ...]:
    """The checked-in suites."""
    return tuple(sorted(p.stem for p in SUITE_DIR.glob("*.json")))


def load_suite(name: str) -> Suite:
    """The suite called ``name`` (`UnknownTaskError` listing the suites)."""
    path = SUITE_DIR / f"{name}.json"
    if not path.is_file():
        raise UnknownTaskError(f"unknown suite {name!r}: choose one of {', '.join(suite_names())}")
    raw = json.loads(path.read_text())
    return Suite(raw["name"], int(raw["version"]), raw["description"], raw["requires"],
                 int(raw["seed"]), int(raw["episodes"]), tuple(raw["tasks"]),
                 {k: tuple(v) for k, v in raw.get("splits", {}).items()},
                 bool(raw.get("require_certified", False)), dict(raw.get("notes", {})))


def check_available(suite: Suite, task_ids: tuple[str, ...]) -> None:
    """Raise a one-line error when the suite's tasks are not registered on this machine."""
    from dexbench.registry import iter_tasks

    known = {e.id for e in iter_tasks()}
    missing = [t for t in task_ids if t not in known]
    if missing:
        hint = ("set DEXBENCH_DATA to a folder laid out like shared/data"
                if suite.requires not in ("none", "pip") else "reinstall dexbench")
        raise UnknownTaskError(f"suite {suite.name!r}: {len(missing)} of {len(task_ids)} tasks are "
                               f"not registered here (e.g. {missing[0]}): {hint}")
    if suite.require_certified:
        from dexbench.certify import certificate_for

        bad = [t for t in task_ids
               if not ((c := certificate_for(t) or {}).get("certified") and not c.get("stale"))]
        if bad:
            raise UnknownTaskError(
                f"suite {suite.name!r} requires certified tasks, and {len(bad)} of {len(task_ids)} "
                f"have no published certificate of success (e.g. {bad[0]}): `dexbench certify "
                "--tasks ID --publish dexbench/certificates/NAME.json`, or drop them")


def _manifests() -> list[dict]:
    """Every suite, computed from the registry (needs the shared data for the DexYCB/TCDM ones)."""
    from dexbench.registry import list_tasks

    def ids(**kw) -> list[str]:
        return [e.id for e in list_tasks(**kw)]

    dex = list_tasks(family="Relocate", source="dexycb", hand="adroit")
    builtin_families = ("Relocate", "Track", "Grasp", "Pour", "PlaceInside", "Bimanual", "Conveyor")
    default = [e.id for e in list_tasks(family="Relocate", source="builtin", hand="adroit")]
    # Bimanual's "adroit" is the Adroit pair (adroit + adroit_left): no Menagerie model needed.
    default += [e.id for f in builtin_families[1:] for e in list_tasks(family=f, source="builtin")
                if e.task.hand == "adroit" and e.task.object in VIVIDEX_OBJECTS]
    cross = [e.id for e in list_tasks(family="Relocate", source="builtin")]
    cross += [e.id for e in list_tasks(family="Relocate", source="dexycb")
              if e.task.object in VIVIDEX_OBJECTS and e.subject == 1]
    five = [e for e in dex if e.task.object in VIVIDEX_OBJECTS]
    return [
        {"name": "default", "requires": "pip", "episodes": 1,
         "description": "built-in references and pip packages only (runs on a fresh machine: no "
                        "DEXBENCH_DATA, no Menagerie model): Relocate on every object, every other "
                        "family on ViViDex's five objects; Adroit (the Adroit pair adroit + "
                        "adroit_left for Bimanual)",
         "tasks": default,
         "splits": {"relocate": [t for t in default if "/Relocate-" in t]},
         "notes": _fragility_notes("default", default)},
        {"name": "dexycb-relocate-5", "requires": "DEXBENCH_DATA", "episodes": 1,
         "description": "ViViDex's five DexYCB objects, every DexYCB-derived reference, Adroit",
         "tasks": [e.id for e in five],
         "splits": {"seen_subjects": [e.id for e in five if e.subject in SEEN_SUBJECTS],
                    "unseen_subjects": [e.id for e in five if e.subject not in SEEN_SUBJECTS]}},
        {"name": "dexycb-relocate", "requires": "DEXBENCH_DATA", "episodes": 1,
         "description": "every DexYCB-derived Relocate reference, Adroit",
         "tasks": [e.id for e in dex],
         "splits": {"seen_objects": [e.id for e in dex if e.task.object in VIVIDEX_OBJECTS],
                    "unseen_objects": [e.id for e in dex if e.task.object not in VIVIDEX_OBJECTS],
                    "seen_subjects": [e.id for e in dex if e.subject in SEEN_SUBJECTS],
                    "unseen_subjects": [e.id for e in dex if e.subject not in SEEN_SUBJECTS]}},
        {"name": "tcdm", "requires": "DEXBENCH_DATA", "episodes": 1,
         "description": "GRAB mocap object trajectories (TCDM), Track, Adroit",
         "tasks": ids(family="Track", source="tcdm")},
        {"name": "cross-hand", "requires": "DEXBENCH_DATA", "episodes": 1,
         "description": "the same references on every hand: built-in Relocate and the subject-01 "
                        "DexYCB references of the five ViViDex objects",
         "tasks": cross,
         "splits": {h: [t for t in cross if _hand(t) == h] for h in _hands()}},
    ]


def _fragility_notes(suite: str, tasks: list[str]) -> dict[str, str]:
    """Notes on the suite's tasks whose replay outcome flips under a 1e-9 start perturbation
    (`dexbench.evaluation.fragility`, published in ``dexbench/fragility/<suite>.json``)."""
    path = SUITE_DIR.parent / "fragility" / f"{suite}.json"  # = evaluation.fragility.FRAGILITY_DIR
    rows = json.loads(path.read_text())["tasks"] if path.is_file() else []
    return {r["task_id"]: (f"fragile: replay's success flips in {r['flips']} of {r['k']} runs from a "
                           f"start moved by {r['scale']:g} (docs/fragility-{suite}.md); its "
                           "outcome is not reproducible across machines bit for bit")
            for r in rows if r["flips"] and r["task_id"] in tasks}


def _hand(task_id: str) -> str:
    from dexbench.task_id import parse_task_id

    return parse_task_id(task_id).hand


def _hands() -> tuple[str, ...]:
    from dexbench.registry import DEXTEROUS_HANDS

    return DEXTEROUS_HANDS


def write_manifests(seed: int = 0, names: tuple[str, ...] | None = None) -> list[Path]:
    """Regenerate every manifest (or those in ``names``); bump ``version`` where the task list
    changed."""
    out = []
    for m in _manifests():
        if names is not None and m["name"] not in names:
            continue
        path = SUITE_DIR / f"{m['name']}.json"
        old = json.loads(path.read_text()) if path.is_file() else None
        version = 1 if old is None else old["version"] + (old["tasks"] != m["tasks"])
        doc = {"name": m["name"], "version": version, "description": m["description"],
               "requires": m["requires"], "seed": seed, "episodes": m["episodes"],
               "tasks": m["tasks"], "splits": m.get("splits", {})}
        path.write_text(json.dumps(doc, indent=1) + "\n")
        out.append(path)
    return out
