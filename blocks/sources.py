"""Sources: signals that are functions of time only (constant, step, ramp, sine, pulse, chirp, noise, tables)."""

from __future__ import annotations

import csv
import io
import math
import os

import numpy as np

from gflow.block import Block, Icon, Param, Port
from gflow.kernel import Kernel, KernelMethods
from gflow.notation import num, text
from gflow.params import FLOAT, INT, OPT_FLOAT, OPT_PATH, OPT_STR, OPT_VECTOR, STR
from gflow.sourcefile import SourceFileError, read_text

TWO_PI = 2.0 * math.pi


# Time t is always a scalar but parameters may be arrays (a batch of variants): the sources with
# a kernel are written once as its statements (gflow.kernel.KernelMethods), whose numpy
# rendering takes either. A source with a jump lists it in `breakpoints`, computed with the
# same float expressions as its arithmetic, so a step that ends exactly on a breakpoint sees
# the new value from there on.


class Constant(KernelMethods, Block):
    """A constant value."""

    type_name = "constant"
    inputs = ()
    outputs = (Port("y", doc="the value"),)
    params = (Param("value", FLOAT, doc="the output value (in the signal's units)"),)
    direct_feedthrough = False
    linear = True

    def arithmetic(self, p, w):
        return Kernel(output=(f"y0 = {w.lit(p.value)}",))

    def icon(self, p):
        return Icon((text(num(p.value), True),))


class Step(KernelMethods, Block):
    """A step: `initial` before t_step, `final` from t_step on."""

    type_name = "step"
    inputs = ()
    outputs = (Port("y", doc="initial before t_step, final from then on (in their units)"),)
    params = (
        Param("final", FLOAT, default=1.0, doc="value from t_step on"),
        Param("t_step", FLOAT, "s", default=0.0, doc="time of the step"),
        Param("initial", FLOAT, default=0.0, doc="value before t_step"),
    )
    direct_feedthrough = False

    def arithmetic(self, p, w):
        return Kernel(output=(f"y0 = {w.lit(p.final)} if t >= {w.lit(p.t_step)} else {w.lit(p.initial)}",))

    def breakpoints(self, p, stop):
        return np.ravel(p.t_step).tolist()

    def icon(self, p):
        return Icon((text(f"{num(p.initial)} → {num(p.final)}"), text(f"at {num(p.t_step)} s")))


class Ramp(KernelMethods, Block):
    """A ramp: `initial` until t_start, then rising at `slope` per second: y = initial + slope (t - t_start)."""

    type_name = "ramp"
    inputs = ()
    outputs = (Port("y", doc="the ramp, in the units of initial (slope is those units per second)"),)
    params = (
        Param("slope", FLOAT, "1/s", default=1.0, doc="rate of change after t_start, signal units per second"),
        Param("t_start", FLOAT, "s", default=0.0, doc="time the ramp starts"),
        Param("initial", FLOAT, default=0.0, doc="value until t_start"),
    )
    direct_feedthrough = False

    def arithmetic(self, p, w):
        return Kernel(output=(f"w0 = t - {w.lit(p.t_start)}",
                              f"y0 = {w.lit(p.initial)} + {w.lit(p.slope)} * (w0 if w0 > 0.0 else 0.0)"))

    def breakpoints(self, p, stop):
        return np.ravel(p.t_start).tolist()  # a kink: the solver should not step across it


class Sine(KernelMethods, Block):
    """A sine wave: y = offset + amplitude sin(2 pi frequency t + phase)."""

    type_name = "sine"
    inputs = ()
    outputs = (Port("y", doc="the sine wave, in the units of amplitude and offset"),)
    params = (
        Param("amplitude", FLOAT, default=1.0, doc="peak deviation from the offset"),
        Param("frequency", FLOAT, "Hz", default=1.0, ge=0, doc="frequency in cycles per second (not rad/s)"),
        Param("phase", FLOAT, "rad", default=0.0, doc="phase at t = 0"),
        Param("offset", FLOAT, default=0.0, doc="mean value (bias) added to the sine"),
    )
    direct_feedthrough = False

    def prepare(self, p):
        p.omega = TWO_PI * p.frequency
        return p

    def arithmetic(self, p, w):
        return Kernel(output=(f"y0 = {w.lit(p.offset)} + {w.lit(p.amplitude)} * sin({w.lit(p.omega)} * t + "
                              f"{w.lit(p.phase)})",))

    def icon(self, p):
        return Icon((text(f"{num(p.amplitude)} sin 2π·{num(p.frequency)} t"),))



