"""Linearization: a checked diagram's small-signal state-space model about an operating point.

Each block gets its own linear model about the operating point (gflow.linearize_point), exact
or by central differences (gflow.linearize_blocks); the block models are then interconnected
from the plan's wiring, the algebraic part solved once (gflow.linearize_interconnect), which
gives the diagram's model from an injected input to the measured signals.

Definitions (see docs/linear.md):
- injecting at a signal: a source's output is replaced by the external input w; any
  other block's output gets w added (a disturbance entering there);
- breaking the loop at a signal b: the blocks that read b read an external input v
  instead, and b (as its own block computes it) is measured; the loop transfer is
  L = -(b / v), so that with negative feedback the closed loop at b is 1 / (1 + L);
- time: all continuous: in s. Any sampled block: in z at its sample time, the
  continuous part discretised with a zero-order hold on its inputs (exact at the
  sample instants for a step input); more than one sample rate is refused.
"""

from __future__ import annotations

from .linearize_blocks import CORNER_RTOL, REL_STEP, block_model
from .linearize_interconnect import interconnect
from .linearize_models import BlockModel, LinearizationError, Linearization, LinearModel, OperatingPoint
from .linearize_point import REST_BEFORE_S, evaluate_signals, operating_point

__all__ = ["linearize", "signal_name", "LinearizationError", "OperatingPoint", "BlockModel", "LinearModel",
           "Linearization", "evaluate_signals", "operating_point", "block_model", "interconnect",
           "REL_STEP", "CORNER_RTOL", "REST_BEFORE_S"]


def _signal(plan, name: str, what: str) -> tuple[int, int]:
    sigs = plan.checked.signals
    if name in sigs:
        return sigs[name]
    if "." not in name:
        outs = [s for s in sigs if s.split(".")[0] == name]
        if len(outs) == 1:
            return sigs[outs[0]]
    from .errors import did_you_mean
    hint = did_you_mean(name, sigs)
    raise LinearizationError(f"{what} '{name}' is not a signal of the diagram"
                             + (f"; {hint}" if hint else f"; signals: {', '.join(list(sigs)[:10])}"))


def signal_name(plan, key: tuple[int, int]) -> str:
    info = plan.checked.atoms[key[0]].info
    return f"{info.name}.{info.outputs[key[1]].name}"


def linearize(model, input: str, output: str, *, loop_at: str | None = None, at: float | None = None,
              input_value: float | None = None) -> Linearization:
    """Linearize `model` (a gflow Model) from the signal `input` to `output`, optionally broken at loop_at."""
    plan = model.plan
    w = _signal(plan, input, "--input")
    y = _signal(plan, output, "--output")
    b = _signal(plan, loop_at, "--loop-at") if loop_at else None
    w_is_source = len(plan.checked.atoms[w[0]].info.inputs) == 0
    op = operating_point(model, w, at=at, input_value=input_value, input_replaces=w_is_source)
    models, problems = [], []
    for i in range(len(plan.checked.atoms)):
        try:
            models.append(block_model(plan, i, op))
        except LinearizationError as e:
            problems.append(str(e))
    if problems:
        raise LinearizationError("cannot linearize the diagram:\n  " + "\n  ".join(problems))
    in_name, out_name = signal_name(plan, w), signal_name(plan, y)
    closed = interconnect(plan, models, [(w, w_is_source)], [y], names=([in_name], [out_name]))
    loop = None
    if b is not None:
        b_name = signal_name(plan, b)
        opened = interconnect(plan, models, [(w, w_is_source)], [b], break_at=b,
                              names=([in_name, f"{b_name} (injected)"], [b_name]))
        loop = LinearModel(opened.A, opened.B[:, 1:], -opened.C, -opened.D[:, 1:], opened.dt,
                           [f"{b_name} (injected)"], [f"-{b_name}"], opened.notes, opened.states)
    return Linearization(closed, loop, models, op, in_name, out_name, signal_name(plan, b) if b else None,
                         closed.dt)
