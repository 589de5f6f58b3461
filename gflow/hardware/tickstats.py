"""What the clock did in a real-time run: the ticks' actual times, periods, lateness and busy time, as observed values.

Every percentile here is a nearest-rank percentile: the smallest observed value that at
least q % of the observations do not exceed. It is always a value some tick had: with
periods of 10 and 20 ms only, p50 and p99 are 10 or 20 ms, never an interpolation between
them that no tick took.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np


def nearest_rank(values, q: float) -> float:
    """The q-th percentile (0 < q <= 100) by nearest rank: sorted values[ceil(q/100 n) - 1]."""
    a = np.sort(np.asarray(values, dtype=float).ravel())
    if not a.size:
        raise ValueError("no values to take a percentile of")
    if not 0 < q <= 100:
        raise ValueError(f"a percentile is in (0, 100], got {q}")
    rank = math.ceil(q / 100.0 * a.size - 1e-9)   # the 1e-9: q/100 n computed just above a whole number
    return float(a[max(rank, 1) - 1])


def _stats(values, *quantiles: int) -> dict:
    a = np.asarray(values, dtype=float)
    out = dict(mean=float(a.mean()), max=float(a.max()), min=float(a.min()))
    out.update({f"p{q}": nearest_rank(a, q) for q in quantiles})
    return out


@dataclass
class TickStats:
    """What the clock did: one entry per tick run (skipped ticks are counted, not timed)."""

    period_s: float
    planned: int = 0
    t_nominal: list = field(default_factory=list)
    t_actual: list = field(default_factory=list)
    io_s: list = field(default_factory=list)      # the tick's exchanges
    busy_s: list = field(default_factory=list)    # exchanges + hit + integrating to the next tick
    skipped: int = 0
    overruns: int = 0

    @property
    def ran(self) -> int:
        return len(self.t_actual)

    def periods(self) -> np.ndarray:
        return np.diff(np.asarray(self.t_actual, dtype=float))

    def lateness(self) -> np.ndarray:
        return np.asarray(self.t_actual, dtype=float) - np.asarray(self.t_nominal, dtype=float)

    def period_stats(self) -> dict:
        """mean, p50, p99 (nearest rank), min and max of the periods between the ticks run; {} without two."""
        p = self.periods()
        return _stats(p, 50, 99) if p.size else {}

    def lateness_stats(self) -> dict:
        a = self.lateness()
        return _stats(a, 50, 99) if a.size else {}

    def busy_stats(self) -> dict:
        out = {}
        for name, values in (("busy", self.busy_s), ("io", self.io_s)):
            if len(values):
                out[name] = _stats(values, 99)
        return out

    def summary(self, policy: str) -> str:
        ms = 1e3
        lines = [f"real time: tick {self.period_s * ms:g} ms, {self.ran} of {self.planned} ticks run, "
                 f"{self.skipped} skipped, {self.overruns} overrun{'s' if self.overruns != 1 else ''} "
                 f"(policy {policy})"]
        p = self.period_stats()
        if p:
            lines.append(f"  period: mean {p['mean'] * ms:.3f} ms, p50 {p['p50'] * ms:.3f}, p99 {p['p99'] * ms:.3f}, "
                         f"max {p['max'] * ms:.3f} (achieved {1 / p['mean']:.1f} Hz)")
        a = self.lateness_stats()
        if a:
            lines.append(f"  lateness: mean {a['mean'] * ms:.3f} ms, p99 {a['p99'] * ms:.3f}, max {a['max'] * ms:.3f}")
        b = self.busy_stats()
        if "busy" in b:
            lines.append(f"  busy a tick: mean {b['busy']['mean'] * ms:.3f} ms (exchanges {b['io']['mean'] * ms:.3f}), "
                         f"p99 {b['busy']['p99'] * ms:.3f}, max {b['busy']['max'] * ms:.3f}")
        return "\n".join(lines)