class Pulse(Block):
    """A square pulse train: `offset + amplitude` for the first `duty` of every period from t_start, `offset` otherwise.

    The k-th period starts at t_start + k period (a rising edge); the pulse falls
    duty * period later. Before t_start the output is `offset`. Every edge up to the
    stop time is a breakpoint, so variable-step solvers land on it exactly.
    """

    type_name = "pulse"
    inputs = ()
    outputs = (Port("y", doc="the pulse train, in the units of amplitude and offset"),)
    params = (
        Param("amplitude", FLOAT, default=1.0, doc="height of the pulse above the offset"),
        Param("period", FLOAT, "s", gt=0, doc="time from one rising edge to the next"),
        Param("duty", FLOAT, default=0.5, ge=0, le=1, doc="fraction of each period the pulse is high"),
        Param("t_start", FLOAT, "s", default=0.0, doc="time of the first rising edge"),
        Param("offset", FLOAT, default=0.0, doc="the low level"),
    )
    direct_feedthrough = False

    def prepare(self, p):
        p.width = p.duty * p.period
        p.always = p.duty >= 1.0  # (ts + k T) + T may round below the next edge: no glitch there
        p.scalar = all(isinstance(v, float) for v in (p.amplitude, p.period, p.width, p.t_start, p.offset))
        return p

    def output(self, t, x, u, p):
        ts, T = p.t_start, p.period
        if p.scalar:  # the common case, in plain Python floats (same IEEE operations as below)
            k = math.floor((t - ts) / T)
            # the division may round across an edge: correct k against the edges' exact floats
            if t < ts + k * T:
                k -= 1
            elif t >= ts + (k + 1) * T:
                k += 1
            high = t >= ts and (p.always or t < (ts + k * T) + p.width)
            return p.offset + p.amplitude if high else p.offset
        k = np.floor((t - ts) / T)
        k = np.where(t < ts + k * T, k - 1, np.where(t >= ts + (k + 1) * T, k + 1, k))
        high = (t >= ts) & ((t < (ts + k * T) + p.width) | p.always)
        return p.offset + p.amplitude * high

    def breakpoints(self, p, stop):
        ts, T, w = (np.ravel(v) for v in np.broadcast_arrays(p.t_start, p.period, p.width))
        pts = []
        for tsi, Ti, wi in zip(ts, T, w):
            if wi <= 0.0 or stop < tsi:
                continue
            k = np.arange(math.floor((stop - tsi) / Ti) + 2, dtype=float)
            rises = tsi + k * Ti
            if wi < Ti:
                pts.append(rises)
                pts.append(rises + wi)
            else:
                pts.append(rises[:1])  # duty 1: high from t_start on
        if not pts:
            return []
        allp = np.concatenate(pts)
        return allp[allp <= stop].tolist()


class Chirp(Block):
    """A linear frequency sweep: y = offset + amplitude sin(phase(t)), frequency f0 at t = 0 rising linearly to f1 at t1.

    The instantaneous frequency is f0 + (f1 - f0) t / t1 until t1 and stays at f1 after it
    (the phase is continuous), so a sweep can be followed by a steady f1 tone.
    """

    type_name = "chirp"
    inputs = ()
    outputs = (Port("y", doc="the sweep, in the units of amplitude and offset"),)
    params = (
        Param("amplitude", FLOAT, default=1.0, doc="peak deviation from the offset"),
        Param("f0", FLOAT, "Hz", default=0.1, ge=0, doc="frequency at t = 0"),
        Param("f1", FLOAT, "Hz", default=1.0, ge=0, doc="frequency at t1 and after"),
        Param("t1", FLOAT, "s", default=100.0, gt=0, doc="duration of the sweep"),
        Param("phase", FLOAT, "rad", default=0.0, doc="phase at t = 0"),
        Param("offset", FLOAT, default=0.0, doc="mean value added to the sweep"),
    )
    direct_feedthrough = False

    def prepare(self, p):
        p.rate = (p.f1 - p.f0) / p.t1  # Hz per second
        return p

    def output(self, t, x, u, p):
        tau = np.minimum(t, p.t1)
        cycles = p.f0 * tau + 0.5 * p.rate * tau * tau + p.f1 * (t - tau)
        return p.offset + p.amplitude * np.sin(TWO_PI * cycles + p.phase)


