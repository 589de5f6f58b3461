"""A batch (gflow.batch: variants as columns of one state) in the C loop against the Python loop:
one shared step sequence, the error the worst running variant's, per-variant held values, modes
and swept values, failed variants left out; the same steps and the same logged values.

Fixed-step batches are bit-equal; adaptive ones take the same steps and their rows inside steps
(dense output, numpy's tensordot in Python) agree within 1e-12 of the signal's scale.
"""

from __future__ import annotations

import os

import numpy as np
import pytest

from gflow import api
from gflow.batch import declared_values, make_batch, prepare_variant, resolve_targets, run_variants, check_batch
from gflow.native import build
from gflow.simulate import simulate

pytestmark = pytest.mark.skipif(build.compiler() is None, reason="no C compiler")

HERE = os.path.dirname(os.path.abspath(__file__))
MAGLEV_PID = os.path.join(HERE, "..", "diagrams", "maglev_pid.yaml")
PARTS = os.path.join(HERE, "..", "diagrams", "parts")
REL = 1e-12
COUNTS = ("steps", "rejected", "nfev", "min_step_used", "max_step_used", "forced_at_min_step", "sample_hits",
          "switches_located", "tiny_steps", "failed_variants")
GRID = [{"pid.kp": kp, "pid.kd": kd} for kp in (2.0, 6.55, 10.0) for kd in (0.01, 0.05)]

GROW = """\
gflow: 1
name: grow
simulation: {{stop: 0.5, solver: {solver}}}
blocks:
  one: {{type: constant, value: 1.0}}
  add: {{type: sum, signs: "++"}}
  int: {{type: integrator}}
  k:   {{type: gain, k: -1.0}}
wires: [one.y -> add.u1, k.y -> add.u2, add.y -> int.u, int.y -> k.u]
log: [int.y]
"""

PI = """\
gflow: 1
name: pi
simulation: {stop: 4.0, solver: rk45, rtol: 1.0e-6, atol: 1.0e-9, output_step: 0.01}
blocks:
  e: {type: constant, value: 1.0}
  c: {type: pid, kp: 1.0, ki: 1.0, upper: 3.0, anti_windup: clamping}
wires: [e -> c]
log: [c.y]
"""


def maglev(tmp_path, edit: str = "", final: str = "1.0") -> str:
    text = open(MAGLEV_PID).read().replace("kd: 0.022, n: 10000}", f"kd: 0.022, n: 10000{edit}}}")
    text = text.replace("diagram: parts/", "diagram: " + PARTS + "/").replace("final: 1.0", f"final: {final}")
    p = tmp_path / "maglev.yaml"
    p.write_text(text)
    return str(p)


def batch_system(path, grid, settings):
    """The compiled batch of the grid's variants, checked against its variants alone (gflow.batch)."""
    m = api.load(path, settings=settings)
    targets = resolve_targets(m.checked, sorted(grid[0]))
    base = {t.atom: declared_values(m.checked, t.atom) for t in targets}
    group = [prepare_variant(m.checked, targets, i, v, base, m.settings.stop) for i, v in enumerate(grid)]
    system, plan = make_batch(m.checked, group)
    why, _ = check_batch(system, plan, group, m.settings)
    assert not why, why
    return system, m.settings


def both(path, grid, **settings):
    system, s = batch_system(path, grid, settings)
    with np.errstate(all="ignore"):
        py = simulate(system, s, batch=len(grid), backend="python")
        c = simulate(system, s, batch=len(grid), backend="c")
    assert py.stats.backend == "python" and c.stats.backend == "c"
    return py, c


