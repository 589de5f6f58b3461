"""Sweep plots: a metric against a swept parameter over the variants of a sweep CSV."""

from __future__ import annotations

import math
import os

from ..errors import UsageError
from .metrics import metric_label
from .table import STATUS_OK, read_sweep, resolve_column, sweep_columns


MAX_LINES = 8  # more combinations of the other parameters than this: points instead of lines


def plot_sweep(rows: list[dict], x: str, y: str, path: str, *, params: list[str] | None = None,
               title: str | None = None, size=None, dpi: int = 150) -> str:
    """y against x over the sweep's ok variants: one line per value of the other swept parameters
    (a grid), or points (random draws, or too many combinations). Failed variants are counted in the title."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from ..plotting import STYLE
    import matplotlib

    ok = [r for r in rows if r.get("status") == STATUS_OK and isinstance(r.get(x), (int, float))
          and isinstance(r.get(y), (int, float)) and math.isfinite(r[y])]
    n_failed = sum(1 for r in rows if r.get("status") != STATUS_OK)
    n_undefined = sum(1 for r in rows if r.get("status") == STATUS_OK) - len(ok)
    others = [p for p in (params or []) if p != x and len({r[p] for r in ok}) > 1]
    groups: dict[tuple, list] = {}
    for r in ok:
        groups.setdefault(tuple(r[p] for p in others), []).append(r)
    lines = 1 <= len(groups) <= MAX_LINES and all(len({r[x] for r in g}) == len(g) for g in groups.values())
    with matplotlib.rc_context(STYLE):
        fig = Figure(figsize=size or (8.0, 4.5))
        FigureCanvasAgg(fig)
        ax = fig.add_subplot(1, 1, 1)
        if lines:
            for key, g in sorted(groups.items()):
                g = sorted(g, key=lambda r: r[x])
                label = ", ".join(f"{p} = {v:g}" for p, v in zip(others, key)) or None
                ax.plot([r[x] for r in g], [r[y] for r in g], marker="o", markersize=3, label=label)
            if others:
                ax.legend(loc="best")
        else:
            ax.plot([r[x] for r in ok], [r[y] for r in ok], linestyle="none", marker="o", markersize=3, alpha=0.6)
        ax.set_xlabel(x)
        ax.set_ylabel(metric_label(y))
        notes = []
        if n_failed:
            notes.append(f"{n_failed} failed")
        if n_undefined:
            notes.append(f"{n_undefined} undefined")
        head = title if title is not None else f"{y} against {x}, {len(ok)} variants"
        if notes and title is None:
            head += " (" + ", ".join(notes) + " not shown)"
        if head:
            ax.set_title(head)
        fig.tight_layout()
        fig.savefig(path, dpi=dpi)
    return path


def plot_sweep_file(path: str, x: str | None, y: str | None, out: str | None, **kw) -> str:
    """`gflow plot sweep.csv --x pid.kp --y overshoot`: the sweep CSV's columns by name (or their end)."""
    columns, rows = read_sweep(path)
    params, metric_cols = sweep_columns(columns)
    if not x or not y:
        raise UsageError(f"error: '{path}' is a sweep: say what to plot with --x and --y\n"
                         f"  why: parameters: {', '.join(params)}; metrics: {', '.join(metric_cols) or '(none)'}\n"
                         f"  fix: gflow plot {path} --x {params[0] if params else 'PARAM'} --y "
                         f"{metric_cols[0].split('.')[-1] if metric_cols else 'METRIC'}")
    xc, yc = resolve_column(x, columns), resolve_column(y, columns)
    out = out or os.path.splitext(os.path.basename(path))[0] + ".png"
    from ..outputs import FIGURE_FORMATS, check_output
    check_output(out, FIGURE_FORMATS, "-o", command="plot")
    return plot_sweep(rows, xc, yc, out, params=params, **kw)
