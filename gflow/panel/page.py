"""The panel's page, a Bokeh document: run buttons and status, the diagram with its probes, the knobs, the scopes.

`build_page(doc, session, view)` fills one browser tab's document; every tab of a server
shows the same session. A periodic callback (every FRAME_MS) streams the rows logged since
the last frame into the scopes (thinned to at most MAX_POINTS a window), writes the probes'
values and the status line. Widgets call the session: a knob's slider or field sets the
parameter in the running loop (compiled at once, applied at the next tick).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

FRAME_MS = 100              # the page's update period: 10 frames a second
MAX_POINTS = 600            # points a scope line keeps in its window (the rows are thinned beyond)
SCOPE_HEIGHT = 230
COLORS = ("#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b", "#e377c2", "#17becf")

PROBE_JS = """
const view = Bokeh.index.find_one(div);
if (view == null || view.shadow_el == null) { return; }
const names = src.data.name, texts = src.data.text;
for (let k = 0; k < names.length; k++) {
    const el = view.shadow_el.getElementById("probe-" + names[k]);
    if (el != null) { el.textContent = texts[k]; }
}
"""


def column(signal: str) -> str:
    """A signal's column name in a scope's data source (letters, digits and _ only)."""
    return "s_" + "".join(c if c.isalnum() else "_" for c in signal)


def fmt(v) -> str:
    a = np.ravel(np.asarray(v, dtype=float))
    if a.size == 1:
        return f"{a[0]:.4g}"
    return "[" + ", ".join(f"{x:.3g}" for x in a[:3]) + (", …]" if a.size > 3 else "]")


@dataclass
class PageStats:
    """What one page streamed: frames, and points per scope (for docs/panel.md's figures)."""

    frames: int = 0
    points: dict = field(default_factory=dict)   # scope index -> points streamed


class PanelView:
    """One tab: its widgets and data sources, and the frame callback that feeds them."""

    def __init__(self, doc, session):
        self.doc = doc
        self.session = session
        self.run_id = None
        self.n = 0
        self.paused = False
        self._last = None   # the last row shown (its values go on the probes of a new drawing)
        self._fresh = False  # a new run began: the scopes are cleared when its first rows come
        self.stats = PageStats()
        self.window = session.panel.window
        self._status_text = ""
        self._build()

    # --- layout ----------------------------------------------------------------------------------
    def _build(self) -> None:
        from bokeh.layouts import column as col, row
        from bokeh.models import Div
        s = self.session
        name = s.checked.diagram.name
        self.doc.title = f"gflow panel: {name}"
        head = Div(text=f"<h2 style='margin:4px 0'>{name}</h2><span style='color:#555'>{_shown_path(s.path)} · "
                        f"target {s.target} · tick {s.period_s * 1e3:g} ms</span>", name="title")
        # fixed heights: a text that changes every frame then never makes Bokeh lay the page out again
        self.status = Div(text="", name="status", styles={"font-family": "monospace", "font-size": "12px"},
                          sizing_mode="stretch_width", height=40)
        self.notice = Div(text="", name="notice", styles={"color": "#b00020"}, sizing_mode="stretch_width")
        left = col(self._diagram(), *self._controls(), width=560)
        right = col(*self._scopes(), sizing_mode="stretch_width")
        self.doc.add_root(col(head, self._buttons(), self.status, self.notice, row(left, right,
                          sizing_mode="stretch_width"), sizing_mode="stretch_width", name="panel"))
        self.doc.add_periodic_callback(self.frame, FRAME_MS)
        self.frame()

    def _buttons(self):
        from bokeh.layouts import row
        from bokeh.models import Button, Div, Spinner, Toggle
        start = Button(label="▶ start", button_type="success", width=90, name="start")
        stop = Button(label="■ stop", button_type="danger", width=90, name="stop")
        reset = Button(label="↺ reset", width=90, name="reset")
        start.on_click(lambda: self._act(self.session.start))
        stop.on_click(lambda: self._act(self.session.stop))
        reset.on_click(lambda: self._act(self.session.reset))
        pause = Toggle(label="❚❚ pause scopes", width=130, name="pause")
        pause.on_change("active", lambda attr, old, new: setattr(self, "paused", bool(new)))
        self.window_field = Spinner(title="window [s]", value=self.window, low=0.01, step=0.5, width=90,
                                    name="window")
        self.window_field.on_change("value", lambda attr, old, new: self._set_window(new))
        links = Div(text="<a href='run.csv' download>download the run (CSV)</a> · "
                         "<a href='diagram.yaml' download>download the diagram with these values</a>",
                    name="downloads")
        return row(start, stop, reset, pause, self.window_field, links)

    def _act(self, fn) -> None:
        problem = fn()
        self.notice.text = "" if not problem else _html(problem)
        self.frame()

    def _diagram(self):
        from bokeh.models import ColumnDataSource, CustomJS, Div
        s = self.session
        self.svg_version = s.svg_version
        self.svg_div = Div(text=s.svg, width=540, name="diagram")
        names = [p.signal for p in s.probes]
        self.probe_src = ColumnDataSource({"name": names, "text": ["…"] * len(names)}, name="probes")
        self.probe_src.js_on_change("data", CustomJS(args={"div": self.svg_div, "src": self.probe_src},
                                                     code=PROBE_JS))
        self.doc.add_root(self.probe_src)  # a root of its own: no drawn model refers to it
        return self.svg_div

    def _controls(self):
        from bokeh.layouts import row
        from bokeh.models import Div, Slider, Spinner
        out = [Div(text="<b>controls</b>")] if self.session.knobs else []
        self.sliders = {}
        for key, k in self.session.knobs.items():
            title = k.label + (f" [{k.unit}]" if k.unit else "")
            now = self.session.values[key]   # a tab opened later shows what the loop has
            slider = Slider(start=k.lo, end=k.hi, step=k.step, value=now, title=title, width=380,
                            name=f"slider:{key}", format="0[.]0000")
            field_ = Spinner(value=now, low=k.lo, high=k.hi, step=k.step, width=110, name=f"field:{key}")
            slider.on_change("value", lambda attr, old, new, key=key: self._knob(key, new))
            field_.on_change("value", lambda attr, old, new, key=key: self._knob(key, new))
            self.sliders[key] = (slider, field_)
            out.append(row(slider, field_))
        return out

    def _knob(self, key: str, value) -> None:
        s = self.session
        if value is None or value == s.values[key]:
            return
        problem = s.set_knob(key, value)
        self.notice.text = _html(problem) if problem else ""
        for w in self.sliders[key]:   # both widgets show what the loop has (the old value when refused)
            if w.value != s.values[key]:
                w.value = s.values[key]

    def _scopes(self):
        from bokeh.models import ColumnDataSource, DataRange1d
        from bokeh.plotting import figure
        s = self.session
        self.sources, self.figures = [], []
        declared = s.panel.declared
        for j, sc in enumerate(s.panel.scopes):
            data = {"t": []} | {column(n): [] for n in sc.signals}
            src = ColumnDataSource(data, name=f"scope{j}")
            unit = f" [{sc.unit}]" if sc.unit else ""
            fig = figure(height=SCOPE_HEIGHT, sizing_mode="stretch_width", title=sc.title, name=f"figure{j}",
                         x_axis_label="t [s]", y_axis_label=(sc.title if declared else "value") + unit,
                         x_range=DataRange1d(follow="end", follow_interval=sc.window, range_padding=0,
                                             default_span=sc.window),
                         y_range=DataRange1d(default_span=1.0),
                         tools="xpan,xwheel_zoom,box_zoom,reset,save", output_backend="canvas",
                         min_border_left=70)  # room for any tick label: a new label width does not re-lay out
            for n, name in enumerate(sc.signals):
                fig.line("t", column(name), source=src, legend_label=name, line_width=1.6,
                         color=COLORS[n % len(COLORS)])
            fig.legend.location = "top_right"
            fig.legend.background_fill_alpha = 0.7
            fig.legend.click_policy = "hide"
            self.sources.append(src)
            self.figures.append(fig)
            self.stats.points[j] = 0
        return self.figures

    def _set_window(self, value) -> None:
        if value is None or not value > 0:
            return
        self.window = float(value)
        for fig in self.figures:
            fig.x_range.follow_interval = self.window

    # --- the frame ---------------------------------------------------------------------------------
    def frame(self) -> None:
        s = self.session
        if s.run_id != self.run_id and not self.paused:
            # a new run (start, reset, a repeat): its rows replace the last run's once they come, so a
            # scope keeps the last response meanwhile (a triggered scope); paused, it keeps it throughout
            self.run_id, self.n, self._fresh = s.run_id, 0, True
        if s.svg_version != self.svg_version:   # the diagram drawn anew with the knobs' values
            self.svg_version, self.svg_div.text = s.svg_version, s.svg
            if self._last is not None:
                self._probes(self._last)
        times, rows = s.rows_since(self.n) if not self.paused else ([], [])
        if times:
            if self._fresh:
                for src in self.sources:
                    src.data = {k: [] for k in src.data}
                self._fresh = False
            self._stream(times, rows)
            self.n += len(times)
            self._last = rows[-1]
            self._probes(rows[-1])
        self.stats.frames += 1
        text = _status_html(s.status())
        if text != self._status_text:
            self.status.text = self._status_text = text

    def _stream(self, times, rows) -> None:
        s = self.session
        index = {n: k for k, n in enumerate(s.log_names)}
        for j, (sc, src) in enumerate(zip(s.panel.scopes, self.sources)):
            window = max(self.window, sc.window)
            stride = max(1, math.ceil(window / s.period_s / MAX_POINTS))
            keep = [k for k in range(len(times)) if (self.n + k) % stride == 0]
            if not keep:
                continue
            new = {"t": [times[k] for k in keep]}
            for name in sc.signals:
                c = index[name]
                new[column(name)] = [float(np.ravel(rows[k][c])[0]) for k in keep]
            src.stream(new, rollover=int(window / (s.period_s * stride)) + 2)
            self.stats.points[j] += len(keep)

    def _probes(self, last) -> None:
        s = self.session
        index = {n: k for k, n in enumerate(s.log_names)}
        names = self.probe_src.data["name"]
        self.probe_src.data = {"name": names, "text": [fmt(last[index[n]]) for n in names]}


def _shown_path(path: str) -> str:
    """The diagram's path as a person wrote it, or relative to the working folder when below it."""
    import os
    full = os.path.abspath(path)
    rel = os.path.relpath(full)
    return _html(rel if not rel.startswith("..") else full)


def _html(text: str) -> str:
    from xml.sax.saxutils import escape
    return escape(str(text)).replace("\n", "<br>")


def _status_html(st: dict) -> str:
    """One status line: state, simulated time, real-time factor, overruns, lateness, links, knobs."""
    color = {"running": "#1a7f37", "failed": "#b00020"}.get(st["state"], "#555")
    parts = [f"<b style='color:{color}' id='state'>{st['state']}</b>",
             f"t = {st['t']:.3f} s of {st['stop']:g}"]
    if "rtf" in st and math.isfinite(st["rtf"]):
        parts.append(f"real-time factor {st['rtf']:.3f}")
    if "ran" in st:
        parts.append(f"{st['ran']} ticks run, {st['skipped']} skipped, {st['overruns']} overruns")
    if "late_p99" in st:
        parts.append(f"lateness p99 {st['late_p99'] * 1e3:.3f} ms")
    b = st.get("board")   # --target deployed: the loop runs on the board (gflow/panel/deployed.py)
    if b is not None and "ticks" in b:
        parts.append(f"board: {b['ticks']:,} ticks, {b['overruns']} overruns, longest tick {b['longest']:,} of "
                     f"{b['period_cycles']:,.0f} cycles")
    if b is not None:
        rate = f" ({b['rows_s']:.0f}/s)" if math.isfinite(b["rows_s"]) else ""
        parts.append(f"{b['rows']:,} rows{rate}, {b['lost']} lost on the link, {b['dropped']} dropped on the board")
    for ln in st.get("links", ()):
        parts.append(f"{ln['name']}: {ln['frames']} frames, {ln['retries']} retries, {ln['timeouts']} timeouts, "
                     f"round trip {ln['rtt_ms']:.2f} ms")
    if st["changes"]:
        n = st["changes"]
        parts.append(f"{n} knob change{'s' if n != 1 else ''} (the last compiled in {st['compile_s'] * 1e3:.1f} ms)")
    return " · ".join(parts) + f"<br><span style='color:#555'>{_html(st['message'])}</span>"
