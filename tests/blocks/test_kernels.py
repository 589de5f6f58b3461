"""Kernels (gflow/kernel.py, gflow/codegen/): every block's arithmetic, fused and derived, checked.

- a kernel computes what the block's methods do (random points, limits, NaN); a block with discrete
  state (sampled) has update statements (the next state zn<k>, after the output statements) and
  computes what its update method does (tests/blocks/test_kernels_update.py checks the sampled
  blocks against references of their own: the textbook PID, scipy.signal.dlsim);
- every kernel is in the expression form (gflow.codegen.form);
- where the methods are derived from the kernel (KernelMethods), the numpy rendering on
  arrays (a batch of points, NaN among them) equals the float rendering point by point,
  and the block writes no arithmetic of its own beyond the cases its kernel does not cover;
- a linear block's kernel is its (A, B, C, D).
"""

from __future__ import annotations

import numpy as np
import pytest
from test_contract import REGISTRY, RUNNABLE, example, instance, variants

from gflow.codegen import form
from gflow.kernel import FLOATS, KernelMethods, LinearKernel, TableLiterals, derived

# --- kernels (gflow/kernel.py): the fused single-run code must compute what the methods do ----

KERNEL_VARIANTS: dict[str, list[dict]] = {
    "step": [{"t_step": 0.37, "initial": -2.0, "final": 3.0}],
    "ramp": [{"slope": -2.0, "t_start": 0.2, "initial": 1.0}],
    "sine": [{"amplitude": 2.0, "frequency": 3.0, "phase": 0.5, "offset": -1.0}],
    "sum": [{"signs": "+-"}, {"signs": "-+"}, {"signs": "--"}, {"signs": "-"}, {"signs": "-+-+"}],
    "product": [{"ops": "***"}, {"ops": "*/"}],
    "min_max": [{"function": "max", "n": 3}, {"function": "min", "n": 1}],
    "saturation": [{"lower": -np.inf, "upper": 0.5}],
    "polynomial": [{"coefficients": [2.0]}],
    "lookup_1d": [{"x": [-1.0, 0.0, 2.0], "y": [0.0, 1.0, -1.0], "method": "nearest"},
                  {"x": [-1.0, 0.0, 2.0], "y": [0.0, 1.0, -1.0], "extrapolate": True}],
    "hall_calibration": [{"extrapolate": True}],
    "transfer_function": [{"num": [1.0, 0.0, 0.0, 2.0], "den": [2.0, 0.0, 3.0, 1.0]}],
    "pid": [{"kp": 2.0, "ki": 3.0, "kd": 0.1, "n": 100.0, "lower": -1.0, "upper": 1.0},
            {"kp": 2.0, "ki": 3.0, "lower": -1.0, "upper": 1.0, "anti_windup": "back_calculation", "kb": 1.5},
            {"kp": 2.0, "ki": 30.0, "kd": 0.1, "n": 50.0, "sample_time": 0.01, "lower": -1.0, "upper": 1.0},
            {"kp": 2.0, "ki": 30.0, "kd": 0.1, "sample_time": 0.01, "lower": -1.0, "upper": 1.0,
             "anti_windup": "back_calculation", "kb": 4.0},
            {"ki": 30.0, "sample_time": 0.01, "lower": -0.5, "upper": 0.5, "anti_windup": "none"},
            {"sample_time": 0.01, "lower": -0.5, "upper": 0.5},
            {"kp": 1.5, "ki": 20.0, "kd": 0.05, "n": 80.0, "sample_time": 0.01, "setpoint_weighting": True,
             "b": 0.5, "c": 0.0, "lower": -1.0, "upper": 1.0}],
    "discrete_integrator": [{"sample_time": 0.1, "lower": -0.5, "upper": 1.0},
                            {"sample_time": 0.1, "method": "backward_euler", "gain": 2.0, "upper": 1.0},
                            {"sample_time": 0.1, "method": "trapezoidal", "gain": -1.5, "lower": -1.0}],
}
KERNEL_TIMES = (0.0, 0.2, 0.37, 0.9, 2.5)


