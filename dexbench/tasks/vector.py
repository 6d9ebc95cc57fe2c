"""The native vector env: ``gym.make_vec(id, num_envs=N)`` (the ids' ``vector_entry_point``).

N `DexEnv` of one task, stepped together. Each step checks every env's action first (one
vectorised test, so a bad action raises before any physics), then runs each env's whole step on a
persistent thread pool: `DexEnv.begin_step` (controls), ``n_substeps`` of ``mj_step``, and
`DexEnv.end_step` (reward, success, record, observation), or its autoreset: the single env's own
step logic, not a second copy. MuJoCo releases the GIL in ``mj_step``, so one env's physics runs
beside another's Python; the threads (the caller's among them) take the envs one at a time, so an
autoreset does not hold back a fixed share of the batch. Env i of a batch gives bit for bit the
trajectory of one env with the same seed and actions (``tests/test_vector.py``). The Python of an
env step (about 0.15 ms after the physics) holds the GIL; with the two-thread physics speed-up of
this machine it is what bounds the speed-up (``docs/SCALING.md``).

Each env has its own compiled model (about 25 ms to build; a family may change its model per episode,
as Conveyor sets its belt speed) and its own data.

Seeds: ``reset(seed=s)`` seeds env i with ``s + i`` (a list gives one seed per env), as
Gymnasium's vector envs do; ``seed=None`` gives every env its nominal start. Autoreset is
Gymnasium 1.x's ``NextStep`` mode (``metadata["autoreset_mode"]``): the step after an episode
ends resets that env, ignoring its action, and returns the new episode's first observation with
reward 0. An autoreset start is drawn from the env's own generator (the start distribution of
the task, continuing the seeded stream), not the nominal start. ``info`` is batched as Gymnasium
does it: one array per key with a ``_key`` mask of the envs that have it.
"""

from __future__ import annotations

import os
import threading
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from typing import Any

import mujoco
import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from dexbench.tasks.env import DexEnv, checked_action


class PhysicsPool:
    """Persistent threads that run each env's physics step (``n_substeps`` of ``mj_step``), or
    any per-env work (`map`).

    ``threads`` ≤ 1 runs in the calling thread. Otherwise the caller and ``threads - 1`` pool
    threads each pull the next item until none is left, so a slow item (an autoreset settles
    its start with 0.1 s of physics) does not hold back a fixed share of the others.
    """

    def __init__(self, threads: int) -> None:
        self.threads = max(1, int(threads))
        self._pool = (ThreadPoolExecutor(self.threads - 1, "dexbench-physics")
                      if self.threads > 1 else None)

    def step(self, envs: list[DexEnv]) -> None:
        """One control step of physics for every env."""
        self.map(_physics, envs)

    def map(self, fn: Callable[[Any], Any], items: list) -> list:
        """``[fn(x) for x in items]`` on the threads (results in order). The first exception
        stops the handing out of items and is raised here once every thread has stopped."""
        if self._pool is None or len(items) < 2:
            return [fn(x) for x in items]
        out: list = [None] * len(items)
        queue = iter(range(len(items)))
        lock = threading.Lock()
        errors: list[BaseException] = []

        def drain() -> None:
            while not errors:
                with lock:
                    i = next(queue, None)
                if i is None:
                    return
                try:
                    out[i] = fn(items[i])
                except BaseException as exc:  # the others stop taking items
                    errors.append(exc)

        futures = [self._pool.submit(drain) for _ in range(min(self.threads, len(items)) - 1)]
        drain()
        for f in futures:
            f.result()
        if errors:
            raise errors[0]
        return out

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True)
            self._pool = None


def _physics(env: DexEnv) -> None:
    mujoco.mj_step(env.model, env.data, nstep=env.n_substeps)


def check_actions(actions: np.ndarray, shape: tuple[int, ...], task_id: str,
                  skip: np.ndarray | None = None) -> None:
    """Raise the single env's `ActionError` for the first bad row of a batch of ``actions``
    (rows where ``skip`` is True are not checked): one vectorised test, then row by row only
    when it fails."""
    if actions.dtype.kind in "fiu" and actions.shape[1:] == shape:
        ok = np.isfinite(actions).reshape(len(actions), -1).all(axis=1)
        if (ok if skip is None else ok | skip).all():
            return
    for i, row in enumerate(actions):
        if skip is None or not skip[i]:
            checked_action(row, shape, task_id)


