"""gflow's own simulation of the deployed loop (gflow/deploy/hostsim.py) against independent computations.

The paper's PID at 1 kHz on the beam, the model's own C compiled for the host:
- with an ideal ADC, sample by sample equal to a numpy loop built from python-control's
  tustin discretization of the printed controller and the beam's exact ZOH discretization,
  with the PWM's duty quantization written out (float32 against float64: within one duty step's
  worth of the beam's DC gain, 2.6 um);
- its overshoot and 2 % settling time within the issue's bounds of the linear sampled loop
  (control.feedback of the discretized controller and plant, no quantization at all);
- with simavr's 10-bit ADC, within the ADC's resolution of the ideal run;
- slots written during a run (a retune) act as a rebuilt model does.
"""

from __future__ import annotations

import sys
from pathlib import Path

import control
import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))
from test_emit import rig_diagram  # noqa: E402

from gflow.deploy.emit import deploy  # noqa: E402
from gflow.deploy.hostsim import BEAM_A0, BEAM_A1, BEAM_NUM, CAL_MM, CAL_V, simulate  # noqa: E402
from gflow.native.build import compiler  # noqa: E402

pytestmark = pytest.mark.skipif(compiler() is None, reason="no C compiler")

KP, KI, KD, N = 6.55, 149.36, 0.022, 1e4
T = 1e-3
REF = 0.25  # mm: the derivative kick (43.3 V per mm in the first tick) stays inside +-12 V
STOP = 2.0


@pytest.fixture(scope="module")
def model(tmp_path_factory):
    path = rig_diagram(tmp_path_factory.mktemp("loop"),
                       main_edit=lambda s: s.replace("type: step, final: 1.0,", f"type: step, final: {REF},"))
    return deploy(str(path))


def _controller_and_plant():
    s = control.tf("s")
    C = control.sample_system(KP + KI / s + KD * s / (1 + s / N), T, method="tustin")
    P = control.sample_system(control.tf([BEAM_NUM], [1.0, BEAM_A1, BEAM_A0]), T, method="zoh")
    return C, P


def _independent_loop(n: int) -> np.ndarray:
    """y[k] of the sampled loop in numpy: controller and plant in state space from python-control."""
    C, P = (control.ss(G) for G in _controller_and_plant())
    xc, xp = np.zeros(C.nstates), np.zeros(P.nstates)
    ys = np.empty(n)
    for k in range(n):
        y = float((P.C @ xp)[0])  # strictly proper: no D
        ys[k] = y
        e = REF - y
        u = float((C.C @ xc)[0] + C.D[0, 0] * e)
        u = min(max(u, -12.0), 12.0)
        duty = np.floor(255.0 * min(abs(u) / 12.0, 1.0) + 0.5)
        applied = np.copysign(duty, u) * 12.0 / 255.0
        xc = C.A @ xc + C.B[:, 0] * e
        xp = P.A @ xp + P.B[:, 0] * applied
    return ys


def test_the_host_run_equals_an_independent_sampled_loop(model):
    r = simulate(model, STOP, adc="ideal")
    want = _independent_loop(len(r["t"]))
    # float32 against float64 may round a duty the other way near a step of the PWM: the loop then
    # goes on from there, at most a duty step's worth of the beam's DC gain away
    bound = 12.0 / 255.0 * BEAM_NUM / BEAM_A0
    np.testing.assert_allclose(r["y_mm"], want, rtol=0, atol=bound)
    assert np.median(np.abs(r["y_mm"] - want)) < 1e-5
    np.testing.assert_allclose(r["beam.y"], r["y_mm"], rtol=0, atol=1e-5)  # the sensor path inverts the table


def _metrics(t, y, final):
    overshoot = 100.0 * (np.max(y) - final) / final
    outside = np.flatnonzero(np.abs(y - final) > 0.02 * final)
    if not outside.size:
        return overshoot, t[0]
    return overshoot, t[outside[-1] + 1] if outside[-1] + 1 < len(t) else np.inf  # inf: not settled


def test_overshoot_and_settling_are_the_linear_sampled_loops(model):
    r = simulate(model, STOP, adc="ideal")
    C, P = _controller_and_plant()
    t = np.arange(len(r["t"])) * T
    _, y_lin = control.step_response(control.feedback(C * P, 1), T=t)
    y_lin = REF * np.ravel(y_lin)
    final = REF * float(control.dcgain(control.feedback(C * P, 1)))
    os_got, ts_got = _metrics(t, r["y_mm"], final)
    os_want, ts_want = _metrics(t, y_lin, final)
    assert abs(os_got - os_want) <= 1.0, (os_got, os_want)
    assert abs(ts_got - ts_want) <= 0.1 * ts_want, (ts_got, ts_want)


