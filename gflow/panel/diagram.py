"""The diagram on the panel: `gflow draw`'s picture as inline SVG (text as text), a probe on each wire, a block's parameters on hover.

`panel_svg(path, ...)` returns the SVG text and the probes: each distinct signal carried by
a wire of the top level, with the place its value is written (just after the source's
port, above the wire). The page writes the running values into the `<text id="probe-NAME">`
elements; each block is covered by a transparent rectangle whose `<title>` lists its type
and parameters, which a browser shows on hover.
"""

from __future__ import annotations

import os
import re
import tempfile
from dataclasses import dataclass
from xml.sax.saxutils import escape, quoteattr

PROBE_DX, PROBE_DY = 4.0, -3.5     # points from the source's port: right of it, above the wire
PROBE_FONT = 7.5


@dataclass
class Probe:
    signal: str
    x: float
    y: float


def _render(path: str, sets: dict, target: str):
    """The drawing (SVG text, text kept as text) and its layout."""
    from matplotlib import rc_context

    from ..draw import build, draw
    fd, tmp = tempfile.mkstemp(suffix=".svg")
    os.close(fd)
    try:
        with rc_context({"svg.fonttype": "none"}):
            lay = draw(path, tmp, set=sets, target=target)
        with open(tmp, encoding="utf-8") as f:
            svg = f.read()
    finally:
        os.remove(tmp)
    _, _, diagram = build(path, set=sets, target=target)
    return svg, lay, diagram


def _params_text(spec) -> str:
    lines = [f"{k} = {v.value}" for k, v in spec.params.items()]
    return "\n".join(lines) if lines else "(no parameters)"


def panel_svg(path: str, signals, *, sets: dict | None = None, target: str = "simulation",
              width_px: int = 540) -> tuple[str, list[Probe]]:
    """(SVG text, probes) of the diagram's top level, width_px wide; signals: the names a probe may show."""
    svg, lay, diagram = _render(path, sets or {}, target)
    svg = re.sub(r"<\?xml[^>]*>\s*|<!DOCTYPE[^>]*>\s*|<metadata>.*?</metadata>\s*", "", svg, flags=re.S)
    # the picture scales to the width it is given (its viewBox keeps the proportions), its text with it
    height_px = width_px * lay.height / lay.width
    svg = re.sub(r'<svg([^>]*?) width="[^"]*" height="[^"]*"',
                 rf'<svg\1 width="{width_px}" height="{height_px:.0f}"', svg, count=1)
    known = set(signals)
    probes, seen = [], set()
    for r in lay.routes:
        name = f"{r.edge.src}.{r.edge.src_port}"
        if name in seen or name not in known:
            continue
        seen.add(name)
        (x0, y0), (x1, y1) = r.points[0], r.points[1]
        probes.append(Probe(name, x0 + PROBE_DX, min(y0, y1) + PROBE_DY))
    extra = ['<g id="gflow-probes">']
    for p in probes:
        extra.append(f'<text id={quoteattr("probe-" + p.signal)} class="probe" x="{p.x:.1f}" y="{p.y:.1f}" '
                     f'style="font: {PROBE_FONT}px sans-serif; fill: #b3005e">…</text>')
    extra.append('</g><g id="gflow-blocks">')
    for key, box in lay.boxes.items():
        spec = diagram.blocks.get(key)
        if spec is None:
            continue
        if target == "hardware" and spec.hardware is not None:
            spec = spec.hardware
        tip = f"{key} ({spec.type})\n{_params_text(spec)}"
        extra.append(f'<rect class="block" data-block={quoteattr(key)} x="{box.x:.1f}" y="{box.y:.1f}" '
                     f'width="{box.w:.1f}" height="{box.h:.1f}" style="fill: transparent; cursor: help">'
                     f"<title>{escape(tip)}</title></rect>")
    extra.append("</g>")
    svg = svg.replace("</svg>", "\n".join(extra) + "\n</svg>")
    return svg, probes
