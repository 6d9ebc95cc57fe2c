"""The worker side of both worker backends (processes: `dexbench.evaluation.parallel`; Ray
actors: `dexbench.evaluation.ray_backend`): `EpisodeRunner` holds the policy loaded from its spec
and the last few envs, and runs one episode at a time.

Since every episode starts with ``env.reset(seed=...)`` and ``policy.reset(task_info)`` (which
re-seeds the baselines), a record does not depend on which worker ran it or what ran before.
"""

from __future__ import annotations

from typing import Any

from dexbench.evaluation.episode import open_env, run_episode
from dexbench.evaluation.records import build_error_record

#: Envs a worker keeps open (least recently used closed first).
ENV_CACHE_SIZE = 2


class EpisodeRunner:
    """The worker side of both backends: the policy loaded from its spec, the last
    `ENV_CACHE_SIZE` envs (one per task), the build errors of the tasks whose env could not be
    built (each tried once) and `run` for one episode."""

    def __init__(self, policy_spec: str, env_kwargs: dict[str, Any],
                 step_timeout_s: float | None) -> None:
        from dexbench.policies import load_policy

        self.policy = load_policy(policy_spec)
        self.env_kwargs = dict(env_kwargs)
        self.step_timeout_s = step_timeout_s
        self.envs: dict[str, Any] = {}
        self.build_errors: dict[str, str] = {}

    def prepare(self, tid: str) -> int:
        """Build (or reuse) the env of ``tid``; its horizon (the episode's most steps), 0 when it
        cannot be built (`run` then gives build error records)."""
        if tid in self.build_errors:
            return 0
        env = self.envs.pop(tid, None)
        if env is None:
            while len(self.envs) >= ENV_CACHE_SIZE:
                self.envs.pop(next(iter(self.envs))).close()
            env, error = open_env(tid, self.env_kwargs)
            if env is None:
                self.build_errors[tid] = error or "build_error"
                return 0
        self.envs[tid] = env  # most recently used last
        return int(env.horizon)

    def run(self, tid: str, seed: int) -> dict[str, Any]:
        """One episode (the env is built first if `prepare` was not called)."""
        if tid not in self.envs:
            self.prepare(tid)
        if tid in self.build_errors:
            return build_error_record(tid, seed, self.build_errors[tid])
        return run_episode(self.envs[tid], self.policy, seed, self.step_timeout_s)

    def close(self) -> None:
        for env in self.envs.values():
            try:
                env.close()
            except Exception:
                pass
        self.envs.clear()
