"""The block-diagram picture: each block drawn as its type's icon says (boxes, fractions, summing circles, gain triangles), placed by gflow.draw_layout.

`draw(path, out)` checks the diagram, builds one node per block of the top level (a
subsystem is one block; with expand=True it is opened as a framed group, recursively),
lays them out and writes SVG, PNG or PDF with matplotlib's object API (no pyplot, no external
programs). What a block shows is its own declaration, `Block.icon(p)` (gflow.block.Icon);
this module knows shapes, not block types. Sizes are in points: one unit of the drawing is
one point of the figure. An SVG keeps its text as <text> elements (svg.fonttype none).
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from functools import lru_cache

from .draw_geometry import EdgeSpec, Layout, NodeSpec, PortSpec
from .draw_layout import layout
from .notation import MINUS

FONT_NAME = 8.5        # block names, above the blocks
FONT_BODY = 8.5        # parameters inside
FONT_TYPE = 7.0        # the type line
FONT_PORT = 6.5
PORT_LABEL_DX = 5.5    # a port's name, inside the box, this far from its edge (clear of a double border)
FONT_TITLE = 11.0
PAD = 6.0
LABEL_H = 12.0         # room above a block for its name
SUM_D = 24.0
SUM_ARC = 110.0        # degrees of the left arc a sum's inputs spread over
SIGN_DX = 7.0          # a sum's sign: this far left of its input port, beside the arrow
MIN_BOX_W = 54.0
MIN_BOX_H = 30.0
PORT_PITCH = 16.0      # vertical room per port
FRAME_PAD = 10.0
FRAME_TITLE_H = 16.0
ARROW_L, ARROW_W = 6.0, 3.2
DOT_R = 2.3
DPI = 150
DESCRIPTION_LINES = 2
EDGE = "#23324d"
FILL = "#f5f8fd"
FILL_SUB = "#e9f0fb"
FILL_PORT = "#fff3df"
WIRE = "#1f2a3a"
FEEDBACK = "#7a3b12"


# --- text -------------------------------------------------------------------------------------

@lru_cache(maxsize=4096)
def text_size(s: str, size: float, bold: bool = False) -> tuple[float, float]:
    """(width, height) of s in points, as Agg renders it at DPI (hinting widens text at low resolution)."""
    from matplotlib.font_manager import FontProperties
    w, h, _ = _renderer().get_text_width_height_descent(
        s or " ", FontProperties(size=size, weight="bold" if bold else "normal"), ismath=False)
    return float(w) * 72.0 / DPI, float(h) * 72.0 / DPI


@lru_cache(maxsize=1)
def _renderer():
    from matplotlib.backends.backend_agg import RendererAgg
    return RendererAgg(10, 10, DPI)


# --- what a block shows --------------------------------------------------------------------------

@dataclass
class Visual:
    """How one node looks: its shape and the rows of text inside."""

    name: str
    type: str
    shape: str = "box"                 # an Icon's shape (box, junction, triangle, port_in, port_out), subsystem or frame
    rows: list = field(default_factory=list)  # ("text", s, bold) or ("frac", num, den)
    signs: str = ""
    port_labels: bool = False
    inner: tuple | None = None         # (Layout, visuals) of an expanded subsystem
    subtitle: str = ""
    name_dx: float = 0.0               # the name's offset from the node's centre (a sum's, clear of its signs)


def visual_of(name: str, info) -> Visual:
    """How a block instance looks: its block's icon (gflow.block.Icon) for its parameters."""
    icon = info.block.icon(info.params)
    names = [p.name for p in info.inputs] + [p.name for p in info.outputs]
    plain = len(info.inputs) <= 1 and len(info.outputs) <= 1 and all(n in ("u", "y") for n in names)
    return Visual(name, info.block.type_name, icon.shape, rows=list(icon.rows), signs=icon.signs,
                  port_labels=icon.shape == "box" and not plain)