# Counter-based random numbers (splitmix64, Steele, Lea & Flood, OOPSLA 2014): sample k of a
# seed is a pure function of (seed, k), so a run is reproducible whatever the solver, the
# step sizes or the batch, and the only state is the counter.
_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)
_S30, _S27, _S31, _S11 = (np.uint64(s) for s in (30, 27, 31, 11))
_TWO_M53 = 2.0 ** -53


_MASK64 = 2 ** 64 - 1


def _mix64(z: np.ndarray) -> np.ndarray:
    z = (z ^ (z >> _S30)) * _M1  # uint64 arrays wrap around silently, as the algorithm needs
    z = (z ^ (z >> _S27)) * _M2
    return z ^ (z >> _S31)


def _mix64_int(z: int) -> int:
    """_mix64 of one number in Python ints (cheaper than numpy's scalar path for one sample)."""

    z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & _MASK64
    z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & _MASK64
    return z ^ (z >> 31)


def _uniform01(key: np.ndarray, i: np.ndarray) -> np.ndarray:
    """The i-th splitmix64 number of stream `key`, mapped to the open interval (0, 1)."""
    h = _mix64(key + i * _GOLDEN)
    return ((h >> _S11).astype(float) + 0.5) * _TWO_M53


def _uniform01_int(key: int, i: int) -> float:
    return ((_mix64_int((key + i * 0x9E3779B97F4A7C15) & _MASK64) >> 11) + 0.5) * _TWO_M53


def noise_key(seed: int) -> int:
    """The stream key of a seed (any non-negative int; taken modulo 2**64)."""
    return _mix64_int((int(seed) + 0x9E3779B97F4A7C15) & _MASK64)


def noise_samples(key: int, k, distribution: str = "normal"):
    """Standardized samples (mean 0, variance 1) number k (a number or an array) of a stream key."""
    if np.ndim(k) == 0:
        k = int(k)
        u1 = _uniform01_int(key, 2 * k + 1)
        if distribution == "uniform":
            return math.sqrt(3.0) * (2.0 * u1 - 1.0)
        u2 = _uniform01_int(key, 2 * k + 2)
        return math.sqrt(-2.0 * math.log(u1)) * math.cos(TWO_PI * u2)  # Box-Muller
    k = np.asarray(k).astype(np.uint64)
    key = np.uint64(key)
    u1 = _uniform01(key, np.uint64(2) * k + np.uint64(1))
    if distribution == "uniform":
        return np.sqrt(3.0) * (2.0 * u1 - 1.0)
    u2 = _uniform01(key, np.uint64(2) * k + np.uint64(2))
    return np.sqrt(-2.0 * np.log(u1)) * np.cos(TWO_PI * u2)


class Noise(Block):
    """Seeded white noise: a new random value every sample_time, held in between.

    Sample k (at offset + k sample_time) depends only on the seed and k, so a run is
    reproducible and independent of the solver and its steps; different seeds give
    independent sequences. `normal` is Gaussian; `uniform` is flat on
    mean +- sqrt(3) std. Give `std` or `variance` (neither: std 1). To approximate
    continuous white noise of power spectral density S (units^2/Hz, two-sided) use
    variance = S / sample_time, like Simulink's band-limited white noise.
    """

    type_name = "noise"
    inputs = ()
    outputs = (Port("y", doc="the noise sample, held until the next one, in the units of mean and std"),)
    params = (
        Param("mean", FLOAT, default=0.0, doc="mean value"),
        Param("std", OPT_FLOAT, default=None, ge=0, doc="standard deviation; none: 1, or sqrt(variance) if given"),
        Param("variance", OPT_FLOAT, default=None, ge=0, doc="variance (signal units squared), instead of std"),
        Param("seed", INT, default=0, ge=0, doc="seed of the random sequence; the same seed gives the same noise"),
        Param("sample_time", FLOAT, "s", default=0.01, gt=0, doc="time between new values"),
        Param("offset", FLOAT, "s", default=0.0, ge=0, doc="time of the first new value (sample hit)"),
        Param("distribution", STR, default="normal", choices=("normal", "uniform"), doc="shape of the distribution"),
    )
    n_states = 1  # the sample counter k
    direct_feedthrough = False

    def validate(self, p):
        if p.std is not None and p.variance is not None:
            yield "variance", "both std and variance are given", "give one of them"

    def prepare(self, p):
        p.scale = math.sqrt(p.variance) if p.variance is not None else (1.0 if p.std is None else p.std)
        p.key = noise_key(p.seed)
        return p

    def output(self, t, x, u, p):
        return p.mean + p.scale * noise_samples(p.key, x[0], p.distribution)

    def update(self, t, x, u, p):
        return x + 1.0


