"""The block contract, checked over every registered block type (gflow.block's module docstring).

Every type needs an entry in EXAMPLES: the smallest set of parameters it accepts. A new
block without one fails `test_every_block_has_an_example`, which says what to add.
"""

from __future__ import annotations

import inspect

import numpy as np
import pytest

from gflow.block import convert_params, instantiate
from gflow.check import check_diagram
from gflow.errors import DiagnosticSink
from gflow.library import load_library
from gflow.loader import load_diagram_text

REGISTRY = load_library()
TYPES = sorted(REGISTRY)

# type -> the smallest set of valid parameters (as a diagram would give them)
EXAMPLES: dict[str, dict] = {
    # sources
    "constant": {"value": 1.5},
    "step": {},
    "ramp": {},
    "sine": {},
    "pulse": {"period": 1.0},
    "chirp": {},
    "noise": {},
    "from_csv": {"t": [0.0, 1.0], "values": [0.0, 2.0]},
    # math
    "gain": {"k": 2.0},
    "sum": {},
    "product": {},
    "bias": {"bias": 0.5},
    "abs": {},
    "sign": {},
    "min_max": {},
    "math_function": {"function": "exp"},
    "polynomial": {"coefficients": [1.0, -2.0, 0.5]},
    # nonlinear
    "saturation": {"lower": -1.0, "upper": 1.0},
    "dead_zone": {"lower": -0.5, "upper": 0.5},
    "rate_limiter": {"rising": 1.0, "falling": -1.0},
    "quantizer": {"interval": 0.1},
    "lookup_1d": {"x": [0.0, 1.0, 2.0], "y": [0.0, 1.0, 4.0]},
    "backlash": {"width": 0.2},
    "coulomb_friction": {"coulomb": 1.0},
    "relay": {"on_point": 1.0, "off_point": 0.0},
    # continuous
    "integrator": {},
    "derivative": {"n": 100.0},
    "transfer_function": {"num": [1.0], "den": [1.0, 1.0]},
    "state_space": {"a": [[0.0, 1.0], [-2.0, -3.0]], "b": [[0.0], [1.0]], "c": [[1.0, 0.0]]},
    "zpk": {"poles": [-1.0, -2.0]},
    "transport_delay": {"delay": 0.1},
    # discrete
    "unit_delay": {"sample_time": 0.1},
    "zero_order_hold": {"sample_time": 0.1},
    "discrete_transfer_function": {"num": [1.0], "den": [1.0, -0.5], "sample_time": 0.1},
    "discrete_state_space": {"a": [[0.5]], "b": [[1.0]], "c": [[1.0]], "sample_time": 0.1},
    "discrete_integrator": {"sample_time": 0.1},
    # logic
    "relational": {},
    "logic": {},
    "switch": {},
    # control
    "pid": {"kp": 1.0},
    "lead_lag": {"kc": 2.0, "tau_lead": 0.1, "alpha": 0.2},
    # sensors
    "hall_calibration": {},
    "hall_sensor": {},
    # hardware (simulation twins; blocks/hardware.py)
    "analog_in": {"device": "nano", "sample_time": 0.01},
    "pwm_out": {"device": "nano", "pins": [9, 10], "sample_time": 0.01},
    "digital_out": {"device": "nano", "pin": 7, "sample_time": 0.01},
    "serial_in": {"device": "scope", "sample_time": 0.01},
    # structure
    "subsystem": {"diagram": "sub.yaml"},
    "inport": {},
    "outport": {},
}

