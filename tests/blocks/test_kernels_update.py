"""The update role of kernels (gflow.codegen.form: zn<k>, the next discrete state): sampled blocks
written once, checked against references of their own.

- the sampled pid's derived output and update (and the Python-floats kernel a single run would
  paste) run the textbook recursions written here independently: backward Euler integral and
  filtered (or unfiltered) derivative, limits, clamping / back-calculation / no anti-windup,
  setpoint weighting;
- the linear sampled blocks (discrete transfer function, discrete state space, unit delay,
  discrete integrator) step as scipy.signal.dlsim of their z-domain definitions; the discrete
  integrator with limits as its clipped recursion;
- the C form of output then update (gflow.codegen.c on double) is the Python-floats kernel
  bit for bit, and the form refuses update statements outside the role;
- per-variant parameters (a batch: LA[k]) give each variant's own update.
"""

from __future__ import annotations

import ctypes
import math
from functools import lru_cache

import numpy as np
import pytest
from scipy import signal
from test_contract import instance
from test_kernels import KERNEL_VARIANTS, _kernel_cases, _kernel_function

from gflow.codegen import c, form
from gflow.kernel import TableLiterals
from gflow.native import build

PID_CASES = [raw for raw in KERNEL_VARIANTS["pid"] if "sample_time" in raw] + [
    {"kp": 2.0, "ki": 3.0, "kd": 0.1, "sample_time": 0.01},
    {"kp": 1.0, "ki": 40.0, "kd": 0.02, "n": 200.0, "sample_time": 0.005, "lower": -0.3, "upper": 0.8,
     "anti_windup": "clamping"},
    {"ki": 25.0, "kd": 0.1, "sample_time": 0.01, "setpoint_weighting": True, "b": 0.0, "lower": -1.0, "upper": 1.0,
     "anti_windup": "back_calculation", "kb": 10.0}]


def textbook_pid(raw: dict, inputs: np.ndarray) -> np.ndarray:
    """The sampled parallel PID at period T, from its definition (blocks/control.py's docstring):
    I[k] = I[k-1] + ki T e_i[k], D[k] = (D[k-1] + kd n (e_d[k] - e_d[k-1])) / (1 + n T) (n absent:
    kd (e_d[k] - e_d[k-1]) / T), v = kp e_p + I[k] + D[k], y = v clipped. Anti-windup on the
    integral's increment: clamping drops it when v is beyond a limit and it pushes v further out;
    back-calculation adds kb T (y - v). inputs: (K, 1) errors, or (K, 2) setpoints and measurements."""
    T, kp, ki, kd, n = (raw.get(k, 0.0) for k in ("sample_time", "kp", "ki", "kd", "n"))
    n = raw.get("n")
    lo, hi = raw.get("lower", -math.inf), raw.get("upper", math.inf)
    limited = "lower" in raw or "upper" in raw
    mode = raw.get("anti_windup", "clamping") if limited else "none"
    b, cw = raw.get("b", 1.0), raw.get("c", 1.0)
    integral = derivative = ed_before = 0.0
    out = []
    for row in inputs:
        if raw.get("setpoint_weighting"):
            r, ym = row
            ep, ei, ed = b * r - ym, r - ym, cw * r - ym
        else:
            ep = ei = ed = row[0]
        if n is None:
            derivative = kd * (ed - ed_before) / T
        else:
            derivative = (derivative + kd * n * (ed - ed_before)) / (1.0 + n * T)
        increment = ki * T * ei
        v = kp * ep + integral + increment + derivative
        y = min(max(v, lo), hi)
        if mode == "clamping" and ((v > hi and increment > 0) or (v < lo and increment < 0)):
            increment = 0.0
        elif mode == "back_calculation":
            increment += raw["kb"] * T * (y - v)
        integral += increment
        ed_before = ed
        out.append(y)
    return np.array(out)