class DexVectorEnv(VectorEnv):
    """``num_envs`` copies of one task. ``threads``: physics threads (default: one per core, at
    most one per env). The other keywords are `DexEnv`'s (reward, action_mode, start, ...).
    The single envs are public as ``envs`` (read-only use: ``envs[i].state``, ``.fingerprint``)."""

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": []}

    def __init__(self, task_id: str, num_envs: int, threads: int | None = None,
                 max_episode_steps: int | None = None, **kwargs: Any) -> None:
        # ``max_episode_steps``: what `gym.make_vec` passes from a spec that has one; a DexBench
        # env ends its episodes at the task's horizon itself, so it is not used.
        from dexbench.tasks.factory import make_envs

        if not isinstance(num_envs, int) or isinstance(num_envs, bool) or num_envs < 1:
            raise ValueError(f"num_envs={num_envs!r}: pass a whole number ≥ 1")
        self.envs = make_envs(task_id, num_envs, **kwargs)
        self.num_envs = num_envs
        self.task_id = task_id
        self.single_observation_space = self.envs[0].observation_space
        self.single_action_space = self.envs[0].action_space
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self.action_space = batch_space(self.single_action_space, num_envs)
        self.pool = PhysicsPool(min(num_envs, threads or os.cpu_count() or 1))
        self._autoreset = np.zeros(num_envs, dtype=bool)

    # ------------------------------------------------------------------ gym API
    def reset(self, *, seed: int | list[int | None] | None = None, options: dict | None = None):
        """Reset every env (``options["reset_mask"]``: only those). ``seed``: an int seeds env i
        with ``seed + i``; a list gives each env its seed; None: every env's nominal start."""
        seeds = self._seeds(seed)
        options = dict(options or {})
        mask = np.asarray(options.pop("reset_mask", np.ones(self.num_envs, dtype=bool)), dtype=bool)
        if mask.shape != (self.num_envs,):
            raise ValueError(f"reset_mask has shape {mask.shape}, expected ({self.num_envs},)")
        obs = np.zeros(self.observation_space.shape, dtype=self.observation_space.dtype)
        infos: dict[str, Any] = {}
        for i in np.flatnonzero(mask):
            obs[i], info = self.envs[i].reset(seed=seeds[i], options=options or None)
            infos = self._add_info(infos, info, int(i))
        self._autoreset[mask] = False
        return obs, infos

    def step(self, actions):
        actions = np.asarray(actions)
        if actions.shape[:1] != (self.num_envs,):
            raise ValueError(f"actions have shape {actions.shape}, expected "
                             f"{self.action_space.shape}: one row per env")
        # Every row is checked here, before any physics: a bad action raises the single env's
        # error and no env moves. An autoresetting env's action is ignored, as Gymnasium does.
        check_actions(actions, self.single_action_space.shape, self.task_id, skip=self._autoreset)
        # Each env's step (controls, physics, reward, observation), or its autoreset, on the
        # threads: one env's Python overlaps another's physics.
        results = self.pool.map(self._advance, list(enumerate(actions)))
        obs = np.zeros(self.observation_space.shape, dtype=self.observation_space.dtype)
        rewards = np.zeros(self.num_envs)
        terminated = np.zeros(self.num_envs, dtype=bool)
        truncated = np.zeros(self.num_envs, dtype=bool)
        infos: dict[str, Any] = {}
        for i, result in enumerate(results):
            if self._autoreset[i]:
                obs[i], info = result
            else:
                obs[i], rewards[i], terminated[i], truncated[i], info = result
            infos = self._add_info(infos, info, i)
        self._autoreset = terminated | truncated
        return obs, rewards, terminated, truncated, infos

    def _advance(self, item: tuple[int, np.ndarray]):
        """Env i's whole step (`DexEnv.begin_step`, its physics, `DexEnv.end_step`), or its
        autoreset (a new start from the env's own stream)."""
        i, action = item
        env = self.envs[i]
        if self._autoreset[i]:
            return env.reset(options={"start": env.start})
        env.begin_step(action)
        _physics(env)
        return env.end_step()

    def close_extras(self, **kwargs: Any) -> None:
        self.pool.close()
        for env in self.envs:
            env.close()

    # ------------------------------------------------------------------ helpers
    def _seeds(self, seed: int | list[int | None] | None) -> list[int | None]:
        if seed is None:
            return [None] * self.num_envs
        if isinstance(seed, (int, np.integer)) and not isinstance(seed, bool):
            return [int(seed) + i for i in range(self.num_envs)]
        seeds = list(seed)
        if len(seeds) != self.num_envs:
            raise ValueError(f"{len(seeds)} seeds for {self.num_envs} envs: pass one per env, an "
                             "int (env i gets seed + i) or None")
        return seeds
