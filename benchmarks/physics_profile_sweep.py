"""Sweep candidate physics profiles: replay success on the `default` suite's Relocate and Grasp
tasks (10 seeds) and the raw physics cost on the built-in mustard tasks (docs/PHYSICS.md).

Run: ``python benchmarks/physics_profile_sweep.py`` (writes ``physics_profile_sweep.json``
in the working directory and prints one line per profile).
"""

import json
import statistics
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import test_physics_profiles as tp  # noqa: E402 (a sibling benchmark module)

from dexbench.assets.physics_profiles import PROFILES, PhysicsProfile
from dexbench.evaluation.runner import evaluate
from dexbench.suites import load_suite

CANDIDATES = {
    "pyr_noslip": PhysicsProfile("pyr_noslip", 1, cone="pyramidal", noslip_iterations=20),
    "pyr_imp100": PhysicsProfile("pyr_imp100", 1, cone="pyramidal", noslip_iterations=0, impratio=100.0),
    "ell_imp100": PhysicsProfile("ell_imp100", 1, cone="elliptic", noslip_iterations=0, impratio=100.0),
    "pyr_noslip5": PhysicsProfile("pyr_noslip5", 1, cone="pyramidal", noslip_iterations=5),
}
PROFILES.update(CANDIDATES)
suite = load_suite("default")
tasks = [t for t in suite.tasks if "/Relocate-" in t or "/Grasp-" in t]
out = {}
for name in ["shipped", "fast", "fast_elliptic", *CANDIDATES]:
    res = evaluate(tasks, "replay", 10, suite.seed, env_kwargs={"physics": name}, workers=1)
    fam = {}
    for e in res["episodes"]:
        f = e["task_id"].split("/")[1].split("-")[0]
        fam.setdefault(f, []).append(float(e["metrics"].get("success") or 0))
    speed = {}
    for tid in ["DexBench/Relocate-mustard-v2", "DexBench/Grasp-mustard-v2"]:
        env, states = tp._replay_states(tid, name)
        speed[tid] = statistics.median(tp._time_from(env, states) for _ in range(3))
    out[name] = {"success": {f: sum(v) / len(v) for f, v in fam.items()},
                 "raw_ms": {k: v * 1e3 for k, v in speed.items()}}
    print(name, json.dumps(out[name]), flush=True)
json.dump(out, open("physics_profile_sweep.json", "w"), indent=1)
