"""Stable-Baselines3's ``VecEnv`` over DexBench's native vector env, with seeded training starts.

SB3 algorithms step a ``VecEnv`` that resets an env in the step that ends its episode ("same
step" autoreset, the last observation in ``info["terminal_observation"]``). DexBench's
`DexVectorEnv` (``gym.make_vec``) resets on the next step instead, so this adapter resets the
finished envs at once through ``reset(options={"reset_mask": done})``.

Every episode starts from the task's start distribution with its own seed: env episodes take the
seeds ``TRAIN_SEED_BASE + SEED_STREAM × s``, +1, … in the order they start, for training seed
``s`` (SB3 passes it through ``seed(s)``). SB3 itself calls ``reset()``
without a seed, which in a DexBench env would be the nominal start every time, so training would
see one start only; here it never does. Evaluation seeds (`dexbench.evaluation.ablate`) are below
`TRAIN_SEED_BASE`, so training never sees an evaluation start.

Needs the ``rl`` extra (stable-baselines3); import this module only where training happens.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from stable_baselines3.common.vec_env.base_vec_env import VecEnv

from dexbench.tasks.vector import DexVectorEnv

#: The first training start seed (evaluation seeds are 0 … n − 1, far below it), and the room
#: each training seed's stream has (episodes) before it would reach the next one's.
TRAIN_SEED_BASE, SEED_STREAM = 1_000_000, 100_000


class DexSB3VecEnv(VecEnv):
    """``num_envs`` envs of ``task_id`` (keywords: `DexEnv`'s, e.g. ``reward``, ``action_mode``)
    stepped by one in-process `DexVectorEnv`; episodes start from seeds ``train_seed`` + k."""

    def __init__(self, task_id: str, num_envs: int, train_seed: int = TRAIN_SEED_BASE,
                 **env_kwargs: Any) -> None:
        self.vec = DexVectorEnv(task_id, num_envs, **env_kwargs)
        self.render_mode = None
        self.next_seed = int(train_seed)
        self.episodes_started = 0
        super().__init__(num_envs, self.vec.single_observation_space, self.vec.single_action_space)
        self._actions: np.ndarray | None = None

    def _take(self, mask: np.ndarray) -> list[int | None]:
        """One fresh training seed per masked env (None for the others)."""
        seeds: list[int | None] = [None] * self.num_envs
        for i in np.flatnonzero(mask):
            seeds[i] = self.next_seed
            self.next_seed += 1
        self.episodes_started += int(mask.sum())
        return seeds

    def reset(self) -> np.ndarray:
        everyone = np.ones(self.num_envs, dtype=bool)
        obs, _ = self.vec.reset(seed=self._take(everyone))
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions)

    def step_wait(self):
        obs, reward, terminated, truncated, info = self.vec.step(self._actions)
        done = terminated | truncated
        infos: list[dict[str, Any]] = [{} for _ in range(self.num_envs)]
        if done.any():
            for i in np.flatnonzero(done):
                infos[i] = {"terminal_observation": obs[i].copy(),
                            "TimeLimit.truncated": bool(truncated[i] and not terminated[i]),
                            "is_success": bool(info["is_success"][i]),
                            "episode_metrics": {k: v[i] for k, v in info["episode_metrics"].items()
                                                if not k.startswith("_")}}
            fresh, _ = self.vec.reset(seed=self._take(done), options={"reset_mask": done})
            obs = np.where(done[:, None], fresh, obs)
        return obs, reward.astype(np.float32), done, infos

    def close(self) -> None:
        self.vec.close()

    # ------------------------------------------------------------------ VecEnv's rest
    def get_attr(self, attr_name: str, indices: Any = None) -> list[Any]:
        return [getattr(self.vec.envs[i], attr_name) for i in self._indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: Any = None) -> None:
        for i in self._indices(indices):
            setattr(self.vec.envs[i], attr_name, value)

    def env_method(self, method_name: str, *args: Any, indices: Any = None, **kwargs: Any) -> list:
        return [getattr(self.vec.envs[i], method_name)(*args, **kwargs)
                for i in self._indices(indices)]

    def env_is_wrapped(self, wrapper_class: type, indices: Any = None) -> list[bool]:
        return [False for _ in self._indices(indices)]

    def seed(self, seed: int | None = None) -> list[int | None]:
        """Give training seed ``seed`` its own start stream, ``TRAIN_SEED_BASE`` +
        `SEED_STREAM` × seed onwards (SB3 calls this with the algorithm's seed; None: keep it)."""
        if seed is not None:
            self.next_seed = TRAIN_SEED_BASE + SEED_STREAM * int(seed)
        return [None] * self.num_envs

    def _indices(self, indices: Any) -> list[int]:
        if indices is None:
            return list(range(self.num_envs))
        return [int(indices)] if np.isscalar(indices) else [int(i) for i in indices]