def _inputs(info, K: int, seed: int) -> np.ndarray:
    """K inputs that drive the output past its limits both ways (the anti-windup acts)."""
    rng = np.random.default_rng(seed)
    t = np.arange(K)
    level = 2.0 * np.sign(np.sin(2 * np.pi * t / 60.0)) + 0.3 * rng.standard_normal(K)
    return np.column_stack([level] + [0.5 * rng.standard_normal(K)] * (len(info.inputs) - 1))


def _run_methods(info, inputs) -> np.ndarray:
    """y[k] from the block's output and update methods, stepped as a sample hit does."""
    blk, p = info.block, info.params
    x = info.x0.astype(float).copy()
    ys = []
    for k, u in enumerate(inputs):
        u = tuple(float(v) for v in u)
        ys.append(float(np.asarray(blk.output(k * 0.01, x.copy(), u if info.feedthrough else None, p))))
        x = np.asarray(blk.update(k * 0.01, x.copy(), u, p), float)
    return np.array(ys)


def _run_floats(info, inputs) -> np.ndarray:
    """y[k] from the Python-floats kernel (what a single run pastes): output, then update."""
    k = info.block.kernel(info.params)
    n_in, n_x, n_out = len(info.inputs), info.n_states, len(info.outputs)
    out_f = _kernel_function(k, "output", n_in, n_x, n_out)
    upd_f = _kernel_function(k, "update", n_in, n_x, n_out)
    x = info.x0.astype(float).tolist()
    ys = []
    for j, u in enumerate(inputs):
        u = tuple(float(v) for v in u)
        ys.append(out_f(j * 0.01, u, x)[0])
        x = list(upd_f(j * 0.01, u, x))
    return np.array(ys)


@pytest.mark.parametrize("raw", PID_CASES)
def test_the_sampled_pid_is_the_textbook_recursion(raw):
    info = instance("pid", raw)
    assert info.block.kernel(info.params).update, "the sampled pid writes its update once, as statements"
    u = _inputs(info, 300, 7)
    want = textbook_pid(raw, u)
    if "upper" in raw and any(raw.get(g) for g in ("kp", "ki", "kd")):  # the limits are reached
        assert np.any(want >= raw["upper"]) and np.any(want <= raw["lower"])
    np.testing.assert_allclose(_run_methods(info, u), want, rtol=1e-10, atol=1e-10, err_msg=f"pid {raw}: methods")
    np.testing.assert_allclose(_run_floats(info, u), want, rtol=1e-10, atol=1e-10, err_msg=f"pid {raw}: floats")


def _z_definition(tname: str, raw: dict, info):
    """The block's z-domain definition as a scipy dlti (or None: not linear as given)."""
    T = raw["sample_time"]
    if tname == "discrete_transfer_function":
        return signal.dlti(raw["num"], raw["den"], dt=T)
    if tname == "discrete_state_space":
        a = np.atleast_2d(raw["a"])
        b = np.asarray(raw["b"], float).reshape(a.shape[0], -1)
        cm = np.atleast_2d(raw["c"])
        d = np.full((cm.shape[0], b.shape[1]), float(raw.get("d", 0.0)))
        return signal.StateSpace(a, b, cm, d, dt=T)
    if tname == "unit_delay":
        return signal.dlti([1.0], [1.0, 0.0], dt=T)
    if tname == "discrete_integrator" and "lower" not in raw and "upper" not in raw:
        g = raw.get("gain", 1.0) * T
        method = raw.get("method", "forward_euler")
        num = {"forward_euler": [g], "backward_euler": [g, 0.0], "trapezoidal": [g / 2, g / 2]}[method]
        return signal.dlti(num, [1.0, -1.0], dt=T)
    return None


LINEAR = [(t, raw) for t, raw in _kernel_cases()
          if t in ("discrete_transfer_function", "discrete_state_space", "unit_delay", "discrete_integrator")]
