"""At the nominal reset of each task: the deepest contact of each object (with what), the
smallest collision piece (volume, thinnest extent) and the object's principal inertia (smallest
over largest). Checks for objects that start interpenetrating or carry degenerate pieces.

    python benchmarks/stability/reset_check.py $(cat benchmarks/stability/validation_tasks.txt)
"""

from __future__ import annotations

import sys

import gymnasium as gym
import numpy as np
import trimesh

import dexbench  # noqa: F401


def check(task: str) -> str:
    env = gym.make(task)
    u = env.unwrapped
    env.reset()
    m, d = u.model, u.data
    obj = u.index.geom_object
    deepest, with_what = 0.0, "-"
    for i in range(d.ncon):
        c = d.contact[i]
        if (obj[c.geom[0]] >= 0 or obj[c.geom[1]] >= 0) and c.dist < deepest:
            deepest, with_what = float(c.dist), f"{m.geom(c.geom[0]).name}/{m.geom(c.geom[1]).name}"
    pieces = [trimesh.load(str(p), force="mesh") for o in u.task.objects for p in o.collision_meshes]
    vol = min(abs(p.volume) for p in pieces)
    thin = min(float(np.ptp(p.vertices, axis=0).min()) for p in pieces)
    ratio = min(float(m.body_inertia[b].min() / m.body_inertia[b].max()) for b in u.index.object_body)
    return (f"{task}: deepest object contact {deepest * 1e3:.1f} mm ({with_what}); {len(pieces)} pieces, "
            f"smallest {vol * 1e6:.2f} cm³, thinnest {thin * 1e3:.1f} mm; inertia min/max {ratio:.3f}")


if __name__ == "__main__":
    for t in sys.argv[1:]:
        print(check(t), flush=True)
