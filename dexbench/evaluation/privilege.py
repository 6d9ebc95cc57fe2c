"""Which runs are privileged: the policy gets the simulator (`has_simulator_access`) or an env
option gives it privileged help (`PRIVILEGED_ENV_KWARGS`). Recorded as ``config["privileged"]``;
the leaderboard files such runs only as ``policy_type: privileged``."""

from __future__ import annotations

from typing import Any

#: Env options that give the policy privileged help (the reference oracle teleports the objects).
PRIVILEGED_ENV_KWARGS = ("teleport_object",)


def has_simulator_access(policy: Any) -> bool:
    """Whether `run_episode` hands ``policy`` the simulator (``task_info["env"]``): it (or its
    class) declares ``privileged = True``."""
    return bool(getattr(policy, "privileged", False) or getattr(type(policy), "privileged", False))


def run_is_privileged(policy: Any, env_kwargs: dict[str, Any]) -> bool:
    """Whether a run of ``policy`` with ``env_kwargs`` is privileged: the policy gets the
    simulator, or an env option in `PRIVILEGED_ENV_KWARGS` is on. Recorded as
    ``config["privileged"]`` whatever the policy spec string says."""
    return has_simulator_access(policy) or any(env_kwargs.get(k) for k in PRIVILEGED_ENV_KWARGS)
