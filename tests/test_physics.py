"""Physics profiles: named solver settings that are part of the task (and its fingerprint)."""

from __future__ import annotations

import gymnasium as gym
import mujoco
import pytest

from dexbench.assets.physics_profiles import PROFILES, physics_profile
from dexbench.errors import DexBenchError

TASK = "DexBench/Relocate-mustard-v2"


def test_profiles_set_the_model_options_and_the_fingerprint():
    shipped = gym.make(TASK).unwrapped
    fast = gym.make(TASK, physics="fast").unwrapped
    assert shipped.physics is PROFILES["shipped"]
    assert (shipped.model.opt.cone, shipped.model.opt.noslip_iterations) == (
        mujoco.mjtCone.mjCONE_ELLIPTIC, 20)
    assert (fast.model.opt.cone, fast.model.opt.noslip_iterations) == (
        mujoco.mjtCone.mjCONE_PYRAMIDAL, 0)
    assert fast.task_config()["physics"]["name"] == "fast"
    assert "physics" not in shipped.task_config()  # the v1 fingerprints stand
    assert fast.fingerprint != shipped.fingerprint
    assert gym.make(TASK, physics="shipped").unwrapped.fingerprint == shipped.fingerprint


@pytest.mark.parametrize("bad", ["turbo", 3, ""])
def test_an_unknown_profile_names_the_choices(bad):
    with pytest.raises(DexBenchError, match="choose one of shipped, fast, fast_elliptic"):
        gym.make(TASK, physics=bad)
    with pytest.raises(DexBenchError, match="choose one of"):
        physics_profile(bad)
