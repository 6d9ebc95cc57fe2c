"""Error types. Every message names the cause and the fix in one line."""


class DexBenchError(Exception):
    """Base class of all DexBench errors."""


class DataRootError(DexBenchError):
    """The data root is missing or does not hold what was asked for."""


class AssetError(DexBenchError):
    """An asset (mesh, hand model) is missing or cannot be built."""


class MenagerieUnavailable(AssetError):
    """A Menagerie hand model cannot be had here (no ``MENAGERIE_ROOT``, no cached copy, and the
    download is off or failed). Tests that need such a model skip with its message."""


class ReferenceFormatError(DexBenchError):
    """A reference file is truncated, corrupt or violates the format (SPEC §3)."""


class UnknownTaskError(DexBenchError):
    """A task id does not parse or names no registered task."""


class ActionError(DexBenchError, ValueError):
    """An action has the wrong shape or non-finite values."""


class EnvOptionError(DexBenchError, TypeError, ValueError):
    """A keyword argument of ``gym.make`` / ``make_env`` has the wrong type or value (e.g.
    ``teleport_object="no"``: a string where a bool is needed)."""


class PolicySpecError(DexBenchError, ValueError):
    """A policy spec names nothing loadable, or what it names is not a policy."""
