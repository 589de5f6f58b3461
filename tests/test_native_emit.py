"""The C of a compiled system (gflow/native/emit.py): gf_rhs, gf_signals and gf_mode_check compiled and
called equal the Python functions of the same system bit for bit, for every example diagram with a C
form, a system with modes, and a batch (one variant's LA row at a time); a block without a C form is
refused by name, type and reason."""

from __future__ import annotations

import ctypes
import glob
import os

import numpy as np
import pytest

import gflow
from gflow.native import build
from gflow.native.emit import NativeSource, Refusal, native_source

pytestmark = pytest.mark.skipif(build.compiler() is None, reason="no C compiler on this machine")

ROOT = os.path.join(os.path.dirname(__file__), "..")
DIAGRAMS = sorted(glob.glob(os.path.join(ROOT, "diagrams", "*.yaml")))
MAGLEV = os.path.join(ROOT, "diagrams", "maglev_pid.yaml")
ARGS = "double t, const double *x, {out}const double *H, const double *M, const double *LA"
REFUSED = {"maglev_pid_delay": ("link", "transport_delay", "sampled or MAJOR"),
           "stick_slip": ("friction", "coulomb_friction", "no kernel")}

P = ctypes.POINTER(ctypes.c_double)


class Native:
    """The emitted functions, exported through wrappers (they are static) and called on numpy arrays."""

    def __init__(self, ns: NativeSource):
        wrap = "".join(
            f"{ret} t_{name}({ARGS.format(out=out)}) {{ {'return ' if ret == 'int' else ''}"
            f"gf_{name}(t, x, {'y, ' if out else ''}H, M, LA); }}\n"
            for name, ret, out in (("rhs", "void", "double *y, "), ("signals", "void", "double *y, "),
                                   ("mode_check", "int", "")))
        lib = build.load(ns.c_source + wrap)
        self.ns = ns
        self.fns = {}
        for name in ("rhs", "signals", "mode_check"):
            f = getattr(lib, f"t_{name}")
            f.argtypes = [ctypes.c_double, P] + ([P] if name != "mode_check" else []) + [P, P, P]
            f.restype = ctypes.c_int if name == "mode_check" else None
            self.fns[name] = f

    @staticmethod
    def _p(a):
        a = np.ascontiguousarray(a, dtype=float)
        return a, a.ctypes.data_as(P)

    def call(self, name, t, x, H, M, LA=None):
        keep = [self._p(v) for v in (x, H, M)]
        la = self._p(LA) if LA is not None else (None, None)
        args = [t, keep[0][1]]
        out = None
        if name != "mode_check":
            out = np.zeros(self.ns.n_x if name == "rhs" else self.ns.n_log)
            args.append(out.ctypes.data_as(P))
        r = self.fns[name](*args, keep[1][1], keep[2][1], la[1])
        return out if out is not None else r


def _bits(a) -> np.ndarray:
    return np.asarray(a, dtype=float).view(np.uint64)


def _state(system, rng, scale=3.0):
    """A random state about x0, random held values in H, and random modes (set in the system's own H and M)."""
    x = system.x0 + scale * rng.standard_normal(system.x0.shape)
    for k in range(len(system.H)):
        system.H[k] = float(rng.standard_normal())
    if len(system.M):
        system.M[:] = rng.integers(0, 2, len(system.M)).astype(float)
    return x


def _compare(system, native: Native, rng, n=40):
    for k in range(n):
        t = float(rng.uniform(0.0, 2.0)) if k else 0.0
        x = _state(system, rng)
        H, M = np.array(system.H, float), np.array(system.M, float)
        if system.plan.n_x:
            want = system.rhs(t, x.copy())
            np.testing.assert_array_equal(_bits(native.call("rhs", t, x, H, M)), _bits(want), err_msg=f"rhs at t={t}")
        want = system.signals(t, x.copy())
        np.testing.assert_array_equal(_bits(native.call("signals", t, x, H, M)), _bits(want),
                                      err_msg=f"signals at t={t}")
        if system.mode_check is not None:
            assert native.call("mode_check", t, x, H, M) == int(bool(system.mode_check(t, x.copy())))


