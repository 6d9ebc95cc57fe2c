"""Strict types for the keyword arguments of ``gym.make`` / `make_env` (checked before an env is
built, so ``teleport_object="no"`` is a one-line error, not a truthy string that turns teleport on).

Boolean options take only ``True`` / ``False`` (a numpy bool too); ``augment`` may also be
``None``. ``reward`` is ``None`` (the task's default) or a non-empty reward spec string
(`dexbench.rewards.compose.parse_reward_spec`: known modules, finite weights).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from dexbench.errors import EnvOptionError

#: Options that must be real booleans (None allowed for the ones in `NULLABLE_BOOLS`).
BOOL_OPTIONS = ("teleport_object", "reference_cut", "augment")
NULLABLE_BOOLS = ("augment",)


def check_bool_option(name: str, value: Any) -> bool | None:
    """``value`` as a bool; `EnvOptionError` naming ``name`` when it is not one."""
    if value is None and name in NULLABLE_BOOLS:
        return None
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    raise EnvOptionError(f"{name}={value!r} is not a bool ({type(value).__name__}): pass "
                         f"{name}=True or {name}=False")


def check_reward_option(value: Any) -> str | None:
    """``value`` (None: the task's default reward) once it parses as a reward spec."""
    if value is None:
        return None
    from dexbench.rewards.compose import parse_reward_spec

    parse_reward_spec(value)
    return value


def check_env_options(kwargs: dict[str, Any]) -> dict[str, Any]:
    """``kwargs`` with the boolean options as bools; `EnvOptionError` / `DexBenchError` (one
    line) for a non-bool boolean option, a bad reward spec or an unknown physics profile."""
    out = dict(kwargs)
    for name in BOOL_OPTIONS:
        if name in out:
            out[name] = check_bool_option(name, out[name])
    if "reward" in out:
        out["reward"] = check_reward_option(out["reward"])
    if out.get("physics") is not None:
        from dexbench.assets.physics_profiles import physics_profile

        physics_profile(out["physics"])  # a one-line error naming the profiles
    return out
