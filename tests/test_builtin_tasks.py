"""Every built-in Relocate task makes, resets and steps on a fresh machine."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from dexbench.assets.objects import OBJECTS


@pytest.mark.parametrize("short", [o.short for o in OBJECTS])
def test_builtin_relocate_makes_and_steps(short):
    env = gym.make(f"DexBench/Relocate-{short}-v2")
    obs, info = env.reset(seed=0)
    assert env.unwrapped.reference.meta["source"] == "builtin"
    env.action_space.seed(0)  # unseeded full-range actions can blow the physics up (a known issue)
    for _ in range(3):
        obs, reward, term, trunc, info = env.step(env.action_space.sample())
        if term or trunc:
            break
    assert np.isfinite(obs).all() and np.isfinite(reward)
    env.close()
