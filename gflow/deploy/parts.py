"""The blocks of a deployed diagram, each as the kernel statements the chip runs at every tick.

Every block of the hardware variant becomes a Part: its output statements (y<j> from u<k>, x<k>,
t) and, for a block with state, its next-state statements (`dx<k>`: x<k> at the next tick):

- a block with a kernel and no state (sum, saturation, bias, a table lookup, the step
  reference, ...): its own arithmetic, the same statements the simulation runs;
- a continuous linear block (pid, lead_lag, transfer_function, ...): discretized at the tick
  (gflow.deploy.discretize) into discrete state-space statements;
- a sampled block at the tick: its kernel's output and update statements where it writes its
  arithmetic (KernelMethods: the sampled pid, limits and anti-windup included; unit_delay,
  discrete_integrator), else, when it is linear, its own discrete (A, B, C, D)
  (discrete_transfer_function, discrete_state_space);
- analog_in: u<k> is channel k's ADC count this tick; pwm_out: y1.. are the pins' duties;
  their `arithmetic(p, w)` (blocks/hardware.py).

What has no such form is a Refusal: the block, why, and how to fix it.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..codegen.form import FormError, Kernel, NotScalar, check
from ..errors import Pos
from ..iodecl import ANALOG_IN, NEXT_TICK, PWM_OUT
from ..samplegrid import SampleGrid
from . import discretize as dz


@dataclass
class Part:
    """One block as the chip computes it (the next-state statements run after every output statement
    of the tick and may read the block's own temporaries)."""

    atom: int
    name: str
    type_name: str
    kernel: Kernel            # output; derivative: the next state (dx<k> = x<k>[k+1])
    drivers: list             # (atom, output) per input
    n_out: int
    x0: list[float] = field(default_factory=list)
    feedthrough: bool = True
    adc: tuple[int, ...] = ()  # analog_in: its channels
    adc_offset: float = 0.0     # analog_in: counts added before scaling (0.5: decode: mid)
    pins: tuple[int, ...] = ()  # pwm_out: its pins
    summary: str | None = None

    @property
    def n_x(self) -> int:
        return len(self.x0)


@dataclass
class Refusal:
    """Why a block (or the diagram) cannot be deployed: a diagnostic's parts."""

    pos: Pos
    code: str
    what: str
    why: str
    fix: str


NO_C = "E460"      # a block with no C form
RATE = "E462"      # a block at another rate than the tick


def _param_pos(spec, name: str) -> Pos:
    v = spec.params.get(name)
    return getattr(v, "pos", spec.pos) if v is not None else spec.pos


def declared(info) -> dict:
    """The block's parameters by name (to name a slot by the parameter it holds)."""
    try:
        return {k: getattr(info.params, k) for k in (p.name for p in type(info.block).params)}
    except AttributeError:
        return {}


def _hardware(i: int, atom, T: float, w) -> Part | Refusal:
    info, b, p = atom.info, atom.info.block, atom.info.params
    decl = b.hardware_io(p)
    name, spec = info.name, atom.spec
    if decl.kind not in (ANALOG_IN, PWM_OUT) or not hasattr(b, "arithmetic"):
        return Refusal(spec.pos, NO_C, f"block '{name}' ({b.type_name}) cannot run on the chip",
                       f"the deployed model reads analog inputs and writes PWM pins; {decl.kind} is not among them",
                       "run it with --target hardware, or replace it with analog_in / pwm_out")
    if decl.actuation == NEXT_TICK:
        return Refusal(_param_pos(spec, "actuation"), NO_C, f"block '{name}' ({b.type_name}) has actuation: "
                       "next_tick", "on the chip the command is written in the tick that computes it",
                       "remove actuation: next_tick (same_tick, the default, is what the chip does)")
    if not SampleGrid(T).is_hit(info.timing[0]) or abs(info.timing[0] - T) > 1e-9 * T:
        return Refusal(_param_pos(spec, "sample_time"), RATE, f"hardware block '{name}' runs every "
                       f"{info.timing[0]:g} s, not at the tick of {T:g} s",
                       "the deployed model reads every input and writes every output at each tick",
                       f"give every hardware block sample_time: {T:g}")
    k = b.arithmetic(p, w)
    if decl.kind == ANALOG_IN:
        return Part(i, name, b.type_name, k, [], len(info.outputs), feedthrough=False,
                    adc=decl.channels, adc_offset=decl.offset)
    return Part(i, name, b.type_name, k, list(atom.drivers), len(info.outputs), pins=decl.channels)


def _no_c(atom, why: str, fix: str) -> Refusal:
    b = atom.info.block
    return Refusal(atom.spec.pos, NO_C, f"block '{atom.info.name}' ({b.type_name}) has no C form", why, fix)


def _stateful(i: int, atom, T: float, rate_hz: float, method: str, continuous: bool, w) -> Part | Refusal:
    info, b, p = atom.info, atom.info.block, atom.info.params
    if not continuous and not isinstance(info.timing, tuple):  # MAJOR: updated after each solver step
        return _no_c(atom, "its state is updated after each accepted solver step by a hand-written method "
                     "(a memory of the simulation's steps, not of ticks)",
                     "leave it in the simulation twin (hardware: entry), or replace it with a sampled block")
    if not continuous:
        period, offset = info.timing
        if abs(period - T) > 1e-9 * T or offset:
            return Refusal(_param_pos(atom.spec, "sample_time"), RATE, f"block '{info.name}' runs every {period:g} s"
                           + (f" from {offset:g} s" if offset else ""), f"the deployed model has one tick, {T:g} s",
                           f"give it sample_time: {T:g} (and no offset), or make it continuous")
    own = None if continuous or not hasattr(b, "arithmetic") else b.kernel(p, w)  # its output and update
    own = own.next_state_as_dx() if own is not None and own.update else None
    if own is not None:
        x0 = np.broadcast_to(np.asarray(info.x0, dtype=float), (info.n_states,)).tolist()
        return Part(i, info.name, b.type_name, own, list(atom.drivers), len(info.outputs), x0=x0,
                    feedthrough=bool(info.feedthrough),
                    summary=f"{info.name}: sampled, {info.n_states} state{'' if info.n_states == 1 else 's'}, "
                            f"its own statements at {dz.rate_text(rate_hz)}")
    if not getattr(b, "linear", False) or b.time_delay(p) is not None:
        return _no_c(atom, "its state is updated by a hand-written method (it is not a linear block)",
                     "leave it in the simulation twin (hardware: entry) or replace it with a linear block")
    try:
        d = dz.discretize(b, p, T, method) if continuous else dz.sampled(b, p, T)
    except dz.NotDiscretizable as e:
        return _no_c(atom, str(e), f"give it sample_time: {T:g} where it has a sampled form that keeps its limits "
                     "(pid), or put an unlimited block and a saturation after it")
    if d.C.shape[0] != len(info.outputs) or d.D.shape[1] != len(atom.drivers):
        return _no_c(atom, "its state-space form has other ports than the block (a vector signal)",
                     "split it into single-output blocks")
    x0 = np.broadcast_to(np.asarray(info.x0, dtype=float), (d.n_states,)).tolist() if d.n_states else []
    w.begin(info.name, {}, "discretized")  # its numbers are the discrete matrices', not its parameters
    return Part(i, info.name, b.type_name, d.kernel(w), list(atom.drivers), len(info.outputs), x0=x0,
                feedthrough=d.feedthrough, summary=dz.summary(info.name, d, rate_hz, continuous))


def part_of(i: int, atom, plan, T: float, rate_hz: float, method: str, w) -> Part | Refusal:
    """The Part of atom i of the plan, or why it has none."""
    info, b, p = atom.info, atom.info.block, atom.info.params
    w.begin(info.name, declared(info))
    stateful = not b.hardware and (i in plan.x_slices or i in plan.z_slices)
    try:
        if b.vector_valued(p):
            return _no_c(atom, "it carries a vector signal; the chip computes scalars",
                         "split it into blocks of one output each")
        if b.hardware:
            made = _hardware(i, atom, T, w)
        elif stateful:
            made = _stateful(i, atom, T, rate_hz, method, i in plan.x_slices, w)
        else:
            k = None if isinstance(info.timing, tuple) else b.kernel(p, w)  # sampled: its rate checked below
            if k is None and isinstance(info.timing, tuple) and getattr(b, "linear", False):
                made = _stateful(i, atom, T, rate_hz, method, False, w)  # a sampled block without state (a hold)
            elif k is None:
                return _no_c(atom, "its arithmetic is a hand-written Python method, not kernel statements "
                             "(gflow.codegen.form) for these parameters",
                             "replace it by blocks that have kernels (docs/blocks.md), or leave it in the simulation")
            elif k.derivative or k.modes:
                return _no_c(atom, "it has modes", "replace it by blocks without modes")
            else:
                made = Part(i, info.name, b.type_name, k, list(atom.drivers), len(info.outputs),
                            feedthrough=bool(info.feedthrough))
    except NotScalar as e:
        return _no_c(atom, f"a parameter is not one number ({e})", "give it one value")
    if isinstance(made, Part):
        try:
            check(made.kernel)
        except FormError as e:
            return _no_c(atom, str(e), "report this: a block's kernel is outside the form")
    return made
