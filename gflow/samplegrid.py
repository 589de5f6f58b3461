"""Sample grids: the hits offset + k T of one rate, each computed from its index k, never accumulated.

Every question about sample hits (when is hit k, which hit is this time, is this time a hit,
which is the first hit from t on, how many hits fall in a span) is answered here, with one
tolerance: a time within HIT_TOL of a period of a hit is that hit, so that t = 0.1 + 0.2
lands on the hit at 0.3 of a 0.1 s rate.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

HIT_TOL = 1e-9  # of a period: how far a time may lie from a hit and still be it


@dataclass(frozen=True)
class SampleGrid:
    """The hits offset + k period, k = 0, 1, 2, ... (no hit before offset)."""

    period: float
    offset: float = 0.0

    def __post_init__(self):
        if not (math.isfinite(self.period) and self.period > 0.0):
            raise ValueError(f"a sample period is finite and > 0; got {self.period!r}")
        if not math.isfinite(self.offset) or self.offset < 0.0:
            raise ValueError(f"a sample offset is finite and >= 0; got {self.offset!r}")

    def time(self, k: int) -> float:
        """The instant of hit k."""
        return self.offset + k * self.period

    def index(self, t: float) -> int:
        """The index of the hit nearest t (negative before the offset)."""
        return round((t - self.offset) / self.period)

    def is_hit(self, t: float) -> bool:
        """Whether t is a hit, to HIT_TOL of a period."""
        k = self.index(t)
        return k >= 0 and self.matches(k, t)

    def matches(self, k: int, t: float) -> bool:
        """Whether t is hit k, to HIT_TOL of a period (a clock waiting for hit k asks this)."""
        return abs(t - self.time(k)) <= HIT_TOL * self.period

    def first_index(self, t: float) -> int:
        """The index of the first hit at or after t (a hit within the tolerance before t counts)."""
        return max(0, math.ceil((t - self.offset) / self.period - HIT_TOL))

    def next_index(self, t: float) -> int:
        """The index of the first hit strictly after t (a hit within the tolerance of t does not count)."""
        return max(0, math.floor((t - self.offset) / self.period + HIT_TOL) + 1)

    def count(self, t0: float, t1: float) -> int:
        """How many hits lie in [t0, t1] (each end to the tolerance)."""
        if t1 < t0:
            return 0
        last = math.floor((t1 - self.offset) / self.period + HIT_TOL)
        return max(0, last - self.first_index(t0) + 1)

    def times(self, t0: float, t1: float) -> list[float]:
        """The hits in [t0, t1], in order."""
        k0 = self.first_index(t0)
        return [self.time(k) for k in range(k0, k0 + self.count(t0, t1))]