def _rows_size(rows) -> tuple[float, float]:
    w = h = 0.0
    for r in rows:
        if r[0] == "frac":
            wn, hn = text_size(r[1], FONT_BODY)
            wd, hd = text_size(r[2], FONT_BODY)
            w = max(w, wn, wd)
            h += FONT_BODY * 1.3 * 2 + 4
        else:
            tw, _ = text_size(r[1], FONT_BODY, r[2])
            w = max(w, tw)
            h += FONT_BODY * 1.3
    return w, h


def _side_ports(names, x: float, top: float, h: float, side: str) -> list[PortSpec]:
    n = len(names)
    return [PortSpec(nm, x, top + h * (k + 1) / (n + 1), side) for k, nm in enumerate(names)]


def node_for(key: str, vis: Visual, in_names: list[str], out_names: list[str]) -> NodeSpec:
    """Size and ports of a node from how it looks."""
    name_w, _ = text_size(vis.name, FONT_NAME, True)
    if vis.shape == "junction":
        d, r = SUM_D, SUM_D / 2
        n = len(in_names)
        # inputs spread over the left arc, u1 on top: delta is the angle above the leftmost point
        deltas = [0.0] if n == 1 else [SUM_ARC * (0.5 - k / (n - 1)) for k in range(n)]
        # the name sits centred above the circle unless it would run into the upper sign: then it moves right
        sign_right = r - r * math.cos(math.radians(SUM_ARC / 2)) - SIGN_DX + 4.0  # from the circle's left
        left = max(0.0, name_w / 2 - r)  # room the centred name needs left of the circle
        shift = max(0.0, sign_right + 2.0 - (r - name_w / 2) - left) if n > 1 else 0.0
        cx = r + left
        w = max(cx + r, cx + shift + name_w / 2)
        vis.name_dx = cx + shift - w / 2
        cy = LABEL_H + r

        def arc(names, ds):
            return [PortSpec(nm, cx - r * math.cos(math.radians(dl)), cy - r * math.sin(math.radians(dl)), "left")
                    for nm, dl in zip(names, ds)]

        node = NodeSpec(key, w, LABEL_H + d, arc(in_names, deltas), [PortSpec(o, cx + r, cy, "right") for o in out_names],
                        body=(cx - r, LABEL_H, d, d))
        # the inputs when one of them enters from below: the others spread over the left
        for nm in in_names:
            rest = [x for x in in_names if x != nm]
            m = len(rest)
            ds = [0.0] if m == 1 else [SUM_ARC * (0.5 - k / (m - 1)) for k in range(m)]
            alt = {p.name: p for p in arc(rest, ds)}
            alt[nm] = PortSpec(nm, cx, LABEL_H + d, "bottom")
            node.alt_inputs[nm] = [alt[x] for x in in_names]
        return node
    if vis.shape in ("port_in", "port_out"):
        tw, _ = text_size(vis.name, FONT_BODY, True)
        w, h = tw + 2 * PAD + 8, 18.0
        ins = [PortSpec(nm, 0.0, h / 2, "left") for nm in in_names]
        outs = [PortSpec(nm, w, h / 2, "right") for nm in out_names]
        return NodeSpec(key, w, h, ins, outs, body=(0.0, 0.0, w, h), pin="first" if vis.shape == "port_in" else "last")
    if vis.shape == "frame":
        inner_layout, inner_vis = vis.inner
        w = inner_layout.width + 2 * FRAME_PAD
        h = FRAME_TITLE_H + inner_layout.height + FRAME_PAD
        ins, outs = [], []
        for nm in in_names:
            b = inner_layout.boxes[nm]
            ins.append(PortSpec(nm, 0.0, FRAME_TITLE_H + b.y + b.h / 2, "left"))
        for nm in out_names:
            b = inner_layout.boxes[nm]
            outs.append(PortSpec(nm, w, FRAME_TITLE_H + b.y + b.h / 2, "right"))
        return NodeSpec(key, w, h, ins, outs, body=(0.0, 0.0, w, h))
    cw, ch = _rows_size(vis.rows)
    tw, _ = text_size(vis.type, FONT_TYPE)
    label_w = 0.0
    if vis.port_labels:
        label_w = max([text_size(p, FONT_PORT)[0] for p in in_names] + [0]) + \
            max([text_size(p, FONT_PORT)[0] for p in out_names] + [0]) + 2 * PORT_LABEL_DX + 4
    if vis.shape == "triangle":
        bw = max(34.0, cw + 22)
        bh = max(28.0, cw * 0.6 + 16)
        w = max(bw, name_w)
        x0 = (w - bw) / 2
        return NodeSpec(key, w, LABEL_H + bh, [PortSpec(nm, x0, LABEL_H + bh / 2, "left") for nm in in_names],
                        [PortSpec(nm, x0 + bw, LABEL_H + bh / 2, "right") for nm in out_names],
                        body=(x0, LABEL_H, bw, bh))
    bw = max(MIN_BOX_W, cw + label_w + 2 * PAD, tw + 2 * PAD)
    type_h = FONT_TYPE * 1.4 + 3  # the type line at the top of the box
    n_ports = max(len(in_names), len(out_names), 1)
    bh = max(MIN_BOX_H, ch + type_h + 2 * PAD, PORT_PITCH * n_ports + (type_h if vis.port_labels else 0))
    w = max(bw, name_w)
    x0 = (w - bw) / 2
    # named ports keep below the type line, so their labels do not run into it
    top, span = (LABEL_H + type_h, bh - type_h) if vis.port_labels else (LABEL_H, bh)
    return NodeSpec(key, w, LABEL_H + bh, _side_ports(in_names, x0, top, span, "left"),
                    _side_ports(out_names, x0 + bw, top, span, "right"), body=(x0, LABEL_H, bw, bh))


