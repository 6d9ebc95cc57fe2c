"""Policy specs → policy objects.

Spec forms: ``zero``, ``random``, ``replay``, ``reference`` (the baselines; ``reference`` is the
teleporting oracle that checks tracking metrics); ``package.module:attr``; or
``path/to/file.py:attr``. ``attr`` (dotted for nested names) may be a class (instantiated with no
arguments), an instance with ``act``, a factory function with no required arguments, or a plain
function ``obs -> action`` (wrapped). ``tcp://HOST:PORT[?timeout=SECONDS]`` is a policy served by a
policy server (`dexbench.policies.remote.RemotePolicy`; docs/POLICY_SERVER.md). A bad spec raises
`PolicySpecError` naming cause and fix.
"""

from __future__ import annotations

import hashlib
import importlib
import importlib.util
import inspect
import os
import sys
from collections.abc import Callable
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np

from dexbench.errors import PolicySpecError
from dexbench.policies.baselines import BASELINES, Policy

FORMS = ("zero, random, replay, hold, reference, package.module:attr, path/to/file.py:attr or "
         "tcp://HOST:PORT (a policy server)")


class FunctionPolicy:
    """Wraps a function ``obs -> action`` as a policy."""

    def __init__(self, fn: Callable[[np.ndarray], np.ndarray]) -> None:
        self.fn = fn

    def act(self, obs: np.ndarray) -> np.ndarray:
        """Call the wrapped function."""
        return self.fn(obs)


def is_file_target(target: str) -> bool:
    return target.endswith(".py") or "/" in target or os.sep in target


def _load_file(target: str, spec: str) -> ModuleType:
    path = Path(target).expanduser().resolve()
    if not path.is_file():
        raise PolicySpecError(
            f"policy spec {spec!r}: file {target!r} not found (looked at {path}): check the path, "
            "relative to the current directory"
        )
    name = f"dexbench_user_policy_{path.stem}_{hashlib.sha1(str(path).encode()).hexdigest()[:8]}"
    if name in sys.modules:
        return sys.modules[name]
    mspec = importlib.util.spec_from_file_location(name, path)
    if mspec is None or mspec.loader is None:
        raise PolicySpecError(f"policy spec {spec!r}: cannot import {path}: give a .py file")
    module = importlib.util.module_from_spec(mspec)
    sys.modules[name] = module
    sys.path.insert(0, str(path.parent))  # so the file can import its siblings
    try:
        mspec.loader.exec_module(module)
    except Exception as exc:
        del sys.modules[name]
        raise PolicySpecError(
            f"policy spec {spec!r}: importing {target} raised {type(exc).__name__}: {exc}: fix that "
            "file"
        ) from exc
    finally:
        sys.path.remove(str(path.parent))
    return module


def _import_module(target: str, spec: str) -> ModuleType:
    cwd = os.getcwd()
    if cwd not in sys.path and "" not in sys.path:
        sys.path.append(cwd)  # console scripts do not see the working directory otherwise
    try:
        return importlib.import_module(target)
    except ModuleNotFoundError as exc:
        if exc.name and (target == exc.name or target.startswith(exc.name + ".")):
            raise PolicySpecError(
                f"policy spec {spec!r}: no module named {exc.name!r}: check the spelling, install "
                "it or run from the directory that holds it, or give a file (path/to/file.py:attr)"
            ) from exc
        raise PolicySpecError(
            f"policy spec {spec!r}: importing {target} failed: {exc}: install the missing package"
        ) from exc
    except Exception as exc:
        raise PolicySpecError(
            f"policy spec {spec!r}: importing {target} raised {type(exc).__name__}: {exc}: fix that "
            "module"
        ) from exc


def _resolve(module: ModuleType, attr: str, spec: str) -> Any:
    obj: Any = module
    for part in attr.split("."):
        if not hasattr(obj, part):
            names = sorted(n for n in vars(module) if not n.startswith("_"))[:12]
            raise PolicySpecError(
                f"policy spec {spec!r}: {module.__name__!r} has no attribute {attr!r}: check the "
                f"name after ':' (public names there: {', '.join(names) or 'none'})"
            )
        obj = getattr(obj, part)
    return obj