# more parameter sets for the run-time checks (feedthrough, batch, linearize): the other
# branches of blocks whose behaviour depends on their parameters
VARIANTS: dict[str, list[dict]] = {
    "integrator": [{"x0": 0.5, "lower": -1.0, "upper": 1.0}],
    "coulomb_friction": [{"coulomb": 1.0, "viscous": 0.5, "threshold": 0.3}],
    "transfer_function": [{"num": [2.0, 1.0, 3.0], "den": [1.0, 0.5, 4.0]}, {"num": [3.0], "den": [2.0]}],
    "zpk": [{"zeros": [-1.0, "-2+3j", "-2-3j"], "poles": [-4.0, "-1+1j", "-1-1j"], "gain": 2.0}],
    "state_space": [{"a": [[-1.0]], "b": [[2.0]], "c": [[0.5]], "d": [[0.25]], "x0": [1.0]}],
    "discrete_transfer_function": [{"num": [1.0, 0.3], "den": [1.0, -0.5], "sample_time": 0.1, "offset": 0.05}],
    "discrete_state_space": [{"a": [[0.5, 0.1], [0.0, 0.2]], "b": [1.0, 1.0], "c": [[1.0, -1.0]], "d": 0.5,
                              "x0": [1.0, 2.0], "sample_time": 0.1}],
    "discrete_integrator": [{"sample_time": 0.1, "method": "backward_euler", "gain": 2.0, "x0": 0.5},
                            {"sample_time": 0.1, "method": "trapezoidal", "gain": -1.5}],
    "relational": [{"operator": "<", "value": 0.5}, {"operator": "!="}],
    "logic": [{"function": "xor", "n": 3}, {"function": "not", "n": 1}, {"function": "nor"}],
    "switch": [{"criterion": ">", "threshold": 1.5}, {"criterion": "!=0"}],
    "pid": [{"kp": 2.0, "ki": 3.0, "kd": 0.1, "n": 50.0},
            {"ki": 3.0},
            {"kp": 2.0, "ki": 3.0, "kd": 0.1, "n": 50.0, "lower": -1.0, "upper": 1.0},
            {"kp": 2.0, "ki": 3.0, "lower": -1.0, "upper": 1.0, "anti_windup": "back_calculation", "kb": 4.0},
            {"kp": 2.0, "ki": 3.0, "kd": 0.1, "n": 50.0, "setpoint_weighting": True, "b": 0.5, "c": 0.0},
            {"kp": 2.0, "ki": 3.0, "kd": 0.1, "sample_time": 0.01},
            {"kp": 2.0, "ki": 3.0, "kd": 0.1, "n": 50.0, "sample_time": 0.01, "lower": -1.0, "upper": 1.0},
            {"ki": 3.0, "kd": 0.1, "sample_time": 0.01, "setpoint_weighting": True, "b": 0.0}],
    "lead_lag": [{"kc": 11.0, "lead_zero": -180.0, "lead_pole": -750.0, "lag_zero": -0.001, "lag_pole": -0.0001},
                 {"kc": 11.0, "tau_lead": 0.00556, "alpha": 0.24, "tau_lag": 1000.0, "beta": 10.0}],
    "hall_calibration": [{"method": "pchip", "extrapolate": True}],
    "hall_sensor": [{"method": "pchip", "bits": 10}, {"resolution": 0.02}],
    "analog_in": [{"device": "nano", "channels": [0, 3], "unit": "counts", "sim_volts": [1.0, 2.5],
                   "sample_time": 0.01}],
    "pwm_out": [{"device": "nano", "pins": [9], "sample_time": 0.01},
                {"device": "nano", "pins": [9, 10], "actuation": "next_tick", "sample_time": 0.01}],
    "digital_out": [{"device": "nano", "pin": 7, "actuation": "next_tick", "sample_time": 0.01}],
}


def variants(types) -> list[tuple[str, dict]]:
    return [(t, EXAMPLES.get(t)) for t in types] + [(t, v) for t in types for v in VARIANTS.get(t, [])]


SUBSYSTEM_FILE = """gflow: 1
name: sub
blocks:
  a: {type: inport}
  g: {type: gain, k: 2}
  b: {type: outport}
wires:
  - a -> g
  - g -> b
"""
SUBSYSTEM_INPUTS = ("a",)

# blocks whose output, although they declare direct feedthrough, need not change between the
# two test inputs used below: type -> why (none needed today; subsystems never run, sinks
# have no output)
FEEDTHROUGH_EXEMPT: dict[str, str] = {}

# parameters whose value is a time and must say so
TIME_PARAMS = ("sample_time", "period", "t_step", "t_start", "t1", "t0", "delay")
FREQUENCY_PARAMS = ("frequency", "f0", "f1")


def example(tname: str) -> dict:
    """The EXAMPLES entry of a type; the test fails, saying what to add, when there is none."""
    if tname not in EXAMPLES:
        pytest.fail(f"no EXAMPLES entry for '{tname}' (see test_every_block_has_an_example)")
    return EXAMPLES[tname]


