"""What a notebook shows (Jupyter's `_repr_*_` protocol): a model as its diagram, a run as its summary and
plot, a sweep as its table.

The pictures are the commands' own: a model's SVG is `gflow draw`'s (gflow.draw), a run's plot
`gflow plot`'s (gflow.plotting.plot_runs); this module only wraps them for display. A picture is
made once per object and kept on it (a notebook asks for several formats of one output).
matplotlib is imported only when a picture is asked for.
"""

from __future__ import annotations

import base64
import html
import io
import math
import os
import tempfile

import numpy as np

NOTEBOOK_DPI = 100     # a run's plot: 800 px wide, as a notebook's column is
MAX_TABLE_ROWS = 50    # a sweep's table shows its first rows and counts the others
MAX_SIGNALS_TEXT = 6   # signals named in a one-line repr


# --- a model ------------------------------------------------------------------------------------

def model_text(model) -> str:
    d, s = model.diagram, model.settings
    n_x = len(model.system.x0)
    return (f"<gflow.Model '{d.name}' ({d.path}): {len(d.blocks)} blocks, {len(d.wires)} wires, "
            f"{n_x} continuous state{'s' if n_x != 1 else ''}; simulation {s.start:g}..{s.stop:g} s, {s.solver}>")


def model_svg(model) -> str:
    """`gflow draw`'s SVG of the model's diagram (with the set= it was loaded with), from <svg> on."""
    cached = model.__dict__.get("_svg")
    if cached is None:
        from .draw import draw
        with tempfile.TemporaryDirectory() as tmp:
            out = os.path.join(tmp, "diagram.svg")
            draw(model.diagram.path, out, set=model.sets or None, target=model.target)
            with open(out, encoding="utf-8") as f:
                text = f.read()
        cached = text[text.find("<svg"):]
        model.__dict__["_svg"] = cached
    return cached


# --- a run --------------------------------------------------------------------------------------

def _label(name: str, units: dict) -> str:
    return f"{name} [{units[name]}]" if units.get(name) else name


def _status(result) -> str:
    if result.error is not None:
        return f"failed: {str(result.error).splitlines()[0] if str(result.error) else type(result.error).__name__}"
    if result.interrupted:
        return "interrupted"
    return "ok"


def result_text(result) -> str:
    names = [_label(n, result.units) for n in result.names]
    shown = ", ".join(names[:MAX_SIGNALS_TEXT]) + (f", ... ({len(names)} signals)" if len(names) > MAX_SIGNALS_TEXT else "")
    span = f"t {result.t[0]:g}..{result.t[-1]:g} s" if len(result.t) else "no samples"
    head = f"'{result.name}' " if result.name else ""
    return f"<gflow.Result {head}{len(result.t)} samples, {span}; {shown or 'nothing logged'}; {_status(result)}>"


def signal_rows(result) -> list[tuple[str, str, str, str, str]]:
    """(signal, unit, final, min, max) of each logged signal (a vector signal: over all its entries)."""
    rows = []
    for n, v in result.data.items():
        v = np.asarray(v, dtype=float)
        if not v.size:
            rows.append((n, result.units.get(n, ""), "-", "-", "-"))
            continue
        last = v[-1] if v.ndim == 1 else v[-1].ravel()
        final = f"{float(last):.6g}" if np.ndim(last) == 0 else "[" + ", ".join(f"{x:.4g}" for x in last[:4]) + \
            (", ...]" if len(last) > 4 else "]")
        rows.append((n, result.units.get(n, ""), final, f"{np.nanmin(v):.6g}", f"{np.nanmax(v):.6g}"))
    return rows


def result_png(result) -> bytes | None:
    """The plot of every logged signal against time (`gflow plot`'s figure), as PNG; None when nothing to plot."""
    cached = result.__dict__.get("_png")
    if cached is None:
        if not len(result.t) or not result.data:
            return None
        from .plotting import plot_runs
        fig, _ = plot_runs([result], title=result.name or "", dpi=NOTEBOOK_DPI)
        buf = io.BytesIO()
        fig.savefig(buf, format="png", dpi=NOTEBOOK_DPI)
        cached = buf.getvalue()
        result.__dict__["_png"] = cached
    return cached


def result_html(result) -> str:
    """The run's summary (span, status, the solver's statistics), a table of its signals and the plot."""
    e = html.escape
    span = f"t = {result.t[0]:g} .. {result.t[-1]:g} s, {len(result.t)} samples" if len(result.t) else "no samples"
    parts = ['<div class="gflow-result">',
             f"<p><b>gflow run{' ' + e(result.name) if result.name else ''}</b>: {e(span)}; {e(_status(result))}</p>"]
    if result.stats is not None:
        parts.append(f'<pre style="white-space: pre-wrap">{e(result.stats.summary())}</pre>')
    parts.append(_table(["signal", "unit", "final", "min", "max"], signal_rows(result)))
    png = result_png(result)
    if png is not None:
        parts.append(f'<img alt="logged signals against time" src="data:image/png;base64,'
                     f'{base64.b64encode(png).decode("ascii")}"/>')
    parts.append("</div>")
    return "\n".join(parts)


# --- a sweep ------------------------------------------------------------------------------------

def _cell(v) -> str:
    if isinstance(v, (float, np.floating)):
        return "nan" if math.isnan(v) else f"{float(v):.6g}"
    return str(v)


def sweep_html(res) -> str:
    """The sweep's summary and its table: one row per variant (the first MAX_TABLE_ROWS)."""
    e = html.escape
    rows = [[_cell(r.get(c, "")) for c in res.columns] for r in res.rows[:MAX_TABLE_ROWS]]
    more = len(res.rows) - len(rows)
    parts = ['<div class="gflow-sweep">', f'<pre style="white-space: pre-wrap">{e(res.summary())}</pre>',
             _table(res.columns, rows)]
    if more > 0:
        parts.append(f"<p>... and {more} more rows (all of them: res.rows, or the CSV)</p>")
    parts.append("</div>")
    return "\n".join(parts)


def _table(heads, rows) -> str:
    e = html.escape
    out = ["<table>", "<thead><tr>" + "".join(f"<th>{e(str(h))}</th>" for h in heads) + "</tr></thead>", "<tbody>"]
    out += ["<tr>" + "".join(f"<td>{e(str(c))}</td>" for c in row) + "</tr>" for row in rows]
    out.append("</tbody></table>")
    return "\n".join(out)
