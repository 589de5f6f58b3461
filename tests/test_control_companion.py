"""python-control as the companion: Model.linearize gives control objects with the diagram's names, and a
block's num/den (or a, b, c, d) can be a python-control object in set=.

Checked against `gflow analyze`'s own numbers (gflow.analysis.analyze on the same linearization:
its poles, DC gain and margins) and against the loop written by hand in python-control and closed
with control.feedback.
"""

import re

import control
import numpy as np
import pytest

import gflow
from gflow.analysis import analyze
from gflow.errors import DiagramError
from gflow.linearize import linearize

PID = "diagrams/maglev_pid.yaml"
KP, KI, KD, N = 6.55, 149.36, 0.022, 1e4           # pid in diagrams/maglev_pid.yaml
PLANT = ([337.5], [1.0, 8.1, 5994.0])               # beam: eq. 11


@pytest.fixture(scope="module")
def model():
    return gflow.load(PID)


def by_hand(num=PLANT[0], den=PLANT[1], kp=KP, ki=KI, kd=KD, n=N):
    """The paper's loop in python-control: L = C G with C the PID with its derivative filter."""
    s = control.tf("s")
    return (kp + ki / s + kd * s / (1 + s / n)) * control.tf(num, den)


def sorted_poles(sys) -> np.ndarray:
    return np.sort_complex(np.asarray(control.poles(sys), dtype=complex))


def test_closed_loop_is_a_named_state_space(model):
    T = model.linearize(input="ref.y", output="beam.y")
    assert isinstance(T, control.StateSpace)
    assert T.input_labels == ["ref_y"] and T.output_labels == ["beam_y"]
    assert T.state_labels == ["pid_x[0]", "pid_x[1]", "beam_x[0]", "beam_x[1]"]
    assert T.name == "maglev_pid" and T.dt == 0


def test_closed_loop_against_analyze_and_feedback(model):
    T = model.linearize(input="ref.y", output="beam.y")
    rep = analyze(linearize(model, "ref.y", "beam.y"))
    np.testing.assert_allclose(sorted_poles(T), np.sort_complex([p.value for p in rep.poles]), rtol=1e-9)
    assert control.dcgain(T) == pytest.approx(rep.dc_gain, rel=1e-9)
    hand = control.feedback(by_hand(), 1)
    np.testing.assert_allclose(sorted_poles(T), sorted_poles(hand), rtol=1e-9)
    assert control.dcgain(T) == pytest.approx(control.dcgain(hand), rel=1e-9)
    w = np.logspace(0, 4, 50)
    np.testing.assert_allclose(T(1j * w), hand(1j * w), rtol=1e-7)


def test_tf_form_is_the_transfer_function_analyze_prints(model):
    T = model.linearize(input="ref.y", output="beam.y", form="tf")
    assert isinstance(T, control.TransferFunction)
    assert T.input_labels == ["ref_y"] and T.output_labels == ["beam_y"]
    rep = analyze(linearize(model, "ref.y", "beam.y"))
    np.testing.assert_allclose(T.num[0][0], rep.tf.num[0][0], rtol=1e-12)
    np.testing.assert_allclose(T.den[0][0], rep.tf.den[0][0], rtol=1e-12)


@pytest.mark.parametrize("form", ["ss", "tf"])
def test_loop_transfer_margins_against_analyze_and_by_hand(model, form):
    L = model.linearize(input="ref.y", output="beam.y", loop_at="sat.y", form=form)
    assert L.input_labels == ["sat_y_in"] and L.output_labels == ["sat_y_out"] and L.name == "L_sat_y"
    _, pm, sm, _, wgc, wms = control.stability_margins(L)
    mg = analyze(linearize(model, "ref.y", "beam.y", loop_at="sat.y")).margins
    assert (pm, sm, wgc, wms) == pytest.approx((mg.phase, mg.stability, mg.w_gain, mg.w_stability), rel=1e-6)
    _, pm_h, sm_h, _, wgc_h, _ = control.stability_margins(by_hand())
    assert (pm, sm, wgc) == pytest.approx((pm_h, sm_h, wgc_h), rel=1e-6)
    assert pm == pytest.approx(21.938, abs=1e-3)  # docs/linear.md's figure
    # closing the loop python-control's way: 1/(1 + L) has the closed loop's poles
    np.testing.assert_allclose(sorted_poles(control.feedback(L, 1)), sorted_poles(control.feedback(by_hand(), 1)),
                               rtol=1e-8)