# --- building the graph of one diagram level --------------------------------------------------

def _level_graph(diagram, infos: dict, prefix: str, expand: bool, target: str = "simulation"):
    """(nodes, edges, visuals) of one level; subsystems as blocks or, expanded, as frames; under
    the hardware target a block with a `hardware:` entry is drawn as that entry."""
    nodes, vis, ports = [], {}, {}
    for name, spec in diagram.blocks.items():
        if target == "hardware" and spec.hardware is not None:
            spec = spec.hardware
        qual = prefix + name
        if spec.type == "subsystem" and spec.subsystem is not None:
            sub = spec.subsystem
            ins = [n for n, s in sub.blocks.items() if s.type == "inport"]
            outs = [n for n, s in sub.blocks.items() if s.type == "outport"]
            fname = os.path.basename(str(spec.params["diagram"].value)) if "diagram" in spec.params else ""
            if expand:
                inner_nodes, inner_edges, inner_vis = _level_graph(sub, infos, qual + "/", expand, target)
                lay = layout(inner_nodes, inner_edges, top=6.0)
                v = Visual(name, "subsystem", "frame", inner=(lay, inner_vis), subtitle=fname)
            else:
                v = Visual(name, "subsystem", "subsystem", rows=[("text", fname, False)], port_labels=True)
            ports[name] = (ins, outs)
        elif spec.type in ("inport", "outport") and prefix:
            v = Visual(name, spec.type, "port_in" if spec.type == "inport" else "port_out")
            ports[name] = ([], ["y"]) if spec.type == "inport" else (["u"], [])
        else:
            info = infos.get(qual)
            if info is None:
                continue
            ins = [p.name for p in info.inputs]
            outs = [p.name for p in info.outputs]
            v = visual_of(name, info)
            ports[name] = (ins, outs)
        vis[name] = v
        nodes.append(node_for(name, v, *ports[name]))
    edges = []
    for w in diagram.wires:
        if w.src.block not in ports or w.dst.block not in ports:
            continue
        sp = w.src.port or (ports[w.src.block][1][0] if len(ports[w.src.block][1]) == 1 else None)
        dp = w.dst.port or (ports[w.dst.block][0][0] if len(ports[w.dst.block][0]) == 1 else None)
        if sp is None or dp is None:
            continue
        edges.append(EdgeSpec(w.src.block, sp, w.dst.block, dp))
    return nodes, edges, vis


