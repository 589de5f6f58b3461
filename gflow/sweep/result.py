"""The result of a sweep: its rows in variant order, the best variants by a metric, and a summary."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .progress import format_duration
from .table import STATUS_OK, resolve_column


@dataclass
class SweepResult:
    """The rows of a sweep (every variant done, in variant order) and how it went."""

    columns: list[str]
    rows: list[dict]
    params: list[str]
    metrics: list[str]
    total: int
    seed: int | None = None
    elapsed_s: float = 0.0
    interrupted: bool = False
    out: str | None = None
    traces: str | None = None
    resumed: int = 0
    reports: list = field(default_factory=list)

    @property
    def failed(self) -> list[dict]:
        return [r for r in self.rows if r["status"] != STATUS_OK]

    @property
    def ok(self) -> list[dict]:
        return [r for r in self.rows if r["status"] == STATUS_OK]

    def column(self, name: str) -> np.ndarray:
        """One column over the rows (a metric may be named by its end: 'overshoot')."""
        c = resolve_column(name, self.columns)
        return np.array([r[c] for r in self.rows], dtype=float if c != "status" and c != "error" else object)

    def best(self, metric: str, n: int = 5) -> list[dict]:
        """The n ok variants with the smallest metric (NaN, undefined, last)."""
        c = resolve_column(metric, self.metrics, "metric")
        ok = [r for r in self.ok if isinstance(r[c], (int, float)) and not math.isnan(r[c])]
        return sorted(ok, key=lambda r: r[c])[:n]

    def _repr_html_(self) -> str:
        """A notebook shows the sweep as its summary and its table (gflow.notebook)."""
        from ..notebook import sweep_html
        return sweep_html(self)

    def summary(self, best: str | None = None, n: int = 5) -> str:
        done = len(self.rows)
        nf = len(self.failed)
        lines = [f"sweep: {done} of {self.total} variants ({done - nf} ok, {nf} failed) in {format_duration(self.elapsed_s)}"
                 + (f", {self.resumed} from the earlier run" if self.resumed else "")
                 + (f"; seed {self.seed}" if self.seed is not None else "")]
        batched = sum(r.size for r in self.reports if r.batched)
        alone = [r for r in self.reports if not r.batched]
        if self.reports:
            nb = sum(1 for r in self.reports if r.batched)
            lines.append(f"  {batched} variants ran in {nb} batch{'es' if nb != 1 else ''}"
                         + (f", {sum(r.size for r in alone)} one by one ("
                            + "; ".join(sorted({r.why for r in alone})) + ")" if alone else ""))
        if self.out:
            lines.append(f"  rows -> {self.out}")
        if self.traces:
            lines.append(f"  traces -> {self.traces}")
        if nf:
            first = self.failed[0]
            lines.append(f"  first failure: variant {first['variant']}: {first['error'][:200]}")
        if best:
            c = resolve_column(best, self.metrics, "metric")
            top = self.best(c, n)
            lines.append(f"best {len(top)} by {c} (smallest first):")
            cols = ["variant"] + self.params + [c] + [m for m in self.metrics if m != c and m.split(".")[-1]
                                                          in ("rise", "settling", "overshoot", "ess")][:3]
            table = [[_show(r[k]) for k in cols] for r in top]
            widths = [max(len(k), *(len(t[j]) for t in table)) if table else len(k) for j, k in enumerate(cols)]
            lines.append("  " + "  ".join(k.rjust(w) for k, w in zip(cols, widths)))
            lines += ["  " + "  ".join(v.rjust(w) for v, w in zip(t, widths)) for t in table]
        return "\n".join(lines)


def _show(v) -> str:
    return f"{v:.6g}" if isinstance(v, float) else str(v)
