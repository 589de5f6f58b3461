"""The hybrid scheduler: sample hits, holds, rates and offsets, output grids, breakpoints, step control, failures."""

from __future__ import annotations

import functools
import math
import os
import textwrap

import numpy as np
import pytest
from scipy.integrate import solve_ivp

import gflow.blocks.continuous
import gflow.blocks.math
import gflow
from gflow.block import MAJOR, REGISTRY, Block, Param
from gflow.errors import BlockRuntimeError, SolverError
from gflow.params import FLOAT


def model(tmp_path, text: str, **kw):
    p = tmp_path / "d.yaml"
    p.write_text(textwrap.dedent(text))
    return gflow.load(str(p), **kw)


@pytest.fixture
def recorders():
    """Test-only blocks that record when the engine calls them (removed from the registry afterwards)."""

    class SampleRecorder(Block):
        """Test only: a sampled block that records the times of its hits."""

        type_name = "test_sample_recorder"
        outputs = ()
        params = (Param("sample_time", FLOAT, "s", gt=0), Param("offset", FLOAT, "s", default=0.0, ge=0))
        n_states = 1
        direct_feedthrough = False

        def prepare(self, p):
            p.hits = []
            return p

        def output(self, t, x, u, p):
            return ()

        def update(self, t, x, u, p):
            p.hits.append(t)
            return x

    class StepRecorder(Block):
        """Test only: updated once per accepted step; records the step end times."""

        type_name = "test_step_recorder"
        outputs = ()
        n_states = 1
        sample_time = MAJOR
        direct_feedthrough = False

        def prepare(self, p):
            p.times = []
            return p

        def output(self, t, x, u, p):
            return ()

        def update(self, t, x, u, p):
            p.times.append(t)
            return x

    yield SampleRecorder, StepRecorder
    for name in ("test_sample_recorder", "test_step_recorder"):
        REGISTRY.pop(name, None)


def params_of(m, name):
    return next(a.info.params for a in m.checked.atoms if a.info.name == name)


# --- sample hits ------------------------------------------------------------------------------

@pytest.mark.parametrize("solver, extra", [("rk4", "step: 0.05"), ("rk45", "rtol: 1.0e-6"), ("euler", "step: 0.03")])
def test_sample_hits_are_computed_from_k_without_drift(tmp_path, recorders, solver, extra):
    m = model(tmp_path, f"""\
        gflow: 1
        simulation: {{stop: 100.0, solver: {solver}, {extra}, output_step: 1.0}}
        blocks:
          src:  {{type: sine, frequency: 0.1}}
          lag:  {{type: transfer_function, num: [1.0], den: [1.0, 1.0]}}
          hits: {{type: test_sample_recorder, sample_time: 0.1, offset: 0.05}}
          steps: {{type: test_step_recorder}}
        wires:
          - src -> lag
          - lag -> hits
          - lag -> steps
        """)
    r = m.run()
    assert r.ok
    hits = params_of(m, "hits").hits
    expected = [0.05 + k * 0.1 for k in range(1000)]  # t_k = offset + k*T from k, up to 99.95
    assert hits == expected  # exactly: no accumulated 0.1 + 0.1 + ...
    steps = set(params_of(m, "steps").times)
    assert set(expected) <= steps  # every hit is the end of a solver step
    assert r.stats.sample_hits == 1000


def test_discrete_output_is_held_between_hits_and_rates_and_offsets_mix(tmp_path):
    m = model(tmp_path, """\
        gflow: 1
        simulation: {stop: 1.0, solver: rk4, step: 0.01, output_step: 0.01}
        blocks:
          ramp: {type: ramp, slope: 2.0}
          fast: {type: zero_order_hold, sample_time: 0.1}
          slow: {type: zero_order_hold, sample_time: 0.25, offset: 0.05}
          dly:  {type: unit_delay, sample_time: 0.1, x0: -1.0}
        wires:
          - ramp -> fast
          - ramp -> slow
          - ramp -> dly
        """)
    r = m.run()
    t = r.t
    assert len(t) == 101
    k_fast = np.floor(t / 0.1 + 1e-9)
    np.testing.assert_allclose(r["fast.y"], 2.0 * 0.1 * k_fast, atol=1e-12)
    # the slow hold: its initial value (the ramp at t=0) until its first hit at 0.05
    k_slow = np.floor((t - 0.05) / 0.25 + 1e-9)
    np.testing.assert_allclose(r["slow.y"], np.where(t < 0.05 - 1e-12, 0.0, 2.0 * (0.05 + 0.25 * k_slow)), atol=1e-12)
    # the delay: x0 until its second hit, then the sample of the previous hit
    np.testing.assert_allclose(r["dly.y"], np.where(k_fast < 1, -1.0, 2.0 * 0.1 * (k_fast - 1)), atol=1e-12)
    assert m.plan.rates == [(0.1, 0.0), (0.25, 0.05)]