def _kernel_function(kernel, what: str, n_in: int, n_x: int, n_out: int, n_m: int = 0):
    """The kernel's statements for `what` as a function (t, u, x, m) -> tuple, under the names it was written with."""
    from gflow.kernel import HELPERS, rename
    names = {f"u{k}": f"u{k}" for k in range(n_in)} | {f"x{k}": f"x{k}" for k in range(n_x)}
    names |= {f"m{k}": f"m[{k}]" for k in range(n_m)} | {f"nm{k}": f"nm{k}" for k in range(n_m)}
    names |= {f"y{k}": f"y{k}" for k in range(n_out)} | {f"dx{k}": f"dx{k}" for k in range(n_x)}
    names |= {f"w{k}": f"w{k}" for k in range(16)} | {f"zn{k}": f"zn{k}" for k in range(n_x)}
    result = {"output": [f"y{k}" for k in range(n_out)], "derivative": [f"dx{k}" for k in range(n_x)],
              "modes": [f"nm{k}" for k in range(n_m)], "update": [f"zn{k}" for k in range(n_x)]}[what]
    lines = kernel.output + kernel.update if what == "update" else getattr(kernel, what)  # update: after the output
    body = [rename(line, names) for line in lines]  # unknown names raise here
    src = ("def f(t, u, x, m=()):\n"
           + "".join(f"    u{k} = u[{k}]\n" for k in range(n_in))
           + "".join(f"    x{k} = x[{k}]\n" for k in range(n_x))
           + "".join(f"    {line}\n" for line in body)
           + "    return (" + "".join(f"{r}, " for r in result) + ")\n")
    ns = dict(HELPERS)
    exec(compile(src, f"<kernel {what}>", "exec"), ns)
    return ns["f"]


def _kernel_cases():
    return [(t, raw) for t, raw in variants(RUNNABLE) + [(t, v) for t, vs in KERNEL_VARIANTS.items() for v in vs]]


@pytest.mark.parametrize("tname,raw", _kernel_cases())
def test_kernel_computes_what_the_methods_do(tname, raw):
    """Outputs and derivatives of the kernel equal the methods' at random states, inputs and times
    (to rounding: a dot product may sum in another order), and a NaN input stays NaN."""
    info = instance(tname, raw)
    blk, p = info.block, info.params
    kernel = blk.kernel(p)
    if kernel is None:
        return
    n_in, n_x, n_out = len(info.inputs), info.n_states, len(info.outputs)
    discrete = info.timing is not None and n_x > 0
    assert info.timing in (None,) or isinstance(info.timing, tuple), f"{tname}: a kernel for a block with MAJOR state"
    out_f = _kernel_function(kernel, "output", n_in, n_x, n_out)
    der_f = _kernel_function(kernel, "derivative", n_in, n_x, n_out, info.n_modes) if n_x and not discrete else None
    upd_f = _kernel_function(kernel, "update", n_in, n_x, n_out) if discrete else None
    assert n_x == 0 or kernel.derivative or discrete, f"{tname}: a kernel with states needs derivative statements"
    assert not discrete or (kernel.update and not kernel.derivative), \
        f"{tname}: a sampled block's kernel has update statements (zn<k>) and no derivative"
    rng = np.random.default_rng(11)
    # random points, then the edges: states and inputs exactly at the block's limits, pushed both ways
    edges = [float(v) for k, v in (raw or {}).items() if k in ("lower", "upper") and np.isfinite(v)]
    cases = [(KERNEL_TIMES[k % len(KERNEL_TIMES)], 3.0 * rng.standard_normal(n_in),
              info.x0 + 2.0 * rng.standard_normal(n_x)) for k in range(12)]
    cases += [(0.5, np.full(n_in, s * 1.0 if which else e), np.full(n_x, e))
              for e in edges for s in (-1.0, 1.0) for which in (True, False)]
    for t, u, x in cases:
        u = tuple(float(v) for v in u)
        x = x if n_x else None
        xs = x.tolist() if n_x else []
        want = blk.output(t, None if x is None else x.copy(), u if info.feedthrough else None, p)
        want = want if isinstance(want, tuple) else (want,)
        got = out_f(t, u, xs)
        assert all(isinstance(g, (float, int)) for g in got), f"{tname}: kernel output is not a float: {got}"
        np.testing.assert_allclose(np.asarray(got, float), np.asarray(want, float), rtol=1e-13, atol=1e-13,
                                   err_msg=f"{tname} {raw}: kernel output at t={t}, u={u}, x={xs}")
        if discrete:
            zwant = blk.update(t, x.copy(), u, p)
            np.testing.assert_allclose(np.asarray(upd_f(t, u, xs), float), np.asarray(zwant, float), rtol=1e-13,
                                       atol=1e-13, err_msg=f"{tname} {raw}: kernel update at t={t}, u={u}, x={xs}")
        elif n_x and info.n_modes:  # with the modes decided here, and with each flipped (a mode held over a step)
            decided = [float(v) for v in blk.modes(t, x.copy(), u, p)]
            if kernel.modes:
                got = _kernel_function(kernel, "modes", n_in, n_x, n_out, info.n_modes)(t, u, xs)
                assert list(got) == decided, f"{tname} {raw}: kernel modes {got}, methods {decided} at u={u}, x={xs}"
            for m in [decided] + [[1.0 - v if j == k else v for j, v in enumerate(decided)] for k in range(info.n_modes)]:
                dwant = blk.derivative(t, x.copy(), u, p, np.array(m))
                np.testing.assert_allclose(np.asarray(der_f(t, u, xs, m), float), np.asarray(dwant, float),
                                           rtol=1e-13, atol=1e-13, err_msg=f"{tname} {raw}: kernel derivative, modes {m}")
        elif n_x:
            dwant = blk.derivative(t, x.copy(), u, p)
            np.testing.assert_allclose(np.asarray(der_f(t, u, xs), float), np.asarray(dwant, float),
                                       rtol=1e-13, atol=1e-13, err_msg=f"{tname} {raw}: kernel derivative")
    if n_in and info.feedthrough:
        u = (np.nan,) * n_in
        xs = info.x0.tolist() if n_x else []
        want = blk.output(0.5, info.x0.copy() if n_x else None, u, p)
        want = want if isinstance(want, tuple) else (want,)
        got = out_f(0.5, u, xs)
        assert np.array_equal(np.isnan(np.asarray(want, float)), np.isnan(np.asarray(got, float))), \
            f"{tname}: a NaN input gives {want} from the methods but {got} from the kernel"


