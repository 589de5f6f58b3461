"""Algebraic loops: the graph of what one evaluation passes on, its loops, their cuts, and E201.

Both the planner (gflow.plan, on a checked diagram) and the checker (gflow.check, on the
valid part of a diagram that has other mistakes) build a feedthrough graph with
`feedthrough_graph`. Under `algebraic_loops: error` they report its loops with
`report_algebraic_loops`; otherwise the planner orders the blocks with `order_blocks`, each
loop (a strongly connected set of direct-feedthrough blocks) becoming an `AlgebraicLoop`: a
smallest set of its signals (the cut) whose values, taken as unknowns, let its blocks be
evaluated in order, and that order; gflow.algebraic solves for the cut values by Newton.
Without a loop the order is `stable_order`'s. The graph is a plain edge list: networkx is
imported only for a diagram that has a loop, so a run of one without does not import it.
"""

from __future__ import annotations

import heapq
import itertools
from dataclasses import dataclass
from typing import Iterable, Sequence

from .errors import DiagnosticSink, Pos

Link = tuple[int, int, str, str, Pos]  # (source node, destination node, 'src.port', 'dst.port', wire position)
Edge = tuple[int, int, int]  # (source block, its output port, destination block): a wire into a feedthrough input
CUT_WORK = 1_000_000  # the exhaustive cut search's budget: candidates tried times the loop's blocks and wires
PRUNE = 64  # a greedy cut of at most this many signals is pruned, one signal at a time


@dataclass(frozen=True)
class AlgebraicLoop:
    """A strongly connected set of direct-feedthrough blocks: evaluated in `blocks` order with the
    `cut` signals (block, output port) taken as unknowns, then solved for them (gflow.algebraic)."""

    blocks: tuple[int, ...]
    cut: tuple[tuple[int, int], ...]
    edges: tuple[Edge, ...]          # the wires inside the loop
    names: tuple[str, ...]           # the blocks' names, in `blocks` order
    cut_names: tuple[str, ...]       # 'block.port' of each cut signal

    @property
    def key(self) -> tuple:
        """What identifies the loop to its solver (a literal of the generated code)."""
        return (self.blocks, self.cut)

    def text(self) -> str:
        """'err -> k -> err' for a loop that is one cycle, else its blocks '{a, b, c}'."""
        if len(self.edges) == len(self.blocks) and len({(s, d) for s, _, d in self.edges}) == len(self.blocks):
            return " -> ".join(self.names + self.names[:1])
        return "{" + ", ".join(self.names) + "}"

    def describe(self) -> str:
        return f"algebraic loop {self.text()}, cut at {', '.join(self.cut_names)}"


def order_blocks(nodes: Iterable[int], edges: Iterable[Edge], name, port_name) -> list:
    """The nodes in evaluation order, file order among the ready ones: ints, and an AlgebraicLoop in
    place of each strongly connected set (where its first block would stand). name(i) and
    port_name(i, j) say what a loop's descriptions print."""
    nodes, edges = sorted(nodes), list(edges)
    plain = _kahn(nodes, [(s, d) for s, _, d in edges])
    if len(plain) == len(nodes):
        return plain
    import networkx as nx
    g = nx.DiGraph()
    g.add_nodes_from(nodes)
    inside = [e for e in edges if e[0] in g and e[2] in g]
    g.add_edges_from((s, d) for s, _, d in inside)
    cond = nx.condensation(g)
    out: list = []
    for c in nx.lexicographical_topological_sort(cond, key=lambda c: min(cond.nodes[c]["members"])):
        members = cond.nodes[c]["members"]
        if len(members) == 1 and not any(g.has_edge(m, m) for m in members):
            out.extend(members)
            continue
        own = tuple(sorted(e for e in inside if e[0] in members and e[2] in members))
        cut, order = _cut(sorted(members), own)
        out.append(AlgebraicLoop(tuple(order), tuple(cut), own, tuple(name(i) for i in order),
                                 tuple(port_name(i, j) for i, j in cut)))
    return out