def test_sampled_controller_on_a_continuous_plant_matches_the_exact_recursion(tmp_path):
    """x' = K (r - x(t_k)) between hits: x_(k+1) = x_k + T K (r - x_k), exact for any RK method."""
    m = model(tmp_path, """\
        gflow: 1
        simulation: {stop: 2.0, solver: rk45, rtol: 1.0e-9, atol: 1.0e-12, output_step: 0.2}
        blocks:
          ref:   {type: constant, value: 1.0}
          err:   {type: sum, signs: "+-"}
          hold:  {type: zero_order_hold, sample_time: 0.2}
          k:     {type: gain, k: 3.0}
          plant: {type: integrator}
        wires:
          - ref -> err.u1
          - plant -> err.u2
          - err -> hold
          - hold -> k
          - k -> plant
        """)
    r = m.run()
    x, expected = 0.0, []
    for _ in range(11):
        expected.append(x)
        x = x + 0.2 * 3.0 * (1.0 - x)
    np.testing.assert_allclose(r["plant.y"], expected, rtol=1e-9, atol=1e-12)


# --- the output grid ---------------------------------------------------------------------------

INTEGRATE_SINE = """\
gflow: 1
simulation: {{stop: 1.0, solver: {solver}, {extra}}}
blocks:
  src: {{type: sine, frequency: 1.5}}
  i:   {{type: integrator}}
wires:
  - src -> i
"""


@pytest.mark.parametrize("solver, extra", [
    ("rk4", "step: 0.01, output_step: 0.015"),       # not a multiple of the step
    ("rk45", "output_step: 0.015, rtol: 1.0e-8, atol: 1.0e-10"),  # dense output
    ("rk23", "output_step: 0.3, rtol: 1.0e-6, atol: 1.0e-9"),     # 0, 0.3, 0.6, 0.9 and the stop time
])
def test_logging_lands_exactly_on_the_output_grid(tmp_path, solver, extra):
    r = model(tmp_path, INTEGRATE_SINE.format(solver=solver, extra=extra)).run()
    dt = 0.015 if "0.015" in extra else 0.3
    n = int(math.floor(1.0 / dt + 1e-9))
    expected_t = [k * dt for k in range(n + 1)] + ([1.0] if abs(n * dt - 1.0) > 1e-12 else [])
    assert r.t.tolist() == expected_t
    w = 2 * np.pi * 1.5
    exact = (1 - np.cos(w * r.t)) / w
    tol = 1e-6 if solver == "rk23" else 1e-8
    np.testing.assert_allclose(r["i.y"], exact, atol=tol)
    assert np.max(np.abs(r["i.y"] - exact)) > 0  # a real integration, not the formula


def test_breakpoints_are_landed_exactly_and_the_jump_starts_the_next_step(tmp_path, recorders):
    for solver, extra in (("rk4", "step: 0.1"), ("rk45", "rtol: 1.0e-6"), ("euler", "step: 0.1")):
        m = model(tmp_path, f"""\
            gflow: 1
            simulation: {{stop: 1.0, solver: {solver}, {extra}}}
            blocks:
              s:     {{type: step, t_step: 0.37}}
              i:     {{type: integrator}}
              steps: {{type: test_step_recorder}}
            wires:
              - s -> i
              - i -> steps
            """)
        r = m.run()
        # a step ends there (MAJOR blocks see its left limit, the instant before the jump)
        assert min(abs(t - 0.37) for t in params_of(m, "steps").times) <= 1e-16
        # the integral of the step is exact: no stage saw the jump before it happened
        assert abs(r["i.y"][-1] - 0.63) < 1e-12, solver


# --- adaptive step control ---------------------------------------------------------------------

FAST_TRANSIENT = """\
gflow: 1
simulation: {{stop: 2.0, solver: {solver}, rtol: 1.0e-6, atol: 1.0e-9, max_step: 0.1, {extra} output_step: 0.001}}
blocks:
  s:   {{type: step, t_step: 1.0}}
  lag: {{type: transfer_function, num: [1.0], den: [1.0e-3, 1.0]}}
wires:
  - s -> lag
"""

# a 50 Hz burst between 1.0 and 1.1 s, integrated: fast, but not stiff (no fast eigenvalue)
BURST = """\
gflow: 1
simulation: {{stop: 2.0, solver: {solver}, rtol: 1.0e-6, atol: 1.0e-9, max_step: 0.1, min_step: 1.0e-8,
             output_step: 0.001}}
blocks:
  wave:  {{type: sine, frequency: 50.0}}
  gate:  {{type: pulse, period: 10.0, duty: 0.01, t_start: 1.0}}
  burst: {{type: product}}
  i:     {{type: integrator}}
  steps: {{type: test_step_recorder}}
wires:
  - wave -> burst.u1
  - gate -> burst.u2
  - burst -> i
  - i -> steps
"""


@pytest.mark.parametrize("solver", ["rk23", "rk45"])
def test_step_control_rejects_at_a_fast_transient_and_recovers(tmp_path, recorders, solver):
    m = model(tmp_path, BURST.format(solver=solver))
    r = m.run()
    st = r.stats
    assert st.rejected > 0 and st.forced_at_min_step == 0
    # t0, then every accepted step's end; at a breakpoint the left limit first, an ulp before it
    t_all = np.array(params_of(m, "steps").times)
    left = np.flatnonzero(np.diff(t_all) <= 1e-12 * np.maximum(1.0, np.abs(t_all[1:])))
    np.testing.assert_allclose(t_all[left + 1], [1.0, 1.1], rtol=1e-12)  # the gate's edges
    t_all = np.delete(t_all, left)
    h, t = np.diff(t_all), t_all[1:]
    assert np.all(h <= 0.1 * (1 + 1e-12)) and st.max_step_used <= 0.1 * (1 + 1e-12)  # max_step honoured
    assert np.all(h >= 1e-8) and st.min_step_used >= 1e-8                          # min_step honoured
    assert h[t <= 1.0].max() == pytest.approx(0.1)          # large steps before the burst
    assert h[(t > 1.0) & (t <= 1.1)].max() < 5e-3            # small steps in it
    assert h[t > 1.5].max() == pytest.approx(0.1)           # and large ones again after it
    w = 2 * np.pi * 50.0
    tt = np.clip(r.t, 1.0, 1.1)
    exact = (np.cos(w * 1.0) - np.cos(w * tt)) / w
    err = np.max(np.abs(r["i.y"] - exact))
    assert 1e-12 < err < 1e-6


