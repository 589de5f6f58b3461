"""The C loop (gflow.native.loop, driven by gflow.native.segment) against the Python loop: the same
steps and the same logged values, on every example diagram with a C form and every explicit solver.

The reference is the Python path itself (backend="python"), which the rest of the suite checks
against analytic results and scipy. Fixed-step runs log at step ends: bit-equal. Adaptive runs
take the same steps (counts and step sizes equal, as the error norm is computed operation for
operation); their rows inside steps come from the dense output, whose numpy dot products
(BLAS) may sum in another order than the C: within 1e-12 of the signal's scale.
"""

from __future__ import annotations

import _thread
import glob
import random
import re
import threading
from pathlib import Path

import numpy as np
import pytest

from gflow import api
from gflow.budget import estimate
from gflow.cli import main
from gflow.errors import DiagramError, UsageError
from gflow.native import build
from gflow.simulate import Simulation, simulate

pytestmark = pytest.mark.skipif(build.compiler() is None, reason="no C compiler")

ROOT = Path(__file__).resolve().parents[1]
EXPLICIT = ("euler", "heun", "rk4", "rk23", "rk45")
REL = 1e-12
COUNTS = ("steps", "rejected", "nfev", "min_step_used", "max_step_used", "forced_at_min_step", "sample_hits",
          "switches_located", "tiny_steps", "forced_times")
# no C form (a block without a kernel, one updated after every step, an algebraic loop)
PYTHON_ONLY = {"stick_slip.yaml": "friction", "maglev_pid_delay.yaml": "link", "algebraic_loop.yaml": "algebraic"}
DIAGRAMS = sorted(Path(p).name for p in glob.glob(str(ROOT / "diagrams" / "*.yaml")))
NATIVE = [d for d in DIAGRAMS if d not in PYTHON_ONLY]

# a mass on a spring whose velocity integrator stops at its limits: modes, located inside adaptive steps
LIMITED = """\
gflow: 1
name: limited
simulation: {stop: 20.0, solver: rk45, rtol: 1.0e-6, atol: 1.0e-10, output_step: 0.01}
blocks:
  force:    {type: step, final: 1.0, t_step: 1.0}
  net:      {type: sum, signs: "+--"}
  vel:      {type: integrator, x0: 0.0, upper: 0.3, lower: -0.2}
  pos:      {type: integrator, x0: 0.0}
  damper:   {type: gain, k: 0.5}
  spring:   {type: gain, k: 4.0}
wires:
  - force -> net.u1
  - damper -> net.u2
  - spring -> net.u3
  - net -> vel
  - vel -> pos, damper
  - pos -> spring
log: [force.y, pos.y, vel.y]
"""

# x' = x^2 from 1: Inf at t = 1, where the product block's output overflows first
BLOWUP = """\
gflow: 1
name: blowup
simulation: {stop: 2.0, solver: rk45}
blocks:
  i: {type: integrator, x0: 1.0}
  p: {type: product, ops: "**"}
wires:
  - i -> p.u1, p.u2
  - p -> i
log: [i.y, p.y]
"""


# x' = -sign(x) from 0.1: it slides on x = 0 from t = 0.1 at steps of about 1e-8 s (chatter, then stuck)
SLIDE = """\
gflow: 1
name: slide
simulation: {stop: 1.0, solver: rk45, rtol: 1.0e-6, atol: 1.0e-9}
blocks:
  s: {type: sign}
  g: {type: gain, k: -1.0}
  x: {type: integrator, x0: 0.1}
wires: [x -> s, s -> g, g -> x]
"""


def both(path, **settings):
    """The run of the diagram at path on both backends: (python, c)."""
    m = api.load(str(path), settings=settings)
    with np.errstate(all="ignore"):
        py = simulate(m.system, m.settings, backend="python")
        c = simulate(m.system, m.settings, backend="c")
    assert py.stats.backend == "python" and c.stats.backend == "c"
    return py, c


def assert_same(py, c):
    """The same steps, times, errors; every logged value within REL of its signal's scale."""
    for k in COUNTS:
        assert getattr(c.stats, k) == getattr(py.stats, k), k
    assert str(c.error) == str(py.error)
    assert c.interrupted == py.interrupted
    np.testing.assert_array_equal(c.t, py.t)
    for name, want in py.data.items():
        got = c.data[name]
        assert got.shape == want.shape, name
        finite = np.isfinite(want)
        np.testing.assert_array_equal(np.isfinite(got), finite, err_msg=name)
        scale = np.max(np.abs(want[finite])) if finite.any() else 0.0
        np.testing.assert_allclose(got[finite], want[finite], rtol=REL, atol=REL * scale, err_msg=name)


