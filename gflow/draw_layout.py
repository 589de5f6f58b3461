"""Layered block-diagram layout: columns by longest path, barycentre ordering, orthogonal wires, feedback routed underneath.

Pure geometry, no drawing: nodes are boxes with port offsets, edges join ports. Steps
(Sugiyama's framework, simplified for control diagrams):
1. feedback edges: the back edges of a depth-first walk from the sources (file order);
2. layers: longest path from the sources over the remaining edges; a source moves right
   to sit just before its first reader; edges spanning several layers get dummy nodes;
3. order within each layer: barycentre sweeps, keeping the order with fewest crossings;
4. vertical positions: each node aligned with the ports it connects to, ordering and
   spacing kept (isotonic regression per layer, alternating sweeps);
5. wires: forward ones run right with their vertical part on a track in the gap between
   columns; feedback ones leave to the right, drop to a lane below every block, run left
   and rise to their input (or straight up into a port at the bottom of a sum). Tracks in
   a gap are ordered to minimise crossings; a fan-out shares one trunk, marked with dots.
Coordinates are points, y grows downwards. What it takes and gives (NodeSpec, EdgeSpec,
Layout) and the geometry of tracks and polylines are gflow.draw_geometry's.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from .draw_geometry import (EPS, Box, EdgeSpec, Layout, NodeSpec, Route, _crossings_in_gap, _junctions,
                            _order_tracks, _simplify, _Track)

LAYER_GAP_MIN = 34.0     # empty gap between columns
TRACK_SPACING = 9.0      # between vertical wire tracks in a gap
NODE_GAP = 26.0          # between nodes stacked in a column
DUMMY_GAP = 12.0         # room a wire passing through a column keeps free
LANE_SPACING = 12.0      # between feedback lanes
LANE_CLEARANCE = 20.0    # from the lowest block to the first lane
MARGIN = 18.0
SWEEPS = 8
ALIGN_ROUNDS = 12


# --- 1. feedback edges, 2. layers -----------------------------------------------------------

def feedback_edges(nodes: list[NodeSpec], edges: list[EdgeSpec]) -> set[int]:
    """Indices of the edges that close loops: back edges of a DFS from the sources, file order."""
    order = {n.key: k for k, n in enumerate(nodes)}
    port_rank = {(n.key, p.name): k for n in nodes for k, p in enumerate(n.outputs)}
    out: dict[str, list[int]] = {n.key: [] for n in nodes}
    indeg = {n.key: 0 for n in nodes}
    for k, e in enumerate(edges):
        out[e.src].append(k)
        indeg[e.dst] += 1
    for key in out:
        out[key].sort(key=lambda k: (port_rank.get((edges[k].src, edges[k].src_port), 0), order[edges[k].dst]))
    state = {n.key: 0 for n in nodes}  # 0 new, 1 on the stack, 2 done
    back: set[int] = set()
    starts = [n.key for n in nodes if indeg[n.key] == 0] + [n.key for n in nodes]
    for s in starts:
        if state[s]:
            continue
        stack = [(s, iter(out[s]))]
        state[s] = 1
        while stack:
            v, it = stack[-1]
            k = next(it, None)
            if k is None:
                state[v] = 2
                stack.pop()
                continue
            w = edges[k].dst
            if state[w] == 1:
                back.add(k)
            elif state[w] == 0:
                state[w] = 1
                stack.append((w, iter(out[w])))
    return back


def assign_layers(nodes: list[NodeSpec], edges: list[EdgeSpec], back: set[int]) -> dict[str, int]:
    fwd = [e for k, e in enumerate(edges) if k not in back]
    preds: dict[str, list[str]] = {n.key: [] for n in nodes}
    succs: dict[str, list[str]] = {n.key: [] for n in nodes}
    for e in fwd:
        preds[e.dst].append(e.src)
        succs[e.src].append(e.dst)
    layer: dict[str, int] = {}

    def depth(v, seen=()):
        if v in layer:
            return layer[v]
        layer[v] = 0  # provisional (the forward graph is acyclic, so this is never read early)
        layer[v] = max((depth(u) + 1 for u in preds[v]), default=0)
        return layer[v]

    for n in nodes:
        depth(n.key)
    pinned = {n.key: n.pin for n in nodes}
    # sources move right, next to their first reader (a disturbance input next to the plant)
    for n in nodes:
        if not preds[n.key] and succs[n.key] and pinned[n.key] != "first":
            layer[n.key] = max(layer[n.key], min(layer[s] for s in succs[n.key]) - 1)
    last = max(layer.values(), default=0)
    for n in nodes:
        if pinned[n.key] == "last":
            layer[n.key] = last
        elif pinned[n.key] == "first":
            layer[n.key] = 0
    return layer


# --- 3. ordering ------------------------------------------------------------------------------

@dataclass
class _Item:
    """A node or a dummy (a wire passing a column) in one layer."""

    key: str
    layer: int
    h: float
    dummy: bool = False
    node: NodeSpec | None = None


@dataclass
class _Link:
    """An edge piece between adjacent layers: upper item/port offset to lower item/port offset."""

    a: str
    a_dy: float
    b: str
    b_dy: float
    edge: int


def _port_dy(node: NodeSpec | None, name: str, side: str) -> float:
    if node is None:
        return 0.0
    ports = node.inputs if side == "in" else node.outputs
    for p in ports:
        if p.name == name:
            return p.dy
    raise KeyError(name)


def _port_frac(node: NodeSpec | None, name: str, side: str) -> float:
    if node is None:
        return 0.5
    return _port_dy(node, name, side) / max(node.h, EPS)


def _count_crossings(upper: list[str], lower: list[str], links: list[_Link], frac) -> int:
    pos_u = {k: i for i, k in enumerate(upper)}
    pos_l = {k: i for i, k in enumerate(lower)}
    segs = sorted((pos_u[l.a] + frac(l.a, l, "a"), pos_l[l.b] + frac(l.b, l, "b")) for l in links
                  if l.a in pos_u and l.b in pos_l)
    n = 0
    for i in range(len(segs)):
        for j in range(i + 1, len(segs)):
            if (segs[i][0] - segs[j][0]) * (segs[i][1] - segs[j][1]) < 0:
                n += 1
    return n


# --- 4. vertical positions ---------------------------------------------------------------------

def _isotonic(targets: list[float], weights: list[float]) -> list[float]:
    """Pool-adjacent-violators: the non-decreasing sequence nearest the targets (weighted)."""
    blocks: list[list[float]] = []  # [value, weight, count]
    for t, w in zip(targets, weights):
        blocks.append([t, w, 1])
        while len(blocks) > 1 and blocks[-2][0] > blocks[-1][0]:
            v2, w2, c2 = blocks.pop()
            v1, w1, c1 = blocks.pop()
            blocks.append([(v1 * w1 + v2 * w2) / (w1 + w2), w1 + w2, c1 + c2])
    out = []
    for v, _, c in blocks:
        out += [v] * c
    return out


def _place_column(items: list[_Item], desired: dict[str, float | None], current: dict[str, float]) -> None:
    """y of each item (top), in order, at least NODE_GAP apart, as near as possible to its desired y."""
    offsets, acc = [], 0.0
    for k, it in enumerate(items):
        offsets.append(acc)
        gap = DUMMY_GAP if it.dummy or (k + 1 < len(items) and items[k + 1].dummy) else NODE_GAP
        acc += it.h + gap
    targets, weights = [], []
    for it, off in zip(items, offsets):
        d = desired.get(it.key)
        w = 1.0 if d is not None else 1e-3
        d = current[it.key] if d is None else d
        targets.append(d - off)
        weights.append(w * (0.5 if it.dummy else 1.0))
    z = _isotonic(targets, weights)
    for it, off, zz in zip(items, offsets, z):
        current[it.key] = zz + off


# --- the whole layout --------------------------------------------------------------------------

@dataclass
class _Graph:
    """The layout's working state: nodes (a sum fed back from below gets its bottom input), edges,
    feedback edges, layers, and the items and links of the layered graph."""

    nodes: list[NodeSpec]
    edges: list[EdgeSpec]
    back: set[int]
    bottom: set[str]                       # nodes whose feedback input enters from below
    by_key: dict[str, NodeSpec]
    layer: dict[str, int]
    n_layers: int
    rank: dict[str, int]                   # file order
    items: dict[str, _Item] = field(default_factory=dict)
    links: list[list[_Link]] = field(default_factory=list)  # links[l]: between layer l-1 and l
    chains: dict[int, list[str]] = field(default_factory=dict)  # forward edge -> its items, dummies included

    def frac(self, key, link, end):
        it = self.items[key]
        if it.dummy:
            return 0.5
        name = self.edges[link.edge].src_port if end == "a" else self.edges[link.edge].dst_port
        return _port_frac(it.node, name, "out" if end == "a" else "in")

    def port_y(self, y: dict, key: str, name: str, side: str) -> float:
        return y[key] + _port_dy(self.by_key[key], name, side)

    def enters_bottom(self, e: EdgeSpec) -> bool:
        n = self.by_key[e.dst]
        return e.dst in self.bottom and n.inputs[[p.name for p in n.inputs].index(e.dst_port)].side == "bottom"


def layout(nodes: list[NodeSpec], edges: list[EdgeSpec], *, top: float = MARGIN) -> Layout:
    """Place the nodes and route the edges; see the module docstring for the method."""
    g = _graph(nodes, edges)
    columns, crossings = _order(g, _columns(g))
    y = _heights(g, columns, top)
    blocks_bottom = max((y[n.key] + n.h for n in g.nodes), default=top)
    lane_of = _lanes(g, blocks_bottom)
    gaps, plan = _wire_plan(g, y, lane_of)
    boxes, right_edge, track_crossings = _place(g, columns, gaps, y)
    routes = _routes(g, boxes, gaps, plan)
    height = max([blocks_bottom] + list(lane_of.values())) + MARGIN
    return Layout(boxes, routes, _junctions(routes), right_edge + MARGIN, height, dict(g.layer),
                  [edges[k] for k in sorted(g.back)], sorted(lane_of.values()), track_crossings + crossings)


def _graph(nodes: list[NodeSpec], edges: list[EdgeSpec]) -> _Graph:
    """Steps 1 and 2: feedback edges and layers; a sum fed back once gets its input from below."""
    back = feedback_edges(nodes, edges)
    bottom: set[str] = set()
    nodes = list(nodes)
    for i, n in enumerate(nodes):
        fb_ports = [edges[k].dst_port for k in back if edges[k].dst == n.key]
        if len(fb_ports) == 1 and fb_ports[0] in n.alt_inputs:
            nodes[i] = NodeSpec(n.key, n.w, n.h, n.alt_inputs[fb_ports[0]], n.outputs, n.body, n.pin)
            bottom.add(n.key)
    layer = assign_layers(nodes, edges, back)
    return _Graph(nodes, edges, back, bottom, {n.key: n for n in nodes}, layer, max(layer.values(), default=0) + 1,
                  {n.key: k for k, n in enumerate(nodes)})


def _columns(g: _Graph) -> list[list[_Item]]:
    """Items per layer, with dummies for long forward edges; fills g.items, g.links, g.chains."""
    columns: list[list[_Item]] = [[] for _ in range(g.n_layers)]
    g.links = [[] for _ in range(g.n_layers)]
    for n in g.nodes:
        it = _Item(n.key, g.layer[n.key], n.h, node=n)
        columns[g.layer[n.key]].append(it)
        g.items[n.key] = it
    for k, e in enumerate(g.edges):
        if k in g.back:
            continue
        la, lb = g.layer[e.src], g.layer[e.dst]
        chain = [e.src]
        for l in range(la + 1, lb):
            d = _Item(f"\0{k}:{l}", l, 0.0, dummy=True)
            columns[l].append(d)
            g.items[d.key] = d
            chain.append(d.key)
        chain.append(e.dst)
        g.chains[k] = chain
        for a, b in zip(chain, chain[1:]):
            a_dy = _port_dy(g.by_key.get(a), e.src_port, "out") if a == e.src else 0.0
            b_dy = _port_dy(g.by_key.get(b), e.dst_port, "in") if b == e.dst else 0.0
            g.links[g.layer[e.dst] if b == e.dst else g.items[b].layer].append(_Link(a, a_dy, b, b_dy, k))
    return columns


def _order(g: _Graph, columns: list[list[_Item]]) -> tuple[list[list[_Item]], int]:
    """Step 3: the order within each layer (file order first, then barycentre sweeps, the order
    with the fewest crossings kept); returns the columns in that order and its crossings."""
    edges, bottom, n_layers, links, rank = g.edges, g.bottom, g.n_layers, g.links, g.rank
    order = [[it.key for it in col] for col in columns]
    for l in range(n_layers):  # dummies after their source's position
        order[l].sort(key=lambda key: (key in bottom, rank.get(key, rank.get(edges[int(key[1:].split(":")[0])].src, 0)
                                                             + 0.5 if key.startswith("\0") else 0)))

    def total_crossings(o):
        return sum(_count_crossings(o[l - 1], o[l], links[l], g.frac) for l in range(1, n_layers))

    best, best_c = [list(c) for c in order], total_crossings(order)
    for sweep in range(SWEEPS):
        down = sweep % 2 == 0
        rng = range(1, n_layers) if down else range(n_layers - 2, -1, -1)
        for l in rng:
            ref = order[l - 1] if down else order[l + 1]
            pos = {k: i for i, k in enumerate(ref)}
            bary = {}
            for key in order[l]:
                vals = []
                for lk in (links[l] if down else links[l + 1]):
                    if down and lk.b == key and lk.a in pos:
                        vals.append(pos[lk.a] + g.frac(lk.a, lk, "a"))
                    elif not down and lk.a == key and lk.b in pos:
                        vals.append(pos[lk.b] + g.frac(lk.b, lk, "b"))
                bary[key] = sum(vals) / len(vals) if vals else None
            cur = {k: i for i, k in enumerate(order[l])}
            order[l].sort(key=lambda k: (k in bottom, bary[k] if bary[k] is not None else cur[k]))
        c = total_crossings(order)
        if c < best_c:
            best, best_c = [list(o) for o in order], c
    return [[g.items[k] for k in o] for o in best], best_c


def _heights(g: _Graph, columns: list[list[_Item]], top: float) -> dict[str, float]:
    """Step 4: each item's top, aligned with the ports it connects to (alternating sweeps)."""
    y = {}
    for col in columns:
        acc = 0.0
        for it in col:
            y[it.key] = acc
            acc += it.h + NODE_GAP
    in_links: dict[str, list[_Link]] = {}
    out_links: dict[str, list[_Link]] = {}
    for l in range(g.n_layers):
        for lk in g.links[l]:
            in_links.setdefault(lk.b, []).append(lk)
            out_links.setdefault(lk.a, []).append(lk)
    for rnd in range(ALIGN_ROUNDS):
        down = rnd % 2 == 0 or rnd == ALIGN_ROUNDS - 1
        rng = range(g.n_layers) if down else range(g.n_layers - 1, -1, -1)
        for l in rng:
            desired: dict[str, float | None] = {}
            for it in columns[l]:
                ds = []
                if down or rnd < 2:
                    ds += [y[lk.a] + lk.a_dy - lk.b_dy for lk in in_links.get(it.key, [])]
                if not down or rnd < 2:
                    ds += [y[lk.b] + lk.b_dy - lk.a_dy for lk in out_links.get(it.key, [])]
                if not ds:
                    ds = [y[lk.a] + lk.a_dy - lk.b_dy for lk in in_links.get(it.key, [])] + \
                         [y[lk.b] + lk.b_dy - lk.a_dy for lk in out_links.get(it.key, [])]
                ds.sort()
                desired[it.key] = ds[len(ds) // 2] if len(ds) % 2 else (ds[len(ds) // 2 - 1] + ds[len(ds) // 2]) / 2 \
                    if ds else None
            _place_column(columns[l], desired, y)
    y_min = min(y.values(), default=0.0)
    return {k: v + top - y_min for k, v in y.items()}


def _lanes(g: _Graph, blocks_bottom: float) -> dict[tuple[str, str], float]:
    """The height of each feedback net's lane below the blocks: one per source port, short spans above long ones."""
    fb_nets: dict[tuple[str, str], list[int]] = {}
    for k in sorted(g.back):
        fb_nets.setdefault((g.edges[k].src, g.edges[k].src_port), []).append(k)
    spans = {net: g.layer[net[0]] - min(g.layer[g.edges[k].dst] for k in ks) for net, ks in fb_nets.items()}
    return {net: blocks_bottom + LANE_CLEARANCE + i * LANE_SPACING
            for i, net in enumerate(sorted(fb_nets, key=lambda n: (spans[n], g.rank[n[0]])))}


def _wire_plan(g: _Graph, y: dict, lane_of: dict) -> tuple[list[dict[tuple, _Track]], dict[int, list]]:
    """Step 5: the tracks of each gap (gap i lies left of column i; the last right of the last
    column) and each edge's way through them, described symbolically."""
    gaps: list[dict[tuple, _Track]] = [dict() for _ in range(g.n_layers + 1)]

    def track(gap, key) -> _Track:
        t = gaps[gap].get(key)
        if t is None:
            t = gaps[gap][key] = _Track(key)
        return t

    plan: dict[int, list] = {}
    for k, e in enumerate(g.edges):
        net = ("net", e.src, e.src_port)
        ys = g.port_y(y, e.src, e.src_port, "out")
        g0 = g.layer[e.src] + 1
        if k in g.back:
            lane = lane_of[(e.src, e.src_port)]
            t0 = track(g0, net)
            t0.add(ys, "left")
            t0.add(lane, "left")  # the lane leaves the trunk's foot to the left
            gd = g.layer[e.dst]
            if g.enters_bottom(e):
                plan[k] = [("fb_bottom", g0, lane)]
            else:
                yt = g.port_y(y, e.dst, e.dst_port, "in")
                t1 = track(gd, ("fbin", e.src, e.src_port, gd))
                t1.add(lane, "right")  # the lane arrives from the right
                t1.add(yt, "right")
                plan[k] = [("fb", g0, lane, gd, yt)]
            continue
        chain = g.chains[k]
        pts_y = [ys] + [y[c] for c in chain[1:-1]] + [g.port_y(y, e.dst, e.dst_port, "in")]
        segs = []
        for j in range(len(chain) - 1):
            gap = g.layer[e.src] + 1 + j
            ya, yb = pts_y[j], pts_y[j + 1]
            key = net if j == 0 else ("edge", k, gap)
            if abs(ya - yb) < 0.5 and j > 0:
                segs.append((gap, None, ya, yb))
                continue
            t = track(gap, key)
            t.add(ya, "left")
            t.add(yb, "right")
            segs.append((gap, key, ya, yb))
        plan[k] = [("fw", segs)]
    # straight trunks: a net whose only piece in its first gap is level needs no track
    for gap in gaps:
        for key, t in list(gap.items()):
            if t.hi - t.lo < 0.5 and all(s in ("left", "right") for _, s in t.stubs):
                del gap[key]
    return gaps, plan


def _place(g: _Graph, columns: list[list[_Item]], gaps: list[dict], y: dict) -> tuple[dict, float, int]:
    """Tracks ordered in each gap, the gaps' widths, the columns' x and the tracks' x: (boxes,
    right edge, crossings of the tracks)."""
    crossings = 0
    widths = []
    for k in range(g.n_layers + 1):
        ordered = _order_tracks(list(gaps[k].values()))
        crossings += _crossings_in_gap(ordered)
        gaps[k] = {t.key: t for t in ordered}
        widths.append(LAYER_GAP_MIN + max(0, len(ordered) - 1) * TRACK_SPACING)
    col_w = [max((it.node.w for it in col if it.node), default=0.0) for col in columns]
    xs, x = [], MARGIN + widths[0]
    for l in range(g.n_layers):
        xs.append(x)
        x += col_w[l] + widths[l + 1]
    gap_left = [MARGIN] + [xs[l] + col_w[l] for l in range(g.n_layers)]
    for k in range(g.n_layers + 1):
        ts = list(gaps[k].values())
        span = (len(ts) - 1) * TRACK_SPACING
        mid = gap_left[k] + widths[k] / 2
        for i, t in enumerate(ts):
            t.x = mid - span / 2 + i * TRACK_SPACING
    boxes = {}
    for n in g.nodes:
        l = g.layer[n.key]
        bx = xs[l] + (col_w[l] - n.w) / 2  # centred in its column
        body = None if n.body is None else (bx + n.body[0], y[n.key] + n.body[1], n.body[2], n.body[3])
        boxes[n.key] = Box(n.key, bx, y[n.key], n.w, n.h, {p.name: p for p in n.inputs},
                           {p.name: p for p in n.outputs}, l, body)
    return boxes, x, crossings


def _routes(g: _Graph, boxes: dict, gaps: list[dict], plan: dict[int, list]) -> list[Route]:
    """Each edge's points, from its plan and the tracks' x."""
    def gx(gap, key):
        t = gaps[gap].get(key)
        return t.x if t is not None else None

    routes = []
    for k, e in enumerate(g.edges):
        sx, sy = boxes[e.src].port(e.src_port, "out")
        dxp, dyp = boxes[e.dst].port(e.dst_port, "in")
        pts = [(sx, sy)]
        step = plan[k][0]
        if step[0] == "fw":
            for (gap, key, ya, yb) in step[1]:
                tx = gx(gap, key) if key is not None else None
                if tx is None:
                    continue  # level: the next point carries on at the same height
                pts += [(tx, ya), (tx, yb)]
            pts.append((dxp, dyp))
        elif step[0] == "fb":
            _, g0, lane, gd, yt = step
            t0x = gx(g0, ("net", e.src, e.src_port))
            t1x = gx(gd, ("fbin", e.src, e.src_port, gd))
            pts += [(t0x, sy), (t0x, lane), (t1x, lane), (t1x, dyp), (dxp, dyp)]
        else:  # into the bottom of a sum
            _, g0, lane = step
            t0x = gx(g0, ("net", e.src, e.src_port))
            pts += [(t0x, sy), (t0x, lane), (dxp, lane), (dxp, dyp)]
        routes.append(Route(e, _simplify(pts), k in g.back))
    return routes