def instance(tname: str, raw: dict | None = None):
    """The prepared block of raw parameters (None: its EXAMPLES entry)."""
    cls = REGISTRY[tname]
    params, problems = convert_params(cls, example(tname) if raw is None else raw)
    assert not problems, f"{tname}: EXAMPLES entry does not convert: {problems}"
    bad = list(cls().validate(params))
    assert not bad, f"{tname}: EXAMPLES entry fails validate(): {bad}"
    return instantiate(tname, cls, params)


def example_diagram(tname: str, params: dict) -> str:
    """A diagram with this block, each of its inputs driven by a constant."""
    def show(v):
        return repr(v) if not isinstance(v, bool) else str(v).lower()

    if tname == "subsystem":
        inputs = SUBSYSTEM_INPUTS
    else:
        cls = REGISTRY[tname]
        conv, problems = convert_params(cls, EXAMPLES[tname])
        inputs = tuple(p.name for p in cls().input_ports(conv)) if not problems else \
            tuple(p.name for p in cls.inputs)
    entry = ", ".join([f"type: {tname}"] + [f"{k}: {show(v)}" for k, v in params.items()])
    lines = ["gflow: 1", "name: contract", "simulation:", "  stop: 1.0", "blocks:", f"  blk: {{{entry}}}"]
    wires = []
    for k, port in enumerate(inputs):
        lines.append(f"  src{k}: {{type: constant, value: {0.3 + 0.4 * k}}}")
        wires.append(f"  - src{k}.y -> blk.{port}")
    if wires:
        lines += ["wires:"] + wires
    return "\n".join(lines) + "\n"


def check_codes(tname: str, params: dict, tmp_path) -> list:
    (tmp_path / "sub.yaml").write_text(SUBSYSTEM_FILE)
    sink = DiagnosticSink()
    d = load_diagram_text(example_diagram(tname, params), str(tmp_path / "main.yaml"), sink)
    check_diagram(d, sink)
    return sink.items


@pytest.mark.parametrize("tname", TYPES)
def test_every_block_has_an_example(tname):
    assert tname in EXAMPLES, (
        f"block type '{tname}' ({REGISTRY[tname].__module__}) has no entry in EXAMPLES of "
        f"tests/blocks/test_contract.py: add '{tname}': {{...}} with the smallest set of parameters it "
        "accepts, so the contract tests cover it")


@pytest.mark.parametrize("tname", TYPES)
def test_block_is_documented_with_units(tname):
    cls = REGISTRY[tname]
    doc = inspect.cleandoc(cls.__doc__ or "")
    assert doc and doc.splitlines()[0].strip(), f"{tname}: no docstring"
    ports = list(cls.inputs) + list(cls.outputs)
    if tname in EXAMPLES and tname != "subsystem":
        info = instance(tname)
        ports += list(info.inputs) + list(info.outputs)
    for port in ports:
        assert port.doc.strip(), f"{tname}: port '{port.name}' has no doc"
    for p in cls.params:
        assert p.doc.strip(), f"{tname}: parameter '{p.name}' has no doc"
        timed = p.name in TIME_PARAMS or (p.name == "offset" and cls.param("sample_time") is not None)
        if timed:
            assert p.unit == "s", f"{tname}: parameter '{p.name}' is a time: unit 's', not {p.unit!r}"
        if p.name in FREQUENCY_PARAMS:
            assert p.unit == "Hz", f"{tname}: parameter '{p.name}' is a frequency: unit 'Hz', not {p.unit!r}"
        if p.name == "phase":
            assert p.unit == "rad", f"{tname}: parameter 'phase' needs the unit 'rad'"


@pytest.mark.parametrize("tname", TYPES)
def test_defaults_pass_their_own_checks(tname):
    cls = REGISTRY[tname]
    params, problems = convert_params(cls, {})
    assert all(what == "required" for _, what in problems), f"{tname}: defaults fail: {problems}"
    for p in cls.params:
        if not p.required and p.default is not None:
            p.check(p.type.convert(p.default))


@pytest.mark.parametrize("tname", TYPES)
def test_example_is_valid(tname, tmp_path):
    assert [d.format() for d in check_codes(tname, example(tname), tmp_path)] == []