def write(tmp_path, text: str, name: str) -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


@pytest.mark.parametrize("solver", EXPLICIT)
@pytest.mark.parametrize("diagram", NATIVE)
def test_every_diagram_and_solver(diagram, solver):
    py, c = both(ROOT / "diagrams" / diagram, solver=solver)
    assert_same(py, c)
    if solver in ("euler", "heun", "rk4"):  # rows at step ends only: bit-equal
        for name in py.data:
            np.testing.assert_array_equal(c.data[name], py.data[name])


@pytest.mark.parametrize("settings", [
    {"solver": "rk45", "max_step": 0.003}, {"solver": "rk23", "max_step": 0.05, "output_step": 0.0005},
    {"solver": "rk45", "output_step": 0.1, "rtol": 1e-8, "atol": 1e-10}, {"solver": "rk23", "output_step": 0.0123},
    {"solver": "rk4", "step": 0.0005, "output_step": 0.002}, {"solver": "heun", "step": 0.002, "output_step": 0.0033},
    {"solver": "euler", "step": 0.0007}, {"solver": "rk45", "min_step": 2e-4, "max_step": 0.01},
    {"solver": "rk23", "start": 0.0525, "output_step": 0.004}, {"solver": "rk4", "start": 0.0525, "step": 0.0011}])
@pytest.mark.parametrize("diagram", ["maglev_pid.yaml", "multirate.yaml", "discrete_pid_motor.yaml"])
def test_step_and_log_settings(diagram, settings):
    assert_same(*both(ROOT / "diagrams" / diagram, stop=0.5, **settings))


@pytest.mark.parametrize("solver", ["rk45", "rk4"])
def test_more_rows_than_the_log_buffer(solver):
    """Rows past the C's buffer (MAX_BUFFER_ROWS) come back in several segments, none lost."""
    py, c = both(ROOT / "diagrams" / "mass_spring_damper.yaml", solver=solver, stop=4.0, output_step=4e-5,
                 **({"step": 4e-5} if solver == "rk4" else {}))
    assert len(c.t) == 100001
    assert_same(py, c)


@pytest.mark.parametrize("solver", EXPLICIT)
def test_mode_switches_equal(tmp_path, solver):
    py, c = both(write(tmp_path, LIMITED, "limited.yaml"), solver=solver)
    assert_same(py, c)
    assert np.max(py["vel.y"]) == 0.3 and np.min(py["vel.y"]) == -0.2  # it did stop at both limits
    if solver in ("rk23", "rk45"):
        assert py.stats.switches_located >= 2


@pytest.mark.parametrize("solver", EXPLICIT)
def test_clamping_pid_equal(tmp_path, solver):
    """The paper's loop with the PID clamped at +-1 V on a setpoint it just reaches (its modes)."""
    text = (ROOT / "diagrams" / "maglev_pid.yaml").read_text()
    text = text.replace("kd: 0.022, n: 10000}", "kd: 0.022, n: 10000, lower: -1.0, upper: 1.0}")
    text = text.replace("diagram: parts/", f"diagram: {ROOT / 'diagrams' / 'parts'}/").replace("final: 1.0", "final: 0.055")
    py, c = both(write(tmp_path, text, "clamped.yaml"), solver=solver, stop=0.3,
                 **({"step": 1e-4} if solver in ("euler", "heun", "rk4") else {}))
    assert np.max(py["pid.y"]) == 1.0
    assert_same(py, c)


@pytest.mark.parametrize("stop", [0.1002, 1.0])
def test_chatter_and_stuck_as_in_python(tmp_path, stop):
    py, c = both(write(tmp_path, SLIDE, "slide.yaml"), stop=stop)
    assert py.stats.tiny_steps >= 1000 and py.stats.summary().splitlines()[1:-1] == c.stats.summary().splitlines()[1:-1]
    assert (py.error is not None and py.error.code == "E311") == (stop == 1.0)
    assert_same(py, c)


@pytest.mark.parametrize("solver", EXPLICIT)
def test_nonfinite_named_as_in_python(tmp_path, solver):
    py, c = both(write(tmp_path, BLOWUP, "blowup.yaml"), solver=solver)
    assert py.error is not None and getattr(py.error, "block", None) == "p"
    assert_same(py, c)