def test_a_stiff_transient_keeps_the_step_at_the_stability_limit(tmp_path, recorders):
    """A 1 ms lag: after its transient an explicit method stays near its stability limit, and accurate."""
    text = FAST_TRANSIENT.format(solver="rk23", extra="min_step: 1.0e-8,")
    m = model(tmp_path, text.replace("wires:", "  steps: {type: test_step_recorder}\nwires:\n  - lag -> steps"))
    r = m.run()
    t_all = np.array(params_of(m, "steps").times)
    h, t = np.diff(t_all), t_all[1:]
    assert r.stats.rejected > 0
    assert 1e-3 < np.median(h[t > 1.5]) < 4e-3  # rk23's real stability limit is about 2.5 tau
    exact = 1.0 - np.exp(-np.maximum(r.t - 1.0, 0.0) / 1e-3)
    assert 1e-12 < np.max(np.abs(r["lag.y"] - exact)) < 1e-4


SATURATED_LOOP = """\
gflow: 1
simulation: {stop: 6.0, solver: rk45, rtol: 1.0e-8, atol: 1.0e-10, output_step: 0.01}
blocks:
  ref:   {type: step, final: 0.2, t_step: 0.5}
  err:   {type: sum, signs: "+-"}
  k:     {type: gain, k: 50.0}
  sat:   {type: saturation, lower: -1.0, upper: 1.0}
  plant: {type: transfer_function, num: [1.0], den: [1.0, 0.2, 4.0]}
wires:
  - ref -> err.u1
  - plant -> err.u2
  - err -> k
  - k -> sat
  - sat -> plant
"""


@functools.lru_cache(maxsize=None)
def _reference(t_eval: tuple):
    def f(t, x):
        u = np.clip(50.0 * ((0.2 if t >= 0.5 else 0.0) - x[0]), -1.0, 1.0)
        return [x[1], u - 4.0 * x[0] - 0.2 * x[1]]
    sol = solve_ivp(f, (0.0, 6.0), [0.0, 0.0], method="RK45", rtol=1e-11, atol=1e-13, t_eval=t_eval,
                    max_step=1e-3)
    return sol.y[0]


def saturated_loop_reference(t_eval):
    return _reference(tuple(t_eval))


def test_rejected_steps_do_not_corrupt_the_reused_first_stage(tmp_path):
    """FSAL after rejections (the k1-aliasing regression), checked against solve_ivp."""
    r = model(tmp_path, SATURATED_LOOP).run()
    assert r.stats.rejected > 50  # the loop leaves and enters saturation: corners the control meets
    ref = saturated_loop_reference(r.t)
    assert np.max(np.abs(r["plant.y"] - ref)) < 1e-6


def test_the_reference_check_would_see_an_aliased_first_stage(tmp_path, monkeypatch):
    """The test above can fail: overwriting k1 with a rejected step's last stage breaks it."""
    import gflow.simulate as sim
    real = sim.stepper

    def aliasing_stepper(tab):
        step = real(tab)

        def aliasing(f, t, x, h, k1, t_cap=math.inf):
            x_new, ks = step(f, t, x, h, k1, t_cap)
            k1[...] = ks[-1]  # what `k1 = K[-1]` did with a reused K array
            return x_new, ks
        return aliasing
    monkeypatch.setattr(sim, "stepper", aliasing_stepper)
    from gflow.compile import CompiledSystem
    monkeypatch.setattr(CompiledSystem, "float_step", lambda self, tab, rtol, atol: None)  # the arrays' step
    r = model(tmp_path, SATURATED_LOOP).run(backend="python")
    assert np.max(np.abs(r["plant.y"] - saturated_loop_reference(r.t))) > 2e-6


# --- convergence through the whole engine, and the statistics ---------------------------------

@pytest.mark.parametrize("solver, order", [("euler", 1), ("heun", 2), ("rk4", 4)])
def test_engine_convergence_slope_on_a_first_order_lag(tmp_path, solver, order):
    errs, hs = [], [0.1, 0.05, 0.025, 0.0125]
    for h in hs:
        r = model(tmp_path, f"""\
            gflow: 1
            simulation: {{stop: 2.0, solver: {solver}, step: {h}, output_step: 0.1}}
            blocks:
              one: {{type: constant, value: 1.0}}
              lag: {{type: transfer_function, num: [1.0], den: [1.0, 1.0]}}
            wires:
              - one -> lag
            """).run()
        errs.append(np.max(np.abs(r["lag.y"] - (1.0 - np.exp(-r.t)))))
    slope = np.polyfit(np.log(hs), np.log(errs), 1)[0]
    assert abs(slope - order) <= 0.3


