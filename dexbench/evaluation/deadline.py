"""The per-step deadline of an episode (``step_timeout_s``): `StepDeadline` limits each
``policy.act`` call, raising `PolicyTimeout` in it (SIGALRM where it can, else timing the call)."""

from __future__ import annotations

import signal
import threading
import time
import warnings
from typing import Any


class PolicyTimeout(BaseException):
    """Raised inside ``policy.act`` by `StepDeadline` (a BaseException, so that a policy's own
    ``except Exception`` does not swallow it)."""


_warned_no_alarm = False


class StepDeadline:
    """Limits each ``policy.act`` call to ``seconds`` (None: no limit).

    Uses ``signal.setitimer`` (SIGALRM), which needs the main thread of the process that runs the
    episode (the evaluating process, or a worker's). Elsewhere (another thread, no SIGALRM) it
    falls back, with one warning, to timing the call: a slow call that returns is still a timeout,
    but a call that never returns cannot be interrupted. A call busy in native code is stopped
    when it returns to Python.
    """

    def __init__(self, seconds: float | None) -> None:
        self.seconds = float(seconds) if seconds else None
        self._signals = False
        self._armed = False
        self._old: Any = None
        self._t0 = 0.0

    def __enter__(self) -> StepDeadline:
        global _warned_no_alarm
        if self.seconds is None:
            return self
        if hasattr(signal, "setitimer") and threading.current_thread() is threading.main_thread():
            self._old = signal.signal(signal.SIGALRM, self._fire)
            self._signals = True
        elif not _warned_no_alarm:
            _warned_no_alarm = True
            warnings.warn("step_timeout_s: SIGALRM is unavailable here (not the main thread, or "
                          "no setitimer); slow steps are detected only once they return",
                          RuntimeWarning, stacklevel=3)
        return self

    def __exit__(self, *exc: object) -> None:
        if self._signals:
            self._armed = False
            signal.setitimer(signal.ITIMER_REAL, 0)
            signal.signal(signal.SIGALRM, self._old if self._old is not None else signal.SIG_DFL)
            self._signals = False

    def _fire(self, signum: int, frame: Any) -> None:
        if self._armed:  # a signal handled after disarm() is ignored: the call returned in time
            self._armed = False
            raise PolicyTimeout

    def arm(self) -> None:
        """Start timing one call."""
        if self.seconds is None:
            return
        self._t0 = time.perf_counter()
        if self._signals:
            self._armed = True
            signal.setitimer(signal.ITIMER_REAL, self.seconds)

    def disarm(self) -> None:
        """Stop the timer; `PolicyTimeout` if the call took longer than the limit anyway."""
        if self.seconds is None:
            return
        if self._signals:
            self._armed = False
            signal.setitimer(signal.ITIMER_REAL, 0)
        if time.perf_counter() - self._t0 > self.seconds:
            raise PolicyTimeout
