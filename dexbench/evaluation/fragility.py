"""How fragile a task's outcome is: does success flip when the start state moves by ~1e-9?

Physics is chaotic near contact events: an outcome that flips under a perturbation far below any
physical meaning cannot be reproduced across machines (where floating-point sums differ in their
last bits). For each task this runs open-loop ``replay`` (the reference's joint targets) once from
the exact start state and ``k`` times from start states whose robot joints and object position
were moved by ``scale`` × N(0, 1) (m or rad, default 1e-9), and reports how many of the perturbed
outcomes differ from the exact one, and how far the final object position spreads.

``python -m dexbench.evaluation.fragility --suite default --k 8`` writes
``dexbench/fragility/<suite>.json`` (package data, read by ``dexbench info``) and
``docs/fragility-<suite>.md``; it resumes from the ``.json`` (rows of the same task fingerprint).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

SCALE = 1e-9


def _replay(env: Any, seed: int, rng: np.random.Generator | None, scale: float) -> tuple[float, np.ndarray]:
    """One replay episode (perturbed when ``rng`` is given): (success, final object position)."""
    env.reset(seed=seed)
    if rng is not None:
        d, idx = env.data, env.index
        d.qpos[idx.robot_qpos] += scale * rng.standard_normal(len(idx.robot_qpos))
        for a in idx.object_qpos:
            d.qpos[a : a + 3] += scale * rng.standard_normal(3)
        mujoco.mj_forward(env.model, d)
    info: dict = {}
    for k in range(env.horizon):
        _, _, terminated, truncated, info = env.step(env.reference_actions[min(k + 1, env.horizon)])
        if terminated or truncated:
            break
    metrics = info.get("episode_metrics") or env.episode_metrics()
    success = float(metrics.get(env.family.success_key, math.nan))
    return success, env.data.qpos[env.index.object_qpos[0] : env.index.object_qpos[0] + 3].copy()


def task_fragility(task_id: str, seed: int = 0, k: int = 8, scale: float = SCALE) -> dict[str, Any]:
    """Success of the exact replay, flips among ``k`` perturbed replays, final-position spread (cm)."""
    from dexbench.tasks.factory import make_env

    env = make_env(task_id)
    try:
        exact, p0 = _replay(env, seed, None, scale)
        rng = np.random.default_rng(seed)
        runs = [_replay(env, seed, rng, scale) for _ in range(k)]
    finally:
        env.close()
    flips = sum(1 for s, _ in runs if s != exact)
    spread = max(float(np.linalg.norm(p - p0)) for _, p in runs) * 100.0
    return {"task_id": task_id, "fingerprint": env.fingerprint, "success": exact, "k": k,
            "flips": flips, "max_final_shift_cm": round(spread, 4), "scale": scale}


FRAGILITY_DIR = Path(__file__).resolve().parent.parent / "fragility"


def write_report(rows: list[dict[str, Any]], out_json: Path, out_md: Path, suite: str) -> None:
    out_json.parent.mkdir(parents=True, exist_ok=True)
    out_json.write_text(json.dumps({"suite": suite, "tasks": rows}, indent=1) + "\n")
    lines = [f"# Fragility of `{suite}` under replay", "",
             f"Each task: open-loop `replay` from the exact start state, then {rows[0]['k']} times "
             f"with the robot joints and object position moved by {rows[0]['scale']:g} × N(0, 1) "
             "(`python -m dexbench.evaluation.fragility`). *flips*: perturbed outcomes whose success "
             "differs from the exact one; *shift*: the largest final object displacement between a "
             "perturbed and the exact run. A task that flips cannot be reproduced across machines "
             "and needs a margin or a note.", "",
             "| task | success | flips | shift (cm) |", "|---|---|---|---|"]
    for r in rows:
        flag = " **fragile**" if r["flips"] else ""
        lines.append(f"| `{r['task_id']}` | {r['success']:g} | {r['flips']}/{r['k']}{flag} | "
                     f"{r['max_final_shift_cm']:.3g} |")
    fragile = sum(1 for r in rows if r["flips"])
    lines += ["", f"{fragile} of {len(rows)} tasks flip; {sum(r['max_final_shift_cm'] > 0.1 for r in rows)} "
              "move their final object position by more than 1 mm.", ""]
    out_md.write_text("\n".join(lines))


def fragility_for(task_id: str, folder: Path = FRAGILITY_DIR) -> dict[str, Any] | None:
    """The published fragility row of ``task_id`` (``dexbench/fragility/*.json``), or None."""
    for f in sorted(folder.glob("*.json")) if folder.is_dir() else []:
        try:
            rows = json.loads(f.read_text())["tasks"]
        except (OSError, ValueError, KeyError):
            continue
        for r in rows:
            if r.get("task_id") == task_id:
                return {**r, "file": f.name}
    return None


def _fingerprint(task_id: str) -> str:
    from dexbench.tasks.factory import make_env

    return make_env(task_id).fingerprint


def main(argv: list[str] | None = None) -> int:
    from dexbench.suites import load_suite

    parser = argparse.ArgumentParser(description="success flips under a 1e-9 start perturbation")
    parser.add_argument("--suite", default="default")
    parser.add_argument("--k", type=int, default=8)
    parser.add_argument("--scale", type=float, default=SCALE)
    parser.add_argument("--md", default=None, help="default docs/fragility-<suite>.md")
    args = parser.parse_args(argv)
    suite = load_suite(args.suite)
    out_json = FRAGILITY_DIR / f"{suite.name}.json"
    out_md = Path(args.md or f"docs/fragility-{suite.name}.md")
    done: dict[str, dict] = {}
    if out_json.is_file():
        done = {r["task_id"]: r for r in json.loads(out_json.read_text())["tasks"]}
    rows = []
    for i, tid in enumerate(suite.tasks):
        t0 = time.perf_counter()
        row = done.get(tid)
        if row is None or row.get("k") != args.k or row.get("fingerprint") != _fingerprint(tid):
            row = task_fragility(tid, suite.seed, args.k, args.scale)
        rows.append(row)
        write_report(rows, out_json, out_md, suite.name)
        print(f"[{i + 1}/{len(suite.tasks)}] {tid}: success {row['success']:g}, flips "
              f"{row['flips']}/{row['k']} ({time.perf_counter() - t0:.1f} s)", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