@pytest.mark.parametrize("solver", ["rk4", "rk45", "euler"])
def test_statistics_count_what_happened(tmp_path, solver):
    m = model(tmp_path, SATURATED_LOOP.replace("solver: rk45, rtol: 1.0e-8, atol: 1.0e-10",
                                               f"solver: {solver}" + (", step: 0.001" if solver != "rk45" else
                                                                      ", rtol: 1.0e-6")))
    calls = [0]
    rhs = m.system.rhs
    floats = m.system._namespace["rhs_floats"]  # what a single run's float step calls

    def counting(t, x):
        calls[0] += 1
        return rhs(t, x)

    def counting_floats(t, *q):
        calls[0] += 1
        return floats(t, *q)
    m.system.rhs = counting
    m.system._namespace["rhs_floats"] = counting_floats
    r = m.run(backend="python")  # the Python functions counted (the C loop's counts: test_native_loop)
    st = r.stats
    assert st.solver == solver and st.nfev == calls[0] > 0
    assert st.wall_s > 0 and st.min_step_used <= st.max_step_used
    if solver != "rk45":
        assert st.steps == 6000 and st.rejected == 0  # 6 s at 1 ms, every step accepted
        assert st.min_step_used == pytest.approx(1e-3) and st.max_step_used == pytest.approx(1e-3)
    else:
        assert st.steps > 50 and st.rejected > 0


# --- failures --------------------------------------------------------------------------------

def test_division_by_a_signal_crossing_zero_names_the_block_and_the_time(tmp_path):
    r = model(tmp_path, """\
        gflow: 1
        simulation: {stop: 2.0, solver: rk4, step: 0.1}
        blocks:
          one: {type: constant, value: 1.0}
          r:   {type: ramp, slope: 1.0, initial: -1.0}
          q:   {type: product, ops: "*/"}
          i:   {type: integrator}
        wires:
          - one -> q.u1
          - r -> q.u2
          - q -> i
        """).run()
    e = r.error
    assert isinstance(e, SolverError) and e.code == "E310"
    assert e.block == "q" and e.t == pytest.approx(1.0)
    assert "Inf" in str(e) and "u = (1.0, 0.0)" in str(e)
    assert len(r.t) == 10 and r.t[-1] == pytest.approx(0.9)  # what was logged before is kept
    assert not r.ok


def test_an_adaptive_solver_retries_a_nan_trial_step_before_it_gives_up(tmp_path):
    """x' = -sqrt(x), x(0) = 1: x = (1 - t/2)^2 reaches 0 at t = 2, where trial steps go negative."""
    r = model(tmp_path, """\
        gflow: 1
        simulation: {stop: 3.0, solver: rk45, rtol: 1.0e-6, atol: 1.0e-9}
        blocks:
          x:    {type: integrator, x0: 1.0}
          root: {type: math_function, function: sqrt}
          neg:  {type: gain, k: -1.0}
        wires:
          - x -> root
          - root -> neg
          - neg -> x
        """).run()
    e = r.error
    assert isinstance(e, SolverError) and e.block == "root" and "became NaN" in str(e)
    assert e.t == pytest.approx(2.0, abs=1e-3)
    assert r.stats.rejected > 10  # shrunk down to min_step first
    ok = r.t < 1.99
    np.testing.assert_allclose(r["x.y"][ok], (1 - r.t[ok] / 2) ** 2, atol=1e-5)


def test_an_unstable_loop_with_euler_stops_with_the_block_and_time(tmp_path):
    r = model(tmp_path, """\
        gflow: 1
        simulation: {stop: 100.0, solver: euler, step: 0.5}
        blocks:
          ref:   {type: constant, value: 1.0}
          err:   {type: sum, signs: "+-"}
          plant: {type: transfer_function, num: [100.0], den: [1.0, 1.0]}
        wires:
          - ref -> err.u1
          - plant -> err.u2
          - err -> plant
        """).run()
    e = r.error
    assert isinstance(e, SolverError) and e.block == "plant"
    assert 0 < e.t < 100 and np.all(np.isfinite(r["plant.y"]))
    assert r.t[-1] < e.t


@pytest.mark.parametrize("solver", ["rk4", "rk45"])
def test_a_block_that_raises_gives_block_t_u_and_x(tmp_path, monkeypatch, solver):
    real = gflow.blocks.continuous.Integrator.derivative

    def failing(self, t, x, u, p):
        if t > 0.5:
            raise ValueError("broken")
        return real(self, t, x, u, p)
    monkeypatch.setattr(gflow.blocks.continuous.Integrator, "derivative", failing)
    monkeypatch.setattr(gflow.blocks.continuous.Integrator, "kernel", lambda self, p, w=None: None)  # the method runs
    r = model(tmp_path, f"""\
        gflow: 1
        simulation: {{stop: 1.0, solver: {solver}, step: 0.1}}
        blocks:
          c: {{type: constant, value: 2.0}}
          g: {{type: gain, k: 3.0}}
          i: {{type: integrator, x0: 1.0}}
        wires:
          - c -> g
          - g -> i
        """).run()
    e = r.error
    assert isinstance(e, BlockRuntimeError) and e.code == "E301"
    assert e.block == "i" and 0.5 < e.t <= 0.6 + 1e-12
    assert e.u == (6.0,)
    assert e.x == pytest.approx([1.0 + 6.0 * e.t], rel=1e-6)  # the state at that stage
    assert isinstance(e.cause, ValueError)
    assert "derivative raised ValueError: broken" in str(e) and "block 'i'" in str(e)


