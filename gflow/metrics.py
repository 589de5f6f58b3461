"""Step-response metrics of a logged signal (MATLAB stepinfo's definitions, parameters explicit) and run comparison.

Definitions (y_init: the value before the step, y_final: the steady-state value, dy = y_final - y_init,
y_n(t) = (y(t) - y_init) / dy the normalised response, times measured from the step):

- rise time: from the first time y_n reaches rise[0] to the first time it reaches rise[1];
- settling time: the first time T with |y(t) - y_final| <= band*|dy| for every t >= T;
- transient time: the same with band * max|y(t) - y_final| (stepinfo's TransientTime);
- overshoot: max(0, 100 * (max y_n - 1)) %; undershoot: max(0, -100 * min y_n) %;
- peak: max |y(t) - y_init| and peak time the (first) time it occurs;
- settling min / max: min and max of y once y_n has reached rise[1];
- steady-state error: |r - y_final|, r the reference's final value.

These are the definitions of stepinfo (Control System Toolbox, R2021b and later). Crossing times
(rise, settling, transient) are interpolated linearly between the two samples around the
crossing; the peak is the largest sample (not interpolated). python-control's step_info differs:
it takes y_init = 0, measures the settling band as band*|y_final| and the peak as max|y|, and
reports crossings at the first sample at or past them (no interpolation), so its crossing times
are later than these by less than one sample interval.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field

import numpy as np

from .errors import UsageError

DEFAULT_BAND = 0.02
DEFAULT_RISE = (0.1, 0.9)
LATE_SETTLING_FRACTION = 0.9  # settling after this fraction of the record: the run may be too short


class MetricsError(UsageError):
    """The metrics were asked of data or with parameters they cannot have (exit status 2)."""


@dataclass(frozen=True)
class StepMetrics:
    """Step-response characteristics of one signal; times in seconds from the step."""

    rise_time: float
    peak_time: float
    peak: float                 # max |y - y_init| (stepinfo's Peak)
    peak_value: float           # y at peak_time
    overshoot: float            # %
    undershoot: float           # %
    settling_time: float
    transient_time: float
    settling_min: float
    settling_max: float
    steady_state_error: float   # |r - y_final|; nan without a reference
    final: float                # y_final used
    initial: float              # y_init used
    reference: float | None     # r used
    step_time: float            # absolute time of the step in the record
    band: float
    rise: tuple[float, float]
    final_source: str = "last sample"
    initial_source: str = "first sample"
    reference_source: str = ""
    notes: tuple[str, ...] = field(default_factory=tuple)

    def as_dict(self) -> dict:
        """Plain types for JSON: NaN (undefined) becomes None."""
        d = {k: (None if isinstance(v, float) and math.isnan(v) else v) for k, v in asdict(self).items()}
        d["rise"] = list(self.rise)
        d["notes"] = list(self.notes)
        return d


def definitions(band: float = DEFAULT_BAND, rise: tuple[float, float] = DEFAULT_RISE) -> list[tuple[str, str]]:
    """The definitions with these parameters, as (name, text) lines for printing."""
    lo, hi = (f"{100 * r:g} %" for r in rise)
    b = f"{100 * band:g} %"
    return [
        ("y_n(t)", "(y(t) - y_init) / (y_final - y_init); times from the step; crossings "
                   "interpolated linearly between samples"),
        ("rise time", f"first time y_n reaches {hi} minus first time it reaches {lo}"),
        ("settling time", f"first time after which |y - y_final| <= {b} of |y_final - y_init|"),
        ("transient time", f"first time after which |y - y_final| <= {b} of max |y - y_final|"),
        ("overshoot", "max(0, 100 (max y_n - 1)) %;  undershoot: max(0, -100 min y_n) %"),
        ("peak", "max |y - y_init| (the largest sample) and the time it first occurs"),
        ("steady-state error", "|r - y_final|, r the reference's final value"),
    ]


def _first_crossing(tw: np.ndarray, yn: np.ndarray, level: float) -> tuple[float, int]:
    """Time y_n first reaches level (linear between samples) and the sample index at or past it."""
    idx = np.flatnonzero(yn >= level)
    if idx.size == 0:
        return math.nan, -1
    i = int(idx[0])
    if i == 0:
        return float(tw[0]), 0
    y0, y1 = yn[i - 1], yn[i]
    return float(tw[i - 1] + (tw[i] - tw[i - 1]) * (level - y0) / (y1 - y0)), i


def _settle_time(tw: np.ndarray, err: np.ndarray, tol: float) -> float:
    """First time after which |err| <= tol for good (linear between samples); nan if never."""
    outside = np.flatnonzero(np.abs(err) > tol)
    if outside.size == 0:
        return float(tw[0])
    k = int(outside[-1])
    if k == len(tw) - 1:
        return math.nan
    s = 1.0 if err[k] > 0 else -1.0  # the band edge crossed is +tol above, -tol below
    e0, e1 = s * err[k], s * err[k + 1]
    return float(tw[k] + (tw[k + 1] - tw[k]) * (e0 - tol) / (e0 - e1))


def _as_1d(name: str, v) -> np.ndarray:
    a = np.asarray(v, dtype=float)
    if a.ndim != 1:
        raise MetricsError(f"{name} must be one signal (1-D), got shape {a.shape}; "
                         f"pick one component, e.g. 'beam.y[0]'")
    return a


def _checked_record(t, y, band: float, rise) -> tuple[np.ndarray, np.ndarray, float, float]:
    """t and y as 1-D arrays of one length, and the rise fractions (low, high), checked with the band."""
    t = _as_1d("t", t)
    y = _as_1d("y", y)
    if len(t) != len(y):
        raise MetricsError(f"t and y differ in length: {len(t)} and {len(y)}")
    lo, hi = (float(r) for r in rise)
    if not 0.0 <= lo < hi <= 1.0:
        raise MetricsError(f"rise fractions must satisfy 0 <= low < high <= 1, got {lo:g}, {hi:g}")
    if not 0.0 < band < 1.0:
        raise MetricsError(f"band must be a fraction between 0 and 1 (0.02 for 2 %), got {band:g}")
    return t, y, lo, hi


def _unusable(t: np.ndarray, y: np.ndarray) -> str:
    """Why the record gives no metrics (too short, NaN or Inf), or '' when it does."""
    if len(t) < 2:
        return f"only {len(t)} sample{'s' if len(t) != 1 else ''}"
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(y))):
        return "NaN or Inf values in the record (did the run fail?)"
    return ""


@dataclass(frozen=True)
class _StepBasis:
    """Where the step is and what the response is measured against, each with where it came from."""

    k0: int                     # the step's sample
    initial: float              # y_init
    final: float                # y_final
    reference: float | None     # r
    initial_source: str
    final_source: str
    reference_source: str


def _step_basis(t: np.ndarray, y: np.ndarray, reference, final: float | None, initial: float | None,
                step_time: float | None) -> _StepBasis:
    """The step's sample, y_init, y_final and r, from the arguments of step_metrics and the record."""
    k0 = 0
    r = None
    ref_source = ""
    if reference is not None and np.ndim(reference) == 0:
        r = float(reference)
        ref_source = "given"
    elif reference is not None:
        ref = _as_1d("reference", reference)
        if len(ref) != len(t):
            raise MetricsError(f"reference and t differ in length: {len(ref)} and {len(t)}")
        r = float(ref[-1])
        ref_source = "reference's last sample"
        moved = np.flatnonzero(ref != ref[0])
        k0 = int(moved[0]) if moved.size else 0
    if step_time is not None:
        k0 = int(np.searchsorted(t, step_time, side="left"))
        if k0 >= len(t) - 1:
            raise MetricsError(f"step time {step_time:g} s is at or after the end of the record ({t[-1]:g} s)")
    if initial is not None:
        yi, init_source = float(initial), "given"
    elif k0 > 0:
        yi, init_source = float(y[k0 - 1]), "last sample before the step"
    else:
        yi, init_source = float(y[0]), "first sample"
    if final is not None:
        yf, final_source = float(final), "given"
    else:
        yf, final_source = float(y[-1]), "last sample"
    return _StepBasis(k0, yi, yf, r, init_source, final_source, ref_source)


