"""The metrics of a variant: which logged signals to measure, against what, one column each."""

from __future__ import annotations

import math
import re
from dataclasses import dataclass

import numpy as np

from ..errors import UsageError, did_you_mean

# column suffix -> StepMetrics attribute (gflow.metrics, stepinfo's definitions)
STEP_METRICS = {"rise": "rise_time", "settling": "settling_time", "overshoot": "overshoot",
                "undershoot": "undershoot", "peak_time": "peak_time", "peak": "peak_value", "final": "final"}
REFERENCE_METRICS = ("ess", "iae", "ise")  # |r - y_final|, integral of |r - y| dt, of (r - y)^2 dt
# the unit of a metric that has one whatever the signal's (the others are in the signal's units)
METRIC_UNITS = {"rise": "s", "settling": "s", "peak_time": "s", "overshoot": "%", "undershoot": "%"}


def metric_label(column: str) -> str:
    """An axis label for a metric column: 'beam.y.overshoot [%]'; as it is when the unit depends on the signal."""
    unit = METRIC_UNITS.get(column.rsplit(".", 1)[-1])
    return f"{column} [{unit}]" if unit else column


@dataclass(frozen=True)
class MetricSpec:
    """Which signals to measure and against what: one column per (signal, metric)."""

    signals: tuple[str, ...] = ()
    reference: str | float | None = None
    band: float = 0.02

    def columns(self) -> list[str]:
        names = list(STEP_METRICS) + (list(REFERENCE_METRICS) if self.reference is not None else [])
        return [f"{s}.{m}" for s in self.signals for m in names]

    def measure(self, result) -> dict[str, float]:
        from ..metrics import step_metrics
        out = {}
        ref = None
        if isinstance(self.reference, str):
            ref = _over_time(result, self.reference)
        elif self.reference is not None:
            ref = float(self.reference)
        for s in self.signals:
            y = _over_time(result, s)
            m = step_metrics(result.t, y, reference=ref, band=self.band)
            for col, attr in STEP_METRICS.items():
                out[f"{s}.{col}"] = _float(getattr(m, attr))
            if ref is not None:
                e = ref - y
                out[f"{s}.ess"] = _float(m.steady_state_error)
                out[f"{s}.iae"] = _integral(result.t, np.abs(e))
                out[f"{s}.ise"] = _integral(result.t, e * e)
        return out


def _over_time(result, name: str) -> np.ndarray:
    """A logged signal as floats over the logged times (a constant one spread over them)."""
    from ..plotting import signal_values
    return np.broadcast_to(np.asarray(signal_values(result, name), dtype=float), result.t.shape)


def _integral(t: np.ndarray, f: np.ndarray) -> float:
    """Trapezoidal integral of f over the logging grid (NaN for fewer than two samples)."""
    if len(t) < 2:
        return math.nan
    return float(np.sum(np.diff(t) * (f[1:] + f[:-1])) / 2.0)


def _float(v) -> float:
    return math.nan if v is None else float(v)


def metric_spec(checked, metrics, reference, band) -> MetricSpec:
    signals = []
    for item in metrics or ():
        signals += [s.strip() for s in str(item).split(",") if s.strip()]
    logged = list(checked.log)
    if isinstance(reference, str):
        try:
            reference = float(reference)
        except ValueError:
            pass
    for s in signals + ([reference] if isinstance(reference, str) else []):
        base = re.sub(r"\[\d+\]$", "", s)
        if base not in logged:
            raise UsageError(f"error: '{s}' is not logged by the diagram\n  why: logged: {', '.join(logged)}\n"
                             "  fix: " + (did_you_mean(base, logged) or f"add {base} to the diagram's log:"))
    if not 0.0 < band < 1.0:
        raise UsageError(f"error: --band must be a fraction between 0 and 1 (0.02 for 2 %), got {band:g}")
    return MetricSpec(tuple(signals), reference, band)
