"""The float C of every block's kernel (the chip's arithmetic) against the block's own methods.

Each block type with a kernel (and each variant of the block contract's table) has its statements
rendered by gflow.codegen.c on float into one C function, host-compiled (gflow.native.build), and
run on random inputs and states: its outputs and derivatives equal the methods' (float64 on the
same float32 inputs) to float32 rounding, and a NaN input gives NaN where the methods give NaN.
The hardware blocks' deployed arithmetic (analog_in: counts to volts; pwm_out: volts to the
applied voltage and each pin's duty) is checked against their twins' methods the same way.
"""

from __future__ import annotations

import ctypes
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "blocks"))
from test_contract import RUNNABLE, instance, variants  # noqa: E402

from gflow.codegen import c as c_renderer  # noqa: E402
from gflow.kernel import FLOATS  # noqa: E402
from gflow.native.build import compiler, load  # noqa: E402

pytestmark = pytest.mark.skipif(compiler() is None, reason="no C compiler")

EXTRA = [("hall_calibration", {"extrapolate": True}),
         ("hall_calibration", {"displacement": [0.0, 1.0, 2.0], "volts": [2.5, 1.5, 1.0]}),
         ("lookup_1d", {"x": [-1.0, 0.0, 2.0], "y": [0.0, 1.0, -1.0], "extrapolate": True}),
         ("lookup_1d", {"x": [-1.0, 0.0, 0.5, 2.0], "y": [0.0, 1.0, 3.0, -1.0], "method": "nearest"}),
         ("pwm_out", {"device": "nano", "pins": [9, 10], "supply": 7.5, "sample_time": 0.001}),
         ("analog_in", {"device": "nano", "channels": [2], "divisor": 1024, "vref": 3.3, "sample_time": 0.001}),
         ("analog_in", {"device": "nano", "channels": [0, 5], "decode": "mid", "sample_time": 0.001})]
N_POINTS = 25
MAX_OUT = 8


def _kernel(info):
    b, p = info.block, info.params
    if b.hardware:
        if not hasattr(b, "arithmetic") or getattr(p, "delayed", False):
            return None
        return b.arithmetic(p, FLOATS)
    k = b.kernel(p, FLOATS)
    return None if k is None or (info.timing is not None and info.n_states) else k


def _n_in(info) -> int:
    """The kernel's inputs: analog_in's are its channels' counts."""
    return len(info.params.channel_list) if info.block.type_name == "analog_in" else len(info.inputs)


def _cases():
    out = []
    for tname, raw in variants(RUNNABLE) + EXTRA:
        info = instance(tname, raw)
        if _kernel(info) is not None:
            out.append((tname, raw))
    return out


CASES = _cases()
# sampled blocks with statements of their own for the chip: output, then the next state (as dx<k>)
def _tick(info):
    """A sampled block's kernel as the chip runs it (its update as dx<k>: the next state), or None."""
    k = info.block.kernel(info.params, FLOATS) if info.timing is not None and not info.block.hardware else None
    return k.next_state_as_dx() if k is not None and k.update else None


TICK_CASES = [(t, raw) for t, raw in variants(RUNNABLE) if _tick(instance(t, raw)) is not None]
TICK_CASES += [("pid", {"kp": 2.0, "ki": 30.0, "kd": 0.1, "n": 50.0, "sample_time": 0.01, "lower": -1.0,
                        "upper": 1.0, "anti_windup": "back_calculation", "kb": 4.0}),
               ("pid", {"ki": 30.0, "sample_time": 0.001, "lower": -0.5, "upper": 0.5}),
               ("pid", {"sample_time": 0.01, "lower": -0.5, "upper": 0.5})]


def _function(k: int, kernel, n_in: int, n_x: int, n_m: int) -> str:
    names = {f"u{j}": f"u[{j}]" for j in range(n_in)} | {f"x{j}": f"x[{j}]" for j in range(n_x)}
    names |= {f"m{j}": f"M[{j}]" for j in range(n_m)} | {f"y{j}": f"y[{j}]" for j in range(MAX_OUT)}
    names |= {f"dx{j}": f"dx[{j}]" for j in range(n_x)} | {f"w{j}": f"w{j}" for j in range(16)}
    body = [c_renderer.render(line, names, "float") for line in kernel.output + kernel.derivative]
    return (f"void case_{k}(float t, const float *u, const float *x, const float *M, float *y, float *dx) {{\n"
            "  float w0, w1, w2, w3, w4, w5, w6, w7, w8, w9, w10, w11, w12, w13, w14, w15;\n"
            "  (void)t; (void)u; (void)x; (void)M; (void)y; (void)dx;\n"
            "  (void)w0; (void)w1; (void)w2; (void)w3; (void)w4; (void)w5; (void)w6; (void)w7;\n"
            "  (void)w8; (void)w9; (void)w10; (void)w11; (void)w12; (void)w13; (void)w14; (void)w15;\n"
            + "".join(f"  {line}\n" for line in body) + "}\n")