def _measure(tw: np.ndarray, yw: np.ndarray, b: _StepBasis, band: float, lo: float,
             hi: float) -> tuple[tuple[float, ...], list[str]]:
    """The response's rise, peak, overshoot, settling and transient figures (StepMetrics' first ten), and notes."""
    notes: list[str] = []
    yi, yf = b.initial, b.final
    dy = yf - yi
    yn = (yw - yi) / dy
    t_lo, _ = _first_crossing(tw, yn, lo)
    t_hi, i_hi = _first_crossing(tw, yn, hi)
    rise_time = t_hi - t_lo
    if i_hi < 0:
        notes.append(f"the response never reaches {100 * hi:g} % of the step: no rise time")
        s_min = s_max = math.nan
    else:
        s_min, s_max = float(yw[i_hi:].min()), float(yw[i_hi:].max())

    overshoot = max(0.0, 100.0 * (float(yn.max()) - 1.0))
    undershoot = max(0.0, -100.0 * float(yn.min()))
    dev = np.abs(yw - yi)
    ip = int(np.argmax(dev))

    err = yw - yf
    settling = _settle_time(tw, err, band * abs(dy))
    e_max = float(np.abs(err).max())
    transient = _settle_time(tw, err, band * e_max) if e_max > 0 else float(tw[0])
    if math.isnan(settling):
        notes.append(f"never settles: at the end of the record |y - y_final| = {abs(err[-1]):.4g} "
                     f"> {100 * band:g} % of |y_final - y_init| = {band * abs(dy):.4g}; run longer "
                     "or check the final value")
    elif settling > LATE_SETTLING_FRACTION * tw[-1] and tw[-1] > 0:
        notes.append(f"settles only in the last {100 * (1 - settling / tw[-1]):.0f} % of the record "
                     f"(at {settling:.4g} s of {tw[-1]:.4g} s): y_final ({b.final_source}) may not be "
                     "steady yet; run longer or give the final value")
    return ((rise_time, float(tw[ip]), float(dev[ip]), float(yw[ip]), overshoot, undershoot,
             settling, transient, s_min, s_max), notes)