LINEAR += [("discrete_transfer_function", {"num": [0.2, 0.1, -0.05], "den": [1.0, -1.2, 0.5], "sample_time": 0.1}),
           ("unit_delay", {"sample_time": 0.1, "x0": 0.75}),
           ("discrete_integrator", {"sample_time": 0.05, "method": "backward_euler", "gain": 3.0})]


@pytest.mark.parametrize("tname,raw", LINEAR)
def test_a_linear_sampled_block_steps_as_dlsim_of_its_definition(tname, raw):
    info = instance(tname, raw)
    sys = _z_definition(tname, raw, info)
    u = _inputs(info, 80, 3)[:, :1]
    got_m, got_f = _run_methods(info, u), _run_floats(info, u)
    if sys is None:  # the integrator with limits: its clipped recursion
        T, g = raw["sample_time"], raw.get("gain", 1.0)
        lo, hi = raw.get("lower", -np.inf), raw.get("upper", np.inf)
        x, before, want = raw.get("x0", 0.0), 0.0, []
        for e in u[:, 0]:
            method = raw.get("method", "forward_euler")
            v = x if method == "forward_euler" else x + g * T * e if method == "backward_euler" else \
                x + g * T / 2 * (e + before)
            y = min(max(v, lo), hi)
            want.append(y)
            x, before = (min(max(x + g * T * e, lo), hi) if method == "forward_euler" else y), e
        want = np.array(want)
    else:
        x0 = info.x0 if tname == "discrete_state_space" else None
        y = signal.dlsim(sys, u[:, 0], x0=x0)[1]
        want = np.asarray(y)[:, 0]
        if tname == "unit_delay":  # from rest, but y[0] = x0
            want = want + raw.get("x0", 0.0) * (np.arange(len(want)) == 0)
        elif tname == "discrete_integrator":  # from rest, plus the initial integral, held by the pole at 1
            want = want + raw.get("x0", 0.0)
    np.testing.assert_allclose(got_m, want, rtol=1e-12, atol=1e-12, err_msg=f"{tname} {raw}: methods")
    np.testing.assert_allclose(got_f, want, rtol=1e-12, atol=1e-12, err_msg=f"{tname} {raw}: Python floats")


# --- the C form of output, then update -------------------------------------------------------

UPDATE_CASES = [(t, raw) for t, raw in _kernel_cases() if instance(t, raw).block.kernel(instance(t, raw).params)
                is not None and instance(t, raw).block.kernel(instance(t, raw).params).update]
P = ctypes.POINTER(ctypes.c_double)


def _c_update(name: str, kernel, info) -> str:
    n_in, n_x, n_out = len(info.inputs), info.n_states, len(info.outputs)
    names = {f"u{k}": f"u[{k}]" for k in range(n_in)} | {f"x{k}": f"x[{k}]" for k in range(n_x)}
    local = [f"y{k}" for k in range(n_out)] + [f"zn{k}" for k in range(n_x)] + [f"w{k}" for k in range(16)]
    names |= {v: v for v in local}
    body = "".join(f"    {c.render(line, names)}\n" for line in kernel.output + kernel.update)
    outs = "".join(f"    out[{k}] = zn{k};\n" for k in range(n_x))
    return (f"void {name}(double t, const double *u, const double *x, double *out)\n{{\n"
            f"    double {', '.join(local)};\n{body}{outs}}}\n")


@lru_cache(maxsize=1)
def _library():
    src = [c.prelude("double")]
    for k, (tname, raw) in enumerate(UPDATE_CASES):
        info = instance(tname, raw)
        src.append(_c_update(f"u{k}", info.block.kernel(info.params), info))
    return build.load("\n".join(src))


def _bits(v) -> list:
    return ["nan" if np.isnan(b) else int(np.float64(b).view(np.uint64)) for b in np.asarray(v, float).reshape(-1)]


