"""Physics profiles: the solver settings a task runs with, named and versioned.

A profile is part of the task: its settings are in the scene's MJCF (so in the task fingerprint),
and a profile other than the shipped one is also named in the task config. Choose one with
``gym.make(id, physics="fast")``.

- ``shipped`` (the default): elliptic friction cones, Newton with 20 iterations and 20 noslip
  iterations, impratio 10 — the settings of the project that produced the DexYCB-derived
  references (``shared/README.md``), impratio lowered from its 300 (*choice*, `scene`).
- ``fast``: pyramidal cones and no noslip pass (neither MJX nor MuJoCo Warp supports noslip, so a
  GPU batch backend needs such a profile).
- ``fast_elliptic``: the shipped settings without the noslip pass.

``docs/PHYSICS.md`` has their cost and their validation against ``shipped``: neither holds the
replayed grasps well enough to become the default; a profile becomes a default only at a task
version that says so.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import mujoco

from dexbench.errors import DexBenchError
from dexbench.timing import TIMESTEP


@dataclass(frozen=True)
class PhysicsProfile:
    """MuJoCo ``<option>`` settings of a task (timestep in s)."""

    name: str
    version: int
    cone: str = "elliptic"  # "elliptic" or "pyramidal"
    iterations: int = 20
    noslip_iterations: int = 20
    impratio: float = 10.0
    timestep: float = TIMESTEP

    def apply(self, opt: mujoco.MjOption) -> None:
        """Write the settings into a spec's (or a model's) option struct."""
        opt.timestep = self.timestep
        opt.cone = {"elliptic": mujoco.mjtCone.mjCONE_ELLIPTIC,
                    "pyramidal": mujoco.mjtCone.mjCONE_PYRAMIDAL}[self.cone]
        opt.impratio = self.impratio
        opt.iterations = self.iterations
        opt.noslip_iterations = self.noslip_iterations

    def as_dict(self) -> dict:
        return asdict(self)


PROFILES = {
    "shipped": PhysicsProfile("shipped", 1),
    "fast": PhysicsProfile("fast", 1, cone="pyramidal", noslip_iterations=0),
    "fast_elliptic": PhysicsProfile("fast_elliptic", 1, noslip_iterations=0),
}
DEFAULT_PROFILE = "shipped"


def physics_profile(name: str | PhysicsProfile | None) -> PhysicsProfile:
    """The profile called ``name`` (None: the default); `DexBenchError` naming the choices."""
    if isinstance(name, PhysicsProfile):
        return name
    if name is None:
        return PROFILES[DEFAULT_PROFILE]
    if not isinstance(name, str) or name not in PROFILES:
        raise DexBenchError(f"physics={name!r}: choose one of {', '.join(PROFILES)} "
                            "(docs/PHYSICS.md compares them)")
    return PROFILES[name]