def test_diverging_loop_named(tmp_path):
    py, c = both(ROOT / "diagrams" / "maglev_pid.yaml", solver="rk4")  # the derivative filter is unstable at 1 ms
    assert c.error is not None and c.error.block == "pid" and str(c.error) == str(py.error)
    assert len(c.t) == len(py.t) > 10


def test_progress_interrupt_keeps_the_log():
    m = api.load(str(ROOT / "diagrams" / "mass_spring_damper.yaml"), settings={"solver": "rk4"})

    def stop(t, stats):
        if stats.steps >= 3 * 2048:
            raise KeyboardInterrupt

    py = simulate(m.system, m.settings, backend="python", progress=stop)
    c = simulate(m.system, m.settings, backend="c", progress=stop)
    assert c.interrupted and py.interrupted
    assert_same(py, c)
    assert 0 < len(c.t) < 2001


def test_ctrl_c_in_a_long_run_keeps_the_log():
    m = api.load(str(ROOT / "diagrams" / "mass_spring_damper.yaml"),
                 settings={"solver": "rk4", "stop": 1e5, "output_step": 1.0})
    timer = threading.Timer(0.3, _thread.interrupt_main)
    timer.start()
    try:
        r = simulate(m.system, m.settings, backend="c")
    finally:
        timer.cancel()
    assert r.interrupted and r.stats.backend == "c"
    assert 0 < len(r.t) < 100001 and np.all(np.isfinite(r["pos.y"]))
    assert r.stats.steps >= len(r.t) - 1


@pytest.mark.parametrize("diagram, named", sorted(PYTHON_ONLY.items()))
def test_fallback_says_why_once(diagram, named):
    m = api.load(str(ROOT / "diagrams" / diagram))
    r = m.run(stop=0.05)
    lines = [w for w in r.stats.warnings if w.startswith("backend:")]
    assert len(lines) == 1 and lines[0].startswith("backend: python (") and named in lines[0]
    assert r.stats.backend == "python"
    with pytest.raises(UsageError, match=named):
        Simulation(m.system, m.settings, backend="c")


def test_rosenbrock_stays_python():
    m = api.load(str(ROOT / "diagrams" / "maglev_pid.yaml"), settings={"solver": "rosenbrock23", "stop": 0.01})
    r = m.run()
    assert r.stats.backend == "python" and "backend: python (solver rosenbrock23 is not" in r.stats.summary()
    with pytest.raises(UsageError, match="rosenbrock23"):
        m.run(backend="c")


def test_no_compiler(monkeypatch, tmp_path):
    monkeypatch.setenv("CC", str(tmp_path / "no-such-cc"))
    m = api.load(str(ROOT / "diagrams" / "maglev_pid.yaml"), settings={"stop": 0.01})
    r = m.run()
    assert r.stats.backend == "python" and "no C compiler found" in r.stats.summary()
    with pytest.raises(UsageError, match="no C compiler"):
        m.run(backend="c")


def test_cli_backend(capsys):
    path = str(ROOT / "diagrams" / "maglev_pid.yaml")
    assert main(["run", path, "--stop", "0.05"]) == 0
    assert "backend: c" in capsys.readouterr().out
    assert main(["run", path, "--stop", "0.05", "--backend", "python"]) == 0
    assert "backend: python" in capsys.readouterr().out
    assert main(["run", str(ROOT / "diagrams" / "stick_slip.yaml"), "--stop", "0.05"]) == 0
    assert "backend: python (no C form: block 'friction' (coulomb_friction)" in capsys.readouterr().out
    assert main(["run", str(ROOT / "diagrams" / "stick_slip.yaml"), "--backend", "c"]) == 2
    err = capsys.readouterr().err
    assert "--backend c" in err and "'friction'" in err and "Traceback" not in err
    assert main(["run", path, "--backend", "fortran"]) == 2


def test_env_chooses_the_default(monkeypatch):
    monkeypatch.setenv("GFLOW_BACKEND", "python")
    assert api.run(str(ROOT / "diagrams" / "maglev_pid.yaml"), stop=0.01).stats.backend == "python"
    assert api.run(str(ROOT / "diagrams" / "maglev_pid.yaml"), stop=0.01, backend="c").stats.backend == "c"