@pytest.fixture(scope="module")
def lib():
    src = [c_renderer.prelude("float")]
    for k, (tname, raw) in enumerate(CASES):
        info = instance(tname, raw)
        src.append(_function(k, _kernel(info), _n_in(info), 0 if info.block.hardware else info.n_states,
                             info.n_modes))
    for k, (tname, raw) in enumerate(TICK_CASES):
        info = instance(tname, raw)
        kernel = _tick(info)
        src.append(_function(k, kernel, len(info.inputs), info.n_states, 0).replace(f"case_{k}(", f"tick_{k}("))
    return load("\n".join(src))


def _floats(values, n: int):
    return (ctypes.c_float * max(n, 1))(*[float(v) for v in values])


def _run(lib, k: int, t: float, u, x, m, n_x: int, prefix: str = "case"):
    y, dx = (ctypes.c_float * MAX_OUT)(), (ctypes.c_float * max(n_x, 1))()
    getattr(lib, f"{prefix}_{k}")(ctypes.c_float(t), _floats(u, len(u)), _floats(x, n_x), _floats(m, len(m)), y, dx)
    return np.array(y[:MAX_OUT], float), np.array(dx[:n_x], float)


def _expected(info, t, u, x, m):
    """(outputs, derivatives) of the block's methods; the hardware blocks' twins as the chip computes them."""
    b, p = info.block, info.params
    if b.type_name == "analog_in":
        counts = np.asarray(u, float)
        return (counts if p.unit == "counts" else b.volts(counts, p)), np.zeros(0)
    if b.type_name == "pwm_out":
        from gflow.blocks.hardware import signed_duty
        d = float(signed_duty(u[0], p.supply, p.bidirectional))
        duties = [max(d, 0.0), max(-d, 0.0)] if p.bidirectional else [d]
        if np.isnan(u[0]):
            duties = [0.0] * len(duties)
        return np.array([float(b.output(t, None, tuple(u), p))] + duties), np.zeros(0)
    y = b.output(t, np.array(x) if info.n_states else None, tuple(u) if info.feedthrough else None, p)
    y = np.atleast_1d(np.asarray(y if not isinstance(y, tuple) else [float(v) for v in y], float))
    dx = np.zeros(0)
    if info.n_states:
        args = (np.array(m),) if info.n_modes else ()
        dx = np.asarray(b.derivative(t, np.array(x), tuple(u), p, *args), float)
    return y, dx


def _inputs(info, rng):
    n_in = _n_in(info)
    if info.block.type_name == "analog_in":
        return np.floor(rng.uniform(0, 1024, n_in)).tolist()
    if info.block.type_name == "pwm_out":
        return [float(np.float32(rng.uniform(-15.0, 15.0)))]
    return np.float32(3.0 * rng.standard_normal(n_in)).astype(float).tolist()


@pytest.mark.parametrize("k", range(len(CASES)), ids=[f"{t}-{i}" for i, (t, _) in enumerate(CASES)])
def test_float_c_of_a_kernel_computes_what_the_methods_do(lib, k):
    tname, raw = CASES[k]
    info = instance(tname, raw)
    n_x, n_m = (0 if info.block.hardware else info.n_states), info.n_modes  # a hardware block's state is its I/O
    rng = np.random.default_rng(100 + k)
    for j in range(N_POINTS):
        t = float(np.float32(rng.uniform(0.0, 3.0)))
        u = _inputs(info, rng)
        x = (np.float32(info.x0 + 2.0 * rng.standard_normal(n_x)).astype(float)).tolist() if n_x else []
        m = rng.integers(0, 2, n_m).astype(float).tolist()
        y_want, dx_want = _expected(info, t, u, x, m)
        y_got, dx_got = _run(lib, k, t, u, x, m, n_x)
        n = len(y_want)
        scale = 1.0 + np.max(np.abs(np.concatenate([np.asarray(u, float), np.asarray(x, float)]))) \
            if (u or x) else 1.0
        tol = 2e-6 * scale * (1.0 + np.max(np.abs(y_want))) if n else 0.0
        np.testing.assert_allclose(y_got[:n], y_want, rtol=2e-6, atol=tol,
                                   err_msg=f"{tname} {raw}: C float output at t={t}, u={u}, x={x}")
        if n_x:
            dtol = 2e-6 * scale * (1.0 + np.max(np.abs(dx_want)))
            np.testing.assert_allclose(dx_got, dx_want, rtol=2e-5, atol=dtol,
                                       err_msg=f"{tname} {raw}: C float derivative at t={t}, u={u}, x={x}, m={m}")


