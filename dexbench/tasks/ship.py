"""Build the shipped built-in task data (`dexbench.assets.shipped`): ``python -m dexbench.tasks.ship
--write``.

Run it after changing anything that defines a built-in task (a procedural mesh, the demonstrator,
the retargeter, a hand): it makes

1. ``objects/<ycb_name>/``: every catalogue object's procedural asset (coacd pieces, inertia);
2. ``references/<variant>-<object>.npz``: the built-in demonstrator's references, played on the
   shipped objects;
3. ``retarget/<derivation>-<object>-<hand>.npz``: the joint trajectory of every built-in task's
   reference for every hand (float32), as `dexbench.tasks.factory.load_task` asks for them.

It is resumable: a file whose key already matches is kept, and ``MANIFEST.json`` is rewritten
atomically after every file, so an interrupted build continues where it stopped. Hands whose model
cannot be had here (no Menagerie) are skipped with a line; rerun where they are available.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import sys
import time
from collections.abc import Iterable
from importlib import metadata
from pathlib import Path

import numpy as np

from dexbench.assets import shipped
from dexbench.errors import MenagerieUnavailable

SECTIONS = ("objects", "references", "retarget")


def _versions() -> dict[str, str | None]:
    out: dict[str, str | None] = {"python": platform.python_version(), "platform": platform.platform()}
    for dist in ("dexbench", "mujoco", "numpy", "scipy", "trimesh", "coacd", "gymnasium",
                 "gymnasium-robotics"):
        try:
            out[dist] = metadata.version(dist)
        except metadata.PackageNotFoundError:
            out[dist] = None
    return out


class Manifest:
    """The manifest being written: one entry per shipped file (sha256 + key), saved atomically."""

    def __init__(self, root: Path) -> None:
        self.root = root
        path = root / shipped.MANIFEST_NAME
        self.data = json.loads(path.read_text()) if path.is_file() else {
            "format": shipped.FORMAT_VERSION, "files": {}}

    def has(self, rel: str, key: dict) -> bool:
        entry = self.data["files"].get(rel)
        return (entry is not None and entry.get("key") == shipped.canonical(key)
                and (self.root / rel).is_file())

    def add(self, rel: str, key: dict) -> None:
        self.data["files"][rel] = {"sha256": shipped.sha256_file(self.root / rel),
                                   "key": shipped.canonical(key)}

    def save(self) -> None:
        self.data["built_with"] = _versions()
        self.data["files"] = dict(sorted(self.data["files"].items()))
        path = self.root / shipped.MANIFEST_NAME
        tmp = path.with_name(f".{path.name}.tmp")
        tmp.write_text(json.dumps(self.data, indent=1) + "\n")
        os.replace(tmp, path)
        shipped.clear()


def ship_objects(man: Manifest) -> None:
    """Every catalogue object's procedural asset, as this machine builds it."""
    from dexbench.assets.cache import build_once
    from dexbench.assets.objects.catalogue import OBJECTS
    from dexbench.assets.objects.loader import _build_procedural_entry, procedural_key

    for info in OBJECTS:
        folder, key = f"objects/{info.ycb_name}", procedural_key(info)
        listed = [f for f in man.data["files"] if f.startswith(folder + "/")]
        if not (listed and all(man.has(f, key) for f in listed)):
            entry, _ = build_once("objects", key,
                                  lambda tmp, info=info: _build_procedural_entry(info, tmp))
            shutil.rmtree(man.root / folder, ignore_errors=True)
            shutil.copytree(entry, man.root / folder)
            print(f"objects: {info.short}", flush=True)
        _add_inertia(man.root / folder)
        for f in listed:
            man.data["files"].pop(f)
        for path in sorted((man.root / folder).iterdir()):
            man.add(f"{folder}/{path.name}", key)
        man.save()


