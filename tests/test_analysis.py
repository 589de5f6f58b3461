"""The analysis report and its plots, against python-control's damping, DC gain and stability margins."""

from __future__ import annotations

import math
import struct

import control
import numpy as np
import pytest

import gflow
from gflow.analysis import analyze, format_report
from gflow.analysis_plots import plot_bode, plot_nyquist, plot_rlocus, plot_step, rlocus_data, step_data
from gflow.cli import main
from gflow.linearize import linearize

from test_linearize import G, KD, KI, KP, N, PLANT, assert_same_poles, pid_loop, pid_tf, write


def png_size(path) -> tuple[int, int]:
    with open(path, "rb") as f:
        head = f.read(24)
    assert head[:8] == b"\x89PNG\r\n\x1a\n"
    return struct.unpack(">II", head[16:24])


@pytest.fixture(scope="module")
def pid_report(tmp_path_factory):
    path = pid_loop(tmp_path_factory.mktemp("pid"))
    model = gflow.load(path)
    return analyze(linearize(model, "ref.y", "beam.y", loop_at="sat.y")), model, path


def test_poles_damping_and_natural_frequency_match_control_damp(pid_report):
    rep, _, _ = pid_report
    T = control.feedback(pid_tf() * G, 1)
    wn, zeta, poles = control.damp(T, doprint=False)
    for p, w, z in zip(poles, wn, zeta):
        mine = min(rep.poles, key=lambda q: abs(q.value - p))
        assert mine.value == pytest.approx(p, rel=1e-7)
        assert mine.wn == pytest.approx(w, rel=1e-7)
        assert mine.damping == pytest.approx(z, rel=1e-6, abs=1e-12)
    assert rep.stable
    assert rep.dc_gain == pytest.approx(float(control.dcgain(T)), rel=1e-9)
    assert np.allclose(np.sort_complex(np.array(rep.zeros)), np.sort_complex(control.zeros(T)), rtol=1e-7)


def test_margins_equal_control_stability_margins(pid_report):
    rep, _, _ = pid_report
    gm, pm, sm, wpc, wgc, wms = control.stability_margins(pid_tf() * G)
    m = rep.margins
    assert math.isinf(m.gain) and math.isinf(gm)
    assert m.phase == pytest.approx(pm, rel=1e-6)
    assert m.w_gain == pytest.approx(wgc, rel=1e-6)
    assert m.stability == pytest.approx(sm, rel=1e-6)
    assert m.delay == pytest.approx(math.radians(pm) / wgc, rel=1e-6)
    # the PID loop crosses |L| = 1 three times; all are reported
    _, pms, _, _, wgcs, _ = control.stability_margins(pid_tf() * G, returnall=True)
    assert [w for w, _ in m.gain_crossovers] == pytest.approx(sorted(wgcs), rel=1e-6)


def test_finite_gain_margin_of_a_third_order_loop(tmp_path):
    # k / (s (s+1) (s+5)) with k = 10: gm = 30/10 = 3 at w = sqrt(5) (Routh)
    path = write(tmp_path, """
        ref: {type: step}
        err: {type: sum, signs: "+-"}
        k:   {type: gain, k: 10}
        p:   {type: transfer_function, num: [1], den: [1, 6, 5, 0]}
        """, "- ref -> err.u1\n- p -> err.u2\n- err -> k\n- k -> p")
    rep = analyze(linearize(gflow.load(path), "ref.y", "p.y", loop_at="k.y"))
    assert rep.margins.gain == pytest.approx(3.0, rel=1e-6)
    assert rep.margins.w_phase == pytest.approx(math.sqrt(5), rel=1e-6)
    assert "gain margin: 3 (9.542 dB)" in format_report(rep)


def test_report_text_says_how_each_block_was_taken(pid_report):
    rep, _, _ = pid_report
    text = format_report(rep, "loop.yaml")
    assert "sat   saturation         slope 1 at u = 0 (linear region)" in text
    assert "replaced by the input ref.y" in text
    assert "closed loop ref.y -> beam.y: stable" in text
    assert "L = -(sat.y / v)" in text and "1/(1 + L)" in text
    assert f"{rep.margins.phase:.5g} deg" in text