def test_an_output_that_raises_is_named_too(tmp_path, monkeypatch):
    def failing(self, t, x, u, p):
        raise ZeroDivisionError("float division by zero")
    monkeypatch.setattr(gflow.blocks.math.Gain, "output", failing)
    monkeypatch.setattr(gflow.blocks.math.Gain, "kernel", lambda self, p, w=None: None)
    r = model(tmp_path, """\
        gflow: 1
        simulation: {stop: 1.0, solver: rk4, step: 0.1}
        blocks:
          c: {type: constant, value: 2.0}
          g: {type: gain, k: 3.0}
        wires:
          - c -> g
        """).run()
    assert isinstance(r.error, BlockRuntimeError) and r.error.block == "g" and r.error.u == (2.0,)
    assert r.error.t == 0.0 and len(r.t) == 0


def test_a_kernel_that_raises_is_named_like_a_method(tmp_path, monkeypatch):
    """A block's kernel is pasted into the generated code; an exception there still names the block."""
    from gflow.kernel import Kernel
    monkeypatch.setattr(gflow.blocks.math.Gain, "kernel", lambda self, p, w=None: Kernel(output=("y0 = u0 / 0.0",)))
    r = model(tmp_path, """\
        gflow: 1
        simulation: {stop: 1.0, solver: rk4, step: 0.1}
        blocks:
          c: {type: constant, value: 2.0}
          g: {type: gain, k: 3.0}
        wires:
          - c -> g
        """).run()
    e = r.error
    assert isinstance(e, BlockRuntimeError) and e.block == "g" and e.u == (2.0,)
    assert "output raised ZeroDivisionError" in str(e)


@pytest.mark.parametrize("fused", [True, False])
def test_a_blocks_modes_that_raise_are_named_too(tmp_path, monkeypatch, fused):
    """The mode update (a PID's clamp) is generated code too: a failure there names the block."""
    import dataclasses

    import gflow.blocks.control
    if fused:
        real = gflow.blocks.control.PID.kernel
        monkeypatch.setattr(gflow.blocks.control.PID, "kernel",
                            lambda self, p, w=None: dataclasses.replace(real(self, p, w), modes=("nm0 = u0 / 0.0",)))
    else:
        def failing(self, t, x, u, p):
            raise ValueError("no mode")
        monkeypatch.setattr(gflow.blocks.control.PID, "modes", failing)
        monkeypatch.setattr(gflow.blocks.control.PID, "kernel", lambda self, p, w=None: None)
    r = model(tmp_path, """\
        gflow: 1
        simulation: {stop: 1.0, solver: rk45}
        blocks:
          c: {type: constant, value: 2.0}
          pid: {type: pid, kp: 1.0, ki: 1.0, upper: 1.0}
        wires:
          - c -> pid
        """).run()
    e = r.error
    assert isinstance(e, BlockRuntimeError) and e.block == "pid" and e.u == (2.0,) and e.t == 0.0
    assert ("modes raised ZeroDivisionError" if fused else "modes raised ValueError: no mode") in str(e)


def test_ctrl_c_keeps_what_was_logged(tmp_path, ctrl_c_after_half_a_second):
    r = model(tmp_path, """\
        gflow: 1
        simulation: {stop: 1.0, solver: rk4, step: 0.1, output_step: 0.1}
        blocks:
          c: {type: constant, value: 2.0}
          g: {type: gain, k: 3.0}
          i: {type: integrator}
        wires:
          - c -> g
          - g -> i
        """).run()
    assert r.interrupted and r.error is None and not r.ok
    assert r.t.tolist() == pytest.approx([0.0, 0.1, 0.2, 0.3, 0.4, 0.5])
    np.testing.assert_allclose(r["i.y"], 6.0 * r.t, atol=1e-12)
    assert len(r["g.y"]) == len(r.t)


SLIDE = """\
gflow: 1
name: slide
simulation: {{stop: {stop}, solver: rk45, rtol: 1.0e-6, atol: 1.0e-9}}
blocks:
  s: {{type: sign}}
  g: {{type: gain, k: -1.0}}
  x: {{type: integrator, x0: 0.1}}
wires: [x -> s, s -> g, g -> x]
"""


def test_a_solution_sliding_on_a_switch_is_finished_and_the_summary_says_where_it_began(tmp_path):
    """x' = -sign(x) from 0.1: x reaches 0 at t = 0.1 and stays there, sign(x) flipping at every
    stage; rk45 shrinks its steps to about 1e-8 s. The run ends, right, and its summary warns."""
    r = model(tmp_path, SLIDE.format(stop=0.1002)).run()
    t = r.t
    np.testing.assert_allclose(r["x.y"], np.maximum(0.1 - t, 0.0), rtol=0, atol=1e-6)
    st = r.stats
    assert st.tiny_steps >= 1000 and 0.1 <= st.chatter_t < 0.1002
    assert f"steps shorter than 1e-06 of the run's span and 0.0001 of its longest step (the 1000th at t = {st.chatter_t:.6g} s)" in st.summary()
    assert "blocks that switch: s (sign))" in st.summary()  # the diagram's blocks whose output jumps