def build(path: str, *, expand: bool = False, set: dict | None = None, target: str = "simulation"):
    """Check the diagram and lay it out: (Layout, visuals, diagram)."""
    from . import api
    diagram, checked, _ = api.check(path, set=set, target=target)
    infos = {a.info.name: a.info for a in checked.atoms}
    nodes, edges, vis = _level_graph(diagram, infos, "", expand, target)
    top = LABEL_H + _title_height(diagram)
    return layout(nodes, edges, top=top), vis, diagram


def _title_height(diagram) -> float:
    return FONT_TITLE * 1.5 + (FONT_TYPE * 1.35 * DESCRIPTION_LINES + 4 if diagram.description else 0) + 6


# --- rendering -------------------------------------------------------------------------------

def draw(path: str, out: str, *, expand: bool = False, set: dict | None = None, target: str = "simulation",
         dpi: int = DPI) -> Layout:
    """Draw the diagram at `path` to `out` (.svg or .png); returns the layout (for tests and callers)."""
    ext = os.path.splitext(out)[1].lower()
    if ext not in (".svg", ".png", ".pdf"):
        from .errors import UsageError
        raise UsageError(f"gflow draw: cannot write '{out}': use a .svg, .png or .pdf file name")
    lay, vis, diagram = build(path, expand=expand, set=set, target=target)
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib import rc_context
    W = max(lay.width, _title_width(diagram) + 2 * 18)
    H = lay.height
    # svg.fonttype none: text stays <text> (searchable, selectable), not a path per letter
    with rc_context({"svg.hashsalt": "gflow", "svg.fonttype": "none", "font.size": FONT_BODY}):
        fig = Figure(figsize=(W / 72.0, H / 72.0))
        FigureCanvasAgg(fig)
        ax = fig.add_axes((0, 0, 1, 1))
        ax.set_xlim(0, W)
        ax.set_ylim(H, 0)
        ax.axis("off")
        _title(ax, diagram, W)
        render(ax, lay, vis, 0.0, 0.0)
        fig.savefig(out, dpi=dpi, metadata={"Date": None} if ext == ".svg" else None)  # the same file each time
    lay.width = W
    return lay


def _title_width(diagram) -> float:
    w, _ = text_size(diagram.name, FONT_TITLE, True)
    return w


def _title(ax, diagram, width: float):
    ax.text(18, 8, diagram.name, fontsize=FONT_TITLE, fontweight="bold", va="top", ha="left", color=EDGE)
    for k, line in enumerate(_description_lines(diagram, width)):
        ax.text(18, 8 + FONT_TITLE * 1.5 + k * FONT_TYPE * 1.35, line, fontsize=FONT_TYPE, va="top", ha="left",
                color="0.35")


def _description_lines(diagram, width: float) -> list[str]:
    """The description wrapped to the drawing's width, at most DESCRIPTION_LINES lines."""
    words = " ".join((diagram.description or "").split()).split(" ")
    lines, cur = [], ""
    for wd in words:
        trial = f"{cur} {wd}".strip()
        if cur and text_size(trial, FONT_TYPE)[0] > width - 36:
            lines.append(cur)
            cur = wd
        else:
            cur = trial
    if cur:
        lines.append(cur)
    if len(lines) > DESCRIPTION_LINES:
        lines = lines[:DESCRIPTION_LINES]
        lines[-1] = lines[-1].rstrip(".,;") + " …"
    return lines