def _add_inertia(folder: Path) -> None:
    """Write the pieces' mass properties into an asset manifest made before they were recorded."""
    import trimesh

    from dexbench.assets.objects.asset import mass_properties

    path = folder / "manifest.json"
    meta = json.loads(path.read_text())
    if "inertia" not in meta:
        pieces = [trimesh.load(str(folder / n), force="mesh") for n in meta["collision"]]
        meta["inertia"] = mass_properties(pieces, float(meta["mass"]))
        path.write_text(json.dumps(meta, indent=1, sort_keys=True))


def ship_references(man: Manifest) -> None:
    """The built-in demonstrator's references, played on the shipped objects."""
    from dataclasses import replace

    from dexbench.assets.objects import load_object
    from dexbench.assets.objects.catalogue import OBJECTS
    from dexbench.references import synthetic

    for info in OBJECTS:
        asset = load_object(info.short, mesh="procedural")
        for variant, angle in synthetic.CARRY_VARIANTS.items():
            grasp = synthetic.grasp_for(info.short, asset.source)
            grasp = replace(grasp, goal_angle=grasp.goal_angle + angle) if angle else grasp
            rel = synthetic.shipped_name(info.short, variant)
            key = synthetic.reference_key(info.short, grasp, asset)
            if man.has(rel, key):
                continue
            synthetic._cached(info.short, grasp, "procedural").save(man.root / rel)
            man.add(rel, key)
            man.save()
            print(f"references: {variant}-{info.short}", flush=True)


def ship_retargets(man: Manifest, hands: Iterable[str] | None = None) -> None:
    """The joint trajectories of every built-in task's reference, for every hand."""
    from dexbench.references import retarget
    from dexbench.registry import iter_tasks
    from dexbench.tasks.factory import load_task

    wanted = set(hands) if hands else None
    ids = [e.id for e in iter_tasks() if e.source in ("builtin", "builtin_carry")
           and (wanted is None or e.task.hand in wanted)]
    unavailable: set[str] = set()

    def record(shipped_as: str, hand, ref, qpos32: np.ndarray) -> None:
        rel = retarget.shipped_retarget_name(shipped_as, hand.name)
        key = retarget.shipped_retarget_key(ref, hand)
        if not man.has(rel, key):
            (man.root / rel).parent.mkdir(parents=True, exist_ok=True)
            np.savez_compressed(man.root / rel, qpos=np.asarray(qpos32, dtype=np.float32))
            man.add(rel, key)
            man.save()

    t0 = time.perf_counter()
    with retarget.recording(record):
        for i, tid in enumerate(ids):
            hand = tid.rsplit("-", 2)[-2]
            if hand in unavailable:
                continue
            try:
                load_task(tid)
            except MenagerieUnavailable as exc:
                unavailable.add(hand)
                print(f"retarget: skipping hand {hand}: {exc}", flush=True)
            except Exception as exc:  # report and go on: the rest of the data is still worth it
                print(f"retarget: {tid} failed: {type(exc).__name__}: {exc}", flush=True)
            if i % 50 == 0:
                print(f"retarget: {i + 1}/{len(ids)} tasks ({time.perf_counter() - t0:.0f} s)",
                      flush=True)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--write", action="store_true", help="build the shipped data")
    parser.add_argument("--only", nargs="*", choices=SECTIONS, default=list(SECTIONS))
    parser.add_argument("--hands", nargs="*", default=None, help="retarget only these hands")
    args = parser.parse_args(argv)
    if not args.write:
        parser.print_help()
        return 2
    shipped.SHIPPED_DIR.mkdir(parents=True, exist_ok=True)
    man = Manifest(shipped.SHIPPED_DIR)
    if "objects" in args.only:
        ship_objects(man)
    if "references" in args.only:
        ship_references(man)
    if "retarget" in args.only:
        ship_retargets(man, args.hands)
    man.save()
    print(f"shipped data: {len(man.data['files'])} files in {shipped.SHIPPED_DIR}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
