"""Pluggable reward modules (SPEC §5), composable with spec strings."""

from dexbench.rewards.base import REWARDS, RewardModule, StepContext, StepState, register_reward
from dexbench.rewards.compose import ComposedReward, parse_reward_spec

__all__ = ["REWARDS", "RewardModule", "StepState", "StepContext", "register_reward", "ComposedReward",
           "parse_reward_spec"]
