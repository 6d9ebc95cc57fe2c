"""Baseline policies: zero (mid-range targets), seeded uniform random, reference replay, and
replay adapted to the object's start (``follow``, privileged).

A policy is any object with ``act(obs) -> action`` and, optionally, ``reset(task_info)``, which
the evaluator calls at the start of every episode (see `dexbench.policies.Policy`).
"""

from __future__ import annotations

from typing import Any, Protocol, runtime_checkable

import numpy as np


@runtime_checkable
class Policy(Protocol):
    """What the evaluator needs: ``act``; ``reset(task_info)`` is optional.

    ``task_info`` keys: ``task_id``, ``observation_space``, ``action_space``, ``control_hz``,
    ``horizon``, ``obs_layout``, ``reference_actions`` ((horizon + 1, nu) float32 normalised
    actions that command the reference joint targets in absolute mode), ``action_mode`` and the
    episode ``seed``.
    """

    def act(self, obs: np.ndarray) -> np.ndarray:
        """The action (normalised, in [-1, 1]^nu) for observation ``obs``."""
        ...


def _action_shape(task_info: dict[str, Any]) -> tuple[int, ...]:
    return tuple(task_info["action_space"].shape)


class ZeroPolicy:
    """All-zero actions: mid-range joint targets (absolute mode) or the reference (residual)."""

    def __init__(self) -> None:
        self._action: np.ndarray | None = None

    def reset(self, task_info: dict[str, Any]) -> None:
        """Size the action for this task."""
        self._action = np.zeros(_action_shape(task_info), dtype=np.float32)

    def act(self, obs: np.ndarray) -> np.ndarray:
        """Zeros of the task's action shape."""
        if self._action is None:
            raise RuntimeError("ZeroPolicy.act before reset(task_info): the action size is unknown")
        return self._action.copy()


class RandomPolicy:
    """Uniform actions in the action space, reseeded every episode from (seed, episode seed)."""

    def __init__(self, seed: int = 0) -> None:
        self.seed = int(seed)
        self._episodes = 0
        self._low: np.ndarray | None = None
        self._high: np.ndarray | None = None
        self._rng = np.random.default_rng(self.seed)

    def reset(self, task_info: dict[str, Any]) -> None:
        """Take the action bounds and reseed for the episode (``task_info["seed"]`` if given)."""
        space = task_info["action_space"]
        self._low = np.asarray(space.low, dtype=np.float64)
        self._high = np.asarray(space.high, dtype=np.float64)
        episode_seed = task_info.get("seed")
        if episode_seed is None:
            episode_seed = self._episodes
        self._rng = np.random.default_rng([self.seed, int(episode_seed)])
        self._episodes += 1

    def act(self, obs: np.ndarray) -> np.ndarray:
        """A uniform sample in [low, high]."""
        if self._low is None or self._high is None:
            raise RuntimeError("RandomPolicy.act before reset(task_info): the action space is unknown")
        return self._rng.uniform(self._low, self._high).astype(np.float32)


class ReplayPolicy:
    """Open-loop replay: at step k (since reset) returns ``reference_actions[k + 1]``."""

    def __init__(self) -> None:
        self._actions: np.ndarray | None = None
        self._step = 0

    def reset(self, task_info: dict[str, Any]) -> None:
        """Take the task's reference actions and restart the step count."""
        self._actions = np.asarray(task_info["reference_actions"], dtype=np.float32)
        self._step = 0

    def act(self, obs: np.ndarray) -> np.ndarray:
        """The reference action of the next frame (the last one once past the end)."""
        if self._actions is None:
            raise RuntimeError("ReplayPolicy.act before reset(task_info): no reference actions")
        k = min(self._step + 1, len(self._actions) - 1)
        self._step += 1
        return self._actions[k].copy()


class HoldPolicy(ReplayPolicy):
    """Hold still: always the first reference action (the start pose). A trivial baseline that
    neither grasps nor fails early; it must never beat replay or the oracle on a tracked task."""

    def act(self, obs: np.ndarray) -> np.ndarray:
        if self._actions is None:
            raise RuntimeError("HoldPolicy.act before reset(task_info): no reference actions")
        return self._actions[0].copy()


class FollowReplayPolicy(ReplayPolicy):
    """Open-loop replay of the reference adapted to the episode's object start
    (`dexbench.policies.oracle.follow_actions`: the hand reaches and grasps where the object was
    placed, then blends back to carry it to the unmoved goal; with one object per hand, each
    hand follows its own). A scripted expert with no feedback and no teleporting: privileged
    only because it reads the start draw from the simulator (``env.start_draw``) instead of
    estimating it from the first observation. Without a perturbed object (or on a hand without
    a virtual mount) it is plain replay."""

    privileged = True

    def reset(self, task_info: dict[str, Any]) -> None:
        """Adapt this episode's reference to where its object starts (needs ``task_info['env']``)."""
        from dexbench.policies.oracle import follow_actions

        env = task_info.get("env")
        if env is None:
            raise RuntimeError("the follow policy is privileged: it needs task_info['env'] (the "
                               "DexEnv), which the evaluator passes to in-process policies with "
                               "privileged = True; it cannot run behind a policy server")
        self._actions = follow_actions(env)
        self._step = 0


class ReferenceOracle(ReplayPolicy):
    """Replay plus teleporting the objects along their reference after every step (the
    environment does it: ``env_kwargs``). Tracking metrics must be perfect — ADD-AUC 1.0 — so it
    checks the metric plumbing; it is not a manipulation result."""

    env_kwargs = {"teleport_object": True}


def _oracle() -> type:
    from dexbench.policies.oracle import OraclePolicy

    return OraclePolicy


BASELINES: dict[str, type] = {"zero": ZeroPolicy, "random": RandomPolicy, "replay": ReplayPolicy,
                              "follow": FollowReplayPolicy, "hold": HoldPolicy,
                              "reference": ReferenceOracle, "oracle": _oracle()}
