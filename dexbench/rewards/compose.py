"""Reward spec strings: ``"position"``, ``"position+0.5*contact_force"``.

Grammar: ``spec := term ('+' term)*``, ``term := [weight '*'] name``; weights are finite floats
in [0, `MAX_WEIGHT`]; an empty spec is refused (``reward=None`` means the task's default).
The composed value is Σ weight·module value; terms are reported as ``<name>/<term>``, weighted.
"""

from __future__ import annotations

import math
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


#: The largest weight a term may have (a larger one overflows the reward to inf in a few steps).
MAX_WEIGHT = 1e6


def parse_reward_spec(spec: str) -> list[tuple[float, str]]:
    """(weight, module name) pairs of a reward spec string: non-empty, every module registered,
    every weight finite and at most `MAX_WEIGHT` (`DexBenchError`, one line, otherwise)."""
    if not isinstance(spec, str):
        raise DexBenchError(f"reward spec {spec!r} is not a string ({type(spec).__name__}): give "
                            "e.g. 'position+0.5*contact_force' (or None for the task's default)")
    if not spec.strip():
        raise DexBenchError(f"reward spec {spec!r} is empty: give e.g. 'position' or leave reward "
                            "out (None) for the task's default")
    _load_modules()
    return [_parse_term(raw, spec) for raw in spec.split("+")]


def _parse_term(raw: str, spec: str) -> tuple[float, str]:
    match = _TERM.match(raw)
    if not match:
        raise DexBenchError(
            f"bad reward spec {spec!r} at {raw.strip()!r}: write e.g. 'position+0.5*contact_force'"
        )
    weight = float(match.group(1)) if match.group(1) else 1.0
    if not (math.isfinite(weight) and weight <= MAX_WEIGHT):
        raise DexBenchError(f"reward spec {spec!r}: weight {match.group(1)} of {match.group(2)} is "
                            f"not a finite number <= {MAX_WEIGHT:g}: use a smaller weight")
    name = match.group(2)
    if name not in REWARDS:
        raise DexBenchError(
            f"unknown reward module {name!r} in {spec!r}: choose from {', '.join(sorted(REWARDS))}"
        )
    return weight, name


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