def render(ax, lay: Layout, vis: dict, ox: float, oy: float) -> None:
    """Draw a layout at offset (ox, oy): wires first, then blocks over their ends, then dots and arrows."""
    from matplotlib.patches import Circle, FancyBboxPatch, Polygon, Rectangle
    # feedback wires first: where one shares a trunk with a forward wire, the forward colour shows
    for r in sorted(lay.routes, key=lambda r: not r.feedback):
        xs = [p[0] + ox for p in r.points]
        ys = [p[1] + oy for p in r.points]
        ax.plot(xs, ys, color=FEEDBACK if r.feedback else WIRE, lw=1.0, solid_joinstyle="miter", zorder=2)
    for key, box in lay.boxes.items():
        v = vis[key]
        x, y = box.x + ox, box.y + oy
        if v.shape == "frame":
            ax.add_patch(Rectangle((x, y), box.w, box.h, fc="#fbfcfe", ec=EDGE, lw=1.0, ls=(0, (4, 2)), zorder=1))
            ax.text(x + 6, y + 4, f"{v.name}", fontsize=FONT_NAME, fontweight="bold", va="top", color=EDGE, zorder=5)
            tw, _ = text_size(v.name, FONT_NAME, True)
            ax.text(x + 12 + tw, y + 5, f"subsystem {v.subtitle}", fontsize=FONT_TYPE, va="top", color="0.4", zorder=5)
            inner, inner_vis = v.inner
            render(ax, inner, inner_vis, x + FRAME_PAD, y + FRAME_TITLE_H)
            for nm, p in box.inputs.items():  # frame edge to the inport marker inside
                b = inner.boxes[nm]
                ax.plot([x + p.dx, x + FRAME_PAD + b.x], [y + p.dy] * 2, color=WIRE, lw=1.0, zorder=2)
            for nm, p in box.outputs.items():
                b = inner.boxes[nm]
                ax.plot([x + FRAME_PAD + b.x + b.w, x + p.dx], [y + p.dy] * 2, color=WIRE, lw=1.0, zorder=2)
            continue
        _draw_node(ax, v, box, x, y, Circle, FancyBboxPatch, Polygon)
    for (dx, dy) in lay.dots:
        ax.add_patch(Circle((dx + ox, dy + oy), DOT_R, fc=WIRE, ec="none", zorder=6))
    for r in lay.routes:
        (x0, y0), (x1, y1) = r.points[-2], r.points[-1]
        _arrow(ax, x1 + ox, y1 + oy, x1 - x0, y1 - y0, FEEDBACK if r.feedback else WIRE, Polygon)


def _arrow(ax, x, y, dx, dy, color, Polygon):
    n = math.hypot(dx, dy) or 1.0
    ux, uy = dx / n, dy / n
    bx, by = x - ux * ARROW_L, y - uy * ARROW_L
    pts = [(x, y), (bx - uy * ARROW_W, by + ux * ARROW_W), (bx + uy * ARROW_W, by - ux * ARROW_W)]
    ax.add_patch(Polygon(pts, closed=True, fc=color, ec="none", zorder=7))