def test_a_run_stuck_on_a_switch_stops_saying_where_and_how_to_go_on(tmp_path):
    """x' = -sign(x) for 1 s: sliding from t = 0.1 on at steps of 1e-8 s would take 1e8 steps (hours).
    After STUCK_STEPS tiny steps in a row the run stops with E311, naming the switch and the fixes,
    and keeps what it logged; the min_step it suggests then finishes the run, accepted at min_step."""
    r = model(tmp_path, SLIDE.format(stop=1.0)).run()
    e = r.error
    assert isinstance(e, SolverError) and e.code == "E311" and 0.1 < e.t < 0.2
    assert "stuck on a switch" in str(e) and "s (sign)" in str(e) and "--min-step 1e-05" in str(e)
    assert r.t[-1] <= e.t and len(r.t) > 100 and not r.ok
    np.testing.assert_allclose(r["x.y"], np.maximum(0.1 - r.t, 0.0), rtol=0, atol=1e-6)
    r = model(tmp_path, SLIDE.format(stop=1.0).replace("atol: 1.0e-9", "atol: 1.0e-9, min_step: 1.0e-5")).run()
    assert r.ok and r.t[-1] == 1.0 and r.stats.forced_at_min_step > 1000
    np.testing.assert_allclose(r["x.y"], np.maximum(0.1 - r.t, 0.0), rtol=0, atol=1e-6)


def test_a_relay_without_hysteresis_sliding_is_stuck_and_named(tmp_path):
    """x' = -relay(x) with on_point = off_point = 0: the relay's output jumps inside steps (it is
    updated once a step, but its output reads u), so it is named, and the run stops."""
    r = model(tmp_path, """\
        gflow: 1
        simulation: {stop: 1.0, solver: rk45, rtol: 1.0e-6, atol: 1.0e-9}
        blocks:
          r: {type: relay, on_point: 0.0, off_point: 0.0, on_value: -1.0, off_value: 1.0}
          x: {type: integrator, x0: 0.1}
        wires: [x -> r, r -> x]
        """).run()
    assert r.error is not None and r.error.code == "E311" and "r (relay)" in str(r.error)
    np.testing.assert_allclose(r["x.y"], np.maximum(0.1 - r.t, 0.0), rtol=0, atol=1e-6)


def test_a_switch_behind_a_block_updated_once_a_step_is_named(tmp_path):
    """A delay's output moves inside a step (it reads its history at t - delay): a sign behind it
    switches inside steps, though the delay is updated once a step."""
    from gflow.simulate import switching_blocks
    text = SLIDE.format(stop=0.2).replace(
        "wires: [x -> s, s -> g, g -> x]",
        "  d: {type: transport_delay, delay: 0.01}\nwires: [x -> d, d -> s, s -> g, g -> x]")
    assert switching_blocks(model(tmp_path, text).system.plan) == ["s (sign)"]


def test_small_steps_that_did_not_collapse_are_not_stuck(tmp_path, monkeypatch):
    """A stiff loop (x' = 1e4 (sign(sin 2 pi t) - x)) steps at its stability limit, every step
    shorter than TINY_STEP of the span here: its steps are all alike, not collapsed from longer
    ones, so they are not tiny: no warning, and it runs on."""
    import gflow.runstats as runstats
    monkeypatch.setattr(runstats, "TINY_STEP", 1.0)
    monkeypatch.setattr(runstats, "STUCK_STEPS", 500)
    r = model(tmp_path, """\
        gflow: 1
        simulation: {stop: 0.5, solver: rk45, rtol: 1.0e-3, atol: 1.0e-3}
        blocks:
          w: {type: sine, frequency: 1.0}
          s: {type: sign}
          e: {type: sum, signs: "+-"}
          k: {type: gain, k: 1.0e4}
          x: {type: integrator}
        wires: [w -> s, s -> e.u1, x -> e.u2, e -> k, k -> x]
        """).run()
    assert r.ok and r.stats.steps > 1000 and r.stats.max_step_used < 1e-3 * 0.5
    assert r.stats.tiny_steps == 0 and "warning" not in r.stats.summary()
    r = model(tmp_path, SLIDE.format(stop=1.0)).run()
    assert r.error is not None and r.error.code == "E311"


def test_an_ordinary_run_has_no_chatter_warning(tmp_path):
    r = model(tmp_path, SLIDE.format(stop=0.09)).run()
    assert r.stats.tiny_steps == 0 and "warning" not in r.stats.summary()
    m = gflow.load(os.path.join(os.path.dirname(__file__), "..", "diagrams", "maglev_pid.yaml"))
    assert "warning" not in m.run().stats.summary()


def test_a_switch_fed_only_by_sampled_signals_is_not_named(tmp_path):
    """A sign behind a zero-order hold jumps at sample hits only, where steps end anyway."""
    from gflow.simulate import switching_blocks
    text = SLIDE.format(stop=0.2)
    sampled = text.replace("wires: [x -> s, s -> g, g -> x]",
                           "  h: {type: zero_order_hold, sample_time: 0.01}\nwires: [x -> h, h -> s, s -> g, g -> x]")
    assert "zero_order_hold" in sampled
    assert switching_blocks(model(tmp_path, text).system.plan) == ["s (sign)"]
    assert switching_blocks(model(tmp_path, sampled).system.plan) == []