def _modal_cases():
    return [(t, raw) for t, raw in _kernel_cases() if instance(t, raw).n_modes]


@pytest.mark.parametrize("tname,raw", _modal_cases())
def test_modes_decided_at_a_point_give_the_instantaneous_law_there(tname, raw):
    """A block with modes: its derivative with the modes its modes() decides at (t, x, u) is the one
    it computes there without modes (the switch decided on the spot), at random points and at the edges."""
    info = instance(tname, raw)
    blk, p = info.block, info.params
    rng = np.random.default_rng(5)
    n_in, n_x = len(info.inputs), info.n_states
    seen = set()
    for k in range(200):
        t, u, x = 0.3, tuple(3.0 * rng.standard_normal(n_in)), info.x0 + 2.0 * rng.standard_normal(n_x)
        m = np.array(blk.modes(t, x.copy(), u, p), dtype=float)
        assert m.shape == (info.n_modes,) and set(m.tolist()) <= {0.0, 1.0}
        seen.add(tuple(m))
        np.testing.assert_array_equal(blk.derivative(t, x.copy(), u, p, m), blk.derivative(t, x.copy(), u, p))
    assert len(seen) == 2 ** info.n_modes, f"{tname}: random points reached only the modes {seen}"


@pytest.mark.parametrize("tname", ["constant", "step", "gain", "sum", "saturation", "integrator",
                                   "transfer_function", "pid", "lead_lag", "zpk", "state_space"])
def test_the_hot_blocks_have_kernels(tname):
    """The blocks of the usual loops are fused in single runs (the speed of `gflow run` depends on it)."""
    info = instance(tname, example(tname))
    assert info.block.kernel(info.params) is not None


# blocks without a kernel, which keep hand-written methods: type -> why
NO_KERNEL = {
    "pulse": "a periodic source: floor() of time, outside the form", "chirp": "a sweep: an exponential or a "
    "power of time, outside the form", "noise": "sampled: its samples are a hash of the step count "
    "(noise_samples), outside the form", "from_csv": "a table lookup",
    "math_function": "exp, log, tan, ... may overflow or leave their domain (a float raises where numpy gives "
    "inf or nan)", "rate_limiter": "MAJOR state", "quantizer": "round half to even (np.round), outside the form",
    "backlash": "MAJOR state", "coulomb_friction": "sign() and a threshold "
    "band with its own NaN rules: written by hand", "relay": "MAJOR state", "transport_delay": "MAJOR state "
    "(a ring buffer)", "hall_sensor": "a table lookup, quantized", "analog_in": "a hardware "
    "twin, sampled", "pwm_out": "a hardware twin, sampled", "digital_out": "a hardware twin, sampled",
    "serial_in": "a hardware twin, sampled", "inport": "structure: no arithmetic", "outport": "structure: a sink",
}
# KernelMethods blocks that write output by hand for the parameters their arithmetic leaves out: type -> why
OWN_OUTPUT = {"product": "a division by a signal (a float raises where numpy gives inf)",
              "lookup_1d": "pchip, and nearest past 32 points: a segment search", "hall_calibration": "pchip: a segment search"}


