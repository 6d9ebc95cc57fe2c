"""Suites: named, versioned lists of tasks scored together, as checked-in JSON manifests.

A manifest (``dexbench/suites/<name>.json``) holds ``name``, ``version``, ``description``,
``requires`` (``"pip"``: nothing but the pip-installed dependencies — no data root, no Menagerie
model; ``"none"``: the same, older spelling; or ``"DEXBENCH_DATA"``), ``seed`` and ``episodes``
(per task: episode i of every task runs ``reset(seed=seed + i)``, ``EPISODES`` = 10 of them),
``start`` (the start mode those seeds draw from: the tasks' default, ``"object"``, see
`dexbench.tasks.starts`) and ``tasks``: task ids. A task is left out of every suite when its
reference is flagged (`reference_flags`: a Relocate reference whose object never rises 0.1 m, a
DexYCB-derived one whose object does not rest where it starts). ``splits`` names subsets
(seen/unseen objects or subjects) as lists of ids. An optional ``"require_certified": true`` makes
`check_available` refuse the suite unless every task has a published oracle certificate of
success (`dexbench.certificates.certificate_for`). ``removed`` (task id → reason) lists the
candidates a suite leaves out and why: ``default`` keeps only tasks *witnessed* on at least 2 of
3 start seeds (`WITNESS_CERTIFICATES`; issue "Every suite task provably solvable").
`write_manifests` regenerates them from the registry (``python -m dexbench.suites --write``, with
the shared data present; ``write_manifests(names=...)`` only the named ones); a changed task list,
seed, episode count or start mode means a new suite ``version`` (docs/VERSIONING.md).
"""

from __future__ import annotations

import functools
import json
from dataclasses import dataclass, field
from pathlib import Path

from dexbench.errors import UnknownTaskError

SUITE_DIR = Path(__file__).parent
#: ViViDex's five DexYCB objects (PAPERS.md Part D).
VIVIDEX_OBJECTS = ("mustard", "tomato_soup_can", "sugar_box", "extra_large_clamp", "mug")
#: DexYCB subjects seen in training for the subject split (*choice*: 01–06 seen, 07–08 unseen).
SEEN_SUBJECTS = (1, 2, 3, 4, 5, 6)
#: Episodes per task of every suite (seeds ``seed`` … ``seed + EPISODES − 1``).
EPISODES = 10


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
    #: the start mode the seeds draw from (the tasks' default; `dexbench.tasks.starts`)
    start: str = "object"
    #: candidate task id → why the suite leaves it out (e.g. no witness on 2 of 3 start seeds)
    removed: dict[str, str] = field(default_factory=dict)

    @property
    def seeds(self) -> tuple[int, ...]:
        """The episode seeds of every task: ``seed`` … ``seed + episodes − 1``."""
        return tuple(range(self.seed, self.seed + self.episodes))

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
                 bool(raw.get("require_certified", False)), dict(raw.get("notes", {})),
                 str(raw.get("start", "object")), dict(raw.get("removed", {})))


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
        from dexbench.certificates import certificate_for

        bad = [t for t in task_ids
               if not ((c := certificate_for(t) or {}).get("certified") and not c.get("stale"))]
        if bad:
            raise UnknownTaskError(
                f"suite {suite.name!r} requires certified tasks, and {len(bad)} of {len(task_ids)} "
                f"have no published certificate of success (e.g. {bad[0]}): `dexbench certify "
                "--tasks ID --publish dexbench/certificates/NAME.json`, or drop them")


def reference_flags(task_id: str) -> list[str]:
    """Why a task's reference is left out of the suites (empty: it is not): a Relocate reference
    whose object never rises 0.1 m (no ViViDex cut), or a DexYCB-derived reference whose object,
    re-anchored on the table, still moves or turns while it settles (`starts.settle_check`).
    Judged on the reference's Adroit Relocate task whatever the id's family and hand (the hand
    held at its start pose), cached per reference in this process."""
    from dexbench.task_id import parse_task_id

    tid = parse_task_id(task_id)
    rise, rest = _reference_flags(tid.object, tid.reference, tid.version)
    return [f for f in ((rise if tid.family == "Relocate" else None), rest) if f]


