"""Sensor models: the Hall displacement sensor's calibration table, its inverse map and ADC quantization."""

from __future__ import annotations

import numpy as np

from gflow.block import Block, Param, Port
from gflow.kernel import KernelMethods
from gflow.params import BOOL, FLOAT, OPT_FLOAT, OPT_INT, STR, VECTOR

from .nonlinear import table_kernel

# The seed paper's calibration of the KY-024 Hall sensor (a table in a comment of
# seed/maglev-paper.tex, section "Sensor"): beam displacement in mm, sensor output in volts.
PAPER_DISPLACEMENT_MM = (0.0, 0.25, 0.5, 0.75, 1.0, 1.25, 1.5, 1.75, 2.0, 2.25, 2.5, 2.75, 3.0)
PAPER_VOLTS = (0.93, 0.976, 1.4, 1.9, 2.2, 2.33, 2.38, 2.43, 2.45, 2.46, 2.48, 2.49, 2.51)
METHODS = ("linear", "pchip")


class Table:
    """A 1-D interpolant through (x, y) points, x strictly increasing; numpy-broadcasting evaluation.

    linear: straight segments; pchip: the shape-preserving piecewise cubic Hermite
    interpolant of Fritsch and Carlson (the same slopes as scipy's PchipInterpolator), which
    is monotonic wherever the data are. Outside [x0, xn] it is clipped to the end values or,
    with extrapolate, continued along its slope at the end (linearly, so a monotonic table
    stays monotonic).
    """

    def __init__(self, x, y, method: str, extrapolate: bool):
        x = np.asarray(x, dtype=float)
        y = np.asarray(y, dtype=float)
        if x[0] > x[-1]:
            x, y = x[::-1].copy(), y[::-1].copy()
        self.x, self.y = x, y
        self.h = np.diff(x)
        self.m = np.diff(y) / self.h
        self.pchip = method == "pchip"
        self.d = pchip_slopes(self.h, self.m) if self.pchip else None
        ends = self.d if self.pchip else self.m
        self.slope_lo, self.slope_hi = (ends[0], ends[-1]) if extrapolate else (0.0, 0.0)
        self.extrapolate = extrapolate
        self.last = len(x) - 2

    def __call__(self, v):
        x, y = self.x, self.y
        xc = np.minimum(np.maximum(v, x[0]), x[-1])
        i = np.minimum(np.searchsorted(x, xc, side="right") - 1, self.last)
        s = xc - x[i]
        if self.pchip:
            h = self.h[i]
            t = s / h
            t2 = t * t
            t3 = t2 * t
            out = ((2 * t3 - 3 * t2 + 1) * y[i] + (t3 - 2 * t2 + t) * h * self.d[i]
                   + (3 * t2 - 2 * t3) * y[i + 1] + (t3 - t2) * h * self.d[i + 1])
        else:
            out = y[i] + self.m[i] * s
        if self.extrapolate:
            out = out + self.slope_lo * np.minimum(v - x[0], 0.0) + self.slope_hi * np.maximum(v - x[-1], 0.0)
        return out


def pchip_slopes(h: np.ndarray, m: np.ndarray) -> np.ndarray:
    """Node slopes of the Fritsch-Carlson monotone cubic (as scipy.interpolate.PchipInterpolator)."""
    n = len(h) + 1
    if n == 2:
        return np.array([m[0], m[0]])
    d = np.zeros(n)
    w1 = 2 * h[1:] + h[:-1]
    w2 = h[1:] + 2 * h[:-1]
    same = (m[:-1] * m[1:]) > 0  # no extremum at the node: weighted harmonic mean of the slopes
    with np.errstate(divide="ignore", invalid="ignore"):
        hm = (w1 + w2) / (w1 / m[:-1] + w2 / m[1:])
    d[1:-1] = np.where(same, hm, 0.0)
    d[0] = _edge_slope(h[0], h[1], m[0], m[1])
    d[-1] = _edge_slope(h[-1], h[-2], m[-1], m[-2])
    return d


def _edge_slope(h0, h1, m0, m1) -> float:
    d = ((2 * h0 + h1) * m0 - h0 * m1) / (h0 + h1)
    if np.sign(d) != np.sign(m0):
        return 0.0
    if np.sign(m0) != np.sign(m1) and abs(d) > 3 * abs(m0):
        return 3 * m0
    return float(d)


def table_problems(p, independent: str):
    """(param, what, fix) for a calibration table that cannot be interpolated along `independent`."""
    xs, ys = p.displacement, p.volts
    if len(xs) != len(ys):
        yield "volts", f"the table has {len(xs)} displacements but {len(ys)} volts", "give one volts value per displacement"
        return
    if len(xs) < 2:
        yield "displacement", "the table needs at least two points", "give two or more (displacement, volts) pairs"
        return
    if not (np.all(np.isfinite(xs)) and np.all(np.isfinite(ys))):
        yield "displacement", "the table has a non-finite value", "give finite numbers"
        return
    col = getattr(p, independent)
    steps = np.diff(col)
    if not (np.all(steps > 0) or np.all(steps < 0)):
        k = int(np.flatnonzero(steps <= 0)[0] if np.sum(steps > 0) >= np.sum(steps < 0)
                else np.flatnonzero(steps >= 0)[0])
        other = "displacement" if independent == "volts" else "volts"
        yield (independent, f"the table is not strictly monotonic in {independent}: "
               f"{col[k]:g} at point {k} is followed by {col[k + 1]:g} at point {k + 1}",
               f"each {independent} value must map to one {other}: correct or remove point {k + 1} "
               "(average repeated measurements)")