def assert_same(py, c, bit_equal=False):
    for k in COUNTS:
        assert getattr(c.stats, k) == getattr(py.stats, k), k
    assert str(c.error) == str(py.error)
    np.testing.assert_array_equal(c.t, py.t)
    for name, want in py.data.items():
        got = c.data[name]
        if want.ndim < got.ndim:  # a signal equal for every variant: one column in Python
            want = np.broadcast_to(want[..., None], got.shape)
        assert got.shape == want.shape, name
        finite = np.isfinite(want)
        np.testing.assert_array_equal(np.isfinite(got), finite, err_msg=name)
        if bit_equal:
            np.testing.assert_array_equal(got[finite], want[finite], err_msg=name)
        scale = np.max(np.abs(want[finite])) if finite.any() else 0.0
        np.testing.assert_allclose(got[finite], want[finite], rtol=REL, atol=REL * scale, err_msg=name)


@pytest.mark.parametrize("solver", ["euler", "heun", "rk4", "rk23", "rk45"])
def test_pid_grid(solver):
    settings = {"solver": solver, "stop": 0.2} | ({"step": 1e-4} if solver in ("euler", "heun", "rk4") else {})
    py, c = both(MAGLEV_PID, GRID, **settings)
    assert py.error is None
    assert_same(py, c, bit_equal=solver in ("euler", "heun", "rk4"))


@pytest.mark.parametrize("solver", ["rk4", "rk23"])
def test_sampled_pid_held_values_per_variant(tmp_path, solver):
    path = maglev(tmp_path, ", sample_time: 1.0e-3")
    py, c = both(path, [{"pid.kp": kp} for kp in (3.0, 6.55, 9.0)], solver=solver, stop=0.1,
                 **({"step": 1e-4} if solver == "rk4" else {}))
    assert py.stats.sample_hits == 101
    assert_same(py, c, bit_equal=solver == "rk4")


@pytest.mark.parametrize("solver", ["rk4", "rk23", "rk45"])
def test_clamping_pid_modes_per_variant(tmp_path, solver):
    path = maglev(tmp_path, ", lower: -1.0, upper: 1.0", final="0.055")
    grid = [{"pid.kp": kp, "pid.ki": ki} for kp in (3.0, 9.0) for ki in (20.0, 149.36)]
    py, c = both(path, grid, solver=solver, stop=0.3, **({"step": 1e-4} if solver == "rk4" else {}))
    assert np.max(py["pid.y"]) == 1.0
    assert_same(py, c, bit_equal=solver == "rk4")


def test_each_variants_switch_located(tmp_path):
    p = tmp_path / "pi.yaml"
    p.write_text(PI)
    py, c = both(str(p), [{"c.upper": u} for u in (1.5, 2.5, 3.5)])
    assert c.stats.switches_located == 3
    assert_same(py, c)


@pytest.mark.parametrize("solver", ["rk4", "rk45"])
def test_a_failed_variant_is_left_out(tmp_path, solver):
    p = tmp_path / "grow.yaml"
    p.write_text(GROW.format(solver=solver))
    py, c = both(str(p), [{"k.k": k} for k in (-1.0, 2000.0, -2.0)])
    assert list(c.stats.failed_variants) == [1] and c.error is None
    assert_same(py, c)


def test_sweeps_run_their_batches_in_c():
    m = api.load(MAGLEV_PID, settings={"solver": "rk4", "step": 1e-4, "stop": 0.1})
    outs, reports = run_variants(m.checked, resolve_targets(m.checked, ["pid.kp", "pid.kd"]),
                                 list(enumerate(GRID)), m.settings)
    assert reports[0].batched and reports[0].backend == "c"
    assert all(o.batched and o.result.stats.backend == "c" for o in outs)
    py, c = both(MAGLEV_PID, GRID, solver="rk4", step=1e-4, stop=0.1)
    slow, reports = run_variants(m.checked, resolve_targets(m.checked, ["pid.kp", "pid.kd"]),
                                 list(enumerate(GRID)), m.settings, backend="python")
    assert reports[0].backend == "python"
    for k, (o, p) in enumerate(zip(outs, slow)):
        np.testing.assert_array_equal(o.result["beam.y"], c["beam.y"][:, k])
        np.testing.assert_array_equal(o.result["beam.y"], p.result["beam.y"])