@pytest.mark.parametrize("path", DIAGRAMS, ids=lambda p: os.path.basename(p)[:-5])
def test_the_c_functions_equal_the_python_ones(path):
    name = os.path.basename(path)[:-5]
    system = gflow.load(path).system
    ns = native_source(system)
    gen = system.generator
    without = {gen.atoms[s.block].info.name for f in ("rhs", "signals", "modes") for s in gen.steps(f)
               if s.how not in ("kernel", "held")}  # what the walk computes without a kernel
    assert isinstance(ns, Refusal) == bool(without), str(ns)
    if without:
        assert not ns and {b for b, _, _ in ns.blocks} == without
        if name in REFUSED:
            block, tname, why = REFUSED[name]
            assert any(b == block and t == tname and why in w for b, t, w in ns.blocks), str(ns)
            assert f"'{block}' ({tname})" in str(ns)
        return
    assert isinstance(ns, NativeSource), str(ns)
    assert (ns.n_x, ns.n_h, ns.n_m, ns.n_la) == (system.plan.n_x, len(system.H), system.plan.n_m, 0)
    assert ns.log_names == tuple(system.log_names) and ns.n_log == len(system.log_names)
    _compare(system, Native(ns), np.random.default_rng(3))


@pytest.mark.parametrize("sets", [{"pid.lower": -1.0, "pid.upper": 1.0},
                                  {"pid.lower": -1.0, "pid.upper": 1.0, "pid.anti_windup": "back_calculation",
                                   "pid.kb": 2.0}])
def test_modes_and_their_check_equal_the_python_ones(sets):
    """A limited PID (a clamp: one mode) and an integrator with limits: the mode check sees the same switch."""
    system = gflow.load(MAGLEV, set=sets).system
    ns = native_source(system)
    assert isinstance(ns, NativeSource), str(ns)
    assert ns.n_m == system.plan.n_m
    _compare(system, Native(ns), np.random.default_rng(5), n=200)


def test_a_batch_computes_each_variant_from_its_row_of_la():
    """A sweep of kp and kd: the batch's kernels read LA[k]; gf_rhs with variant v's row equals column v
    of the batch's rhs (numpy's rendering on rows), and gf_signals too."""
    from gflow.batch import declared_values, make_batch, prepare_variant, resolve_targets
    m = gflow.load(MAGLEV)
    targets = resolve_targets(m.checked, ["pid.kp", "pid.kd"])
    base = {t.atom: declared_values(m.checked, t.atom) for t in targets}
    group = [prepare_variant(m.checked, targets, k, {"pid.kp": kp, "pid.kd": kd}, base, m.settings.stop)
             for k, (kp, kd) in enumerate(((3.0, 0.01), (6.55, 0.022), (9.0, 0.05)))]
    batch, plan = make_batch(m.checked, group)
    ns = native_source(batch)
    assert isinstance(ns, NativeSource), str(ns)
    assert ns.n_la >= 2 and ns.la.shape == (3, ns.n_la)
    native = Native(ns)
    rng = np.random.default_rng(9)
    x = batch.reset() + rng.standard_normal((plan.n_x, 3))
    want_dx = batch.rhs(0.4, x.copy())
    want_sig = batch.signals(0.4, x.copy())
    H, M = np.zeros(ns.n_h), np.zeros(ns.n_m)
    for v in range(3):
        np.testing.assert_array_equal(_bits(native.call("rhs", 0.4, x[:, v], H, M, ns.la[v])), _bits(want_dx[:, v]))
        got = native.call("signals", 0.4, x[:, v], H, M, ns.la[v])
        want = [np.broadcast_to(s, (3,))[v] for s in want_sig]
        np.testing.assert_array_equal(_bits(got), _bits(want))


def _write(tmp_path, text: str) -> str:
    p = tmp_path / "d.yaml"
    p.write_text(text)
    return str(p)


def test_a_vector_signal_is_refused_with_the_blocks_it_reaches(tmp_path):
    path = _write(tmp_path, """\
gflow: 1
simulation: {stop: 1.0, solver: rk4, step: 0.01}
blocks:
  c: {type: constant, value: 1.0}
  s: {type: state_space, a: [[-1.0]], b: [[1.0]], c: [[1.0], [2.0]]}
  g: {type: gain, k: 3.0}
wires:
  - c -> s
  - s -> g
log: [g.y]
""")
    ns = native_source(gflow.load(path).system)
    assert isinstance(ns, Refusal)
    named = {b: (t, why) for b, t, why in ns.blocks}
    assert set(named) == {"s", "g"} and all("vector" in why for _, why in named.values()), str(ns)
    assert named["g"][0] == "gain"