def test_the_10_bit_adc_stays_within_its_resolution_of_the_ideal_run(model):
    ideal, real = simulate(model, STOP, adc="ideal"), simulate(model, STOP, adc="simavr")
    # one count (5 V / 1023) in mm on the flattest segment of the Hall table the beam passes
    lo, hi = 1.0 + min(ideal["y_mm"].min(), real["y_mm"].min()), 1.0 + max(ideal["y_mm"].max(), real["y_mm"].max())
    seg = [k for k in range(len(CAL_MM) - 1) if CAL_MM[k] <= hi and CAL_MM[k + 1] >= lo]
    count_mm = max((5.0 / 1023) / ((CAL_V[k + 1] - CAL_V[k]) / (CAL_MM[k + 1] - CAL_MM[k])) for k in seg)
    assert np.max(np.abs(real["y_mm"] - ideal["y_mm"])) < count_mm
    assert abs(np.mean(real["y_mm"][-500:]) - REF) < count_mm


def test_slots_written_in_a_run_act_as_a_rebuilt_model(model):
    slots = model.retune({"pid.kp": 8.0, "ref.final": 0.2})
    tuned = simulate(model, 0.5, adc="simavr", sets={0.0: slots})
    rebuilt = simulate(deploy(model.source, sets={**model.sets, "pid.kp": 8.0, "ref.final": 0.2}), 0.5, adc="simavr")
    np.testing.assert_array_equal(tuned["y_mm"], rebuilt["y_mm"])
    later = simulate(model, 0.5, adc="simavr", sets={0.25: slots})
    assert np.array_equal(later["y_mm"][:251], simulate(model, 0.5, adc="simavr")["y_mm"][:251])
    assert not np.array_equal(later["y_mm"][251:], tuned["y_mm"][251:])


def test_the_output_part_moves_no_state_and_the_tick_is_output_then_update(model):
    """gf_output (what the firmware runs before it writes the duties) reads the states and moves
    none: run twice it gives the same duties; gf_update computes the log and moves the states (the
    PID's output changes under a constant reading); gf_tick is the two in a row, tick for tick."""
    import ctypes

    from gflow.deploy.hostsim import HostModel
    host = HostModel(model, "simavr")
    lib = host.lib
    lib.gf_tick.argtypes = [ctypes.POINTER(host.adc_t), ctypes.POINTER(ctypes.c_uint8)]
    counts = np.random.default_rng(7).integers(380, 420, 200)

    def duties():
        return tuple(host.pwm_buf)

    host.reset()
    split = []
    for c in counts:
        host.adc_buf[0] = int(c)
        lib.gf_output(host.adc_buf, host.pwm_buf)
        first = duties()
        lib.gf_output(host.adc_buf, host.pwm_buf)
        assert duties() == first
        lib.gf_update()
        split.append((first, tuple(host.logged())))
    host.reset()
    whole = []
    for c in counts:
        host.adc_buf[0] = int(c)
        lib.gf_tick(host.adc_buf, host.pwm_buf)
        whole.append((duties(), tuple(host.logged())))
    assert whole == split
    host.reset()
    host.adc_buf[0] = 400
    pid = []
    for _ in range(3):
        lib.gf_output(host.adc_buf, host.pwm_buf)
        lib.gf_update()
        pid.append(host.logged()[model.log_names.index("pid.y")])
    assert len(set(pid)) == 3  # the states moved between the ticks


@pytest.mark.avr
def test_the_simulated_chips_log_is_the_host_run_sample_by_sample(tmp_path):
    """The paper's loop on the simulated chip (gflow_deployed on simavr) against hostsim with the
    firmware's timing (SIMULATED_CHIP) and simavr's ADC: the logged beam.y sample by sample. Where
    the beam crosses an ADC count the chip and the host may read it a tick apart: most samples are
    identical, none more than a count apart."""
    import subprocess
    sys.path.insert(0, str(Path(__file__).resolve().parent / "fixtures"))
    import deployed_sim as ds
    from gflow.deploy.hostsim import SIMULATED_CHIP
    ds.require_avr()
    diagram, out = str(ds.REPO / "diagrams" / "maglev_pid_deployed.yaml"), tmp_path / "d.csv"
    done = subprocess.run([sys.executable, "-m", "gflow.cli", "run", diagram, "--target", "deployed", "--device",
                           "nano=sim?speed=0", "--stop", "1", "--out", str(out)], capture_output=True, text=True,
                          timeout=300)
    assert done.returncode == 0, done.stderr
    rows = np.genfromtxt(out, delimiter=",", names=True)
    chip = {"t": rows["t"], "beam.y": rows[rows.dtype.names[2]]}
    host = simulate(deploy(diagram), 1.0, adc="simavr", **SIMULATED_CHIP)
    k = np.round(chip["t"] * 1000).astype(int)
    y_chip, y_host = chip["beam.y"], host["beam.y"][k]
    lo, hi = 1.0 + min(y_host.min(), 0.0), 1.0 + y_host.max()
    seg = [j for j in range(len(CAL_MM) - 1) if CAL_MM[j] <= hi and CAL_MM[j + 1] >= lo]
    count_mm = max((5.0 / 1023) / ((CAL_V[j + 1] - CAL_V[j]) / (CAL_MM[j + 1] - CAL_MM[j])) for j in seg)
    assert np.mean(y_chip == np.float32(y_host)) > 0.85
    assert np.max(np.abs(y_chip - y_host)) <= count_mm * 1.01
