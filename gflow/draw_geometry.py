"""The geometry of a laid-out block diagram: ports, nodes and edges as given, boxes and routes as placed, wire tracks and polylines.

The data gflow.draw_layout takes (NodeSpec with PortSpec offsets, EdgeSpec) and gives
(Layout: Box per node, Route per edge, the junction dots), and the pieces of wire routing that
are plain geometry: a gap's vertical tracks and their order with the fewest crossings, and the
clean-up of a route's points. Coordinates are points, y grows downwards.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field

EPS = 1e-6
EXACT_TRACK_ORDER_MAX = 7  # permutations tried exhaustively up to this many tracks in a gap


@dataclass
class PortSpec:
    name: str
    dx: float          # offset from the node's top-left corner
    dy: float
    side: str          # 'left', 'right', 'bottom', 'top'


@dataclass
class NodeSpec:
    key: str
    w: float
    h: float
    inputs: list[PortSpec]
    outputs: list[PortSpec]
    body: tuple[float, float, float, float] | None = None  # the drawn shape (dx, dy, w, h); None: all
    pin: str = ""                         # 'first' / 'last': keep in the first / last column
    # a sum's inputs when the named one enters from below (a feedback input), the others respread
    alt_inputs: dict[str, list[PortSpec]] = field(default_factory=dict)


@dataclass
class EdgeSpec:
    src: str
    src_port: str
    dst: str
    dst_port: str


@dataclass
class Box:
    key: str
    x: float
    y: float
    w: float
    h: float
    inputs: dict[str, PortSpec]
    outputs: dict[str, PortSpec]
    layer: int = 0
    body: tuple[float, float, float, float] | None = None  # absolute (x, y, w, h) of the drawn shape

    def port(self, name: str, side: str = "in") -> tuple[float, float]:
        p = (self.inputs if side == "in" else self.outputs)[name]
        return self.x + p.dx, self.y + p.dy

    def port_side(self, name: str, side: str = "in") -> str:
        return (self.inputs if side == "in" else self.outputs)[name].side


@dataclass
class Route:
    edge: EdgeSpec
    points: list[tuple[float, float]]
    feedback: bool


@dataclass
class Layout:
    boxes: dict[str, Box]
    routes: list[Route]
    dots: list[tuple[float, float]]
    width: float
    height: float
    layers: dict[str, int]
    feedback: list[EdgeSpec] = field(default_factory=list)
    lanes: list[float] = field(default_factory=list)
    crossings: int = 0


# --- wire tracks -----------------------------------------------------------------------------

@dataclass
class _Track:
    key: tuple
    stubs: list[tuple[float, str]] = field(default_factory=list)  # (y, 'left' | 'right')
    lo: float = float("inf")
    hi: float = float("-inf")
    x: float = 0.0

    def add(self, y: float, side: str | None = None):
        self.lo, self.hi = min(self.lo, y), max(self.hi, y)
        if side:
            self.stubs.append((y, side))


def _crossings_in_gap(tracks: list[_Track]) -> int:
    n = 0
    for i, a in enumerate(tracks):
        for b in tracks[i + 1:]:  # a left of b
            n += sum(1 for y, s in a.stubs if s == "right" and b.lo + EPS < y < b.hi - EPS)
            n += sum(1 for y, s in b.stubs if s == "left" and a.lo + EPS < y < a.hi - EPS)
    return n


def _order_tracks(tracks: list[_Track]) -> list[_Track]:
    if len(tracks) <= 1:
        return tracks
    if len(tracks) <= EXACT_TRACK_ORDER_MAX:
        return list(min(itertools.permutations(tracks), key=_crossings_in_gap))
    out: list[_Track] = []
    for t in sorted(tracks, key=lambda t: t.lo):  # greedy insertion at the best place
        out = min((out[:k] + [t] + out[k:] for k in range(len(out) + 1)), key=_crossings_in_gap)
    return out


# --- polylines --------------------------------------------------------------------------------

def _simplify(pts):
    """Drop repeated and collinear points of an orthogonal polyline."""
    out = []
    for p in pts:
        if out and abs(p[0] - out[-1][0]) < EPS and abs(p[1] - out[-1][1]) < EPS:
            continue
        out.append(p)
    k = 1
    while k < len(out) - 1:
        a, b, c = out[k - 1], out[k], out[k + 1]
        if (abs(a[0] - b[0]) < EPS and abs(b[0] - c[0]) < EPS) or (abs(a[1] - b[1]) < EPS and abs(b[1] - c[1]) < EPS):
            out.pop(k)
        else:
            k += 1
    return out


def _segments(pts):
    return list(zip(pts, pts[1:]))


def _on_segment(p, seg) -> bool:
    (x0, y0), (x1, y1) = seg
    return (min(x0, x1) - EPS <= p[0] <= max(x0, x1) + EPS and min(y0, y1) - EPS <= p[1] <= max(y0, y1) + EPS
            and (abs(x0 - x1) < EPS or abs(y0 - y1) < EPS))


def _junctions(routes: list[Route]) -> list[tuple[float, float]]:
    """Points where a wire of a net leaves another wire of the same net (T junctions): dots."""
    nets: dict[tuple[str, str], list[Route]] = {}
    for r in routes:
        nets.setdefault((r.edge.src, r.edge.src_port), []).append(r)
    dots = []
    for rs in nets.values():
        if len(rs) < 2:
            continue
        for a in rs:
            for b in rs:
                if a is b:
                    continue
                # the first point of b that is not on a: the branch leaves a at the point before it
                prev = None
                for p in _dense(b.points):
                    if any(_on_segment(p, s) for s in _segments(a.points)):
                        prev = p
                        continue
                    break
                if prev is not None and prev != b.points[-1]:
                    if not any(abs(prev[0] - d[0]) < 0.5 and abs(prev[1] - d[1]) < 0.5 for d in dots) \
                            and prev != a.points[0]:
                        dots.append(prev)
    return dots


def _dense(pts, step: float = 1.0):
    """The polyline's corner points with points every `step` between them (to find where wires part)."""
    out = [pts[0]]
    for (x0, y0), (x1, y1) in _segments(pts):
        n = max(1, int(max(abs(x1 - x0), abs(y1 - y0)) / step))
        for i in range(1, n + 1):
            out.append((x0 + (x1 - x0) * i / n, y0 + (y1 - y0) * i / n))
    return out
