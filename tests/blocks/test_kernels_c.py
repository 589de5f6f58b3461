"""The C form of every kernel (gflow/codegen/c.py on double), compiled and called, against the block:

- bit for bit the Python-floats kernel a single run pastes (the same statements, the same operations;
  a NaN's sign and payload aside: IEEE 754 leaves them open and the compiler may write -a + b as b - a),
- and the block's own methods (output, derivative with modes held and flipped, modes) to 1e-15 relative
  (for a linear block, relative to the sum of its terms' magnitudes: the methods are matrix products,
  summed in another order), at random points and at the block's limits (exactly and pushed both ways);
  with NaN inputs or states, NaN out where the methods give NaN out (a linear kernel leaves its zero
  terms out, so 0 * NaN is not computed there: its derivative is checked against the kernel only);
- every block type without a kernel (test_kernels.NO_KERNEL) is refused by the C emitter by name and
  type, or, sampled, is read from the held outputs (its update stays in Python's sample hits).
"""

from __future__ import annotations

import ctypes
from functools import lru_cache

import numpy as np
import pytest
from test_contract import RUNNABLE, example, example_diagram, instance
from test_kernels import KERNEL_TIMES, NO_KERNEL, _kernel_cases, _kernel_function

from gflow.codegen import c
from gflow.kernel import LinearKernel
from gflow.native import build

pytestmark = pytest.mark.skipif(build.compiler() is None, reason="no C compiler on this machine")

ROLES = {"output": "y", "derivative": "dx", "modes": "nm"}
P = ctypes.POINTER(ctypes.c_double)
RTOL = 1e-15


def _cases():
    out = []
    for tname, raw in _kernel_cases():
        info = instance(tname, raw)
        if info.block.kernel(info.params) is not None:
            out.append((tname, raw))
    return out


CASES = _cases()


def _sizes(info):
    return len(info.inputs), info.n_states, len(info.outputs), info.n_modes


def _c_function(name: str, kernel, role: str, info) -> str:
    """void name(t, u, x, m, out): the kernel's statements for role, out[k] the role's k-th result."""
    n_in, n_x, n_out, n_m = _sizes(info)
    names = {f"u{k}": f"u[{k}]" for k in range(n_in)} | {f"x{k}": f"x[{k}]" for k in range(n_x)}
    names |= {f"m{k}": f"m[{k}]" for k in range(n_m)}
    results = {"output": n_out, "derivative": n_x, "modes": n_m}[role]
    local = [f"y{k}" for k in range(n_out)] + [f"dx{k}" for k in range(n_x)] + [f"nm{k}" for k in range(n_m)]
    local += [f"w{k}" for k in range(16)]
    names |= {v: v for v in local}
    body = "".join(f"    {c.render(line, names)}\n" for line in getattr(kernel, role))
    outs = "".join(f"    out[{k}] = {ROLES[role]}{k};\n" for k in range(results))
    return (f"void {name}(double t, const double *u, const double *x, const double *m, double *out)\n{{\n"
            f"    double {', '.join(local)};\n{body}{outs}}}\n")


@lru_cache(maxsize=1)
def _library():
    """One library of every case's output, derivative and modes functions (one compile for the module)."""
    src = [c.prelude("double")]
    for k, (tname, raw) in enumerate(CASES):
        info = instance(tname, raw)
        kernel = info.block.kernel(info.params)
        for role in ROLES:
            if getattr(kernel, role):
                src.append(_c_function(f"k{k}_{role}", kernel, role, info))
    return build.load("\n".join(src))


def _caller(k: int, role: str, n_results: int):
    f = getattr(_library(), f"k{k}_{role}")
    f.argtypes, f.restype = [ctypes.c_double, P, P, P, P], None

    def call(t, u, x, m=()):
        arrays = [np.ascontiguousarray(np.asarray(v, float).reshape(-1)) for v in (u, x, m)]
        arrays = [a if a.size else np.zeros(1) for a in arrays]
        out = np.zeros(max(n_results, 1))
        f(float(t), *(a.ctypes.data_as(P) for a in arrays), out.ctypes.data_as(P))
        return tuple(out[:n_results].tolist())
    return call


def _bits(v) -> list:
    """The values' bits, every NaN as one (its sign and payload are not the contract's)."""
    return ["nan" if np.isnan(b) else int(np.float64(b).view(np.uint64)) for b in np.asarray(v, float).reshape(-1)]


def _close(got, want, what: str, scale=None) -> None:
    """Bit for bit, or within RTOL of scale (default: the larger magnitude), NaN where the other is NaN."""
    got = np.asarray(got, float)
    want = np.asarray(want, float).reshape(got.shape)
    scale = np.maximum(np.abs(got), np.abs(want)) if scale is None else np.asarray(scale, float).reshape(got.shape)
    same_nan = np.isnan(got) == np.isnan(want)
    close = (got == want) | (np.abs(got - want) <= RTOL * scale)
    assert np.all(same_nan & (close | np.isnan(got))), f"{what}: C {got.tolist()}, methods {want.tolist()}"


def _term_scale(info, role: str, u, x):
    """A linear block's |C| |x| + |D| |u| (output) or |A| |x| + |B| |u| (derivative); None for other blocks."""
    if not isinstance(info.block, LinearKernel):
        return None
    A, B, C, D = (np.atleast_2d(np.asarray(M, float)) for M in info.block.linearize(info.params)[:4])
    n_in, n_x, n_out, _ = _sizes(info)
    M, N = (C.reshape(n_out, n_x), D.reshape(n_out, n_in)) if role == "output" else \
        (A.reshape(n_x, n_x), B.reshape(n_x, n_in))
    return np.abs(M) @ np.abs(np.asarray(x, float).reshape(n_x)) + np.abs(N) @ np.abs(np.asarray(u, float))