@pytest.mark.skipif(build.compiler() is None, reason="no C compiler on this machine")
@pytest.mark.parametrize("k", range(len(UPDATE_CASES)), ids=[f"{t}-{i}" for i, (t, _) in enumerate(UPDATE_CASES)])
def test_the_c_form_of_update_is_the_python_floats_kernel_bit_for_bit(k):
    tname, raw = UPDATE_CASES[k]
    info = instance(tname, raw)
    kernel = info.block.kernel(info.params)
    n_in, n_x, n_out = len(info.inputs), info.n_states, len(info.outputs)
    f = getattr(_library(), f"u{k}")
    f.argtypes, f.restype = [ctypes.c_double, P, P, P], None
    py = _kernel_function(kernel, "update", n_in, n_x, n_out)
    rng = np.random.default_rng(31 + k)
    edges = [float(v) for kk, v in raw.items() if kk in ("lower", "upper")]
    points = [(3.0 * rng.standard_normal(n_in), info.x0 + 2.0 * rng.standard_normal(n_x)) for _ in range(30)]
    points += [(np.full(n_in, e), np.full(n_x, e)) for e in edges] + [(np.full(n_in, np.nan), info.x0.copy())]
    for u, x in points:
        u, x = np.ascontiguousarray(u, float), np.ascontiguousarray(x, float)
        out = np.zeros(n_x)
        f(0.5, u.ctypes.data_as(P), x.ctypes.data_as(P), out.ctypes.data_as(P))
        want = py(0.5, tuple(u.tolist()), x.tolist())
        assert _bits(out) == _bits(want), f"{tname} {raw} at u={u}, x={x}: C {out.tolist()}, Python floats {want}"


# --- the form's rules for the update role -------------------------------------------------------

@pytest.mark.parametrize("kernel,what", [
    (form.Kernel(output=("y0 = x0",), update=("y0 = u0",)), "must assign the next state"),
    (form.Kernel(output=("y0 = x0",), update=("zn0 = dx0",)), "reads 'dx0'"),
    (form.Kernel(output=("y0 = x0",), update=("zn0 = 1.0 if m0 else 0.0",)), "reads 'm0'"),
    (form.Kernel(output=("zn0 = u0",)), "outside the update statements"),
    (form.Kernel(output=("y0 = x0",), update=("zn0 = u0 ** 2",)), "outside the kernel form")])
def test_the_form_refuses_update_statements_outside_the_role(kernel, what):
    with pytest.raises(form.FormError, match=what):
        form.check(kernel)


def test_update_statements_may_read_the_outputs_temporaries_and_outputs():
    k = form.check(form.Kernel(output=("w0 = x0 + u0", "y0 = 2.0 * w0"), update=("zn0 = w0 + y0",)))
    assert k.next_state_as_dx().derivative == ("dx0 = w0 + y0",)


def test_a_sampled_pid_of_stacked_parameters_updates_each_variant():
    """Gains stacked per variant (as gflow.batch stacks them) are LA[k] in the derived update: over the
    two variants (states (3, 2)) it equals each variant's own update."""
    from gflow.batch import stack_params
    raws = [{"kp": 2.0, "ki": 30.0, "kd": 0.1, "n": 50.0, "sample_time": 0.01, "lower": -1.0, "upper": 1.0},
            {"kp": 5.0, "ki": 10.0, "kd": 0.3, "n": 80.0, "sample_time": 0.01, "lower": -1.0, "upper": 1.0}]
    a, b = (instance("pid", r) for r in raws)
    p = stack_params([a, b])
    assert a.block.kernel(p, TableLiterals()).update
    rng = np.random.default_rng(41)
    for _ in range(10):
        u, x = 2.0 * rng.standard_normal(2), 2.0 * rng.standard_normal((3, 2))
        y, z = a.block.output(0.0, x.copy(), (u,), p), a.block.update(0.0, x.copy(), (u,), p)
        for j, one in enumerate((a, b)):
            uj, xj = (float(u[j]),), x[:, j].copy()
            np.testing.assert_array_equal(np.asarray(y)[j], one.block.output(0.0, xj.copy(), uj, one.params))
            np.testing.assert_array_equal(z[:, j], one.block.update(0.0, xj.copy(), uj, one.params))