def test_progress_hears_where_a_long_run_is(tmp_path):
    """simulate(progress=...) is called every PROGRESS_STEPS accepted steps with the time reached."""
    from gflow.simulate import PROGRESS_STEPS
    seen = []
    r = model(tmp_path, SLIDE.format(stop=0.1002)).run(progress=lambda t, st: seen.append((t, st.steps)))
    assert len(seen) == r.stats.steps // PROGRESS_STEPS >= 1
    assert [s for _, s in seen] == [PROGRESS_STEPS * (k + 1) for k in range(len(seen))]
    assert all(0 < t <= 0.1002 for t, _ in seen) and [t for t, _ in seen] == sorted(t for t, _ in seen)


# --- blocks fed only by sampled signals: computed at the hits, held between (inherited rates) ----

HELD = """\
gflow: 1
name: held
simulation: {stop: 0.1, solver: rk45, rtol: 1.0e-9, atol: 1.0e-12, output_step: 0.001}
blocks:
  w:  {type: sine, frequency: 3.0}
  a:  {type: zero_order_hold, sample_time: 0.01}
  b:  {type: zero_order_hold, sample_time: 0.015, offset: 0.002}
  sq: {type: product, ops: "**"}
  s:  {type: sum, signs: "+-"}
  g:  {type: gain, k: 2.0}
  i:  {type: integrator}
wires: [w -> a, w -> b, a -> sq.u1, a -> sq.u2, sq -> s.u1, b -> s.u2, s -> g, g -> i]
log: [g.y, i.y]
"""


def _held(t, T, off=0.0):
    """sin(6 pi t_k) at the latest hit t_k = off + k T <= t (0 before the first)."""
    k = np.floor((t - off) / T + 1e-9)
    return np.where(k >= 0, np.sin(6 * np.pi * (off + k * T)), 0.0)


def test_blocks_fed_by_sampled_signals_are_computed_at_their_hits_and_held(tmp_path):
    """sq, s and g see only zero-order holds: the plan holds them (s and g at the hits of both
    rates), the right-hand side reads them, and they are what the blocks compute from the held
    samples: g = 2 (a^2 - b), and the integral of that staircase, exactly."""
    m = model(tmp_path, HELD)
    plan = m.system.plan
    by_name = {a.info.name: i for i, a in enumerate(plan.checked.atoms)}
    fast, slow = (0.01, 0.0), (0.015, 0.002)
    assert {plan.checked.atoms[i].info.name: rs for i, rs in plan.inherited.items()} == {
        "sq": frozenset({fast}), "s": frozenset({fast, slow}), "g": frozenset({fast, slow})}
    rhs = m.system.source["rhs"] + m.system.source.get("rhs_floats", "")
    assert f"# K{by_name['g']} output" not in rhs and f"# K{by_name['g']} output" in m.system.source["init"]
    assert "at the hits of its inputs (0.01 s, 0.015 s), held between" in plan.describe()
    r = m.run()
    t = r.t
    g = 2 * (_held(t, 0.01) ** 2 - _held(t, 0.015, 0.002))
    np.testing.assert_allclose(r["g.y"], g, rtol=0, atol=1e-12)
    fine = np.linspace(0, 0.1, 100_001)  # the staircase integrated on a grid that holds every hit
    gf = 2 * (_held(fine, 0.01) ** 2 - _held(fine, 0.015, 0.002))
    integral = np.concatenate(([0.0], np.cumsum(gf[:-1] * np.diff(fine))))
    np.testing.assert_allclose(r["i.y"], np.interp(t, fine, integral), rtol=0, atol=3e-6)


def test_held_blocks_give_what_computing_them_at_every_evaluation_gives(tmp_path, monkeypatch):
    """The rig twin (a Hall table and a bias behind the ADC's zero-order hold): held or not, the
    same run to rounding, for a single run and a batch."""
    import gflow.plan
    from gflow.sweep import sweep
    rig = os.path.join(os.path.dirname(__file__), "..", "diagrams", "maglev_pid_rig.yaml")
    settings = {"solver": "rk23", "rtol": 1e-6, "atol": 1e-9, "stop": 0.5}
    held = gflow.load(rig, settings=settings)
    assert {held.system.plan.checked.atoms[i].info.name for i in held.system.plan.inherited} == {"beam/calib", "beam/rest"}
    grid = {"pid.kp": "1,2"}
    runs = [held.run(), sweep(rig, grid=grid, metrics=["beam.y"], settings=settings)]
    monkeypatch.setattr(gflow.plan, "inherited_rates", lambda plan: {})
    every = gflow.load(rig, settings=settings)
    assert not every.system.plan.inherited
    again = [every.run(), sweep(rig, grid=grid, metrics=["beam.y"], settings=settings)]
    np.testing.assert_allclose(runs[0]["beam.y"], again[0]["beam.y"], rtol=0, atol=1e-12)
    assert runs[0].stats.steps == again[0].stats.steps
    assert runs[1].reports[0].batched and len(runs[1].ok) == 2 and runs[1].metrics
    for c in runs[1].metrics:
        np.testing.assert_allclose(runs[1].column(c), again[1].column(c), rtol=1e-12, atol=1e-15)


