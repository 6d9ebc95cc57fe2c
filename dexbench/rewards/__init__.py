"""Pluggable reward modules (SPEC §5), composable with spec strings."""

from dexbench.rewards.base import REWARDS, RewardModule, StepContext, register_reward
from dexbench.rewards.compose import ComposedReward, parse_reward_spec

__all__ = ["REWARDS", "RewardModule", "StepContext", "register_reward", "ComposedReward",
           "parse_reward_spec"]