class _TableError(ValueError):
    def __init__(self, param: str, what: str, fix: str):
        super().__init__(what)
        self.param, self.what, self.fix = param, what, fix


def _read_csv(path: str, column: str) -> tuple[np.ndarray, np.ndarray]:
    """(times, values) of a time,value CSV file; a header row and '#' comment lines are allowed."""
    try:  # a regular file of bounded size (not /dev/zero, not a FIFO), UTF-8
        text = read_text(path, what="table file")
        rows = [(n, r) for n, r in enumerate(csv.reader(io.StringIO(text, newline="")), start=1)
                if r and any(c.strip() for c in r) and not r[0].lstrip().startswith("#")]
    except FileNotFoundError:
        raise _TableError("file", f"no such file '{path}' (looked in {os.path.abspath(path)})",
                          "give an absolute path, or one relative to the diagram file") from None
    except SourceFileError as e:
        where = f" (line {e.line}, column {e.col})" if e.line else ""
        raise _TableError("file", e.what + where + (f": {e.why}" if e.why else ""), e.fix) from None
    except csv.Error as e:
        raise _TableError("file", f"cannot read '{path}' as CSV: {e}", "check the file") from None
    if not rows:
        raise _TableError("file", f"'{path}' has no rows", "write one 'time,value' row per line")
    header = None
    try:
        float(rows[0][1][0])
    except (ValueError, IndexError):
        header = [c.strip() for c in rows[0][1]]
        rows = rows[1:]
    if column.strip().isdigit():
        col = int(column)
        if col < 1:
            raise _TableError("column", "column 0 is the time column", "count value columns from 1")
    elif header is not None and column.strip() in header[1:]:
        col = header.index(column.strip())
    else:
        names = ", ".join(header[1:]) if header else "none (the file has no header row)"
        raise _TableError("column", f"'{path}' has no column '{column}'",
                          f"give a column number from 1 or a header name; names: {names}")
    times, values = [], []
    for n, r in rows:
        if len(r) <= col:
            raise _TableError("file", f"{path}:{n}: the row has {len(r)} column(s); value column {col} needs {col + 1}",
                              "give every row a time and the value column")
        try:
            times.append(float(r[0]))
            values.append(float(r[col]))
        except ValueError:
            raise _TableError("file", f"{path}:{n}: cannot read '{r[0].strip()}' or '{r[col].strip()}' as numbers",
                              "every row after the header must hold numbers") from None
    return np.array(times), np.array(values)