def test_the_figures_gflow_analyze_prints(model, capsys):
    """The command's own text: its poles, DC gain and margins are those of the control objects."""
    from gflow.cli import main
    assert main(["analyze", PID, "--input", "ref.y", "--output", "beam.y", "--loop-at", "sat.y"]) == 0
    out = capsys.readouterr().out
    T = model.linearize(input="ref.y", output="beam.y")
    L = model.linearize(input="ref.y", output="beam.y", loop_at="sat.y", form="tf")
    printed = [complex(a) + (1j * float(b) if b else 0) for a, b in
               re.findall(r"^    (-?[\d.e+-]+)(?: \+/- ([\d.e+-]+)j)?\s{2,}", out, re.M)]
    poles = [p for p in sorted_poles(T) if p.imag >= 0]
    assert len(printed) == len(poles)
    for p in poles:  # 6 significant digits, as printed
        assert min(abs(p - q) for q in printed) <= 1e-5 * abs(p)
    assert float(re.search(r"DC gain: (\S+)", out).group(1)) == pytest.approx(control.dcgain(T), rel=1e-6)
    pm, w = re.search(r"phase margin: (\S+) deg at the gain crossover (\S+) rad/s", out).groups()
    sm = re.search(r"min \|1 \+ L\| = (\S+)", out).group(1)
    _, pm_c, sm_c, _, w_c, _ = control.stability_margins(L)
    assert (pm_c, w_c, sm_c) == pytest.approx((float(pm), float(w), float(sm)), rel=1e-4)  # 5 digits printed
    assert "gain margin: infinite" in out and control.stability_margins(L)[0] == np.inf


def test_a_sampled_loop_is_in_z(tmp_path):
    m = gflow.load("diagrams/discrete_pid_motor.yaml")
    T = m.linearize(input="ref.y", output="motor.y")
    assert T.dt == pytest.approx(0.01) and T.input_labels == ["ref_y"]
    rep = analyze(linearize(m, "ref.y", "motor.y", loop_at="pid.y"))
    np.testing.assert_allclose(sorted_poles(T), np.sort_complex([p.value for p in rep.poles]), atol=1e-12)
    assert control.dcgain(T) == pytest.approx(rep.dc_gain, rel=1e-9)
    L = m.linearize(input="ref.y", output="motor.y", loop_at="pid.y", form="tf")
    _, pm, sm, _, _, _ = control.stability_margins(L)
    assert (pm, sm) == pytest.approx((rep.margins.phase, rep.margins.stability), rel=1e-6)


def test_a_bad_form_or_signal_is_refused(model):
    with pytest.raises(ValueError, match="form must be 'ss' or 'tf'"):
        model.linearize(input="ref.y", output="beam.y", form="zpk")
    with pytest.raises(ValueError, match="E330.*'beam.z' is not a signal"):
        model.linearize(input="ref.y", output="beam.z")


# --- a python-control object in set= -----------------------------------------------------------

def test_a_transfer_function_sets_num_and_den():
    den = [1.0, 8.1, 1.2 * 5994.0]
    by_obj = gflow.load(PID, set={"beam": control.tf([337.5], den)})
    by_list = gflow.load(PID, set={"beam.den": den})
    beam = next(a.info for a in by_obj.checked.atoms if a.info.name == "beam")
    np.testing.assert_array_equal(beam.params.den, den)
    a, b = by_obj.run(), by_list.run()
    np.testing.assert_array_equal(a["beam.y"], b["beam.y"])
    T = by_obj.linearize(input="ref.y", output="beam.y")
    np.testing.assert_allclose(sorted_poles(T), sorted_poles(control.feedback(by_hand(den=den), 1)), rtol=1e-9)


