"""The compiled hot path: a single run's fused code (block kernels) against the method calls a batch uses."""

from __future__ import annotations

import glob
import os

import numpy as np
import pytest

import gflow
from gflow.compile import compile_plan
from gflow.simulate import simulate

ROOT = os.path.join(os.path.dirname(__file__), "..")
DIAGRAMS = sorted(glob.glob(os.path.join(ROOT, "diagrams", "*.yaml")))
MAGLEV = os.path.join(ROOT, "diagrams", "maglev_pid.yaml")


def both(path: str):
    model = gflow.load(path)
    return model, compile_plan(model.plan, fused=True), compile_plan(model.plan, fused=False)


@pytest.mark.parametrize("diagram", DIAGRAMS, ids=os.path.basename)
def test_fused_and_called_code_give_the_same_run(diagram):
    """Every example diagram, run with kernels and with the methods only: the same logged signals
    and steps, to rounding. A dot product may round differently; a fixed step keeps that at
    rounding level, while an adaptive run may then take a step more or less near a kink
    (maglev_pid's saturation: about 4e-5 of the signal's range), well inside the accuracy
    its tolerances give."""
    model, fused, called = both(diagram)
    a = simulate(fused, model.settings)
    b = simulate(called, model.settings)
    assert a.ok and b.ok, (a.error, b.error)
    np.testing.assert_array_equal(a.t, b.t)
    adaptive = model.settings.resolved().tableau.adaptive
    if adaptive:
        assert abs(a.stats.steps - b.stats.steps) <= 0.002 * b.stats.steps
    else:
        assert a.stats.steps == b.stats.steps
    tol = 1e-3 if adaptive else 1e-11
    for name in a.names:
        scale = max(1.0, float(np.max(np.abs(b[name]))))
        np.testing.assert_allclose(a[name], b[name], rtol=0, atol=tol * scale, err_msg=name)


@pytest.mark.parametrize("diagram", DIAGRAMS, ids=os.path.basename)
def test_fused_functions_equal_the_called_ones_at_random_states(diagram):
    model, fused, called = both(diagram)
    rng = np.random.default_rng(5)
    for t in (0.0, 0.013, 0.5, 1.7):
        x = fused.reset() + rng.standard_normal(model.plan.n_x)
        called.reset()
        np.testing.assert_allclose(fused.rhs(t, x.copy()), called.rhs(t, x.copy()), rtol=1e-12, atol=1e-9)
        np.testing.assert_allclose(np.asarray(fused.signals(t, x.copy()), float),
                                   np.asarray(called.signals(t, x.copy()), float), rtol=1e-12, atol=1e-9)


def test_the_maglev_loop_is_one_function_of_floats():
    """No block is called in the maglev PID loop's right-hand side: every one has a kernel."""
    model = gflow.load(os.path.join(ROOT, "diagrams", "maglev_pid.yaml"))
    src = model.system.source["rhs"]
    assert "= x.tolist()" in src and "return array((" in src
    for prefix in ("O", "D"):
        assert not any(f"{prefix}{i}(" in src for i in range(len(model.plan.checked.atoms))), src


def test_a_block_without_kernel_is_called_among_fused_ones(tmp_path):
    """math_function has no kernel (exp may overflow): it is called, its neighbours are fused."""
    p = tmp_path / "mixed.yaml"
    p.write_text("""\
gflow: 1
simulation: {stop: 1.0, solver: rk4, step: 0.01}
blocks:
  c: {type: constant, value: -0.5}
  f: {type: math_function, function: exp}
  i: {type: integrator}
  g: {type: gain, k: 2.0}
wires:
  - c -> f
  - f -> i
  - i -> g
log: [g.y]
""")
    model = gflow.load(str(p))
    src = model.system.source["rhs"]
    assert "O1(" in src and "# K0 output" in src and "# K2 derivative" in src
    r = model.run()
    np.testing.assert_allclose(r["g.y"], 2.0 * np.exp(-0.5) * r.t, rtol=1e-12)