@pytest.mark.parametrize("tname", RUNNABLE)
def test_a_block_has_a_kernel_or_a_reason_not_to(tname):
    info = instance(tname, example(tname))
    has = info.block.kernel(info.params, FLOATS) is not None
    assert has != (tname in NO_KERNEL), (
        f"{tname}: {'has a kernel but is listed in NO_KERNEL' if has else 'has no kernel and no reason in NO_KERNEL'}")


@pytest.mark.parametrize("tname,raw", _kernel_cases())
def test_every_kernel_is_in_the_expression_form(tname, raw):
    info = instance(tname, raw)
    for w in (FLOATS, TableLiterals()):
        k = info.block.kernel(info.params, w)
        if k is not None:
            form.check(k)


@pytest.mark.parametrize("tname", [t for t in RUNNABLE if issubclass(REGISTRY[t], KernelMethods)])
def test_derived_methods_are_not_written_again(tname):
    """A KernelMethods block's derivative, modes and update are its arithmetic's; its output too, except where
    the arithmetic leaves the parameters out (OWN_OUTPUT), and then output gives what the derived one does."""
    cls = REGISTRY[tname]
    for name in ("derivative", "modes", "update", "kernel"):
        assert getattr(cls, name) is getattr(KernelMethods, name), f"{tname} writes its own {name}"
    if cls.output is not KernelMethods.output:
        assert tname in OWN_OUTPUT, f"{tname} writes its own output: derive it from arithmetic()"
    for t, raw in variants([tname]):
        info = instance(t, raw)
        if info.block.arithmetic(info.params, FLOATS) is None:
            continue
        u = tuple(0.3 + 0.2 * k for k in range(len(info.inputs))) if info.feedthrough else None
        x = info.x0 + 0.25 if info.n_states else None
        got = info.block.output(0.4, None if x is None else x.copy(), u, info.params)
        want = derived(info.block, info.params).output(0.4, x, u)
        np.testing.assert_array_equal(np.asarray(got, float), np.asarray(want, float))


def _derived_cases():
    return [(t, raw) for t, raw in _kernel_cases() if issubclass(REGISTRY[t], KernelMethods)
            and instance(t, raw).block.kernel(instance(t, raw).params) is not None]


N_POINTS = 40


@pytest.mark.parametrize("tname,raw", _derived_cases())
def test_numpy_rendering_on_arrays_equals_the_float_kernel_point_by_point(tname, raw):
    """The derived methods on N points at once (inputs (N,), states (n, N), modes (n_m, N)): every
    column equals the float kernel at that point, NaN where it gives NaN; random points, the limits
    exactly and pushed both ways, NaN inputs and states."""
    info = instance(tname, raw)
    blk, p = info.block, info.params
    kernel = blk.kernel(p)
    n_in, n_x, n_out, n_m = len(info.inputs), info.n_states, len(info.outputs), info.n_modes
    rng = np.random.default_rng(17)
    u = 3.0 * rng.standard_normal((n_in, N_POINTS))
    x = info.x0[:, None] + 2.0 * rng.standard_normal((n_x, N_POINTS))
    edges = [float(v) for k, v in (raw or {}).items() if k in ("lower", "upper") and np.isfinite(v)]
    for j, e in enumerate(edges):  # columns at a limit: exactly, and just inside and outside
        for c, v in enumerate((e, np.nextafter(e, np.inf), np.nextafter(e, -np.inf), e)):
            col = 4 * j + c
            u[:, col], x[:, col] = (v if c < 3 else -v), v
    u[:, -1], x[:, -2] = np.nan, np.nan
    if n_in > 1:
        u[0, -3] = np.nan
    m = rng.integers(0, 2, (n_m, N_POINTS)).astype(float)
    t = 0.37
    discrete = bool(kernel.update)
    out_f = _kernel_function(kernel, "output", n_in, n_x, n_out)
    der_f = _kernel_function(kernel, "derivative", n_in, n_x, n_out, n_m) if n_x and not discrete else None
    mod_f = _kernel_function(kernel, "modes", n_in, n_x, n_out, n_m) if kernel.modes else None
    upd_f = _kernel_function(kernel, "update", n_in, n_x, n_out) if discrete else None
    with np.errstate(invalid="ignore"):
        ys = blk.output(t, x.copy() if n_x else None, tuple(u) if info.feedthrough else None, p)
        ys = ys if isinstance(ys, tuple) else (ys,)
        dx = blk.derivative(t, x.copy(), tuple(u), p, m if n_m else None) if der_f else None
        zs = blk.update(t, x.copy(), tuple(u), p) if discrete else None
        decided = blk.modes(t, x.copy(), tuple(u), p) if mod_f else None
        dx_now = blk.derivative(t, x.copy(), tuple(u), p) if n_m else None
    for k in range(N_POINTS):
        uk, xk, mk = tuple(u[:, k].tolist()), x[:, k].tolist(), m[:, k].tolist()
        want = out_f(t, uk, xk)
        got = [np.broadcast_to(np.asarray(y, float), (N_POINTS,))[k] for y in ys]
        np.testing.assert_array_equal(got, want, err_msg=f"{tname} {raw}: output at u={uk}, x={xk}")
        if discrete:
            np.testing.assert_array_equal(np.broadcast_to(zs, (n_x, N_POINTS))[:, k], upd_f(t, uk, xk),
                                          err_msg=f"{tname} {raw}: update at u={uk}, x={xk}")
        elif n_x:
            np.testing.assert_array_equal(np.broadcast_to(dx, (n_x, N_POINTS))[:, k], der_f(t, uk, xk, mk),
                                          err_msg=f"{tname} {raw}: derivative at u={uk}, x={xk}, m={mk}")
        if mod_f:
            now = mod_f(t, uk, xk)
            np.testing.assert_array_equal([np.broadcast_to(v, (N_POINTS,))[k] for v in decided], now,
                                          err_msg=f"{tname} {raw}: modes at u={uk}, x={xk}")
            np.testing.assert_array_equal(dx_now[:, k], der_f(t, uk, xk, list(now)),
                                          err_msg=f"{tname} {raw}: derivative with the modes decided there")