def _kahn(nodes: list[int], pairs) -> list[int]:
    """A topological order of nodes over the (src, dst) pairs among them, the first in file order
    among the ready ones (Kahn's algorithm with a heap); the nodes on or behind a cycle left out."""
    succ: dict[int, list[int]] = {k: [] for k in nodes}
    indegree = dict.fromkeys(nodes, 0)
    for src, dst in pairs:
        if src in succ and dst in succ:
            succ[src].append(dst)
            indegree[dst] += 1
    ready = [k for k, d in indegree.items() if d == 0]
    heapq.heapify(ready)
    order = []
    while ready:
        k = heapq.heappop(ready)
        order.append(k)
        for j in succ[k]:
            indegree[j] -= 1
            if indegree[j] == 0:
                heapq.heappush(ready, j)
    return order


def _order_without(members: list[int], edges: tuple[Edge, ...], cut) -> list[int] | None:
    """The members in order with the cut signals' wires left out, or None when a cycle is left."""
    order = _kahn(members, [(s, d) for s, p, d in edges if (s, p) not in cut])
    return order if len(order) == len(members) else None


def _cut(members: list[int], edges: tuple[Edge, ...]) -> tuple[list[tuple[int, int]], list[int]]:
    """A smallest set of signals that opens every cycle (among those, the one whose order is nearest the
    file's), tried exhaustively, smallest first, while the work stays under CUT_WORK; past that the
    signals of a depth-first search's back edges, pruned (a loop of thousands of blocks stays linear)."""
    signals = sorted({(s, p) for s, p, _ in edges})
    budget = CUT_WORK // (len(members) + len(edges))
    tried = 0
    for k in range(1, len(signals) + 1):
        best = None
        for cut in itertools.combinations(signals, k):
            tried += 1
            if tried > budget:
                return _greedy_cut(members, edges)
            order = _order_without(members, edges, set(cut))
            if order is not None and (best is None or order < best[1]):
                best = (list(cut), order)
        if best is not None:
            return best
    return _greedy_cut(members, edges)


def _greedy_cut(members: list[int], edges: tuple[Edge, ...]) -> tuple[list[tuple[int, int]], list[int]]:
    """The signals of the back edges of a depth-first search from the first blocks (removing them leaves
    no cycle), then each one the others make needless put back (while there are at most PRUNE of them)."""
    out: dict[int, list] = {m: [] for m in members}
    for s, p, d in edges:
        out[s].append((d, (s, p)))
    state = dict.fromkeys(members, 0)  # 0: not seen, 1: on the search's path, 2: done
    cut: set = set()
    for root in members:
        if state[root]:
            continue
        state[root] = 1
        stack = [(root, iter(out[root]))]
        while stack:
            node, it = stack[-1]
            for d, sig in it:
                if state[d] == 1:
                    cut.add(sig)  # a back edge: it closes a cycle
                elif state[d] == 0:
                    state[d] = 1
                    stack.append((d, iter(out[d])))
                    break
            else:
                state[node] = 2
                stack.pop()
    if len(cut) <= PRUNE:
        for sig in sorted(cut):
            if _order_without(members, edges, cut - {sig}) is not None:
                cut.discard(sig)
    return sorted(cut), _order_without(members, edges, cut)


@dataclass
class FeedthroughGraph:
    """Node k is the block names[k] (in file order); edges[(src, dst)] = ('src.port', 'dst.port', pos)
    of a wire into a block with direct feedthrough (the last such wire from src to dst)."""
    names: list[str]
    edges: dict[tuple[int, int], tuple[str, str, Pos]]


def feedthrough_graph(names: Sequence[str], links: Iterable[Link]) -> FeedthroughGraph:
    """The graph of what one evaluation passes on (FeedthroughGraph)."""
    edges = {}
    for src, dst, src_port, dst_port, pos in links:
        edges[(src, dst)] = (src_port, dst_port, pos)
    return FeedthroughGraph(list(names), edges)