def test_hidden_modes_are_marked_and_left_out_of_the_transfer_function(tmp_path):
    # a filter reading the plant's output but feeding nothing the output depends on
    path = write(tmp_path, f"ref: {{type: step}}\n{PLANT}\nside: {{type: transfer_function, num: [1], den: [1, 3]}}",
                 "- ref -> beam\n- beam -> side")
    rep = analyze(linearize(gflow.load(path), "ref.y", "beam.y"))
    hidden = [p for p in rep.poles if p.hidden]
    assert len(hidden) == 1 and hidden[0].value == pytest.approx(-3.0) and "not seen" in hidden[0].hidden
    assert np.allclose(np.sort_complex(np.roots(rep.tf.den[0][0])), np.sort_complex(control.poles(G)))


def test_plots_are_written_with_their_size(pid_report, tmp_path):
    rep, model, _ = pid_report
    rl = plot_rlocus(rep, str(tmp_path / "rl.png"))
    assert png_size(rl) == (1800, 750)  # two panels: the fast derivative-filter pole squashes the slow ones
    assert png_size(plot_bode(rep, str(tmp_path / "b.png"))) == (1125, 900)
    assert png_size(plot_nyquist(rep, str(tmp_path / "n.png"))) == (900, 900)
    assert png_size(plot_step(rep, str(tmp_path / "s.png"), 1.0)) == (1125, 675)
    svg = plot_bode(rep, str(tmp_path / "b.svg"))
    assert open(svg).read(200).lstrip().startswith("<?xml")


def test_numbers_behind_the_plots(pid_report):
    rep, _, _ = pid_report
    gains, loci, cl = rlocus_data(rep)
    T = control.feedback(pid_tf() * G, 1)
    assert np.allclose(np.sort_complex(cl), np.sort_complex(control.poles(T)), rtol=1e-6)
    # the locus at k = 1 passes through the closed-loop poles
    k1 = int(np.argmin(np.abs(gains - 1.0)))
    assert gains[k1] == pytest.approx(1.0)
    assert np.allclose(np.sort_complex(loci[k1]), np.sort_complex(cl), rtol=1e-6)
    t, y = step_data(rep, 1.0)
    ref = control.step_response(T, t)
    assert np.allclose(y, np.asarray(ref.outputs).reshape(-1), atol=1e-9)


def test_cli_analyze(tmp_path, capsys):
    path = pid_loop(tmp_path)
    rl = tmp_path / "rl.svg"
    assert main(["analyze", path, "--input", "ref.y", "--output", "beam.y", "--loop-at", "sat.y",
                 "--rlocus", str(rl)]) == 0
    out = capsys.readouterr().out
    assert "phase margin" in out and rl.exists() and rl.stat().st_size > 1000
    assert main(["analyze", path, "--input", "ref.y", "--output", "beam.y", "--rlocus", str(rl)]) == 2
    assert "--rlocus needs --loop-at" in capsys.readouterr().err
    bad = write(tmp_path, f"ref: {{type: step}}\nrl: {{type: rate_limiter, rising: 1, falling: -1}}\n{PLANT}",
                "- ref -> rl\n- rl -> beam", name="bad.yaml")
    assert main(["analyze", bad, "--input", "ref.y", "--output", "beam.y"]) == 2
    assert "'rl' (rate_limiter)" in capsys.readouterr().err


def test_discrete_margins_include_the_nyquist_crossover(tmp_path):
    T = 0.01
    path = write(tmp_path, f"""
        ref:   {{type: step}}
        err:   {{type: sum, signs: "+-"}}
        pid:   {{type: pid, kp: 2.0, ki: 8.0, sample_time: {T}}}
        motor: {{type: transfer_function, num: [1.0], den: [0.5, 1.0]}}
        """, "- ref -> err.u1\n- motor -> err.u2\n- err -> pid\n- pid -> motor")
    rep = analyze(linearize(gflow.load(path), "ref.y", "motor.y", loop_at="pid.y"))
    z = control.tf([1, 0], [1], T)
    L = (2.0 + 8.0 * T * z / (z - 1)) * control.c2d(control.tf([1.0], [0.5, 1.0]), T, "zoh")
    _, pm, _, _, wgc, _ = control.stability_margins(L)
    assert rep.margins.phase == pytest.approx(pm, rel=1e-6) and rep.margins.w_gain == pytest.approx(wgc, rel=1e-6)
    # L(-1) is real and negative: a phase crossover at the Nyquist frequency, gain margin 1/|L(-1)|
    at_nyquist = complex(L(-1.0))
    assert at_nyquist.real < 0
    assert rep.margins.gain == pytest.approx(1 / abs(at_nyquist), rel=1e-6)
    assert rep.margins.w_phase == pytest.approx(math.pi / T)
    assert rep.margins.stability <= 1 - abs(at_nyquist) + 1e-9