def _linear_cases():
    return [(t, raw) for t, raw in _kernel_cases() if issubclass(REGISTRY[t], LinearKernel)
            and instance(t, raw).block.kernel(instance(t, raw).params) is not None]


@pytest.mark.parametrize("tname,raw", _linear_cases())
def test_linear_kernel_is_its_state_space_form(tname, raw):
    """A LinearKernel block's float statements compute y = C x + D u and dx = A x + B u of its linearize()
    (sampled: the update zn = A x + B u of its discrete matrices)."""
    info = instance(tname, raw)
    blk, p = info.block, info.params
    A, B, C, D = (np.atleast_2d(np.asarray(M, float)) for M in blk.linearize(p)[:4])
    n_in, n_x, n_out = len(info.inputs), info.n_states, len(info.outputs)
    A, B, C = A.reshape(n_x, n_x), B.reshape(n_x, n_in), C.reshape(n_out, n_x)
    kernel = blk.kernel(p)
    role = "update" if kernel.update else "derivative"  # sampled: the next state A x + B u
    out_f = _kernel_function(kernel, "output", n_in, n_x, n_out)
    der_f = _kernel_function(kernel, role, n_in, n_x, n_out) if n_x else None
    rng = np.random.default_rng(23)
    for _ in range(20):
        u, x = 3.0 * rng.standard_normal(n_in), 2.0 * rng.standard_normal(n_x)
        np.testing.assert_allclose(out_f(0.0, tuple(u), x.tolist()), C @ x + D @ u, rtol=1e-13, atol=1e-13,
                                   err_msg=f"{tname} {raw}: kernel output != C x + D u")
        if n_x:
            np.testing.assert_allclose(der_f(0.0, tuple(u), x.tolist()), A @ x + B @ u, rtol=1e-13, atol=1e-12,
                                       err_msg=f"{tname} {raw}: kernel {role} != A x + B u")


# per-variant values written as LA[k]: (type, two parameter sets that differ in floats only)
SWEPT = [("gain", {"k": 2.0}, {"k": -3.0}),
         ("saturation", {"lower": -1.0, "upper": 0.5}, {"lower": -0.2, "upper": 2.0}),
         ("step", {"t_step": 0.1, "final": 2.0}, {"t_step": 0.5, "final": -1.0}),
         ("pid", {"kp": 2.0, "ki": 3.0, "kd": 0.1, "n": 100.0, "lower": -1.0, "upper": 1.0},
          {"kp": 5.0, "ki": 1.0, "kd": 0.3, "n": 50.0, "lower": -2.0, "upper": 0.5}),
         ("polynomial", {"coefficients": [1.0, -2.0, 0.5]}, {"coefficients": [0.5, 3.0, -1.0]})]