def test_a_held_discrete_output_is_read_from_h(tmp_path):
    """A sampled block's output in the rhs is H[k], as the Python reads it; the C holds no update of its own."""
    system = gflow.load(os.path.join(ROOT, "diagrams", "discrete_pid_motor.yaml")).system
    ns = native_source(system)
    assert isinstance(ns, NativeSource) and ns.n_h >= 1
    assert " = H[0];" in ns.c_source
    assert "Z[" not in ns.c_source


def test_the_source_is_the_same_text_for_the_same_system():
    """The cache key is the source: two compiles of one diagram emit the same text."""
    a, b = (native_source(gflow.load(MAGLEV).system) for _ in range(2))
    assert a.c_source == b.c_source


def test_check_code_backend_c_prints_the_c_or_the_refusal(capsys):
    from gflow.cli import main
    assert main(["check", "--code", "--backend", "c", MAGLEV]) == 0
    out = capsys.readouterr().out
    assert "static void gf_rhs(" in out and "static int gf_mode_check(" in out and "def rhs" not in out
    assert main(["check", "--code", "--backend", "c", os.path.join(ROOT, "diagrams", "stick_slip.yaml")]) == 0
    out = capsys.readouterr().out
    assert "no C form" in out and "block 'friction' (coulomb_friction)" in out
    assert main(["check", "--code", MAGLEV]) == 0
    out = capsys.readouterr().out
    assert "def rhs(t, x):" in out and "gf_rhs" not in out


def test_an_algebraic_loop_is_refused_at_its_first_block(tmp_path):
    path = _write(tmp_path, """\
gflow: 1
simulation: {stop: 1.0, solver: rk4, step: 0.01, algebraic_loops: solve}
blocks:
  ref:  {type: step}
  err:  {type: sum, signs: "+-"}
  gain: {type: gain, k: 2.0}
  sat:  {type: saturation, lower: -1.0, upper: 1.0}
wires:
  - ref.y -> err.u1
  - err.y -> gain.u
  - gain.y -> sat.u
  - sat.y -> err.u2
log: [sat.y]
""")
    system = gflow.load(path).system
    if not getattr(system.plan, "algebraic_loops", None):
        pytest.skip("this tree does not solve algebraic loops")
    ns = native_source(system)
    assert isinstance(ns, Refusal) and any("algebraic loop" in why for _, _, why in ns.blocks), str(ns)


@pytest.mark.parametrize("path", DIAGRAMS, ids=lambda p: os.path.basename(p)[:-5])
def test_the_c_and_the_python_compute_the_same_blocks_in_the_same_order(path):
    """One walk: the kernels' statements in the C functions are the Python functions', block for block."""
    import re
    system = gflow.load(path).system
    ns = native_source(system)
    if not ns:
        return
    for py, c_fn in (("rhs", "gf_rhs"), ("signals", "gf_signals"), ("mode_check", "gf_mode_check")):
        if py not in system.source:
            continue
        c_text = ns.c_source.split(f" {c_fn}(")[1].split("\n}\n")[0]
        want = re.findall(r"# (K\d+ \w+)", system.source[py])
        assert re.findall(r"/\* (K\d+ \w+) \*/", c_text) == want, py


def test_a_kernel_statement_without_a_c_form_is_refused_with_its_block(monkeypatch, tmp_path):
    """A table lookup in the continuous loop is C (interp); were its rendering missing (c.CALLS empty), the
    block would be refused by name, saying which construct."""
    from gflow.codegen import c
    path = _write(tmp_path, """\
gflow: 1
simulation: {stop: 1.0, solver: rk4, step: 0.01}
blocks:
  r: {type: ramp, slope: 2.0}
  tab: {type: lookup_1d, x: [0.0, 1.0, 2.0], y: [0.0, 3.0, -1.0]}
  i: {type: integrator}
wires:
  - r -> tab
  - tab -> i
log: [i.y, tab.y]
""")
    system = gflow.load(path).system
    ns = native_source(system)
    if not ns:
        pytest.skip(f"lookup_1d has no kernel here: {ns}")
    assert "gf_interp(" in ns.c_source
    _compare(system, Native(ns), np.random.default_rng(2))
    monkeypatch.setattr(c, "CALLS", {})
    ns = native_source(system)
    assert isinstance(ns, Refusal)
    assert [(b, t) for b, t, _ in ns.blocks] == [("tab", "lookup_1d")]
    assert "no C form" in ns.blocks[0][2] and "interp" in ns.blocks[0][2]