def test_a_state_space_object_for_a_transfer_function_block():
    G = control.ss(control.tf(*PLANT))
    m = gflow.load(PID, set={"beam": G})
    T = m.linearize(input="ref.y", output="beam.y")
    np.testing.assert_allclose(sorted_poles(T), sorted_poles(control.feedback(by_hand(), 1)), rtol=1e-9)


SS_LOOP = """\
gflow: 1
name: ss_loop
simulation: {stop: 1.0, solver: rk45, rtol: 1.0e-8, atol: 1.0e-10}
blocks:
  ref:   {type: step, final: 1.0, t_step: 0.0}
  err:   {type: sum, signs: "+-"}
  k:     {type: gain, k: 2.0}
  plant: {type: state_space, a: [[0, 1], [-1, -1]], b: [[0], [1]], c: [[1, 0]]}
wires:
  - ref -> err.u1
  - plant -> err.u2
  - err -> k
  - k -> plant
log: [plant.y]
"""


def test_a_transfer_function_for_a_state_space_block(tmp_path):
    path = tmp_path / "ss_loop.yaml"
    path.write_text(SS_LOOP)
    G = control.tf([3.0], [1.0, 2.0, 5.0])
    m = gflow.load(str(path), set={"plant": G})
    T = m.linearize(input="ref.y", output="plant.y")
    hand = control.feedback(2.0 * G, 1)
    np.testing.assert_allclose(sorted_poles(T), sorted_poles(hand), rtol=1e-9)
    assert control.dcgain(T) == pytest.approx(control.dcgain(hand), rel=1e-9)
    r = m.run()
    assert r["plant.y"][-1] == pytest.approx(float(control.step_response(hand, [0, 1.0]).outputs[-1]), rel=1e-5)


DZ_LOOP = """\
gflow: 1
name: dz_loop
simulation: {stop: 1.0, solver: rk45}
blocks:
  ref:   {type: step, final: 1.0, t_step: 0.0}
  err:   {type: sum, signs: "+-"}
  plant: {type: discrete_transfer_function, num: [1.0], den: [1.0, -0.5], sample_time: 0.1}
wires:
  - ref -> err.u1
  - plant -> err.u2
  - err -> plant
log: [plant.y]
"""


def test_a_discrete_transfer_function_sets_the_sample_time(tmp_path):
    path = tmp_path / "dz_loop.yaml"
    path.write_text(DZ_LOOP)
    G = control.tf([0.5], [1.0, -0.8], 0.05)
    m = gflow.load(str(path), set={"plant": G})
    plant = next(a.info for a in m.checked.atoms if a.info.name == "plant")
    assert plant.params.sample_time == 0.05
    T = m.linearize(input="ref.y", output="plant.y")
    hand = control.feedback(G, 1)
    assert T.dt == pytest.approx(0.05)
    np.testing.assert_allclose(sorted_poles(T), sorted_poles(hand), rtol=1e-9)
    with pytest.raises(DiagramError, match="sampled but the TransferFunction is continuous"):
        gflow.load(str(path), set={"plant": control.tf([1.0], [1.0, 1.0])})


@pytest.mark.parametrize("sets, message", [
    ({"pid": control.tf([1.0], [1.0, 1.0])},
     r"block 'pid' \(pid\) takes no python-control TransferFunction(.|\n)*fix: use one of: .*transfer_function"),
    ({"beam": control.tf([1.0], [1.0, 1.0], 0.01)}, "is continuous but the TransferFunction is discrete"),
    ({"beam.num": control.tf([1.0], [1.0, 1.0])}, r"sets a whole block(.|\n)*set=\{'beam': sys\}"),
    ({"beam": control.tf([[[1.0]], [[2.0]]], [[[1.0, 1.0]], [[1.0, 2.0]]])}, "single-input single-output"),
    ({"bem": control.tf([1.0], [1.0, 1.0])}, "no block 'bem'"),
])
def test_a_block_that_cannot_take_it_is_an_error(sets, message):
    with pytest.raises(DiagramError, match=message) as e:
        gflow.load(PID, set=sets)
    assert "E115" in str(e.value)
