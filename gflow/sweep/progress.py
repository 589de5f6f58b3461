"""The sweep's progress line on stderr, and how it shows a duration."""

from __future__ import annotations

import math
import sys
import time

PROGRESS_INTERVAL_S = 0.2


class Progress:
    """One line on stderr: variants done of the total, failures, time, an estimate of the time left.

    Shown on a terminal only: into a file or a pipe (a log) it would write a line per update.
    """

    def __init__(self, total: int, done: int = 0, *, enabled: bool = True, stream=None, width: int = 28):
        self.total, self.done, self.failed = total, done, 0
        self.start_done = done
        self.enabled = enabled and total > 0
        self.stream = stream or sys.stderr
        self.enabled = self.enabled and (stream is not None or _is_terminal(self.stream))
        self.width = width
        self.t0 = time.perf_counter()
        self.last = -math.inf
        self.partial = 0.0  # variants of the running chunk, counted by its simulated time

    def update(self, done: int | None = None, failed: int | None = None, partial: float = 0.0, force=False):
        if done is not None:
            self.done = done
        if failed is not None:
            self.failed = failed
        self.partial = partial
        now = time.perf_counter()
        if not self.enabled or (not force and now - self.last < PROGRESS_INTERVAL_S):
            return
        self.last = now
        shown = min(self.total, self.done + self.partial)
        frac = shown / self.total
        fill = int(round(frac * self.width))
        elapsed = now - self.t0
        ran = shown - self.start_done
        left = (self.total - shown) * elapsed / ran if ran > 0 else math.nan
        eta = f", ~{format_duration(left)} left" if math.isfinite(left) and shown < self.total else ""
        fails = f", {self.failed} failed" if self.failed else ""
        line = (f"sweep [{'#' * fill}{'.' * (self.width - fill)}] {int(shown)}/{self.total} "
                f"{100 * frac:3.0f}%{fails}, {format_duration(elapsed)}{eta}")
        self.stream.write("\r" + line.ljust(78))
        self.stream.flush()

    def close(self):
        if self.enabled:
            self.update(force=True)
            self.stream.write("\n")
            self.stream.flush()


def _is_terminal(stream) -> bool:
    try:
        return stream.isatty()
    except (AttributeError, ValueError):  # no isatty, or closed
        return False


def format_duration(s: float) -> str:
    if s < 60:
        return f"{s:.1f} s"
    m, s = divmod(int(s), 60)
    return f"{m} min {s:02d} s" if m < 60 else f"{m // 60} h {m % 60:02d} min"