def stable_order(ft: FeedthroughGraph) -> list[int]:
    """A topological order that, among the blocks ready, takes the first in file order (Kahn's
    algorithm with a heap); the blocks on or behind a cycle are left out."""
    return _kahn(list(range(len(ft.names))), ft.edges)


def report_algebraic_loops(ft: FeedthroughGraph, sink: DiagnosticSink) -> int:
    """E201 once for each algebraic loop (a cycle of a feedthrough graph's strongly connected part);
    returns how many were reported."""
    if len(stable_order(ft)) == len(ft.names):
        return 0
    import networkx as nx
    g = nx.DiGraph()
    for k, name in enumerate(ft.names):  # integer nodes: networkx's cycle search then does not depend on hashing
        g.add_node(k, name=name)
    for (src, dst), (src_port, dst_port, pos) in ft.edges.items():
        g.add_edge(src, dst, src=src_port, dst=dst_port, pos=pos)
    loops = [c for c in nx.strongly_connected_components(g) if len(c) > 1 or g.has_edge(*(list(c) * 2))]
    for comp in sorted(loops, key=min):
        sub = g.subgraph(comp)
        _report_loop(sub, next(nx.simple_cycles(sub)), sink)
    return len(loops)


def _report_loop(sub, cycle: list[int], sink: DiagnosticSink) -> None:
    """E201 for one cycle of the strongly connected subgraph sub (networkx)."""
    start = cycle.index(min(cycle))  # from its first block in file order, however it was found
    cycle = cycle[start:] + cycle[:start]
    names = [sub.nodes[i]["name"] for i in cycle]
    wires = []
    first_pos: Pos | None = None
    for k, i in enumerate(cycle):
        e = sub.edges[i, cycle[(k + 1) % len(cycle)]]
        wires.append(f"{e['src']} -> {e['dst']} (line {e['pos'].line})")
        if first_pos is None or (e["pos"].file, e["pos"].line) < (first_pos.file, first_pos.line):
            first_pos = e["pos"]
    sink.error(first_pos, "E201",
               "algebraic loop: " + " -> ".join(names + [names[0]]),
               why="every block on the cycle passes its input straight to its output "
                   "(direct feedthrough), so no block's output can be computed first",
               fix="put a unit_delay, an integrator or a strictly proper block on one of these wires: "
                   + "; ".join(wires))


def refuse_vector_cuts(ft: FeedthroughGraph, loops: Sequence[AlgebraicLoop], vector, sink: DiagnosticSink) -> None:
    """E202 for each loop cut at a signal that carries a vector (vector(i): block i outputs one), which
    the solver does not take: it starts from zeros, and a vector's size is its block's to know."""
    for lp in loops:
        vec = [n for (i, _), n in zip(lp.cut, lp.cut_names) if vector(i)]
        if vec:
            pos = min((ft.edges[s, d][2] for s, _, d in lp.edges), key=lambda p: (p.file, p.line, p.col))
            sink.error(pos, "E202", f"{lp.describe()}: {', '.join(vec)} carries a vector, which an algebraic loop's "
                       "solver does not take", why="the loop is solved for its cut signals, each a number",
                       fix="put a unit_delay, an integrator or a strictly proper block on the loop, or write the "
                           "vector's parts as separate blocks")


def warn_solved_loops(ft: FeedthroughGraph, loops: Sequence[AlgebraicLoop], sink: DiagnosticSink) -> None:
    """W201 for each loop that will be solved (algebraic_loops: warn), at the first of its wires in the file."""
    for lp in loops:
        pos = min((ft.edges[s, d][2] for s, _, d in lp.edges), key=lambda p: (p.file, p.line, p.col))
        sink.warning(pos, "W201", f"{lp.describe()}: solved by Newton's method at each evaluation",
                     why="every block on it passes its input straight to its output (direct feedthrough)",
                     fix="nothing, if it is meant; algebraic_loops: solve keeps only the run summary's note, "
                         "error refuses it; a unit_delay or an integrator on one of its wires opens it")