def _table(p) -> tuple[np.ndarray, np.ndarray, str]:
    """(times, values, name of the parameter holding the times), checked."""
    inline = p.t is not None or p.values is not None
    if p.file is not None and inline:
        raise _TableError("file", "both 'file' and inline 't'/'values' are given", "use one of them")
    if p.file is None and not inline:
        raise _TableError("file", "no table: give 'file', or 't' and 'values'",
                          "add 'file: data.csv', or 't: [0, 1]' with 'values: [0, 5]'")
    if p.file is not None:
        tt, vv = _read_csv(p.file, p.column)
        where = "file"
    else:
        if p.t is None or p.values is None:
            missing = "values" if p.values is None else "t"
            raise _TableError(missing, f"'{missing}' is missing", "give 't' and 'values' of equal length")
        if len(p.t) != len(p.values):
            raise _TableError("values", f"'t' has {len(p.t)} items but 'values' has {len(p.values)}",
                              "give one value per time")
        tt, vv = p.t, p.values
        where = "t"
    if len(tt) == 0:
        raise _TableError(where, "the table is empty", "give at least one time,value pair")
    if not (np.all(np.isfinite(tt)) and np.all(np.isfinite(vv))):
        raise _TableError(where, "the table holds NaN or Inf", "give finite times and values")
    dt = np.diff(tt)
    if np.any(dt < 0):
        i = int(np.argmax(dt < 0)) + 1
        raise _TableError(where, f"times must not decrease: time {i} ({tt[i]:g} s) is before time {i - 1} "
                                 f"({tt[i - 1]:g} s)", "sort the table by time")
    if np.any((dt[1:] == 0) & (dt[:-1] == 0)):
        i = int(np.argmax((dt[1:] == 0) & (dt[:-1] == 0)))
        raise _TableError(where, f"time {tt[i]:g} s appears three or more times",
                          "a time may appear twice (a jump: the value before, then after), not more")
    return tt, vv, where


class FromCSV(Block):
    """A signal from a table of times and values: a CSV file or inline lists, interpolated or held.

    The file has a time column (s) then value columns, an optional header row and '#'
    comments; a relative `file` is relative to the diagram file that names it. Or give the
    table inline as `t` and `values`. Times must not decrease; a time given twice makes a
    jump (the second value holds from that time on). `method: linear` interpolates,
    `hold` keeps each value until the next time (zero-order hold; every time is then a
    breakpoint). Outside the table's times `outside` decides: hold the first/last value,
    output zero, or stop the run with an error.
    """

    type_name = "from_csv"
    inputs = ()
    outputs = (Port("y", doc="the table's value at t, in the units of its values"),)
    params = (
        Param("file", OPT_PATH, default=None, doc="CSV file of time,value rows (absolute, or relative to the diagram file)"),
        Param("column", STR, default="1", doc="value column: its number counted from 1 after the time column, or its header name"),
        Param("t", OPT_VECTOR, "s", default=None, doc="inline table: the times (instead of file)"),
        Param("values", OPT_VECTOR, default=None, doc="inline table: the value at each time"),
        Param("method", STR, default="linear", choices=("linear", "hold"), doc="linear interpolation, or hold each value until the next time"),
        Param("outside", STR, default="hold", choices=("hold", "zero", "error"),
              doc="before the first / after the last time: hold the end value, output 0, or stop with an error"),
    )
    direct_feedthrough = False

    def validate(self, p):
        try:
            _table(p)
        except _TableError as e:
            yield e.param, e.what, e.fix

    def prepare(self, p):
        tt, vv, _ = _table(p)
        p.tt, p.vv = tt, vv
        dt = np.diff(tt)
        with np.errstate(divide="ignore", invalid="ignore"):
            p.slopes = np.where(dt > 0, np.diff(vv) / np.where(dt > 0, dt, 1.0), 0.0)
        p.hold = p.method == "hold"
        p.t_first, p.t_last, p.n = float(tt[0]), float(tt[-1]), len(tt)
        return p

    def output(self, t, x, u, p):
        if t < p.t_first or t > p.t_last:
            if p.outside == "hold":
                return p.vv[0] if t < p.t_first else p.vv[-1]
            if p.outside == "zero":
                return 0.0
            side = "before the table's first" if t < p.t_first else "after the table's last"
            raise ValueError(f"t = {t:.9g} s is {side} time ({p.t_first:g}..{p.t_last:g} s) and outside is 'error'")
        j = int(np.searchsorted(p.tt, t, side="right")) - 1  # last row with time <= t
        if p.hold or j >= p.n - 1:
            return p.vv[j]
        return p.vv[j] + p.slopes[j] * (t - p.tt[j])

    def breakpoints(self, p, stop):
        tt = p.tt
        if p.hold:
            pts = np.unique(tt)
        else:
            pts = tt[1:][np.diff(tt) == 0]  # the jumps
            if p.outside == "zero":
                pts = np.concatenate([pts, tt[[0, -1]]])
        return pts[pts <= stop].tolist()