TABLE_PARAMS = (
    Param("displacement", VECTOR, "mm", default=list(PAPER_DISPLACEMENT_MM), min_len=2,
          doc="calibration table: displacements (the default is the seed paper's table, in mm; "
              "a table in other units gives the other side in those units)"),
    Param("volts", VECTOR, "V", default=list(PAPER_VOLTS), min_len=2,
          doc="calibration table: the sensor's volts at those displacements (default: the paper's)"),
    Param("method", STR, default="linear", choices=METHODS,
          doc="interpolation between table points: linear, or pchip (monotone cubic)"),
    Param("extrapolate", BOOL, default=False,
          doc="outside the table: false clips to the end values, true continues along the end slope"),
)


class HallCalibration(KernelMethods, Block):
    """The calibration's inverse map: sensor volts -> displacement, interpolated in the table.

    The default table is the seed paper's KY-024 calibration, 0..3 mm against 0.93..2.51 V;
    the output is then in mm. The table must be strictly monotonic in volts (increasing or
    decreasing) so that each voltage names one displacement. Outside the table the output
    is held at the end displacement (extrapolate: false) or continued along the end slope.
    Put it after a hall_sensor (or an analog_in) to feed displacement back. With linear
    interpolation it is the exact inverse of hall_sensor's curve; with pchip it interpolates
    the inverted table (as a calibration from measurements does), which differs from the
    inverse of hall_sensor's pchip curve between the points.
    """

    type_name = "hall_calibration"
    inputs = (Port("u", "V", doc="the sensor's output voltage"),)
    outputs = (Port("y", "mm", doc="displacement, in the table's unit (mm for the default table)"),)
    params = TABLE_PARAMS

    def validate(self, p):
        yield from table_problems(p, "volts")

    def prepare(self, p):
        p.table = Table(p.volts, p.displacement, p.method, p.extrapolate)
        return p

    def arithmetic(self, p, w):
        """The linear table as a kernel (volts sorted increasing); pchip keeps its method."""
        if p.method != "linear":
            return None
        tb = p.table
        return table_kernel(tb.x, tb.y, tb.slope_lo, tb.slope_hi, tb.extrapolate, w)

    def output(self, t, x, u, p):
        if p.method == "linear":
            return super().output(t, x, u, p)  # the arithmetic's numpy rendering
        return p.table(u[0])


class HallSensor(Block):
    """The Hall sensor and its ADC: displacement -> volts through the calibration table, then quantized.

    The forward model of hall_calibration (same table, method and out-of-table behaviour;
    the table must be strictly monotonic in displacement). ADC quantization, optional:
    - `bits` (with `vref`): counts = round(V / q) clipped to 0 .. 2**bits - 1, with
      q = vref / divisor volts per count; divisor 2**bits by default (4.883 mV for a
      10-bit 5 V converter such as the Arduino Nano's), or 2**bits - 1 (4.888 mV, how
      gflow's hardware analog read converts counts by default);
    - or `resolution` (volts per step): rounded to the nearest multiple, clipped to 0 .. vref;
    - neither: no quantization (ideal volts).
    The output is the quantized value in volts (counts times q). The paper quotes 0.02 V
    as the resolution after its AD converter.
    """

    type_name = "hall_sensor"
    inputs = (Port("u", "mm", doc="displacement, in the table's unit (mm for the default table)"),)
    outputs = (Port("y", "V", doc="the sensor voltage as the ADC reads it"),)
    params = TABLE_PARAMS + (
        Param("resolution", OPT_FLOAT, "V", default=None, gt=0,
              doc="volts per ADC step (instead of bits); none: not quantized this way"),
        Param("bits", OPT_INT, default=None, ge=1, le=32, doc="ADC resolution in bits (e.g. 10); none: no ADC"),
        Param("vref", FLOAT, "V", default=5.0, gt=0, doc="ADC reference (full-scale) voltage"),
        Param("divisor", OPT_INT, default=None, gt=0,
              doc="counts per vref: 2**bits (none, default) or 2**bits - 1 (bits only)"),
    )

    def switches(self, p):
        return p.bits is not None or p.resolution is not None  # the ADC's staircase

    def validate(self, p):
        yield from table_problems(p, "displacement")
        if p.resolution is not None and p.bits is not None:
            yield "resolution", "both resolution and bits are given", \
                "give either resolution (volts per step) or bits (with vref)"
        if p.divisor is not None:
            if p.bits is None:
                yield "divisor", "divisor needs bits", "add bits, or remove divisor"
            elif p.divisor not in (2 ** p.bits, 2 ** p.bits - 1):
                yield ("divisor", f"divisor {p.divisor} is neither 2**bits ({2 ** p.bits}) nor 2**bits - 1 "
                       f"({2 ** p.bits - 1})", f"write divisor: {2 ** p.bits} or {2 ** p.bits - 1}")

    def prepare(self, p):
        p.table = Table(p.displacement, p.volts, p.method, p.extrapolate)
        if p.bits is not None:
            p.q = p.vref / (p.divisor or 2 ** p.bits)
            p.count_max = float(2 ** p.bits - 1)
        elif p.resolution is not None:
            p.q = p.resolution
            p.count_max = float(np.floor(p.vref / p.resolution * (1 + 1e-12)))
        else:
            p.q = None
        return p

    def output(self, t, x, u, p):
        v = p.table(u[0])
        if p.q is None:
            return v
        counts = np.minimum(np.maximum(np.floor(v / p.q + 0.5), 0.0), p.count_max)
        return counts * p.q