def test_a_loop_with_a_transport_delay_has_the_margins_of_its_pade_model(tmp_path):
    """K e^(-0.1 s)/(s + 1): gflow analyze's margins equal python-control's on the same Padé approximant."""
    p = tmp_path / "dl.yaml"
    p.write_text("""\
gflow: 1
simulation: {stop: 5.0, solver: rk4, step: 1.0e-3}
blocks:
  r: {type: step}
  e: {type: sum, signs: "+-"}
  k: {type: gain, k: 4.0}
  d: {type: transport_delay, delay: 0.1}
  p: {type: transfer_function, num: [1.0], den: [1.0, 1.0]}
wires: [r -> e.u1, p -> e.u2, e -> k, k -> d, d -> p]
log: [p.y]
""")
    num, den = control.pade(0.1, 5)
    gm, pm, wcg, wcp = control.margin(4 * control.tf(num, den) * control.tf([1], [1, 1]))
    rep = analyze(linearize(gflow.load(str(p)), "r.y", "p.y", loop_at="d.y"))
    assert rep.margins.gain == pytest.approx(gm, rel=1e-6)
    assert rep.margins.phase == pytest.approx(pm, rel=1e-6)
    assert "Pade approximant of order 5" in format_report(rep)


def test_rounding_tolerance_puts_exact_zeros_at_zero_and_keeps_small_values():
    from gflow.analysis import _exact, rounding_tolerance
    A = 1000.0 * np.array([[1.0, 1.0], [1.0, 1.0]])  # eigenvalues 0 and 2000 exactly
    tol = rounding_tolerance(A)
    assert tol == pytest.approx(2 * np.finfo(float).eps * 2000.0)
    vals = sorted((_exact(v, tol) for v in np.linalg.eigvals(A)), key=abs)
    assert vals[0] == 0 and vals[1] == pytest.approx(2000.0)
    small = np.diag([1e-10, 1000.0])  # 1e-10 is far above eps * 1000: a real eigenvalue, kept
    assert _exact(np.linalg.eigvals(small)[0], rounding_tolerance(small)) == 1e-10


def test_a_sampled_pids_extra_state_is_a_pole_and_a_zero_at_exactly_z_0(tmp_path):
    """The sampled PID's third state (the previous error) adds a z = 0 pole cancelled by a z = 0 zero;
    eig and the zeros give them as 1e-17 and 1e-13: they print as 0, the rest as python-control's loop."""
    T = 0.01
    model = gflow.load(pid_loop(tmp_path), set={"pid.sample_time": T})
    rep = analyze(linearize(model, "ref.y", "beam.y"))
    z = control.tf([1.0, 0.0], [1.0], T)
    C = KP + KI * T * z / (z - 1) + KD * N * (z - 1) / ((1 + N * T) * z - 1)  # backward Euler (blocks/control.py)
    cl = control.feedback(C * control.c2d(G, T, "zoh"), 1)
    at_zero = [p for p in rep.poles if abs(p.value) < 1e-6]
    assert len(at_zero) == 1 and at_zero[0].value == 0 and math.isinf(at_zero[0].wn)
    assert_same_poles([p.value for p in rep.poles if p not in at_zero], control.poles(cl), rtol=1e-6)
    assert [zz for zz in rep.zeros if abs(zz) < 1e-6] == [0]
    assert_same_poles([zz for zz in rep.zeros if zz != 0], control.zeros(cl), rtol=1e-6)
    text = format_report(rep)
    pole_line = next(line for line in text.splitlines() if "deadbeat" in line)
    assert pole_line.split()[0] == "0"
    assert "zeros (z): 0, " in text
    tf_line = next(line for line in text.splitlines() if "transfer function:" in line)
    assert "e-1" not in tf_line  # no 1e-14 coefficients left from rounding


def test_an_integrators_pole_prints_wn_0_and_no_damping(tmp_path):
    path = write(tmp_path, "ref: {type: step}\nint: {type: integrator}", "- ref -> int")
    rep = analyze(linearize(gflow.load(path), "ref.y", "int.y"))
    (p,) = rep.poles
    assert p.value == 0 and p.wn == 0 and math.isnan(p.damping)
    with np.errstate(invalid="ignore"):  # control divides 0 by 0 for it
        _, zeta, _ = control.damp(control.tf([1], [1, 0]), doprint=False)
    assert math.isnan(zeta[0])  # python-control's damping of s = 0 is undefined too
    line = next(line for line in format_report(rep).splitlines() if "integrator: s = 0" in line)
    assert line.split()[:3] == ["0", "-", "0"]
