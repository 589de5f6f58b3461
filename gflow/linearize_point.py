"""The operating point: every signal's value at rest or after a simulation, where the diagram is linearized."""

from __future__ import annotations

import numpy as np

from .algebraic import solve_on_values
from .linearize_models import LinearizationError, OperatingPoint

REST_BEFORE_S = 1e-9   # at rest, sources are evaluated this long (relative) before the start


def evaluate_signals(plan, t: float, x: np.ndarray, z: np.ndarray,
                     replace: dict | None = None, add: dict | None = None, t_sources: float | None = None) -> dict:
    """Every block output at (t, x, z), discrete outputs computed fresh; replace/add edit signals.

    t_sources: the time at which blocks without inputs are evaluated (default t).
    """
    replace, add = replace or {}, add or {}
    atoms = plan.checked.atoms
    vals: dict[tuple[int, int], float] = {}

    def compute(i: int) -> None:
        info = atoms[i].info
        if not info.outputs:
            return
        st = state_of(plan, i, x, z)
        u = tuple(vals[d] for d in atoms[i].drivers) if info.feedthrough else None
        ti = t if (t_sources is None or info.inputs) else t_sources
        y = info.block.output(ti, st, u, info.params)
        ys = y if len(info.outputs) > 1 else (y,)
        for j, v in enumerate(ys):
            key = (i, j)
            if key in replace:
                v = replace[key]
            elif key in add:
                v = v + add[key]
            vals[key] = v

    for i in plan.order:
        loop = plan.loop_of.get(i)
        if loop is None:
            compute(i)
        elif i == loop.blocks[0]:  # an algebraic loop: solved for its cut signals, as a run solves it
            solve_on_values(plan, loop, t, vals, compute)
    return vals


def state_of(plan, i, x, z):
    """Atom i's continuous or discrete states in the plan's vectors x and z (None: it has none)."""
    if i in plan.x_slices:
        a, b = plan.x_slices[i]
        return x[a:b]
    if i in plan.z_slices:
        a, b = plan.z_slices[i]
        return z[a:b]
    return None


def _final_state(model, stop: float):
    """Simulate the model to `stop`; the continuous and discrete states reached there."""
    system = model.system
    last = {}
    signals = system.signals

    def spy(t, x):  # the logging call at the final time sees the accepted final state
        last["t"], last["x"] = t, np.array(x, dtype=float, copy=True)
        return signals(t, x)

    system.signals = spy
    try:
        result = model.run(stop=stop, output_step=min(stop - model.settings.start,
                                                      model.settings.output_step or stop))
    finally:
        system.signals = signals
    if result.error is not None:  # a failed run: exit 1, with the block and time it names
        raise result.error
    if "x" not in last or abs(last["t"] - stop) > 1e-9 * max(1.0, abs(stop)):
        raise LinearizationError(f"the simulation did not reach t = {stop:g} s")
    return last["x"], np.array(system.Z, dtype=float, copy=True)


def operating_point(model, input_signal: tuple[int, int] | None = None, *, at: float | None = None,
                    input_value: float | None = None, input_replaces: bool = True) -> OperatingPoint:
    """At rest (initial states, the injected input at input_value or 0) or simulated to `at`."""
    plan = model.plan
    if at is None:
        t = model.settings.start
        x = model.system.x0.copy()
        z = _initial_z(plan)
        value = 0.0 if input_value is None else float(input_value)
        # sources just before the start: a step at the start has not happened yet
        t_src = t - REST_BEFORE_S * max(1.0, abs(t))
        how = f"at rest: t = {t:g} s, initial states, sources as just before t"
    else:
        if not at > model.settings.start:
            raise LinearizationError(f"--at {at:g} must be after the start time {model.settings.start:g} s")
        x, z = _final_state(model, at)
        t = at
        value = input_value  # None: the input keeps the value the diagram gives it at `at`
        t_src = t
        how = f"simulated to t = {at:g} s"
    replace, add = {}, {}
    if input_signal is not None and value is not None:
        (replace if input_replaces else add)[input_signal] = value
    vals = evaluate_signals(plan, t, x, z, replace, add, t_sources=t_src)
    for key, v in vals.items():
        if np.ndim(v) != 0 and np.size(v) != 1:
            i, j = key
            info = plan.checked.atoms[i].info
            raise LinearizationError(f"signal '{info.name}.{info.outputs[j].name}' carries {np.size(v)} values; "
                                     "analyze handles scalar signals only")
    vals = {k: float(np.asarray(v, dtype=float).reshape(())) for k, v in vals.items()}
    if input_signal is not None and value is not None:
        i, j = input_signal
        info = plan.checked.atoms[i].info
        how += f", {info.name}.{info.outputs[j].name} = {vals[input_signal]:g}"
    return OperatingPoint(t, np.asarray(x, dtype=float), np.asarray(z, dtype=float), vals, how)


def _initial_z(plan) -> np.ndarray:
    z0 = np.zeros(plan.n_z)
    for i, (a, b) in plan.z_slices.items():
        z0[a:b] = plan.checked.atoms[i].info.x0
    return z0