def _draw_node(ax, v: Visual, box, x, y, Circle, FancyBboxPatch, Polygon):
    cx = x + box.w / 2
    if v.shape != "port_in" and v.shape != "port_out":
        ax.text(cx + v.name_dx, y + LABEL_H - 3, v.name, fontsize=FONT_NAME, fontweight="bold", ha="center", va="bottom",
                color=EDGE, zorder=5)
    if v.shape == "junction":
        r = SUM_D / 2
        bx, by, _, _ = box.body
        ccx, cy = bx + x - box.x + r, y + LABEL_H + r
        ax.add_patch(Circle((ccx, cy), r, fc=FILL, ec=EDGE, lw=1.2, zorder=3))
        for k, (nm, p) in enumerate(box.inputs.items()):
            sign = v.signs[k] if k < len(v.signs) else "+"
            px, py = x + p.dx, y + p.dy
            # the sign sits outside, beside the arrow of its input (above a left one, left of a bottom one)
            if p.side == "bottom":
                tx, ty = px - 5.5, py + 7.5
            else:  # above the wire for the upper and middle inputs, below it for the lower ones
                tx, ty = px - SIGN_DX, py + (5.5 if py > cy + 1.0 else -5.5)
            ax.text(tx, ty, "+" if sign == "+" else MINUS, fontsize=9.5, ha="center", va="center",
                    color=EDGE, fontweight="bold", zorder=4)
        return
    if v.shape in ("port_in", "port_out"):
        ax.add_patch(FancyBboxPatch((x, y), box.w, box.h, boxstyle="round,pad=0,rounding_size=8", fc=FILL_PORT,
                                    ec=EDGE, lw=1.0, zorder=3))
        ax.text(cx, y + box.h / 2, v.name, fontsize=FONT_BODY, fontweight="bold", ha="center", va="center",
                color=EDGE, zorder=4)
        return
    inp = list(box.inputs.values())
    outp = list(box.outputs.values())
    bx0, by0, bw, bh = box.body
    bx0, by0 = bx0 + x - box.x, by0 + y - box.y
    bx1, by1 = bx0 + bw, by0 + bh
    if v.shape == "triangle":
        ax.add_patch(Polygon([(bx0, by0), (bx1, (by0 + by1) / 2), (bx0, by1)], closed=True, fc=FILL, ec=EDGE,
                             lw=1.2, zorder=3))
        ax.text(bx0 + (bx1 - bx0) * 0.38, (by0 + by1) / 2, v.rows[0][1] if v.rows else "", fontsize=FONT_BODY,
                fontweight="bold", ha="center", va="center", color=EDGE, zorder=4)
        return
    fill = FILL_SUB if v.shape == "subsystem" else FILL
    ax.add_patch(FancyBboxPatch((bx0, by0), bx1 - bx0, by1 - by0, boxstyle="round,pad=0,rounding_size=3",
                                fc=fill, ec=EDGE, lw=1.3 if v.shape == "subsystem" else 1.1, zorder=3))
    if v.shape == "subsystem":
        ax.add_patch(FancyBboxPatch((bx0 + 2.5, by0 + 2.5), bx1 - bx0 - 5, by1 - by0 - 5,
                                    boxstyle="round,pad=0,rounding_size=2", fc="none", ec=EDGE, lw=0.6, zorder=3))
    mid = (bx0 + bx1) / 2
    ax.text(mid, by0 + 3.5, v.type, fontsize=FONT_TYPE, ha="center", va="top", color="0.42", style="italic",
            zorder=4)
    _, ch = _rows_size(v.rows)
    top = by0 + FONT_TYPE * 1.4 + 3 + max(0.0, (by1 - by0 - FONT_TYPE * 1.4 - 3 - ch) / 2)
    for row in v.rows:
        if row[0] == "frac":
            lh = FONT_BODY * 1.3
            wn, _ = text_size(row[1], FONT_BODY)
            wd, _ = text_size(row[2], FONT_BODY)
            ax.text(mid, top + lh / 2, row[1], fontsize=FONT_BODY, ha="center", va="center", color="k", zorder=4)
            bar = max(wn, wd) + 4
            ax.plot([mid - bar / 2, mid + bar / 2], [top + lh + 2] * 2, color="k", lw=0.8, zorder=4)
            ax.text(mid, top + lh + 4 + lh / 2, row[2], fontsize=FONT_BODY, ha="center", va="center", color="k",
                    zorder=4)
            top += 2 * lh + 4
        else:
            lh = FONT_BODY * 1.3
            ax.text(mid, top + lh / 2, row[1], fontsize=FONT_BODY, ha="center", va="center", color="k",
                    fontweight="bold" if row[2] else "normal", zorder=4)
            top += lh
    if v.port_labels:
        for p in inp:
            ax.text(x + p.dx + PORT_LABEL_DX, y + p.dy, p.name, fontsize=FONT_PORT, ha="left", va="center", color="0.3",
                    zorder=4)
        for p in outp:
            ax.text(x + p.dx - PORT_LABEL_DX, y + p.dy, p.name, fontsize=FONT_PORT, ha="right", va="center", color="0.3",
                    zorder=4)

