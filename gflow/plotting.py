"""Report figures of runs: logged signals against time, one axes per unit, several runs overlaid.

matplotlib is imported inside the functions (it is slow to import) and only through its object API
(Figure + the Agg canvas), so no window, no pyplot state and no display are ever needed.

Which signals share an axes: signals with the same unit. A signal's unit comes from, in order,
the `units` argument (`gflow plot --units beam.y=mm`), a `units` mapping on the Result, or a
CSV header written as `name [unit]`. Signals without a known unit are grouped by scale: those
whose largest magnitudes lie within SCALE_GROUP_FACTOR of each other share an axes (so a 0..1
reference and a 0..1 response go together, a +-12 V actuator apart); their axes carry no unit.
"""

from __future__ import annotations

import os
import re

import numpy as np

from .outputs import FIGURE_FORMATS

FIG_WIDTH_IN = 8.0
FIG_HEIGHT_ONE_AXES_IN = 4.5
FIG_HEIGHT_PER_EXTRA_AXES_IN = 1.5  # 150 dpi: whole pixels
DPI = 150
SCALE_GROUP_FACTOR = 10.0
FORMATS = FIGURE_FORMATS
MAX_NAMES_IN_YLABEL = 3
LINESTYLES = ("-", "--", "-.", ":")
SHARED_COLOR = "0.3"  # a signal identical in every overlaid run (the reference) is drawn once, in grey

_UNIT_HEADER = re.compile(r"^(?P<name>.+?) \[(?P<unit>[^\]]*)\]$")

STYLE = {
    "font.size": 10,
    "axes.titlesize": 11,
    "axes.labelsize": 10,
    "legend.fontsize": 9,
    "lines.linewidth": 1.6,
    "axes.grid": True,
    "grid.alpha": 0.35,
    "grid.linestyle": "-",
    "axes.xmargin": 0.0,
    "svg.hashsalt": "gflow",  # stable ids: the same figure gives the same SVG text
}


def split_unit_header(head: str) -> tuple[str, str | None]:
    """'beam.y [mm]' -> ('beam.y', 'mm'); 'beam.y' -> ('beam.y', None). 'x[0]' (no space) is a name."""
    m = _UNIT_HEADER.match(head)
    return (m["name"], m["unit"]) if m else (head, None)


_COMPONENT = re.compile(r"(?P<base>.+)\[(?P<j>\d+)\]")


def signal_values(result, name: str) -> np.ndarray:
    """A logged signal, or one component 'x[1]' of a vector signal; KeyError (with did-you-mean) if absent."""
    if name not in result:
        m = _COMPONENT.fullmatch(name)
        if m and m["base"] in result:
            v = np.asarray(result[m["base"]], dtype=float)
            j = int(m["j"])
            if v.ndim == 2 and j < v.shape[1]:
                return v[:, j]
    return np.asarray(result[name], dtype=float)


def has_signal(result, name: str) -> bool:
    try:
        signal_values(result, name)
    except KeyError:
        return False
    return True


def _columns(result, signal: str) -> list[tuple[str, np.ndarray]]:
    """A logged signal as (name, 1-D column) pairs: vector signals give name[0], name[1], ..."""
    v = signal_values(result, signal)
    if v.ndim <= 1:
        return [(signal, v)]
    flat = v.reshape(len(v), -1)
    return [(f"{signal}[{j}]", flat[:, j]) for j in range(flat.shape[1])]


def _unit_of(name: str, units: dict, results) -> str | None:
    base = name.split("[", 1)[0]
    for key in (name, base):
        if key in units:
            return units[key] or None
    for r in results:
        own = getattr(r, "units", None) or {}
        for key in (name, base):
            if own.get(key):
                return own[key]
    return None


def group_signals(names: list[str], unit_of: dict[str, str | None], scale_of: dict[str, float]) -> list[list[str]]:
    """Axes groups in order of first appearance: same unit together; unknown units by scale."""
    groups: list[list[str]] = []
    by_unit: dict[str, list[str]] = {}
    unknown = [n for n in names if unit_of[n] is None]
    for n in names:
        u = unit_of[n]
        if u is not None:
            if u not in by_unit:
                by_unit[u] = []
                groups.append(by_unit[u])
            by_unit[u].append(n)
    # unknown units: greedy from the largest scale down, each group spanning SCALE_GROUP_FACTOR at most
    clusters: list[list[str]] = []
    tops: list[float] = []
    for n in sorted(unknown, key=lambda n: -scale_of[n]):
        s = scale_of[n]
        if clusters and (s * SCALE_GROUP_FACTOR >= tops[-1] or s == 0.0):
            clusters[-1].append(n)
        else:
            clusters.append([n])
            tops.append(s)
    order = {n: i for i, n in enumerate(names)}
    for c in clusters:
        groups.append(sorted(c, key=order.get))
    groups.sort(key=lambda g: min(order[n] for n in g))
    return groups


def _ylabel(names: list[str], unit: str | None) -> str:
    text = ", ".join(names) if len(names) <= MAX_NAMES_IN_YLABEL else "value"
    return f"{text} [{unit}]" if unit else text


def _check_path(path: str) -> str:
    ext = os.path.splitext(path)[1].lower()
    if ext not in FORMATS:
        raise ValueError(f"cannot write a figure to '{path}': use one of {', '.join(FORMATS)}")
    return ext