def step_metrics(t, y, *, reference=None, final: float | None = None, initial: float | None = None,
                 band: float = DEFAULT_BAND, rise: tuple[float, float] = DEFAULT_RISE,
                 step_time: float | None = None) -> StepMetrics:
    """Step-response metrics of y(t), stepinfo's definitions (see the module docstring).

    reference: None, a number r, or an array over t (its final value is r; the first sample where it
    departs from its initial value is the step time). final: y_final (default: the last sample).
    initial: y_init (default: the last sample before the step, or the first sample when the step
    is at the start). step_time: overrides the step time found from the reference (default t[0]).
    """
    t, y, lo, hi = _checked_record(t, y, band, rise)
    nan = math.nan
    # a run that failed early or blew up still gets its (empty) metrics, with the reason
    unusable = _unusable(t, y)
    if unusable:
        return StepMetrics(nan, nan, nan, nan, nan, nan, nan, nan, nan, nan, nan, nan, nan, None,
                           nan, band, (lo, hi), notes=(f"no metrics: {unusable}",))
    if np.any(np.diff(t) < 0):
        raise MetricsError("t must be non-decreasing")
    b = _step_basis(t, y, reference, final, initial, step_time)
    t_step = float(t[b.k0])
    tw = t[b.k0:] - t_step
    yw = y[b.k0:]
    ess = abs(b.reference - b.final) if b.reference is not None else nan
    basis = (b.final, b.initial, b.reference, t_step, band, (lo, hi),
             b.final_source, b.initial_source, b.reference_source)
    if b.final - b.initial == 0.0:
        note = f"no step: y_final = y_init = {b.final:g}, so the normalised metrics are undefined"
        return StepMetrics(nan, nan, nan, nan, nan, nan, nan, nan, nan, nan, ess, *basis, (note,))
    figures, notes = _measure(tw, yw, b, band, lo, hi)
    return StepMetrics(*figures, ess, *basis, tuple(notes))


def _fmt(v, unit: str = "") -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "n/a"
    return f"{v:.6g}{unit}"


def metric_rows(m: StepMetrics) -> list[tuple[str, str, str]]:
    """(label, unit, key) for the printed table, labels carrying the parameters."""
    lo, hi = (f"{100 * r:g}" for r in m.rise)
    b = f"{100 * m.band:g} %"
    return [
        (f"rise time ({lo}-{hi} %)", " s", "rise_time"),
        ("peak time", " s", "peak_time"),
        ("peak |y - y_init|", "", "peak"),
        ("peak value y", "", "peak_value"),
        ("overshoot", " %", "overshoot"),
        ("undershoot", " %", "undershoot"),
        (f"settling time ({b} band)", " s", "settling_time"),
        (f"transient time ({b})", " s", "transient_time"),
        ("settling min", "", "settling_min"),
        ("settling max", "", "settling_max"),
        ("steady-state error |r - y_final|", "", "steady_state_error"),
        ("y_final", "", "final"),
        ("y_init", "", "initial"),
    ]


def _basis(m: StepMetrics) -> str:
    if math.isnan(m.step_time):
        return "no usable record (see the note)"
    ref = (f"r = {m.reference:.6g} ({m.reference_source})" if m.reference is not None
           else "no reference given, so no steady-state error (gflow metrics RUN.csv --reference ref.y)")
    return (f"step at t = {m.step_time:.6g} s; y_init = {m.initial:.6g} ({m.initial_source}); "
            f"y_final = {m.final:.6g} ({m.final_source}); {ref}")