def test_a_vector_signal_keeps_the_blocks_it_feeds_on_their_methods(tmp_path):
    """A state_space with two outputs carries a vector: the gain it feeds must not run as float code."""
    p = tmp_path / "vec.yaml"
    p.write_text("""\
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
    model = gflow.load(str(p))
    assert "O2(" in model.system.source["signals"]
    r = model.run()
    assert r.ok, r.error
    want = 3.0 * (1.0 - np.exp(-r.t))
    np.testing.assert_allclose(np.asarray(r["g.y"])[:, 0], want, rtol=1e-7)
    np.testing.assert_allclose(np.asarray(r["g.y"])[:, 1], 2.0 * want, rtol=1e-7)


@pytest.mark.parametrize("solver", ["euler", "heun", "rk4", "rk23", "rk45"])
def test_the_float_step_is_the_array_step_and_its_error_norm(solver):
    """A single run steps in floats (solvers.float_stepper_source): the same state, stages and error
    norm as the tableau's array step and error_norm, at random states, to rounding."""
    from gflow.solvers import SOLVERS, error_norm, stepper
    model = gflow.load(os.path.join(ROOT, "diagrams", "maglev_leadlag.yaml"))
    system, tab = model.system, SOLVERS[solver]
    fstep = system.float_step(tab, 1e-6, 1e-9)
    assert fstep is not None
    rng = np.random.default_rng(2)
    for t, h in ((0.0, 1e-4), (0.3, 2e-3), (1.1, 1e-2)):
        x = rng.standard_normal(model.plan.n_x)
        k1 = system.rhs(t, x)
        want_x, want_k = stepper(tab)(system.rhs, t, x, h, k1, np.inf)
        got_x, got_k, err = fstep(t, x, h, k1, np.inf)
        np.testing.assert_allclose(got_x, want_x, rtol=1e-13, atol=1e-13)
        for g, w in zip(got_k, want_k):
            np.testing.assert_allclose(g, w, rtol=1e-13, atol=1e-10)
        if tab.adaptive:
            assert err == pytest.approx(error_norm(tab, want_k, h, x, want_x, 1e-6, 1e-9), rel=1e-12)
        else:
            assert err is None


def test_a_run_in_floats_and_one_in_arrays_agree(monkeypatch):
    from gflow.compile import CompiledSystem
    path = os.path.join(ROOT, "diagrams", "maglev_pid_unlimited.yaml")
    a = gflow.load(path).run()
    monkeypatch.setattr(CompiledSystem, "float_step", lambda self, tab, rtol, atol: None)
    b = gflow.load(path).run()
    assert abs(a.stats.steps - b.stats.steps) <= 2
    np.testing.assert_allclose(a["beam.y"], b["beam.y"], rtol=0, atol=1e-9)


def test_no_float_step_where_it_does_not_apply():
    from gflow.solvers import SOLVERS
    model = gflow.load(os.path.join(ROOT, "diagrams", "maglev_pid.yaml"))
    assert model.system.float_step(SOLVERS["rosenbrock23"], 1e-6, 1e-9) is None  # not a tableau
    assert model.system.float_step(SOLVERS["rk45"], 1e-6, 0.0) is None            # atol 0: a division by 0
    batch = compile_plan(model.plan, fused=False)
    assert batch.float_step(SOLVERS["rk45"], 1e-6, 1e-9) is None                  # a batch keeps arrays


def test_a_batch_fuses_every_kernel_in_its_numpy_rendering():
    """A sweep of the PID's gains: the step source, the sum, the beam's transfer function, the
    saturation and the PID, its swept kp as LA[0] (one value per variant), are fused into the
    batch's functions in their numpy rendering, on rows of arrays: the saturation's conditional
    as one clip() (tests/test_batch.py checks that batched runs equal the variants alone)."""
    from gflow.batch import declared_values, make_batch, prepare_variant, resolve_targets
    m = gflow.load(MAGLEV)
    keys = ["pid.kp", "pid.kd"]
    targets = resolve_targets(m.checked, keys)
    base = {t.atom: declared_values(m.checked, t.atom) for t in targets}
    group = [prepare_variant(m.checked, targets, k, {"pid.kp": kp, "pid.kd": 0.022}, base, m.settings.stop)
             for k, kp in enumerate((3.0, 6.55, 9.0))]
    batch, plan = make_batch(m.checked, group)
    idx = {a.info.name: i for i, a in enumerate(plan.checked.atoms)}
    rhs = batch.source["rhs"]
    for name in ("ref", "err", "beam", "sat", "pid"):
        assert f"# K{idx[name]} " in rhs, name
    assert not any(f"{f}{i}(" in rhs for f in "OD" for i in idx.values()), rhs
    assert f"= clip(s{plan.signal_index[(idx['pid'], 0)]}, -12.0, 12.0)" in rhs
    assert "LA[0] * " in batch.source["init"]
    np.testing.assert_array_equal(batch.namespace["LA"][0], [3.0, 6.55, 9.0])
    assert "= x\n" in rhs  # the kernels read the state's rows


def test_a_batch_of_a_clamping_pid_fuses_its_modes(tmp_path):
    """A limited PID's clamp is a mode: in a batch its modes statements run on rows, compared as one
    (any_ne), and the batch's mode update equals each variant's own."""
    from gflow.batch import declared_values, make_batch, prepare_variant, resolve_targets
    m = gflow.load(MAGLEV, set={"pid.lower": -1.0, "pid.upper": 1.0})
    targets = resolve_targets(m.checked, ["pid.ki"])
    base = {t.atom: declared_values(m.checked, t.atom) for t in targets}
    group = [prepare_variant(m.checked, targets, k, {"pid.ki": ki}, base, m.settings.stop)
             for k, ki in enumerate((50.0, 149.36, 300.0))]
    batch, plan = make_batch(m.checked, group)
    assert "any_ne((nm0, ), M[0:1])" in batch.source["mode_update"] and "MU" not in batch.source["mode_update"]
    rng = np.random.default_rng(4)
    x = batch.reset() + 5.0 * rng.standard_normal((plan.n_x, 3))
    batch.mode_update(0.3, x)
    for k, pv in enumerate(group):
        one = compile_plan(plan, params={i: info.params for i, info in pv.infos.items()})
        one.reset()
        one.mode_update(0.3, x[:, k].copy())
        np.testing.assert_array_equal(one.M, batch.M[:, k])
        np.testing.assert_allclose(one.rhs(0.3, x[:, k].copy()), batch.rhs(0.3, x)[:, k], rtol=1e-13, atol=1e-12)


def test_the_line_table_names_each_blocks_lines():
    """Every generated line that computes for a block is in its function's line table as (block, role);
    the engine's own lines (the state unpacked, the return) are not."""
    m = gflow.load(MAGLEV)
    system = m.system
    idx = {a.info.name: i for i, a in enumerate(m.plan.checked.atoms)}
    lines = system.source["rhs"].splitlines()
    table = system.origins["rhs"]
    for n, text in enumerate(lines, start=1):
        found = system.origin("rhs", n)
        if "# K" in text:
            i, role = text.rsplit("# K", 1)[1].split()
            assert found == (int(i), role), (n, text)
        else:
            assert found is None, (n, text)
    assert (idx["sat"], "output") in table.values() and (idx["beam"], "derivative") in table.values()
    assert system.origin("no_such_function", 3) is None


def test_a_called_block_is_in_the_line_table_with_its_role(tmp_path):
    """A block without kernel is one call per role: its line is listed as (block, output) or (block, derivative)."""
    p = tmp_path / "called.yaml"
    p.write_text("""\
gflow: 1
simulation: {stop: 0.1, solver: rk4, step: 0.01}
blocks:
  c: {type: constant, value: -0.5}
  f: {type: math_function, function: exp}
  i: {type: integrator}
wires:
  - c -> f
  - f -> i
""")
    system = compile_plan(gflow.load(str(p)).plan, fused=False)
    roles = {system.origin("rhs", n): text.strip() for n, text in enumerate(system.source["rhs"].splitlines(), 1)}
    assert roles[(1, "output")] == "s1 = O1(t, None, (s0, ), P1)"
    assert roles[(2, "derivative")].startswith("d0 = s1")  # the integrator's kernel, dx0 = u0, on rows


def test_compiled_system_is_built_by_keyword_from_the_generator():
    """compile_plan's result is a dataclass whose functions the Generator wrote, one method each."""
    import dataclasses

    from gflow.compile import CompiledSystem, Generator
    m = gflow.load(os.path.join(ROOT, "diagrams", "discrete_pid_motor.yaml"))  # sampled: hit functions too
    system = m.system
    assert dataclasses.is_dataclass(CompiledSystem) and isinstance(system.generator, Generator)
    for name in ("rhs", "signals", "init", "major_update"):
        code, table = getattr(system.generator, name)()
        assert code == system.source[name] and table == system.origins[name]
    rates = frozenset(m.plan.rates)
    system.hit(rates)
    name, code, table = system.generator.hit(rates)
    assert code == system.source[name] and table == system.origins[name]
    assert any(role == "update" for _, role in table.values())  # the sampled PID's update, a method call