def _checked_labels_and_signals(results: list, signals, labels) -> tuple[list[str], list[str]]:
    """One label per run and the signals to plot, each one logged by every run."""
    if labels is None:
        labels = [r.name or f"run {i + 1}" for i, r in enumerate(results)]
    labels = list(labels)
    if len(labels) != len(results):
        raise ValueError(f"{len(labels)} labels for {len(results)} runs")
    if signals is None:  # every signal of the first run that all the runs logged
        signals = [s for s in results[0].names if all(has_signal(r, s) for r in results[1:])]
    signals = list(signals)
    if not signals:
        raise ValueError("nothing to plot: no signals")
    for r, lb in zip(results, labels):
        for s in signals:
            try:
                signal_values(r, s)
            except KeyError as e:  # Result's message has the did-you-mean; add which run
                raise KeyError(f"{lb}: {e.args[0]}") from None
    return labels, signals


def _shared_names(results, columns: list[dict], names: list[str]) -> set[str]:
    """The columns identical (same times, same values) in every one of several runs."""
    if len(results) < 2:
        return set()
    return {n for n in names
            if all(len(r.t) == len(results[0].t) and np.array_equal(r.t, results[0].t)
                   and np.array_equal(c[n], columns[0][n]) for r, c in zip(results[1:], columns[1:]))}


def _windows(results, xlim) -> list[slice]:
    """Per run, the samples within xlim and one either side, so y-limits fit the window."""
    if xlim is None:
        return [slice(None)] * len(results)
    windows = []
    for r in results:
        lo = max(int(np.searchsorted(r.t, xlim[0], side="right")) - 1, 0)
        hi = min(int(np.searchsorted(r.t, xlim[1], side="left")) + 1, len(r.t))
        windows.append(slice(lo, hi))
    return windows


def _draw_group(ax, group: list[str], shared: set[str], times, columns, labels, unit: str | None) -> None:
    """One axes: the shared signals once in grey, then each run's own signals."""
    multi = len(columns) > 1
    own = [n for n in group if n not in shared]
    one_signal = len(own) == 1
    for j, n in enumerate(n for n in group if n in shared):
        ax.plot(times[0], columns[0][n], color=SHARED_COLOR, linestyle=LINESTYLES[(j + 1) % 4],
                linewidth=1.2, label=n)
    for j, n in enumerate(own):
        for i, (tt, c, lb) in enumerate(zip(times, columns, labels)):
            if multi:
                ax.plot(tt, c[n], color=f"C{i % 10}", linestyle=LINESTYLES[j % 4],
                        label=lb if one_signal else f"{lb}: {n}")
            else:
                ax.plot(tt, c[n], color=f"C{j % 10}", label=n)
    ax.set_ylabel(_ylabel(group, unit))
    # outside, right of the axes: response curves fill the plot area, so inside, a legend hides one
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)


def _set_time_axis(axes, results, xlim) -> None:
    axes[-1].set_xlabel("time [s]")
    if xlim is not None:
        axes[0].set_xlim(*xlim)
        return
    t0 = min(float(r.t[0]) for r in results if len(r.t))
    t1 = max(float(r.t[-1]) for r in results if len(r.t))
    if t1 > t0:
        axes[0].set_xlim(t0, t1)


def _save(fig, path: str, ext: str, dpi: int) -> None:
    """Write the figure without a creation date, so the same figure gives the same file."""
    meta = {"Date": None} if ext == ".svg" else ({"CreationDate": None} if ext == ".pdf" else None)
    fig.savefig(path, dpi=dpi, metadata=meta)


def plot_runs(results, signals=None, path: str | None = None, *, labels=None, units: dict | None = None,
              title: str | None = None, size: tuple[float, float] | None = None, dpi: int = DPI,
              xlim: tuple[float, float] | None = None):
    """Plot signals of one or more runs against time; write PNG/SVG/PDF to path if given.

    results: Results (a live run or read_run's); signals: names (default: the first run's signals
    that every run logged); labels: one per run (default: the runs' names). A signal identical in every run
    is drawn once (grey, dashed), so an overlay of two loops shows their common reference once.
    Returns (figure, list of axes) so callers and tests can inspect the lines.
    """
    from matplotlib import rc_context
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    results = list(results)
    if not results:
        raise ValueError("nothing to plot: no runs")
    ext = _check_path(path) if path is not None else None
    labels, signals = _checked_labels_and_signals(results, signals, labels)
    units = dict(units or {})

    # columns[run][name] and which names are the same in every run
    columns = [dict(c for s in signals for c in _columns(r, s)) for r in results]
    names = list(columns[0])
    shared = _shared_names(results, columns, names)
    windows = _windows(results, xlim)
    times = [r.t[w] for r, w in zip(results, windows)]
    columns = [{n: v[w] for n, v in c.items()} for c, w in zip(columns, windows)]
    unit_of = {n: _unit_of(n, units, results) for n in names}
    scale_of = {n: max(float(np.max(np.abs(c[n]))) if len(c[n]) else 0.0 for c in columns) for n in names}
    groups = group_signals(names, unit_of, scale_of)

    if size is None:
        size = (FIG_WIDTH_IN, FIG_HEIGHT_ONE_AXES_IN + FIG_HEIGHT_PER_EXTRA_AXES_IN * (len(groups) - 1))
    with rc_context(STYLE):
        fig = Figure(figsize=size, dpi=dpi, layout="constrained")
        FigureCanvasAgg(fig)
        axes = list(np.atleast_1d(fig.subplots(len(groups), 1, sharex=True, squeeze=False)[:, 0]))
        for ax, group in zip(axes, groups):
            _draw_group(ax, group, shared, times, columns, labels, unit_of[group[0]])
        _set_time_axis(axes, results, xlim)
        if title is None:
            title = " vs ".join(labels) if len(results) > 1 else labels[0]
        if title:
            fig.suptitle(title)
        if path is not None:
            _save(fig, path, ext, dpi)
    return fig, axes