@pytest.mark.parametrize("k", range(len(CASES)), ids=[f"{t}-{i}" for i, (t, _) in enumerate(CASES)])
def test_a_nan_input_gives_what_the_methods_give(lib, k):
    tname, raw = CASES[k]
    info = instance(tname, raw)
    if not info.inputs or not info.feedthrough:
        return
    u = [np.nan] * len(info.inputs)
    x = info.x0.tolist() if info.n_states else []
    m = [0.0] * info.n_modes
    with np.errstate(invalid="ignore"):
        y_want, _ = _expected(info, 0.5, u, x, m)
    y_got, _ = _run(lib, k, 0.5, u, x, m, info.n_states)
    assert np.array_equal(np.isnan(y_want), np.isnan(y_got[:len(y_want)])), \
        f"{tname} {raw}: NaN in gives {y_want} from the methods, {y_got[:len(y_want)]} from the C"


@pytest.mark.parametrize("k", range(len(TICK_CASES)), ids=[f"{t}-{i}" for i, (t, _) in enumerate(TICK_CASES)])
def test_float_c_of_a_sampled_blocks_tick_computes_its_output_and_update(lib, k):
    """A sampled block's statements for the chip (its kernel's output and update: the sampled pid, limits and
    anti-windup included) against its output() and update() methods, at random states and inputs; the
    integrator pushed past the limits so that the clamp and the back-calculation act."""
    tname, raw = TICK_CASES[k]
    info = instance(tname, raw)
    b, p, n_x = info.block, info.params, info.n_states
    rng = np.random.default_rng(300 + k)
    for j in range(40):
        u = np.float32(3.0 * rng.standard_normal(len(info.inputs))).astype(float).tolist()
        x = np.float32(2.0 * rng.standard_normal(n_x)).astype(float).tolist()
        y_want = float(b.output(0.0, np.array(x), tuple(u) if info.feedthrough else None, p))
        dx_want = np.asarray(b.update(0.0, np.array(x), tuple(u), p), float)
        y_got, dx_got = _run(lib, k, 0.0, u, x, [], n_x, prefix="tick")
        scale = 1.0 + np.max(np.abs(np.concatenate([u, x])))
        np.testing.assert_allclose(y_got[0], y_want, rtol=2e-6, atol=2e-6 * scale * (1 + abs(y_want)),
                                   err_msg=f"{tname} {raw}: output at u={u}, x={x}")
        np.testing.assert_allclose(dx_got, dx_want, rtol=2e-6, atol=2e-6 * scale * (1 + np.max(np.abs(dx_want))),
                                   err_msg=f"{tname} {raw}: next state at u={u}, x={x}")


def test_interp_in_c_on_double_is_numpy_interp_bit_for_bit():
    """The form's table lookup rendered on double (the host's C) computes numpy.interp's value exactly:
    random points, the table's own points, outside it, inf and NaN."""
    from gflow.codegen.form import interp_text
    xs = (0.93, 0.976, 1.4, 1.9, 2.2, 2.33, 2.38, 2.43, 2.45, 2.46, 2.48, 2.49, 2.51)
    ys = tuple(0.25 * k for k in range(len(xs)))
    line = c_renderer.render("y0 = " + interp_text("u0", xs, ys), {"u0": "u", "y0": "*y"}, "double")
    lib = load(c_renderer.prelude("double") + f"void f(double u, double *y) {{ {line} }}\n")
    lib.f.argtypes = [ctypes.c_double, ctypes.POINTER(ctypes.c_double)]
    points = np.concatenate([np.random.default_rng(3).uniform(0.5, 3.0, 5000), xs, [-np.inf, np.inf, np.nan]])
    out = ctypes.c_double()
    got = []
    for v in points:
        lib.f(float(v), ctypes.byref(out))
        got.append(out.value)
    np.testing.assert_array_equal(got, np.interp(points, xs, ys))