def format_definitions(band: float, rise: tuple[float, float]) -> str:
    return "definitions (MATLAB stepinfo):\n" + "\n".join(f"  {k}: {v}" for k, v in definitions(band, rise))


def format_metrics(signal: str, m: StepMetrics, *, show_definitions: bool = True) -> str:
    """A printable table of one signal's metrics, its basis, any notes and the definitions."""
    rows = metric_rows(m)
    width = max(len(label) for label, _, _ in rows)
    lines = [f"step metrics of {signal}", f"  {_basis(m)}"]
    for label, unit, key in rows:
        lines.append(f"  {label:<{width}}  {_fmt(getattr(m, key), unit)}")
    lines += [f"  note: {n}" for n in m.notes]
    if show_definitions:
        lines.append(format_definitions(m.band, m.rise))
    return "\n".join(lines)


@dataclass(frozen=True)
class CurveDifference:
    """The difference b - a of two curves on their common time span."""

    max_abs: float     # largest |b - a|
    at_time: float     # where it occurs
    rms: float         # sqrt of the time-average of (b - a)^2 (exact for the linear interpolants)
    start: float       # the common span
    stop: float
    n_points: int      # size of the common grid


def curve_difference(t_a, y_a, t_b, y_b) -> CurveDifference:
    """Largest and RMS difference of two sampled curves.

    Both are taken as piecewise linear between their samples and evaluated on the union of their
    sample times within the span they share; the difference of two piecewise-linear curves is
    largest at one of those times, so max_abs is exact for the interpolated curves.
    """
    t_a, y_a, t_b, y_b = (_as_1d(n, v) for n, v in (("t_a", t_a), ("y_a", y_a), ("t_b", t_b), ("y_b", y_b)))
    start, stop = max(t_a[0], t_b[0]), min(t_a[-1], t_b[-1])
    if stop < start:
        raise MetricsError(f"the runs share no time span: [{t_a[0]:g}, {t_a[-1]:g}] s and "
                         f"[{t_b[0]:g}, {t_b[-1]:g}] s")
    grid = np.union1d(t_a, t_b)
    grid = grid[(grid >= start) & (grid <= stop)]
    d = np.interp(grid, t_b, y_b) - np.interp(grid, t_a, y_a)
    i = int(np.argmax(np.abs(d)))
    span = stop - start
    # the exact mean square of the piecewise-linear difference: h (d0^2 + d0 d1 + d1^2) / 3 per segment
    d0, d1 = d[:-1], d[1:]
    ms = float(np.sum(np.diff(grid) * (d0 * d0 + d0 * d1 + d1 * d1) / 3.0)) / span if span > 0 else float(d[0]) ** 2
    rms = math.sqrt(ms)
    return CurveDifference(float(abs(d[i])), float(grid[i]), rms, float(start), float(stop), len(grid))


def format_comparison(signal: str, metrics: list[StepMetrics], labels: list[str],
                      diff: CurveDifference | None = None) -> str:
    """The metrics of several runs side by side (the paper's Tables 1-2), then the curve difference."""
    rows = metric_rows(metrics[0])
    width = max(len(label) for label, _, _ in rows)
    cols = [max(12, len(lb)) for lb in labels]
    two = len(metrics) == 2
    head = f"  {'':<{width}}  " + "  ".join(f"{lb:>{c}}" for lb, c in zip(labels, cols))
    if two:
        head += f"  {labels[1] + ' - ' + labels[0]:>14}"
    lines = [f"comparison of {signal}", head]
    for label, unit, key in rows:
        vals = [getattr(m, key) for m in metrics]
        line = f"  {label:<{width}}  " + "  ".join(f"{_fmt(v, unit):>{c}}" for v, c in zip(vals, cols))
        if two:
            a, b = vals
            dv = b - a if a is not None and b is not None else math.nan
            line += f"  {_fmt(dv, unit):>14}"
        lines.append(line)
    for lb, m in zip(labels, metrics):
        lines.append(f"  {lb}: {_basis(m)}")
        lines += [f"  {lb}: note: {n}" for n in m.notes]
    if diff is not None:
        lines.append(f"  largest |{labels[1]} - {labels[0]}| = {diff.max_abs:.6g} at t = {diff.at_time:.6g} s; "
                     f"RMS {diff.rms:.6g} over [{diff.start:.6g}, {diff.stop:.6g}] s")
        lines.append(f"  (both curves linear between samples, compared on the union of their "
                     f"{diff.n_points} sample times in the common span)")
    lines.append(format_definitions(metrics[0].band, metrics[0].rise))
    return "\n".join(lines)
