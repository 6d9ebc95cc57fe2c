"""DexBench: a benchmark suite for dexterous robot-hand manipulation.

Importing this package is cheap: environments are registered with Gymnasium through the
``gymnasium.envs`` entry point (see :mod:`dexbench.registry`); all asset work is deferred to
``gymnasium.make``.
"""

__version__ = "0.1.0"