@functools.cache
def _reference_flags(obj: str, reference: str, version: int) -> tuple[str | None, str | None]:
    """(why the Relocate cut fails, why the start does not rest), None where it does not."""
    from dexbench.task_id import TaskId
    from dexbench.tasks import starts
    from dexbench.tasks.factory import make_env

    env = make_env(str(TaskId("Relocate", obj, reference, "adroit", version)), start="nominal")
    try:
        rise = rest = None
        cut = env.reference.meta.get("relocate_cut") or {}
        if "frame" in cut and cut["frame"] is None:
            rise = f"the object never rises 10 cm (at most {100 * cut['max_rise_m']:.1f} cm)"
        if env.reference.meta.get("source") in starts.ANCHORED_SOURCES:
            check = starts.settle_check(env)
            if not check["rests"]:
                rest = (f"the object does not rest where it starts (it moves "
                        f"{check['drift_cm']:.1f} cm and turns {check['turn_deg']:.0f} deg in "
                        f"{starts.SETTLE_CHECK_S:g} s)")
        return rise, rest
    finally:
        env.close()


def default_candidates() -> list[str]:
    """What ``default`` draws from (before `witnessed_only`): built-in Relocate on Adroit on every
    object whose reference rises 10 cm, every other built-in family on ViViDex's five objects;
    Bimanual's ``adroit`` is the Adroit pair (adroit + adroit_left: no Menagerie model)."""
    from dexbench.registry import list_tasks

    families = ("Track", "Grasp", "Pour", "PlaceInside", "Bimanual", "Conveyor")
    ids = [e.id for e in list_tasks(family="Relocate", source="builtin", hand="adroit")
           if not reference_flags(e.id)]
    return ids + [e.id for f in families for e in list_tasks(family=f, source="builtin")
                  if e.task.hand == "adroit" and e.task.object in VIVIDEX_OBJECTS]


def _manifests() -> list[dict]:
    """Every suite, computed from the registry (needs the shared data for the DexYCB/TCDM ones);
    tasks on flagged references (`reference_flags`) are left out."""
    from dexbench.registry import list_tasks

    def ok(entries):
        return [e for e in entries if not (e.task.family == "Relocate" or e.source == "dexycb")
                or not reference_flags(e.id)]

    def ids(**kw) -> list[str]:
        return [e.id for e in ok(list_tasks(**kw))]

    dex = ok(list_tasks(family="Relocate", source="dexycb", hand="adroit"))
    default, default_removed = witnessed_only(default_candidates(), WITNESS_CERTIFICATES["default"])
    cross = [e.id for e in ok(list_tasks(family="Relocate", source="builtin"))]
    cross += [e.id for e in ok(list_tasks(family="Relocate", source="dexycb"))
              if e.task.object in VIVIDEX_OBJECTS and e.subject == 1]
    five = [e for e in dex if e.task.object in VIVIDEX_OBJECTS]
    flagged = "; tasks on flagged references (task card) left out"
    return [
        {"name": "default", "requires": "pip",
         "description": "built-in references and pip packages only (runs on a fresh machine: no "
                        "DEXBENCH_DATA, no Menagerie model): Relocate on every object whose "
                        "built-in reference rises 10 cm, every other family on ViViDex's five "
                        "objects; Adroit (the Adroit pair adroit + adroit_left for Bimanual); "
                        "only tasks witnessed on 2 of 3 start seeds (`removed`: the others, why)",
         "tasks": default,
         "splits": {"relocate": [t for t in default if "/Relocate-" in t]},
         "notes": _fragility_notes("default", default), "removed": default_removed},
        {"name": "dexycb-relocate-5", "requires": "DEXBENCH_DATA",
         "description": "ViViDex's five DexYCB objects, every DexYCB-derived reference, Adroit"
                        + flagged,
         "tasks": [e.id for e in five],
         "splits": {"seen_subjects": [e.id for e in five if e.subject in SEEN_SUBJECTS],
                    "unseen_subjects": [e.id for e in five if e.subject not in SEEN_SUBJECTS]}},
        {"name": "dexycb-relocate", "requires": "DEXBENCH_DATA",
         "description": "every DexYCB-derived Relocate reference, Adroit" + flagged,
         "tasks": [e.id for e in dex],
         "splits": {"seen_objects": [e.id for e in dex if e.task.object in VIVIDEX_OBJECTS],
                    "unseen_objects": [e.id for e in dex if e.task.object not in VIVIDEX_OBJECTS],
                    "seen_subjects": [e.id for e in dex if e.subject in SEEN_SUBJECTS],
                    "unseen_subjects": [e.id for e in dex if e.subject not in SEEN_SUBJECTS]}},
        {"name": "tcdm", "requires": "DEXBENCH_DATA",
         "description": "GRAB mocap object trajectories (TCDM), Track, Adroit",
         "tasks": ids(family="Track", source="tcdm")},
        {"name": "cross-hand", "requires": "DEXBENCH_DATA",
         "description": "the same references on every hand: built-in Relocate and the subject-01 "
                        "DexYCB references of the five ViViDex objects" + flagged,
         "tasks": cross,
         "splits": {h: [t for t in cross if _hand(t) == h] for h in _hands()}},
    ]


