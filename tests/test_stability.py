"""No unstable steps: uniformly random actions over the full action range never blow up the physics.

Every (family, hand) pair of the built-in references (and DexYCB-derived Relocate on each hand
when the data root is there) gets `EPISODES_PER_PAIR` episodes: `TASKS_PER_PAIR` tasks drawn by a seeded draw,
each reset on seeds 0, 1, …, then stepped with ``rng.uniform(low, high)`` actions until the
episode ends by its own rules. Any MuJoCo bad-state warning (``BADQACC``/``BADQPOS``/``BADQVEL``,
which `DexEnv` reports as ``info["physics_error"]``) fails the test. With every hand and the
data root that is (45 built-in + 8 DexYCB + 1 door) pairs: 642 episodes (about 90 s on one core).
The cause of the blow-ups this guards against, and the fix, are in benchmarks/stability/README.md.
"""

from __future__ import annotations

from collections import defaultdict

import gymnasium as gym
import numpy as np
import pytest

from dexbench.assets.play import BAD_STATE
from dexbench.paths import data_root
from dexbench.registry import PIP_HANDS, iter_tasks

pytestmark = pytest.mark.slow

TASKS_PER_PAIR, EPISODES_PER_TASK = 2, 6
EPISODES_PER_PAIR = TASKS_PER_PAIR * EPISODES_PER_TASK
HANDS = ("adroit", "adroit_left", "panda", "shadow", "shadow_left", "allegro", "allegro_left",
         "leap", "robotiq")


def _sample(hand: str) -> dict[tuple[str, str], list[str]]:
    """(family, source kind) → the drawn task ids of ``hand``: built-in, plus DexYCB Relocate."""
    pairs: dict[tuple[str, str], list[str]] = defaultdict(list)
    for e in iter_tasks():
        if e.task.hand != hand:
            continue
        if e.source.startswith("builtin"):
            pairs[e.task.family, "builtin"].append(e.id)
        elif e.source == "dexycb" and e.task.family == "Relocate":  # DexYCB-derived, any hand
            pairs[e.task.family, "dexycb"].append(e.id)
        elif e.task.family == "Articulate":  # TCDM's door: data only
            pairs[e.task.family, e.source].append(e.id)
    rng = np.random.default_rng(16)
    return {k: sorted(rng.choice(sorted(v), size=min(TASKS_PER_PAIR, len(v)), replace=False))
            for k, v in sorted(pairs.items())}


def _random_episode(env: gym.Env, seed: int, rng: np.random.Generator) -> tuple[int, str | None]:
    """Steps taken and the physics error (None when the physics stayed sound)."""
    env.reset(seed=seed)
    low, high = env.action_space.low, env.action_space.high
    for step in range(1, 10_000):
        _, _, term, trunc, info = env.step(rng.uniform(low, high).astype(env.action_space.dtype))
        if "physics_error" in info:
            return step, info["physics_error"]
        if env.unwrapped.data.warning.number[BAD_STATE].any():
            return step, "bad-state warning counter set"
        if term or trunc:
            return step, None
    raise AssertionError("an episode ran past 10,000 steps: its horizon is not enforced")


@pytest.mark.parametrize("hand", HANDS)
def test_full_range_random_actions_never_blow_up_the_physics(hand):
    if hand not in PIP_HANDS:
        pytest.importorskip("mujoco")
        from dexbench.assets.hands.mount import menagerie_root

        if menagerie_root() is None:
            pytest.skip(f"{hand} is a MuJoCo Menagerie model: set MENAGERIE_ROOT to a checkout")
    sample = _sample(hand)
    assert sample, f"no built-in task for {hand}"
    if data_root() is not None and hand in ("adroit", "adroit_left"):
        assert ("Relocate", "dexycb") in sample
    rng = np.random.default_rng(0)
    events, episodes, steps = [], 0, 0
    for task_ids in sample.values():
        for task_id in task_ids:
            env = gym.make(task_id)
            for seed in range(EPISODES_PER_TASK):
                n, error = _random_episode(env, seed, rng)
                episodes, steps = episodes + 1, steps + n
                if error is not None:
                    events.append(f"{task_id} seed {seed} step {n}: {error}")
            env.close()
    print(f"{hand}: {episodes} episodes, {steps} steps, {len(events)} bad states")
    assert episodes == EPISODES_PER_TASK * sum(map(len, sample.values()))
    assert not events, f"{len(events)} of {episodes} episodes blew up, e.g. {events[:3]}"