def _points(info, raw):
    n_in, n_x = len(info.inputs), info.n_states
    rng = np.random.default_rng(13)
    edges = [float(v) for kk, v in (raw or {}).items() if kk in ("lower", "upper") and np.isfinite(v)]
    pts = [(KERNEL_TIMES[k % len(KERNEL_TIMES)], 3.0 * rng.standard_normal(n_in),
            info.x0 + 2.0 * rng.standard_normal(n_x)) for k in range(24)]
    for e in edges:
        for v in (e, np.nextafter(e, np.inf), np.nextafter(e, -np.inf)):
            pts += [(0.5, np.full(n_in, v), np.full(n_x, v)), (0.5, np.full(n_in, -v), np.full(n_x, v))]
    pts += [(0.5, np.full(n_in, np.nan), info.x0.copy()), (0.5, np.zeros(n_in), np.full(n_x, np.nan))]
    if n_in > 1:
        pts.append((0.5, np.array([np.nan] + [1.0] * (n_in - 1)), info.x0.copy()))
    return [(t, tuple(float(v) for v in u), x) for t, u, x in pts]


@pytest.mark.parametrize("k", range(len(CASES)), ids=[f"{t}-{i}" for i, (t, _) in enumerate(CASES)])
def test_the_c_form_computes_what_the_kernel_and_the_methods_do(k):
    tname, raw = CASES[k]
    info = instance(tname, raw)
    blk, p = info.block, info.params
    kernel = blk.kernel(p)
    n_in, n_x, n_out, n_m = _sizes(info)
    c_out = _caller(k, "output", n_out)
    py_out = _kernel_function(kernel, "output", n_in, n_x, n_out)
    c_der = _caller(k, "derivative", n_x) if kernel.derivative else None
    py_der = _kernel_function(kernel, "derivative", n_in, n_x, n_out, n_m) if kernel.derivative else None
    c_mod = _caller(k, "modes", n_m) if kernel.modes else None
    py_mod = _kernel_function(kernel, "modes", n_in, n_x, n_out, n_m) if kernel.modes else None
    for t, u, x in _points(info, raw):
        xs = x.tolist() if n_x else []
        at = f"{tname} {raw} at t={t}, u={u}, x={xs}"
        got = c_out(t, u, xs)
        assert _bits(got) == _bits(py_out(t, u, xs)), f"{at}: C output {got}, Python floats {py_out(t, u, xs)}"
        with np.errstate(all="ignore"):
            want = blk.output(t, x.copy() if n_x else None, u if info.feedthrough else None, p)
        _close(got, want if isinstance(want, tuple) else (want,), f"{at}: output", _term_scale(info, "output", u, xs))
        modes = [()]
        if c_mod is not None:
            decided = c_mod(t, u, xs)
            assert _bits(decided) == _bits(py_mod(t, u, xs)), f"{at}: modes"
            with np.errstate(all="ignore"):
                _close(decided, [float(v) for v in blk.modes(t, x.copy(), u, p)], f"{at}: modes")
            modes = [list(decided)] + [[1.0 - v if j == i else v for j, v in enumerate(decided)] for i in range(n_m)]
        elif n_m:
            modes = [[0.0] * n_m, [1.0] * n_m]
        if c_der is None:
            continue
        linear_nan = isinstance(blk, LinearKernel) and np.isnan(np.r_[u, xs]).any()
        for m in modes:
            got = c_der(t, u, xs, m)
            assert _bits(got) == _bits(py_der(t, u, xs, m)), f"{at}, modes {m}: C derivative, Python floats"
            with np.errstate(all="ignore"):
                want = blk.derivative(t, x.copy(), u, p, np.array(m)) if n_m else blk.derivative(t, x.copy(), u, p)
            if not linear_nan:
                _close(got, want, f"{at}, modes {m}: derivative", _term_scale(info, "derivative", u, xs))


def _no_kernel_types():
    return sorted(t for t in NO_KERNEL if t in RUNNABLE and t not in ("inport", "outport"))


@pytest.mark.parametrize("tname", _no_kernel_types())
def test_a_block_without_a_kernel_is_refused_by_name_or_read_from_h(tname, tmp_path):
    import gflow
    from gflow.native.emit import Refusal, native_source
    info = instance(tname, example(tname))
    text = example_diagram(tname, example(tname))
    if info.outputs:
        text += f"log: [blk.{info.outputs[0].name}]\n"
    path = tmp_path / "d.yaml"
    path.write_text(text)
    model = gflow.load(str(path))
    system = model.system
    i = [a.info.name for a in system.plan.checked.atoms].index("blk")
    ns = native_source(system)
    if system.generator.held(i):  # sampled: the C reads its output from H; its update runs at Python's hits
        assert not isinstance(ns, Refusal), str(ns)
        assert "/* held: blk */" in ns.c_source or not info.outputs
        return
    assert isinstance(ns, Refusal), f"{tname}: emitted C for a block without a kernel"
    assert ("blk", tname) in [(n, t) for n, t, _ in ns.blocks] and f"block 'blk' ({tname})" in str(ns)