def test_a_block_that_reads_time_is_not_held(tmp_path, monkeypatch):
    """A stateless block whose output reads t itself (reads_time) is evaluated at every point
    even behind a zero-order hold: u t grows between the hits."""

    class Ramped(Block):
        """Test only: y = u t."""
        type_name = "test_ramped"
        inputs = (gflow.blocks.math.Gain.inputs[0],)
        outputs = (gflow.blocks.math.Gain.outputs[0],)
        reads_time = True

        def output(self, t, x, u, p):
            return u[0] * t

    monkeypatch.setitem(REGISTRY, "test_ramped", Ramped)
    m = model(tmp_path, """\
        gflow: 1
        simulation: {stop: 0.1, solver: rk4, step: 0.001, output_step: 0.001}
        blocks:
          c: {type: constant, value: 3.0}
          h: {type: zero_order_hold, sample_time: 0.01}
          r: {type: test_ramped}
        wires: [c -> h, h -> r]
        """)
    assert not m.system.plan.inherited
    r = m.run()
    np.testing.assert_allclose(r["r.y"], 3.0 * r.t, rtol=0, atol=1e-12)


# --- a fixed-step run logs on its step grid (as Simulink's) -----------------------------------

DECAY = """\
gflow: 1
simulation: {{stop: 1.0, solver: rk4, step: 0.01, output_step: {output_step}}}
blocks:
  k: {{type: gain, k: -1.0}}
  x: {{type: integrator, x0: 1.0}}
wires: [x -> k, k -> x]
"""


def test_an_output_step_finer_than_the_fixed_step_is_raised_to_it_with_a_warning(tmp_path, capsys):
    """x' = -x at rk4's 10 ms asked to log every 1 ms: the run takes its 100 steps of 10 ms (not
    1,000 of 1 ms), logs them, and its summary says so in a warning line (the command line's too)."""
    from gflow.cli import main
    r = model(tmp_path, DECAY.format(output_step=0.001)).run()
    assert r.ok and r.stats.steps == 100 and len(r.t) == 101 and r.settings.output_step == 0.01
    np.testing.assert_allclose(r.t, np.arange(101) * 0.01, rtol=0, atol=1e-15)
    # rk4's global error at h = 0.01 on x' = -x: about h^4/120 t e^-t, < 1e-10
    np.testing.assert_allclose(r["x.y"], np.exp(-r.t), rtol=0, atol=1e-10)
    line = ("warning: output_step 0.001 s is finer than the fixed step 0.01 s of rk4: logged on the step grid, "
            "every 0.01 s")
    assert line in r.stats.summary()
    assert main(["run", str(tmp_path / "d.yaml")]) == 0
    assert f"\n  {line}" in capsys.readouterr().out
    # on the command line too: a finer --output-step than --step
    r = model(tmp_path, DECAY.format(output_step=0.01), settings={"step": 0.02, "output_step": 0.005}).run()
    assert r.stats.steps == 50 and r.settings.output_step == 0.02 and "every 0.02 s" in r.stats.summary()


@pytest.mark.parametrize("output_step", [0.01, 0.05])
def test_an_output_step_on_or_above_the_step_grid_is_kept_without_a_warning(tmp_path, output_step):
    r = model(tmp_path, DECAY.format(output_step=output_step)).run()
    assert r.stats.steps == 100 and "warning" not in r.stats.summary()
    np.testing.assert_allclose(np.diff(r.t), output_step, rtol=1e-9)


def test_a_variable_step_run_logs_on_a_finer_output_step_through_its_dense_output(tmp_path):
    text = DECAY.format(output_step=0.001).replace("solver: rk4, step: 0.01", "solver: rk45, step: 0.01, rtol: 1.0e-8")
    r = model(tmp_path, text).run()
    assert len(r.t) == 1001 and "warning" not in r.stats.summary() and r.stats.steps < 1000
    np.testing.assert_allclose(r["x.y"], np.exp(-r.t), rtol=0, atol=1e-7)


# --- the run's statistics record themselves ---------------------------------------------------

def test_run_stats_count_what_the_loop_records():
    from gflow.runstats import MAX_MIN_STEP_TIMES, RunStats
    st = RunStats(solver="rk45")
    st.watch_steps(2.0, adaptive=True)
    for k in range(MAX_MIN_STEP_TIMES + 3):
        st.record_forced(0.1 * k)
    st.record_rejection(0.5)
    st.record_evaluations(6)
    st.record_hit()
    st.record_switch()
    st.record_failed_variant(3, 0.7)
    for h in (0.01, 0.02, 0.005):
        st.record_step(1.0, h, switching=list)
    assert (st.steps, st.rejected, st.last_rejected_t, st.nfev, st.sample_hits, st.switches_located) == \
        (3, 1, 0.5, 6, 1, 1)
    assert st.forced_at_min_step == MAX_MIN_STEP_TIMES + 3 and len(st.forced_times) == MAX_MIN_STEP_TIMES
    assert (st.min_step_used, st.max_step_used, st.failed_variants) == (0.005, 0.02, {3: 0.7})
    assert st.tiny_limit == 2e-6 and st.tiny_steps == 0
    st.record_step(1.0, 1e-9, switching=list)  # shorter than 1e-6 of the span and 1e-4 of the longest step
    assert st.tiny_steps == 1
    assert "1 mode switch located" in st.summary() and "23 steps accepted at min_step" in st.summary()