@pytest.mark.parametrize("tname,raw_a,raw_b", SWEPT)
def test_a_kernel_of_stacked_parameters_computes_each_variant(tname, raw_a, raw_b):
    """Parameters stacked per variant (as gflow.batch stacks them) are written as LA[k]: the kernel's
    numpy rendering over the two variants equals each variant's own float kernel."""
    from gflow.batch import stack_params
    from gflow.codegen import numpy as numpy_renderer
    a, b = instance(tname, raw_a), instance(tname, raw_b)
    p = stack_params([a, b])
    w = TableLiterals()
    k = a.block.kernel(p, w)
    assert k is not None and w.table, f"{tname}: no swept value written as LA[k]"
    n_in, n_x, n_out, n_m = len(a.inputs), a.n_states, len(a.outputs), a.n_modes
    rng = np.random.default_rng(29)
    u = rng.standard_normal((n_in, 2))
    x = rng.standard_normal((n_x, 2))
    m = np.array([[0.0, 1.0]] * n_m)
    names = {f"{c}{i}": f"{c}{i}" for c in ("u", "x", "y", "dx", "nm", "w") for i in range(16)}
    names |= {f"m{i}": f"m[{i}]" for i in range(n_m)}
    ns = {**numpy_renderer.NAMESPACE, "LA": w.table, "t": 0.3, "m": m}
    ns |= {f"u{i}": u[i] for i in range(n_in)} | {f"x{i}": x[i] for i in range(n_x)}
    for line in k.output + k.derivative + k.modes:
        exec(numpy_renderer.render(line, names), ns)
    for j, one in enumerate((a, b)):
        kj = one.block.kernel(one.params)
        uj, xj = tuple(u[:, j].tolist()), x[:, j].tolist()
        want = _kernel_function(kj, "output", n_in, n_x, n_out)(0.3, uj, xj)
        np.testing.assert_allclose([np.broadcast_to(ns[f"y{i}"], (2,))[j] for i in range(n_out)], want, rtol=1e-14)
        if n_x:
            want = _kernel_function(kj, "derivative", n_in, n_x, n_out, n_m)(0.3, uj, xj, m[:, j].tolist())
            np.testing.assert_allclose([np.broadcast_to(ns[f"dx{i}"], (2,))[j] for i in range(n_x)], want,
                                       rtol=1e-14)


def test_the_extending_guides_kernel_methods_example_derives_its_output(tmp_path):
    """docs/extending.md's ClippedGain writes only arithmetic(): in a fresh process (it must not join this
    session's registry) its output on floats and on arrays is clip(k u), and a run fuses its kernel."""
    import os
    import re
    import subprocess
    import sys
    import textwrap
    root = os.path.join(os.path.dirname(__file__), "..", "..")
    text = open(os.path.join(root, "docs", "extending.md"), encoding="utf-8").read()
    code = [c for c in re.findall(r"```python\n(.*?)```", text, re.S) if "class ClippedGain" in c][0]
    diagram = tmp_path / "cg.yaml"
    diagram.write_text("gflow: 1\nsimulation: {stop: 1.0, solver: rk4, step: 0.1}\nblocks:\n"
                       "  r: {type: ramp, slope: 4.0}\n  g: {type: clipped_gain, k: 2.0, lower: -1.0, upper: 3.0}\n"
                       "wires: [r -> g]\nlog: [g.y]\n")
    check = code + textwrap.dedent(f"""
        import numpy as np, gflow
        from gflow.block import Params
        p = Params(k=2.0, lower=-1.0, upper=3.0)
        u = np.array([-2.0, 0.2, 5.0, np.nan])
        assert np.array_equal(ClippedGain().output(0.0, None, (u,), p), np.clip(2.0 * u, -1.0, 3.0), equal_nan=True)
        assert ClippedGain().output(0.0, None, (1.0,), p) == 2.0
        m = gflow.load({str(diagram)!r})
        r = m.run()
        assert np.allclose(r["g.y"], np.clip(8.0 * r.t, -1.0, 3.0), rtol=0, atol=1e-12)
        assert "# K1 output" in m.system.source["signals"]
        print("ok")
        """)
    done = subprocess.run([sys.executable, "-c", check], capture_output=True, text=True, cwd=root, timeout=60)
    assert done.returncode == 0 and done.stdout.strip() == "ok", done.stderr
