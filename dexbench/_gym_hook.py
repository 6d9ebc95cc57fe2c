"""Register DexBench's ids whenever Gymnasium is imported, without ``import dexbench``.

Gymnasium ≥ 1.0 no longer loads ``gymnasium.envs`` entry-point plugins at import (the entry point
is still declared, for versions that do). The installed ``dexbench-gymnasium.pth`` imports this
tiny module at interpreter start; it waits for ``gymnasium.envs.registration`` to be imported and
then calls `dexbench.registry.register_all` (file names only: a few milliseconds).
"""

from __future__ import annotations

import sys
import warnings
from importlib.machinery import PathFinder

_TARGET = "gymnasium.envs.registration"


class _RegisterAfterGymnasium:  # a meta-path finder (importlib.abc is slow to import)
    def find_spec(self, name, path=None, target=None):
        if name != _TARGET:
            return None
        sys.meta_path.remove(self)
        spec = PathFinder.find_spec(name, path)
        if spec is None or spec.loader is None:
            return spec
        exec_module = spec.loader.exec_module

        def exec_then_register(module):
            exec_module(module)
            try:
                from dexbench.registry import register_all

                register_all()
            except Exception as exc:  # never break gymnasium's import
                warnings.warn(f"DexBench ids not registered ({exc}); `import dexbench.registry` "
                              "and call register_all() to see why", stacklevel=2)

        spec.loader.exec_module = exec_then_register
        return spec


def install() -> None:
    if _TARGET in sys.modules:
        from dexbench.registry import register_all

        register_all()
    elif not any(isinstance(f, _RegisterAfterGymnasium) for f in sys.meta_path):
        sys.meta_path.insert(0, _RegisterAfterGymnasium())


install()