def _required_positional(fn: Callable) -> int | None:
    try:
        params = inspect.signature(fn).parameters.values()
    except (TypeError, ValueError):
        return None
    kinds = (inspect.Parameter.POSITIONAL_ONLY, inspect.Parameter.POSITIONAL_OR_KEYWORD)
    return sum(1 for p in params if p.kind in kinds and p.default is inspect.Parameter.empty)


def _has_act(obj: Any) -> bool:
    return callable(getattr(obj, "act", None))


def _instantiate(obj: Any, attr: str, spec: str) -> Policy:
    if isinstance(obj, type):
        try:
            policy = obj()
        except TypeError as exc:
            raise PolicySpecError(
                f"policy spec {spec!r}: class {attr} cannot be built with no arguments ({exc}): give "
                "its parameters defaults, or point the spec at an instance or a factory function"
            ) from exc
        except Exception as exc:
            raise PolicySpecError(
                f"policy spec {spec!r}: {attr}() raised {type(exc).__name__}: {exc}: fix its "
                "constructor"
            ) from exc
        what = f"class {attr}"
    elif _has_act(obj):
        return obj
    elif callable(obj):
        required = _required_positional(obj)
        if required == 1:
            return FunctionPolicy(obj)
        if required not in (0, None):
            raise PolicySpecError(
                f"policy spec {spec!r}: function {attr} takes {required} required arguments: use a "
                "factory with none, or a policy function obs -> action"
            )
        try:
            policy = obj()
        except Exception as exc:
            raise PolicySpecError(
                f"policy spec {spec!r}: factory {attr}() raised {type(exc).__name__}: {exc}: fix it"
            ) from exc
        what = f"factory {attr}()"
    else:
        raise PolicySpecError(
            f"policy spec {spec!r}: {attr} is a {type(obj).__name__}, not a policy: point the spec "
            "at a class, an instance with act(obs), or a factory function"
        )
    if not _has_act(policy):
        raise PolicySpecError(
            f"policy spec {spec!r}: {what} gave a {type(policy).__name__} without act(obs): add an "
            "act(obs) -> action method"
        )
    return policy


def check_spec_text(spec: Any) -> str:
    """``spec`` stripped of surrounding white space; `PolicySpecError` when it is not a string or
    holds an invisible or non-printable character (a zero-width space, a control character:
    ``oracle\u200b`` must not pass for another policy than ``oracle``)."""
    if not isinstance(spec, str):
        raise PolicySpecError(f"policy spec {spec!r} is a {type(spec).__name__}: give a string "
                              f"({FORMS})")
    text = spec.strip()
    odd = next((i for i, c in enumerate(text) if not c.isprintable()), None)
    if odd is not None:
        raise PolicySpecError(f"policy spec {text!r} has an invisible or non-printable character "
                              f"(U+{ord(text[odd]):04X} at {odd}): retype it without it")
    return text


def load_policy(spec: str) -> Policy:
    """The policy named by ``spec`` (see the module docstring for the forms); a spec with an
    invisible or non-printable character is refused (`check_spec_text`)."""
    spec = check_spec_text(spec)
    if spec.startswith("tcp://"):
        from dexbench.policies.remote import RemotePolicy

        return RemotePolicy.from_spec(spec)
    if spec in BASELINES:
        return BASELINES[spec]()
    if ":" not in spec:
        raise PolicySpecError(
            f"unknown policy spec {spec!r}: use one of {FORMS} (attr after the ':')"
        )
    target, attr = spec.rsplit(":", 1)
    if not target or not attr:
        raise PolicySpecError(f"policy spec {spec!r} lacks a module/file or attribute: use {FORMS}")
    module = _load_file(target, spec) if is_file_target(target) else _import_module(target, spec)
    return _instantiate(_resolve(module, attr, spec), attr, spec)