@pytest.mark.parametrize("tname", TYPES)
def test_unknown_parameter_is_rejected(tname, tmp_path):
    found = check_codes(tname, {**example(tname), "not_a_parameter": 1}, tmp_path)
    assert [d.code for d in found] == ["E103"] and "not_a_parameter" in found[0].what


REQUIRED = [(t, p.name) for t in TYPES for p in REGISTRY[t].params if p.required]


@pytest.mark.parametrize("tname,pname", REQUIRED)
def test_required_parameter_is_reported_missing(tname, pname, tmp_path):
    params = {k: v for k, v in example(tname).items() if k != pname}
    found = [d for d in check_codes(tname, params, tmp_path) if d.code == "E105"]
    assert len(found) == 1 and pname in found[0].what, [d.format() for d in found]


def _inputs(info, a: bool):
    """Two input sets that differ in value and in sign (a sign or a dead zone must see the change)."""
    n = len(info.inputs)
    return tuple((1.3 + 0.4 * k) if a else (-0.7 + 0.45 * k) for k in range(n))


def _state(info):
    return None if info.n_states == 0 else info.x0.copy()


def _state_step(info):
    """(method, name) that advances the block's state: derivative when continuous, else update."""
    return (info.block.derivative, "derivative") if info.timing is None else (info.block.update, "update")


def _same(y1, y2) -> bool:
    a = y1 if isinstance(y1, tuple) else (y1,)
    b = y2 if isinstance(y2, tuple) else (y2,)
    return len(a) == len(b) and all(np.array_equal(np.asarray(p, float), np.asarray(q, float)) for p, q in zip(a, b))


RUNNABLE = [t for t in TYPES if t != "subsystem"]


@pytest.mark.parametrize("tname,raw", variants(RUNNABLE))
def test_feedthrough_flag_is_honest(tname, raw):
    info = instance(tname, raw)  # raw None: no EXAMPLES entry, a failure
    blk, p = info.block, info.params
    if not info.outputs:
        return
    t = 0.37
    ya = blk.output(t, _state(info), _inputs(info, True), p)
    yb = blk.output(t, _state(info), _inputs(info, False), p)
    if not info.feedthrough:
        y_none = blk.output(t, _state(info), None, p)  # what the engine passes: must not be read
        assert _same(y_none, ya) and _same(ya, yb), f"{tname} declares no feedthrough but its output depends on u"
    elif info.inputs and tname not in FEEDTHROUGH_EXEMPT:
        # a third input, all zeros, for blocks whose output is a truth value of their inputs
        y0 = blk.output(t, _state(info), tuple(0.0 for _ in info.inputs), p)
        assert not (_same(ya, yb) and _same(ya, y0)), (
            f"{tname} declares direct feedthrough but its output is the same for three different inputs; "
            "declare direct_feedthrough = False, or add it to FEEDTHROUGH_EXEMPT with the reason")


@pytest.mark.parametrize("tname,raw", variants(RUNNABLE))
def test_a_stateless_block_that_does_not_say_reads_time_ignores_t(tname, raw):
    """Fed only by sampled signals, such a block is computed at the hits and held (plan.inherited):
    its output must then depend on its inputs alone, or the block must declare reads_time."""
    info = instance(tname, raw)
    blk, p = info.block, info.params
    if info.timing is not None or info.n_states or info.n_modes or not info.inputs or not info.outputs \
            or blk.reads_time:
        return
    u = _inputs(info, True)
    ys = [blk.output(t, None, u, p) for t in (0.0, 0.37, 1.9, 123.4)]
    assert all(_same(ys[0], y) for y in ys[1:]), f"{tname}'s output changes with t alone: declare reads_time = True"


