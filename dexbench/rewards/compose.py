"""Reward spec strings: ``"position"``, ``"position+0.5*contact_force"``.

Grammar: ``spec := term ('+' term)*``, ``term := [weight '*'] name``; weights are floats.
The composed value is Σ weight·module value; terms are reported as ``<name>/<term>``, weighted.
"""

from __future__ import annotations

import re

from dexbench.errors import DexBenchError
from dexbench.rewards.base import REWARDS, RewardModule, StepState

_TERM = re.compile(r"^\s*(?:([0-9]*\.?[0-9]+(?:[eE][-+]?[0-9]+)?)\s*\*\s*)?([a-z_][a-z0-9_]*)\s*$")


#: Modules that register reward modules when imported.
MODULES = ("position", "tracking", "contact", "conveyor")


def _load_modules() -> None:
    import importlib

    for name in MODULES:
        importlib.import_module(f"dexbench.rewards.{name}")


def parse_reward_spec(spec: str) -> list[tuple[float, str]]:
    """(weight, module name) pairs of a reward spec string."""
    _load_modules()
    parts = []
    for raw in spec.split("+"):
        match = _TERM.match(raw)
        if not match:
            raise DexBenchError(
                f"bad reward spec {spec!r} at {raw.strip()!r}: write e.g. 'position+0.5*contact_force'"
            )
        weight = float(match.group(1)) if match.group(1) else 1.0
        name = match.group(2)
        if name not in REWARDS:
            raise DexBenchError(
                f"unknown reward module {name!r} in {spec!r}: choose from {', '.join(sorted(REWARDS))}"
            )
        parts.append((weight, name))
    return parts


class ComposedReward(RewardModule):
    """A weighted sum of reward modules built from a spec string."""

    def __init__(self, spec: str) -> None:
        self.spec = spec
        self.parts = [(w, REWARDS[name]()) for w, name in parse_reward_spec(spec)]
        self.needs = frozenset().union(*(m.needs for _, m in self.parts))
        self._names: dict[tuple[str, str], str] = {}

    def reset(self, ctx: StepState) -> None:
        for _, module in self.parts:
            module.reset(ctx)

    def __call__(self, ctx: StepState) -> tuple[float, dict[str, float]]:
        total = 0.0
        terms: dict[str, float] = {}
        names = self._names
        for weight, module in self.parts:
            value, sub = module(ctx)
            total += weight * value
            for key, val in sub.items():
                full = names.get((module.name, key))
                if full is None:
                    full = names[(module.name, key)] = f"{module.name}/{key}"
                terms[full] = weight * val
        return total, terms
