"""Algebraic loops: the graph of what one evaluation passes on, and E201 for each cycle in it.

Both the planner (gflow.plan, on a checked diagram) and the checker (gflow.check, on the
valid part of a diagram that has other mistakes) build a feedthrough graph with
`feedthrough_graph` and report its loops with `report_algebraic_loops`.
"""

from __future__ import annotations

from typing import Iterable, Sequence

import networkx as nx

from .errors import DiagnosticSink, Pos

Link = tuple[int, int, str, str, Pos]  # (source node, destination node, 'src.port', 'dst.port', wire position)


def feedthrough_graph(names: Sequence[str], links: Iterable[Link]) -> nx.DiGraph:
    """The graph of what one evaluation passes on: node k is the block names[k] (in file order), an
    edge src -> dst a wire into a block with direct feedthrough ('src.port', 'dst.port', wire pos)."""
    ft = nx.DiGraph()
    for k, name in enumerate(names):  # integer nodes: networkx's cycle search then does not depend on hashing
        ft.add_node(k, name=name)
    for src, dst, src_port, dst_port, pos in links:
        ft.add_edge(src, dst, src=src_port, dst=dst_port, pos=pos)
    return ft


def report_algebraic_loops(ft: nx.DiGraph, sink: DiagnosticSink) -> int:
    """E201 once for each algebraic loop (a cycle of a feedthrough graph's strongly connected part);
    returns how many were reported."""
    loops = [c for c in nx.strongly_connected_components(ft) if len(c) > 1 or ft.has_edge(*(list(c) * 2))]
    for comp in sorted(loops, key=min):
        _report_loop(ft.subgraph(comp), sink)
    return len(loops)


def _report_loop(sub: nx.DiGraph, sink: DiagnosticSink) -> None:
    cycle = next(nx.simple_cycles(sub))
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