@pytest.mark.parametrize("tname,raw", variants(RUNNABLE))
def test_block_runs_a_batch_of_variants(tname, raw):
    """The same methods on states (n, B) and signals (B,) give each variant's own result."""
    info = instance(tname, raw)  # raw None: no EXAMPLES entry, a failure
    blk, p = info.block, info.params
    if not info.outputs:
        return
    B = 3
    rng = np.random.default_rng(7)
    n = info.n_states
    x = None if n == 0 else info.x0[:, None] + 0.1 * rng.standard_normal((n, B))
    u = tuple(0.2 + rng.standard_normal(B) for _ in info.inputs)
    u_arg = u if info.feedthrough else None
    t = 0.37

    def column(v, k):
        return np.asarray(v, float)[..., k] if np.ndim(v) else float(v)

    y = blk.output(t, x if n else None, u_arg, p)
    ys = y if isinstance(y, tuple) else (y,)
    advance, what = _state_step(info)
    step = advance(t, x, u, p) if n else None
    for k in range(B):
        xk = None if n == 0 else x[:, k].copy()
        uk = tuple(v[k] for v in u) if info.feedthrough else None
        yk = blk.output(t, xk, uk, p)
        yks = yk if isinstance(yk, tuple) else (yk,)
        for a, b in zip(ys, yks):
            np.testing.assert_allclose(column(a, k) if np.ndim(a) else a, b, rtol=1e-12, atol=1e-12,
                                       err_msg=f"{tname}: output of variant {k}")
        if n:
            one = advance(t, xk, tuple(v[k] for v in u), p)
            np.testing.assert_allclose(np.asarray(step)[:, k], one, rtol=1e-12, atol=1e-12,
                                       err_msg=f"{tname}: {what} of variant {k}")


LINEAR = [t for t in RUNNABLE if REGISTRY[t].linear and REGISTRY[t].inputs and REGISTRY[t].outputs]


# linear blocks whose linearize() is an approximation, in states of its own: type -> why
APPROXIMATE_LINEAR = {"transport_delay": "e^(-delay s) has no finite state-space model: linearize gives its "
                                         "Pade approximant (tests/blocks/test_continuous.py checks it)"}
UNLIMITED = [(t, raw) for t, raw in variants(LINEAR)
             if (raw is None or not {"lower", "upper"} & set(raw)) and t not in APPROXIMATE_LINEAR]


@pytest.mark.parametrize("tname,raw", UNLIMITED)
def test_linear_block_linearize_is_exact(tname, raw):
    """linear = True: linearize() gives (A, B, C, D) that reproduce output, derivative / update.

    (Limits are not linear: linearize gives the unlimited model, so limited variants are left out.)
    """
    info = instance(tname, raw)  # raw None: no EXAMPLES entry, a failure
    blk, p = info.block, info.params
    A, B, C, D = (np.atleast_2d(np.asarray(m, float)) for m in blk.linearize(p)[:4])
    n, m, q = info.n_states, len(info.inputs), len(info.outputs)
    shapes = f"A{A.shape} B{B.shape} C{C.shape} D{D.shape} for {n} states, {m} inputs, {q} outputs"
    assert A.size == n * n and B.size == n * m and C.size == q * n and D.shape == (q, m), \
        f"{tname}: linearize() gives {shapes}"
    A, B, C = A.reshape(n, n), B.reshape(n, m), C.reshape(q, n)
    if not info.feedthrough:
        assert not np.any(D), f"{tname}: no direct feedthrough declared but D = {D.tolist()}"
    rng = np.random.default_rng(3)
    x = rng.standard_normal(n)
    u = rng.standard_normal(m)
    y = blk.output(0.0, x if n else None, tuple(u) if info.feedthrough else None, p)
    y0 = blk.output(0.0, np.zeros(n) if n else None, tuple(np.zeros(m)) if info.feedthrough else None, p)
    ys = np.array(y if isinstance(y, tuple) else (y,), float) - np.array(y0 if isinstance(y0, tuple) else (y0,), float)
    np.testing.assert_allclose(ys, C @ x + D @ u, rtol=1e-10, atol=1e-12, err_msg=f"{tname}: output != C x + D u")
    if n:
        advance, what = _state_step(info)
        np.testing.assert_allclose(advance(0.0, x, tuple(u), p), A @ x + B @ u, rtol=1e-10, atol=1e-12,
                                   err_msg=f"{tname}: {what} != A x + B u")


# the kernels' checks (a kernel against the methods, its numpy rendering, (A, B, C, D)): test_kernels.py


@pytest.mark.parametrize("tname,raw", variants(RUNNABLE))
def test_switches_is_a_plain_answer(tname, raw):
    """Block.switches (the blocks a chatter warning names) answers True or False."""
    info = instance(tname, raw)
    assert isinstance(info.block.switches(info.params), bool)