def test_advance_tick_by_tick_as_the_realtime_runner():
    """Simulation.events / advance_to in 1 ms ticks (gflow.hardware.realtime's calls): the same as one run."""
    m = api.load(str(ROOT / "diagrams" / "maglev_pid.yaml"), settings={"stop": 0.2})
    rows = {}
    for backend in ("python", "c"):
        sim = Simulation(m.system, m.settings, backend=backend)
        with sim.numerics():
            sim.events()
            for k in range(1, 201):
                sim.advance_to(k * 1e-3)
                sim.events()
        rows[backend] = sim.result()
    assert_same(rows["python"], rows["c"])
    assert len(rows["c"].t) == 201


def test_a_knob_swap_goes_on_in_python():
    """The panel swaps a block's code between ticks (gflow.panel.knobs): the C, now out of date, hands over."""
    from gflow.panel.knobs import Retuner
    res = {}
    for backend in ("python", "c"):
        m = api.load(str(ROOT / "diagrams" / "maglev_pid.yaml"), settings={"stop": 0.2})
        atom = next(i for i, a in enumerate(m.checked.atoms) if a.info.name == "pid")
        sim, knobs = Simulation(m.system, m.settings, backend=backend), Retuner(m.system, m.checked)
        with sim.numerics():
            sim.events()
            for k in range(1, 201):
                if k == 100:
                    knobs.apply(knobs.prepare({atom: {"kp": 9.0}}))
                sim.advance_to(k * 1e-3)
                sim.events()
        res[backend] = sim.result()
    assert_same(res["python"], res["c"])


_NUMBER = re.compile(r"(?<![A-Za-z_\d.])[-+]?\d+(\.\d*)?([eE][-+]?\d+)?")
_ODD = ["0", "-0.0", "1e-300", "1e308", "-1e308", "1e6", "-3.5", "1e-9"]


@pytest.mark.parametrize("seed", range(3))
def test_mutated_diagrams_equal(tmp_path, seed):
    """The example diagrams with a few of their blocks' numbers changed (extremes among them, so
    runs overflow and fail): whatever the Python loop does, the C loop does too."""
    rng = random.Random(seed)
    compared = 0
    for case in range(12):
        name = rng.choice(NATIVE)
        text = (ROOT / "diagrams" / name).read_text().replace("diagram: parts/", f"diagram: {ROOT / 'diagrams' / 'parts'}/")
        head, body = text[:text.index("blocks:")], text[text.index("blocks:"):]
        for _ in range(rng.randint(1, 3)):
            spans = [m.span() for m in _NUMBER.finditer(body)]
            a, b = rng.choice(spans)
            new = rng.choice(_ODD) if rng.random() < 0.5 else repr(float(body[a:b]) * rng.choice([0.1, 2.0, -1.0]))
            body = body[:a] + new + body[b:]
        path = write(tmp_path, head + body, f"m{case}.yaml")
        solver = rng.choice(EXPLICIT)
        try:
            m = api.load(str(path), settings={"solver": solver, "stop": 0.05})
        except DiagramError:
            continue
        if estimate(m.plan, m.settings).steps > 1e5:  # a sample time of 1e-300 s: no run to compare
            continue
        assert_same(*both(path, solver=solver, stop=0.05))
        compared += 1
    assert compared >= 4


def test_cli_realtime_takes_the_c_loop(capsys):
    """`gflow run --realtime`: the real-time runner's Simulation takes the backend with no change of its own."""
    assert main(["run", str(ROOT / "diagrams" / "maglev_pid.yaml"), "--realtime", "--stop", "0.05"]) == 0
    out = capsys.readouterr().out
    assert "backend: c" in out and "51 ticks" in out
    assert main(["run", str(ROOT / "diagrams" / "stick_slip.yaml"), "--realtime", "--stop", "0.05",
                 "--backend", "c"]) == 2
    assert "'friction'" in capsys.readouterr().err


@pytest.mark.parametrize("solver", EXPLICIT)
def test_no_continuous_state(tmp_path, solver):
    """Only a sampled block: the steps between its hits carry no state, the rows still come from C."""
    text = """\
gflow: 1
name: disc
simulation: {stop: 1.0, solver: rk45}
blocks:
  s: {type: sine, frequency: 2.0}
  d: {type: discrete_integrator, sample_time: 0.01}
wires: [s -> d]
log: [s.y, d.y]
"""
    py, c = both(write(tmp_path, text, "disc.yaml"), solver=solver)
    assert py.stats.sample_hits == 101 and len(c.t) == 1001
    assert_same(py, c)