#: Where a suite's witnesses are published (``dexbench certify --start-seeds 3 --publish``).
WITNESS_CERTIFICATES = {"default": "default.json"}
#: Per family: the documented effort behind a missing witness (docs/CERTIFY.md, "default").
WITNESS_EFFORT = {
    "Pour": "the built-in grasp carries the container to the target but drops it once the tilt "
            "passes ~30 deg (replay; follow; finger targets squeezed 0.3-1.0x past the grasp)",
    "Conveyor": "the Adroit power grasp holds the can 4.2-4.4 cm from the thumb-fingers midpoint, "
                "outside the 2 cm hold radius taken from a gripper paper "
                "(benchmarks/certification/conveyor_adroit_probe.py)",
}


def witnessed_only(tasks: list[str], certificates: str | Path) -> tuple[list[str], dict[str, str]]:
    """``tasks`` split into those witnessed on at least 2 of 3 start seeds in the published
    ``dexbench/certificates/<certificates>`` (or that file) and the others, with their reasons."""
    from dexbench.certificates import BUDGET_S, CERTIFICATE_DIR, witnessed
    from dexbench.task_id import parse_task_id

    path = CERTIFICATE_DIR / certificates if isinstance(certificates, str) else certificates
    doc = json.loads(path.read_text()) if path.is_file() else {}
    published = {} if doc.get("stale") else doc.get("tasks", {})
    kept, removed = [], {}
    for t in tasks:
        entry = published.get(t)
        k, n = witnessed(entry) or (0, 0)
        if entry is not None and n and 3 * k >= 2 * n:
            kept.append(t)
            continue
        late = int(str((entry or {}).get("witnessed", "0/0")).split("/")[0]) - k
        why = (f"no witness on 2 of 3 start seeds ({k}/{n} within the {BUDGET_S:.0f} s budget"
               + (f"; {late} more passed after it" if late > 0 else "")
               + f": tried {_tried(entry)}; docs/CERTIFY.md)"
               if entry is not None
               else "not certified yet: run `dexbench certify --tasks ID --start-seeds 3`")
        effort = WITNESS_EFFORT.get(parse_task_id(t).family)
        removed[t] = why + (f"; {effort}" if effort and entry is not None else "")
    return kept, removed


def _tried(entry: dict) -> str:
    """The witnesses a published certificate tried, in words."""
    names = {"replay": "replay", "follow": "follow", "oracle": "the privileged oracle"}
    tried = [names[w] for w in entry.get("witnesses_tried", ["replay", "follow", "oracle"])]
    return " and ".join([", ".join(tried[:-1]), tried[-1]] if len(tried) > 1 else tried) or "nothing"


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
    """Regenerate every manifest (or those in ``names``); bump ``version`` where what the suite
    runs changed: its task list, seed, episodes or start mode."""
    from dexbench.tasks.starts import DEFAULT_START

    out = []
    for m in _manifests():
        if names is not None and m["name"] not in names:
            continue
        path = SUITE_DIR / f"{m['name']}.json"
        old = json.loads(path.read_text()) if path.is_file() else None
        run = {"seed": seed, "episodes": EPISODES, "start": DEFAULT_START, "tasks": m["tasks"]}
        changed = old is None or any(old.get(k, "object" if k == "start" else None) != v
                                     for k, v in run.items())
        version = 1 if old is None else old["version"] + changed
        doc = {"name": m["name"], "version": version, "description": m["description"],
               "requires": m["requires"], "seed": seed, "episodes": EPISODES,
               "start": DEFAULT_START, "tasks": m["tasks"], "splits": m.get("splits", {})}
        for key in ("notes", "removed"):
            if m.get(key):
                doc[key] = m[key]
        path.write_text(json.dumps(doc, indent=1) + "\n")
        out.append(path)
    return out
