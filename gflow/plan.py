"""The execution plan: the block graph, feedthrough order, algebraic loops, state layout.

build_plan turns a CheckedDiagram into an ExecutionPlan; the hot path is compiled from it
once by gflow.compile. The algebraic-loop search is gflow.loops, which the checker also runs.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from .block import MAJOR, BlockInfo
from .check import CheckedDiagram
from .errors import DiagnosticSink
from .loops import (AlgebraicLoop, feedthrough_graph, order_blocks, refuse_vector_cuts, report_algebraic_loops,
                    warn_solved_loops)


@dataclass
class ExecutionPlan:
    checked: CheckedDiagram
    order: list[int]                         # output evaluation order (feedthrough respected)
    x_slices: dict[int, tuple[int, int]]     # continuous state of each stateful continuous block
    z_slices: dict[int, tuple[int, int]]     # discrete state of sampled and MAJOR blocks
    n_x: int
    n_z: int
    rates: list[tuple[float, float]]         # distinct (period, offset), fastest first
    rate_blocks: dict[tuple[float, float], list[int]]
    major: list[int]                         # blocks updated once per accepted step
    signal_index: dict[tuple[int, int], int] = field(default_factory=dict)
    m_slices: dict[int, tuple[int, int]] = field(default_factory=dict)  # modes of continuous blocks
    n_m: int = 0
    # stateless blocks fed only by sampled signals (or by such blocks): constant between the hits of
    # these rates, so computed at those hits and held, as Simulink's inherited sample times
    inherited: dict[int, frozenset] = field(default_factory=dict)
    # algebraic loops solved at each evaluation (algebraic_loops: solve or warn), each where its first block
    # stands in `order`; loop_of: block -> its loop. A system with one has no C form (gflow.native).
    algebraic_loops: list[AlgebraicLoop] = field(default_factory=list)
    loop_of: dict[int, AlgebraicLoop] = field(default_factory=dict)

    @property
    def graph(self):
        """Every wire, atom -> atom, as a networkx MultiDiGraph (built when asked, so that a run does
        not import networkx)."""
        import networkx as nx
        g = nx.MultiDiGraph()
        atoms = self.checked.atoms
        for i, a in enumerate(atoms):
            g.add_node(i, name=a.info.name)
        for i, a in enumerate(atoms):
            for k, drv in enumerate(a.drivers):
                if drv is not None:
                    g.add_edge(drv[0], i, src_port=drv[1], dst_port=k, pos=a.wire_pos[k])
        return g

    @property
    def atoms(self) -> list[BlockInfo]:
        return [a.info for a in self.checked.atoms]

    def kind(self, i: int) -> str:
        t = self.checked.atoms[i].info.timing
        return "continuous" if t is None else "major" if t == MAJOR else "discrete"

    def sizes(self) -> str:
        """'5 blocks, 4 continuous states, 0 discrete states' (', 1 algebraic loop solved (err -> k -> err)'
        where there are some), in the singular where it is one."""
        def n(k: int, what: str) -> str:
            return f"{k} {what}" + ("" if k == 1 else "s")
        loops = ""
        if self.algebraic_loops:
            more = "; ..." if len(self.algebraic_loops) > 3 else ""
            shown = "; ".join(lp.text() for lp in self.algebraic_loops[:3]) + more
            loops = f", {n(len(self.algebraic_loops), 'algebraic loop')} solved ({shown})"
        return (f"{n(len(self.checked.atoms), 'block')}, {n(self.n_x, 'continuous state')}, "
                f"{n(self.n_z, 'discrete state')}{loops}")

    def describe(self) -> str:
        """A human-readable listing of the plan (for `gflow check --plan`)."""
        atoms = self.checked.atoms
        lines = [self.sizes()]
        if self.rates:
            lines.append("rates: " + ", ".join(f"{T:g} s" + (f" (offset {o:g})" if o else "")
                                                for T, o in self.rates))
        lines.append("evaluation order:")
        for k, i in enumerate(self.order):
            info = atoms[i].info
            extra = []
            if i in self.x_slices:
                a, b = self.x_slices[i]
                extra.append(f"x[{a}:{b}]")
            if i in self.z_slices:
                a, b = self.z_slices[i]
                extra.append(f"z[{a}:{b}]")
            if i in self.m_slices:
                a, b = self.m_slices[i]
                extra.append(f"modes m[{a}:{b}] (set after each accepted step)")
            t = info.timing
            if i in self.inherited:
                extra.append("at the hits of its inputs (" + ", ".join(f"{r[0]:g} s" for r in sorted(self.inherited[i]))
                             + "), held between")
            else:
                extra.append("continuous" if t is None else "each step" if t == MAJOR else f"every {t[0]:g} s")
            extra.append("feedthrough" if info.feedthrough else "no feedthrough")
            lines.append(f"  {k + 1:3d}. {info.name} ({info.block.type_name}): " + ", ".join(extra))
        for lp in self.algebraic_loops:
            lines.append(f"{lp.describe()}: solved by Newton's method at each evaluation")
        return "\n".join(lines)


def build_plan(checked: CheckedDiagram, sink: DiagnosticSink | None = None) -> ExecutionPlan | None:
    """Order the blocks, find algebraic loops, lay out the states; raise or report on a loop."""
    own = sink is None
    sink = sink or DiagnosticSink()
    atoms = checked.atoms
    links, edges = [], []
    for i, a in enumerate(atoms):
        for k, drv in enumerate(a.drivers):
            if drv is None:
                continue
            src, out = drv
            if a.info.feedthrough:
                edges.append((src, out, i))
                links.append((src, i, f"{atoms[src].info.name}.{atoms[src].info.outputs[out].name}",
                              f"{a.info.name}.{a.info.inputs[k].name}", a.wire_pos[k]))
    ft = feedthrough_graph([a.info.name for a in atoms], links)
    how = checked.settings.algebraic_loops
    if how == "error":
        report_algebraic_loops(ft, sink)
    if own:
        sink.raise_if_errors()
    if sink.has_errors:
        return None
    # stable topological order: among ready blocks, keep the file's order; a loop where its first block stands
    items = order_blocks(range(len(atoms)), edges, lambda i: atoms[i].info.name,
                         lambda i, j: f"{atoms[i].info.name}.{atoms[i].info.outputs[j].name}")
    loops = [it for it in items if isinstance(it, AlgebraicLoop)]
    order = [j for it in items for j in (it.blocks if isinstance(it, AlgebraicLoop) else (it,))]
    if how == "warn":
        warn_solved_loops(ft, loops, sink)
    refuse_vector_cuts(ft, loops, lambda i: atoms[i].info.block.vector_valued(atoms[i].info.params), sink)
    if own:
        sink.raise_if_errors()
    if sink.has_errors:
        return None
    x_slices, z_slices = {}, {}
    n_x = n_z = 0
    rate_blocks: dict[tuple[float, float], list[int]] = {}
    major = []
    for i, a in enumerate(atoms):
        info = a.info
        if info.timing is None:
            if info.n_states:
                x_slices[i] = (n_x, n_x + info.n_states)
                n_x += info.n_states
        else:
            if info.n_states:
                z_slices[i] = (n_z, n_z + info.n_states)
                n_z += info.n_states
            if info.timing == MAJOR:
                major.append(i)
            else:
                rate_blocks.setdefault(info.timing, []).append(i)
    rates = sorted(rate_blocks, key=lambda r: (r[0], r[1]))
    plan = ExecutionPlan(checked, order, x_slices, z_slices, n_x, n_z, rates, rate_blocks, major)
    plan.algebraic_loops = loops
    plan.loop_of = {i: lp for lp in loops for i in lp.blocks}
    for i, a in enumerate(atoms):
        if a.info.n_modes:
            plan.m_slices[i] = (plan.n_m, plan.n_m + a.info.n_modes)
            plan.n_m += a.info.n_modes
    plan.inherited = inherited_rates(plan)
    idx = 0
    for i, a in enumerate(atoms):
        for j in range(len(a.info.outputs)):
            plan.signal_index[(i, j)] = idx
            idx += 1
    return plan


def inherited_rates(plan: ExecutionPlan) -> dict[int, frozenset]:
    """The stateless continuous blocks whose inputs are all sampled (directly or through such
    blocks), with the rates whose hits change them. Their outputs only change at those hits,
    so the compiled code computes them there and holds them, instead of at every evaluation
    (a calibration table behind a zero-order hold). Blocks whose output reads t itself
    (Block.reads_time) are not held."""
    atoms = plan.checked.atoms
    out: dict[int, frozenset] = {}
    for i in plan.order:
        a = atoms[i]
        info = a.info
        if (info.timing is not None or info.n_states or info.n_modes or not a.drivers or not info.outputs
                or not info.feedthrough or info.block.reads_time):
            continue
        rates: set = set()
        for d in a.drivers:
            if d is None:
                break
            j = d[0]
            tj = atoms[j].info.timing
            if j in out:
                rates |= out[j]
            elif tj is not None and tj != MAJOR:
                rates.add(tj)
            else:
                break
        else:
            out[i] = frozenset(rates)
    return out
