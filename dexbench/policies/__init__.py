"""Policies: the `Policy` protocol, the baselines and `load_policy` (spec strings)."""

from dexbench.policies.baselines import BASELINES, Policy, RandomPolicy, ReplayPolicy, ZeroPolicy
from dexbench.policies.loader import FunctionPolicy, PolicySpecError, load_policy

__all__ = [
    "BASELINES", "Policy", "RandomPolicy", "ReplayPolicy", "ZeroPolicy", "FunctionPolicy",
    "PolicySpecError", "load_policy",
]
