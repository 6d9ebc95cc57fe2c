"""The progress of an evaluation on a console: `ConsoleProgress` (a line redrawn in place on a
terminal, a line per episode elsewhere)."""

from __future__ import annotations

import math
import shutil
import sys
import time
from collections.abc import Callable, Iterable
from typing import Any, TextIO

from dexbench.evaluation.summary import episode_text, is_failed


class ConsoleProgress:
    """Progress of an evaluation on ``stream`` (stdout by default).

    On a terminal: one line redrawn in place — episodes done/total, ETA, the running success rate
    (mean of the finished episodes' ``metrics["success"]``, the family's success metric, NaN
    ignored) and the latest episode; failed episodes are also printed as lines of their own.
    Elsewhere (a pipe, a log file): ``line(record)`` for every finished episode (by default the
    task, seed, success, the family's own columns (`episode_text`), steps and end reason). `evaluate` calls
    ``begin(total, stored_records)`` before the first episode and ``end()`` after the last.
    """

    def __init__(self, line: Callable[[dict[str, Any]], None] | None = None,
                 stream: TextIO | None = None, tty: bool | None = None) -> None:
        self.stream = stream if stream is not None else sys.stdout
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)()) if tty is None else tty
        self.line = line or self._plain_line
        self.total = self.done = self.new = 0
        self.successes: list[float] = []
        self.t0 = time.perf_counter()
        self._drawn = False

    def _plain_line(self, rec: dict[str, Any]) -> None:
        family = episode_text(rec["task_id"], rec["metrics"], skip=1)  # success is its first
        text = (f"{rec['task_id']}  seed={rec['seed']}  "
                f"success={_fmt_num(rec['metrics'].get('success'), 0)}  "
                + (f"{family}  " if family else "")
                + f"steps={rec['steps']}  ({rec['terminated_reason']})")
        if is_failed(rec):
            text += f"  FAILED: {rec['error'] or rec['terminated_reason']}"
        print(text, file=self.stream, flush=True)

    def begin(self, total: int, already: Iterable[dict[str, Any]] = ()) -> None:
        already = list(already)
        self.total, self.done, self.new = total, len(already), 0
        self.successes = [float(r["metrics"].get("success", math.nan)) for r in already]
        self.t0 = time.perf_counter()
        if already:
            print(f"resuming: {len(already)} of {total} episodes already in the store",
                  file=self.stream, flush=True)
        if self.tty:
            self._draw(None)

    def __call__(self, rec: dict[str, Any]) -> None:
        self.done += 1
        self.new += 1
        self.successes.append(float(rec["metrics"].get("success", math.nan)))
        if not self.tty:
            self.line(rec)
            return
        if is_failed(rec):  # keep failures visible above the status line
            self.stream.write("\r\x1b[K")
            self.stream.flush()
            self.line(rec)
        self._draw(rec)

    def status(self, rec: dict[str, Any] | None = None) -> str:
        """The one-line status (what a terminal shows)."""
        total = max(self.total, self.done)
        pct = 100.0 * self.done / total if total else 100.0
        eta = "?"
        if self.new:
            eta = _fmt_duration((time.perf_counter() - self.t0) / self.new * (total - self.done))
        vals = [v for v in self.successes if math.isfinite(v)]
        rate = f"{sum(vals) / len(vals):.2f}" if vals else "-"
        text = f"{self.done}/{total} episodes ({pct:.0f}%)  ETA {eta}  success {rate}"
        if rec is not None:
            text += f"  last: {rec['task_id'].split('/', 1)[-1]} seed={rec['seed']}"
        return text

    def _draw(self, rec: dict[str, Any] | None) -> None:
        width = shutil.get_terminal_size((100, 20)).columns - 1
        self.stream.write("\r" + self.status(rec)[:max(width, 20)] + "\x1b[K")
        self.stream.flush()
        self._drawn = True

    def end(self) -> None:
        if self.tty and self._drawn:
            self.stream.write("\n")
            self.stream.flush()
            self._drawn = False


def _fmt_num(value: Any, digits: int) -> str:
    if value is None or not math.isfinite(float(value)):
        return "-"
    return f"{float(value):.{digits}f}"


def _fmt_duration(seconds: float) -> str:
    seconds = max(0, int(round(seconds)))
    h, rem = divmod(seconds, 3600)
    m, s = divmod(rem, 60)
    return f"{h}h{m:02d}m" if h else (f"{m}m{s:02d}s" if m else f"{s}s")

