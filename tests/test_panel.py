"""The live panel without a browser: the `panel:` section and its defaults, knobs swapped into a running loop, the session, the write-back, the command and the server's routes (gflow/panel/)."""

from __future__ import annotations

import math
import os
import time
import urllib.request

import numpy as np
import pytest

import gflow
from gflow import api
from gflow import cli
from gflow.compile import compile_plan
from gflow.errors import DiagramError
from gflow.panel.knobs import KnobError, Retuner, default_range
from gflow.panel.spec import check_panel
from gflow.simulate import Simulation, simulate

HERE = os.path.dirname(__file__)
DIAGRAMS = os.path.join(HERE, "..", "diagrams")
MAGLEV_PID = os.path.join(DIAGRAMS, "maglev_pid.yaml")
MAGLEV_RIG = os.path.join(DIAGRAMS, "maglev_pid_rig.yaml")
MAGLEV_DELAY = os.path.join(DIAGRAMS, "maglev_pid_delay.yaml")   # no panel: section
MAGLEV_DEPLOYED = os.path.join(DIAGRAMS, "maglev_pid_deployed.yaml")   # --target deployed

# x' = k x with the gain k a knob: x(t) = exp(k t), and exp(k1 t1 + k2 (t - t1)) once k moves at t1
DECAY = """\
gflow: 1
name: decay
simulation: {{stop: 1.0, solver: rk45, rtol: 1.0e-10, atol: 1.0e-12, output_step: 0.01}}
blocks:
  x: {{type: integrator, x0: 1.0}}
  g: {{type: gain, k: -1.0}}
wires:
  - x -> g
  - g -> x
log: [x.y, g.y]
units: {{x.y: m, g.y: m/s}}
{panel}
"""

PANEL = """\
panel:
  window: 2.0
  controls:
    - {param: g.k, range: [-5, 0], step: 0.1, label: "decay rate"}
  scopes:
    - {signals: [x.y], title: position}
"""


def write(tmp_path, text: str, name: str = "d.yaml") -> str:
    path = tmp_path / name
    path.write_text(text)
    return str(path)


def panel_of(path: str, sink=None):
    from gflow.errors import DiagnosticSink
    sink = sink or DiagnosticSink()
    diagram, checked, _ = api.check(path)
    return check_panel(diagram, checked, sink), sink


# --- the panel: section and its defaults -----------------------------------------------------------

def test_without_a_panel_section_the_set_points_and_controllers_numbers_are_the_knobs_and_each_unit_a_scope():
    panel, sink = panel_of(MAGLEV_DELAY)
    assert not sink.items and not panel.declared
    # the set point (ref's level, not its time t_step) and the PID's numbers; sat, beam: not controllers
    assert [k.key for k in panel.knobs] == ["ref.final", "pid.kp", "pid.ki", "pid.kd", "pid.n"]
    for k in panel.knobs:
        assert k.lo <= k.value <= k.hi and 0 < k.step < k.hi - k.lo
    n = next(k for k in panel.knobs if k.key == "pid.n")
    assert n.lo > 0 and n.unit == "rad/s"          # n must be > 0: the range keeps clear of 0
    assert [(s.unit, s.signals) for s in panel.scopes] == [("mm", ["ref.y", "beam.y"]), ("V", ["pid.y", "link.y"])]


def test_the_maglev_diagrams_panel_repeats_the_step_from_a_set_point_the_coil_can_hold():
    panel, sink = panel_of(MAGLEV_PID)
    assert not sink.items and panel.repeat == 1.0
    start = {k.key: k.initial for k in panel.knobs}
    assert start == {"pid.kp": 6.55, "pid.ki": 149.36, "pid.kd": 0.022, "ref.final": 0.5}
    # 0.5 mm is held within the +-12 V (the paper's 1 mm is not: 337.5 V / 5994 mm at DC, so 17.8 V)
    r = gflow.load(MAGLEV_PID, set={"ref.final": 0.5}, settings={"stop": 1.0}).run()
    assert abs(r["beam.y"][-1] - 0.5) < 0.01 and abs(r["sat.y"][-1]) < 12.0
    assert abs(5994.0 / 337.5 * 1.0 - 17.76) < 0.01


def test_a_sampled_pids_sample_time_is_no_knob_but_its_limits_are():
    panel, _ = panel_of(MAGLEV_RIG)
    assert [k.key for k in panel.knobs] == ["ref.final", "pid.kp", "pid.ki", "pid.kd", "pid.lower", "pid.upper"]


def test_default_range_is_twice_the_value_of_its_sign_within_the_declared_bounds():
    assert default_range(6.55, None)[:2] == (0.0, 13.1)
    assert default_range(-12.0, None)[:2] == (-24.0, 0.0)
    assert default_range(0.0, None)[:2] == (0.0, 1.0)
    lo, hi, step = default_range(10.0, None)
    assert step == 0.1 and (hi - lo) / step == 200


def test_a_declared_panel_is_read_with_its_ranges_labels_and_scopes(tmp_path):
    panel, sink = panel_of(write(tmp_path, DECAY.format(panel=PANEL)))
    assert not sink.items
    (k,) = panel.knobs
    assert (k.key, k.lo, k.hi, k.step, k.label, k.value) == ("g.k", -5.0, 0.0, 0.1, "decay rate", -1.0)
    assert [(s.title, s.signals, s.unit, s.window) for s in panel.scopes] == [("position", ["x.y"], "m", 2.0)]


BAD_PANEL = """\
panel:
  windw: 2
  controls:
    - {param: gg.k}
    - {param: g.kk}
    - {param: x.x0, range: [0, 1]}
    - {param: g.k, range: [1, 0]}
    - {param: g.k, range: [0, 5]}
  scopes:
    - {signals: [x.yy]}
    - {signals: [x.y, g.y]}
"""


def test_mistakes_in_the_panel_section_are_each_reported_with_file_line_col(tmp_path):
    path = write(tmp_path, DECAY.format(panel=BAD_PANEL))
    _, sink = panel_of(path)
    got = sorted((d.pos.line, d.pos.col, d.code, d.what, d.fix) for d in sink.items)
    lines = {line: n + 1 for n, line in enumerate(open(path).read().splitlines())}
    line = {k: lines[k] for k in lines}
    assert [g[:3] for g in got] == [
        (line["  windw: 2"], 3, "E165"),
        (line["    - {param: gg.k}"], 15, "E161"),
        (line["    - {param: g.kk}"], 15, "E161"),
        (line["    - {param: x.x0, range: [0, 1]}"], 15, "E162"),
        (line["    - {param: g.k, range: [1, 0]}"], 27, "E163"),
        (line["    - {param: g.k, range: [0, 5]}"], 15, "E161"),
        (line["    - {signals: [x.yy]}"], 18, "E164"),
        (line["    - {signals: [x.y, g.y]}"], 17, "E164"),
    ]
    text = "\n".join(f"{w} / {f}" for *_, w, f in got)
    assert "did you mean 'window'?" in text and "did you mean 'g'?" in text and "did you mean 'k'?" in text
    assert "did you mean 'x.y'?" in text and "'g.k' has two controls" in text
    assert "x0 is an initial value" not in text and "is an initial value" in "\n".join(d.why for d in sink.items)


def test_a_range_that_leaves_out_the_diagrams_value_is_an_error(tmp_path):
    path = write(tmp_path, DECAY.format(panel="panel:\n  controls:\n    - {param: g.k, range: [0, 5]}\n"))
    _, sink = panel_of(path)
    (d,) = sink.items
    assert (d.code, d.pos.col) == ("E163", 27) and "'g.k' is -1, outside its range [0, 5]" in d.what


def test_gflow_panel_stops_on_the_sections_mistakes_before_serving(tmp_path, capsys):
    path = write(tmp_path, DECAY.format(panel=BAD_PANEL))
    assert cli.main(["panel", path, "--no-browser", "--port", "0"]) == 2
    err = capsys.readouterr().err
    assert f"{path}:" in err and "error[E161]" in err and "8 errors" in err
    assert "Traceback" not in err


def test_gflow_check_reports_the_panel_sections_mistakes_too(tmp_path, capsys):
    path = write(tmp_path, DECAY.format(panel=BAD_PANEL))
    assert cli.main(["check", path]) == 2
    err = capsys.readouterr().err
    assert "error[E161]" in err and "error[E165]" in err and "8 errors" in err and "Traceback" not in err


def test_gflow_panel_speed_is_a_positive_factor_or_max_and_simulation_only(tmp_path, capsys):
    path = write(tmp_path, DECAY.format(panel=PANEL))
    assert cli.main(["panel", path, "--no-browser", "--port", "0", "--speed", "fast"]) == 2
    assert "--speed must be a positive factor or 'max'" in capsys.readouterr().err
    assert cli.main(["panel", path, "--no-browser", "--port", "0", "--speed", "-1"]) == 2
    assert cli.main(["panel", path, "--no-browser", "--target", "hardware", "--speed", "2"]) == 2
    assert "applies to a simulation" in capsys.readouterr().err


def test_the_loader_takes_the_panel_section_and_check_passes(tmp_path):
    path = write(tmp_path, DECAY.format(panel=PANEL))
    assert cli.main(["check", path]) == 0
    assert gflow.load(path).checked.diagram.panel is not None


# --- knobs in a running loop -----------------------------------------------------------------------

def test_a_gain_changed_mid_run_gives_the_analytic_decay_of_both_rates(tmp_path):
    model = gflow.load(write(tmp_path, DECAY.format(panel="")))
    system, checked = model.system, model.checked
    sim = Simulation(system, model.settings)
    rt = Retuner(system, checked)
    g = checked.names.index("g")
    with sim.numerics():
        sim.events()
        sim.advance_to(0.5)
        swap = rt.prepare({g: {"k": -3.0}})          # compiled while the loop waits
        rt.apply(swap)
        sim.events()
        sim.advance_to(1.0)
        sim.events()
    r = sim.result()
    t = r.t
    expected = np.where(t < 0.5, np.exp(-t), np.exp(-0.5 - 3.0 * (t - 0.5)))
    np.testing.assert_allclose(r["x.y"], expected, rtol=1e-8, atol=1e-12)
    k = t >= 0.5
    np.testing.assert_allclose(r["g.y"][k], -3.0 * r["x.y"][k], rtol=1e-12)
    assert swap.compile_s > 0 and swap.applied_s < swap.compile_s


def test_a_swapped_pid_runs_as_the_diagram_compiled_with_that_gain():
    model = gflow.load(MAGLEV_PID, settings={"stop": 0.2})
    rt = Retuner(model.system, model.checked)
    rt.apply(rt.prepare({model.checked.names.index("pid"): {"kp": 3.0, "kd": 0.01}}))
    swapped = simulate(model.system, model.settings)
    fresh = gflow.load(MAGLEV_PID, settings={"stop": 0.2}, set={"pid.kp": 3.0, "pid.kd": 0.01}).run()
    np.testing.assert_array_equal(swapped.t, fresh.t)
    np.testing.assert_allclose(swapped["beam.y"], fresh["beam.y"], rtol=1e-13, atol=1e-15)
    unchanged = gflow.load(MAGLEV_PID, settings={"stop": 0.2}).run()
    assert np.max(np.abs(unchanged["beam.y"] - fresh["beam.y"])) > 1e-3


def test_two_changes_before_a_tick_both_reach_the_loop():
    model = gflow.load(MAGLEV_PID, settings={"stop": 0.1})
    rt = Retuner(model.system, model.checked)
    pid = model.checked.names.index("pid")
    first, second = rt.prepare({pid: {"kp": 3.0}}), rt.prepare({pid: {"ki": 20.0}})
    rt.apply(first)
    rt.apply(second)
    fresh = gflow.load(MAGLEV_PID, settings={"stop": 0.1}, set={"pid.kp": 3.0, "pid.ki": 20.0}).run()
    np.testing.assert_allclose(simulate(model.system, model.settings)["pid.y"], fresh["pid.y"], rtol=1e-13,
                               atol=1e-13)


def test_a_value_the_block_refuses_or_that_changes_the_plan_is_refused():
    model = gflow.load(MAGLEV_RIG)
    rt = Retuner(model.system, model.checked)
    pid = model.checked.names.index("pid")
    with pytest.raises(KnobError, match="sample times"):
        rt.prepare({pid: {"sample_time": 0.02}})
    with pytest.raises(KnobError, match="sample_time must be > 0"):
        rt.prepare({pid: {"sample_time": -1.0}})
    assert rt.requested == {}                     # nothing refused is remembered


# --- the session ----------------------------------------------------------------------------------

def test_a_session_runs_in_real_time_applies_a_knob_at_a_tick_logs_it_and_stops(tmp_path):
    from gflow.panel.session import Session
    path = write(tmp_path, DECAY.format(panel=PANEL).replace("output_step: 0.01", "output_step: 0.005"))
    s = Session(path)
    wall0 = time.perf_counter()
    assert s.start() is None
    deadline = time.monotonic() + 10
    while s.sim_time() < 0.3 and time.monotonic() < deadline:
        time.sleep(0.01)
    assert s.set_knob("g.k", -4.0) is None
    while len(s.changes) < 2 and time.monotonic() < deadline:
        time.sleep(0.01)
    time.sleep(0.2)
    s.stop()
    wall = time.perf_counter() - wall0
    assert s.state == "stopped" and not s.running and "stopped at t =" in s.message
    st = s.status()
    assert 0.3 < st["t"] <= wall + 1e-9           # paced: never ahead of the wall clock
    (t1, key, v), = s.changes[1:]
    assert key == "g.k" and v == -4.0
    r = read_back(s, tmp_path)
    k = r.t >= t1 - 1e-12
    np.testing.assert_array_equal(r["g.k"], np.where(k, -4.0, -1.0))      # the CSV shows when the knob moved
    np.testing.assert_allclose(r["g.y"], r["g.k"] * r["x.y"], rtol=1e-12)  # and the loop had it from that row on
    x1 = r["x.y"][k][0]
    later = r.t[k]
    np.testing.assert_allclose(r["x.y"][k], x1 * np.exp(-4.0 * (later - later[0])), rtol=1e-6)
    assert s.set_knob("g.k", 1.0) is None and s.values["g.k"] == 1.0    # stopped: kept for the next start


def read_back(session, tmp_path):
    from gflow.results import read_run
    out = str(tmp_path / "panel.csv")
    session.write_csv(out)
    return read_run(out)


def test_the_diagram_comes_back_with_the_knobs_values_and_loads(tmp_path):
    from gflow.panel.session import Session
    s = Session(MAGLEV_PID)
    assert s.set_knob("pid.kp", 8.25) is None
    text = s.diagram_text()
    assert "pid:   {type: pid, kp: 8.25, ki: 149.36" in text
    assert "# Magnetic" not in text and text.count("\n") == open(MAGLEV_PID).read().count("\n")
    out = tmp_path / "back.yaml"
    out.write_text(text)
    (tmp_path / "parts").mkdir()
    for name in os.listdir(os.path.join(DIAGRAMS, "parts")):
        (tmp_path / "parts" / name).write_text(open(os.path.join(DIAGRAMS, "parts", name)).read())
    assert gflow.load(str(out)).checked.atoms[2].info.params.kp == 8.25


def test_a_parameter_not_written_in_the_entry_is_added_to_it():
    from gflow.panel.writeback import with_values
    flow = "blocks:\n  g: {type: gain, k: 1.0}\n  h: {type: pid}\n"
    assert with_values(flow, "x", {"h.kp": 2}) == "blocks:\n  g: {type: gain, k: 1.0}\n  h: {type: pid, kp: 2.0}\n"
    block = "blocks:\n  h:\n    type: pid\n    ki: 1  # slow\n"
    assert with_values(block, "x", {"h.kp": 2.5}) == "blocks:\n  h:\n    type: pid\n    ki: 1\n    kp: 2.5  # slow\n"


def test_a_knob_refused_while_idle_keeps_its_value():
    from gflow.panel.session import Session
    s = Session(MAGLEV_DELAY)
    problem = s.set_knob("pid.n", -5.0)
    assert problem and "n" in problem and s.values["pid.n"] == 10000.0


# --- the command and the server ------------------------------------------------------------------

def deployed_copy(tmp_path, edit=lambda text: text, extra: str = "") -> str:
    """diagrams/maglev_pid_deployed.yaml and its two parts in tmp_path, each edited; extra appended to it."""
    (tmp_path / "parts").mkdir(exist_ok=True)
    for name in ("beam_rig_nano_1khz.yaml", "beam_rig_sim_1khz.yaml"):
        with open(os.path.join(DIAGRAMS, "parts", name)) as f:
            (tmp_path / "parts" / name).write_text(edit(f.read()))
    with open(MAGLEV_DEPLOYED) as f:
        return write(tmp_path, edit(f.read()) + extra, "deployed.yaml")


def wait_while(predicate, timeout_s: float = 60.0) -> None:
    deadline = time.monotonic() + timeout_s
    while predicate() and time.monotonic() < deadline:
        time.sleep(0.02)


def test_target_deployed_refuses_a_diagram_with_no_hardware_or_a_tick_too_fast_before_serving(tmp_path, capsys):
    path = write(tmp_path, DECAY.format(panel=""))
    assert cli.main(["panel", path, "--target", "deployed", "--device", "nano=sim", "--no-browser"]) == 2
    err = capsys.readouterr().err
    assert f"{path}:1:1: error[E462]" in err and "no hardware part to deploy" in err and "Traceback" not in err
    # the deployed diagram with its Nano part ticking at 10 kHz: the tick does not fit (emitted, nothing built)
    fast = deployed_copy(tmp_path, lambda text: text.replace("sample_time: 0.001", "sample_time: 0.0001"))
    assert cli.main(["panel", fast, "--target", "deployed", "--device", "nano=sim", "--no-browser"]) == 2
    err = capsys.readouterr().err
    assert "beam_rig_nano_1khz.yaml:" in err and "E461" in err and "does not fit its period" in err
    assert cli.main(["panel", path, "--discretize", "zoh", "--no-browser"]) == 2
    assert "--discretize is for --target deployed" in capsys.readouterr().err


@pytest.mark.avr
def test_a_deployed_session_tunes_the_running_board_and_stop_leaves_every_pwm_pin_at_0(tmp_path):
    """On the simulated chip in real time for about a second: ref.final written into the running image's
    slots moves the logged reference at the tick the change is logged at; stop: every pin 0."""
    import sys
    sys.path.insert(0, os.path.join(HERE, "deploy", "fixtures"))
    import deployed_sim as ds
    from gflow.panel.deployed import DeployedSession
    ds.require_avr()
    pwm = tmp_path / "pwm.csv"
    s = DeployedSession(MAGLEV_DEPLOYED, devices={"nano": f"sim?pwm={pwm}"})
    assert s.target == "deployed" and {"ref.final", "pid.kp"} <= set(s.knobs) and s.period_s == 0.001
    assert s.set_knob("pid.lower", 20.0) and s.values["pid.lower"] == -12.0   # the block refuses it
    assert s.start() is None
    wait_while(lambda: s.sim_time() < 0.4 and s.state in ("starting", "running"))
    assert s.state == "running", s.message
    assert s.set_knob("ref.final", 0.3) is None
    wait_while(lambda: s.sim_time() < 0.9 and s.state == "running")
    st = s.status()["board"]
    s.stop()
    assert s.state == "stopped" and "every output set to 0 (the simulated pins read 0)" in s.message, s.message
    assert set(ds.last_duties(pwm).values()) == {0}
    assert st["ticks"] > 0 and st["overruns"] == 0
    r = s.log_result()
    k = np.round(r.t * 1000).astype(int)
    assert k[0] == 0 and np.all(np.diff(k) >= 1) and len(k) >= 0.95 * (k[-1] + 1)
    (t_set, key, value), = s.changes[len(s.knobs):]
    assert (key, value) == ("ref.final", 0.3)
    ref, col, t = r["ref.y"], r.extra["ref.final"], r.t
    # the step to 0.5 at 0.1 s, then 0.3 (float32 on the chip) from the logged change (the board applies it
    # between two ticks, the first or the second logged after its answer)
    np.testing.assert_array_equal(ref[(t >= 0.1) & (t < t_set - 1e-9)], 0.5)
    np.testing.assert_allclose(ref[t >= t_set + 0.0015], 0.3, rtol=1e-7)
    np.testing.assert_array_equal(col, np.where(t >= t_set - 1e-12, 0.3, 0.5))
    assert np.ptp(r["beam/pwm.y"]) > 0            # the board drove the coil


@pytest.mark.avr
def test_a_deployed_panel_repeat_restarts_the_boards_loop_from_tick_0(tmp_path):
    import sys
    sys.path.insert(0, os.path.join(HERE, "deploy", "fixtures"))
    import deployed_sim as ds
    from gflow.panel.deployed import DeployedSession
    ds.require_avr()
    pwm = tmp_path / "pwm.csv"
    s = DeployedSession(deployed_copy(tmp_path, extra="panel:\n  repeat: 0.3\n"),
                        devices={"nano": f"sim?speed=0&pwm={pwm}"})
    assert s.start() is None
    wait_while(lambda: s.repeats < 2 and s.state in ("starting", "running"))
    s.stop()
    assert s.repeats >= 2 and s.state == "stopped" and set(ds.last_duties(pwm).values()) == {0}, s.message
    r = s.last_repeat.result                      # a whole response: the step again at 0.1 s from tick 0
    assert r.t[0] == 0.0 and r.t[-1] == 0.3
    np.testing.assert_array_equal(r["ref.y"], np.where(r.t >= 0.1 - 1e-9, 0.5, 0.0))


def test_the_server_serves_the_page_from_itself_and_the_downloads():
    pytest.importorskip("bokeh", reason="bokeh is not installed (pip install 'gflow[panel]')")
    from gflow.panel.server import PanelServer
    from gflow.panel.session import Session
    s = Session(MAGLEV_PID)
    server = PanelServer(s, port=0).start_in_thread()
    try:
        assert server.url.startswith("http://127.0.0.1:")
        html = urllib.request.urlopen(server.url, timeout=10).read().decode()
        import re
        scripts = re.findall(r'<script[^>]+src="([^"]+)"', html)
        assert scripts and all(src.startswith("/static/") for src in scripts), scripts   # no CDN
        assert "cdn." not in html and "https://" not in html
        for src in scripts:
            assert urllib.request.urlopen(server.url.rstrip("/") + src.split("?")[0], timeout=10).status == 200
        csv_text = urllib.request.urlopen(server.url + "run.csv", timeout=10).read().decode()
        assert csv_text.splitlines()[0].startswith("t,ref.y [mm],beam.y [mm]") and "pid.kp" in csv_text
        yaml_text = urllib.request.urlopen(server.url + "diagram.yaml", timeout=10).read().decode()
        # no knob moved: the file as it is, but for the panel's own starting value of the set point
        assert yaml_text == open(MAGLEV_PID).read().replace("final: 1.0,", "final: 0.5,")
    finally:
        server.stop()
    assert not math.isnan(s.period_s)


# --- repeat and starting values -----------------------------------------------------------------------

REPEAT_PANEL = """\
panel:
  repeat: 0.2
  controls:
    - {param: g.k, range: [-5, 0], value: -2.0}
"""


def test_a_controls_value_is_where_the_panel_starts_and_a_value_outside_its_range_is_an_error(tmp_path):
    panel, sink = panel_of(write(tmp_path, DECAY.format(panel=REPEAT_PANEL)))
    assert not sink.items and panel.repeat == 0.2
    (k,) = panel.knobs
    assert (k.value, k.initial) == (-1.0, -2.0)     # the diagram's value, and the panel's start
    bad = REPEAT_PANEL.replace("value: -2.0", "value: 3.0").replace("repeat: 0.2", "repeat: -1")
    path = write(tmp_path, DECAY.format(panel=bad), "bad.yaml")
    _, sink = panel_of(path)
    lines = open(path).read().splitlines()
    got = sorted((d.pos.line, d.code, d.what) for d in sink.items)
    assert [(g[0], g[1]) for g in got] == [(lines.index("  repeat: -1") + 1, "E163"),
                                           (lines.index("    - {param: g.k, range: [-5, 0], value: 3.0}") + 1, "E163")]
    assert "outside its range [-5, 0]" in got[1][2]


def test_a_repeating_session_starts_again_from_zero_with_the_knobs_value(tmp_path):
    from gflow.panel.session import Session
    s = Session(write(tmp_path, DECAY.format(panel=REPEAT_PANEL)), speed=4.0)
    assert s.values == {"g.k": -2.0}
    assert s.start() is None
    first = s.run_id
    deadline = time.monotonic() + 20
    while s.repeats < 1 and time.monotonic() < deadline:
        time.sleep(0.01)
    assert s.set_knob("g.k", -4.0) is None
    while (s.repeats < 3 or s.sim_time() < 0.05) and time.monotonic() < deadline:
        time.sleep(0.01)
    r = read_back(s, tmp_path)                          # the CSV: the repeat running now, from t = 0
    s.stop()
    assert s.repeats >= 3 and s.run_id >= first + 3 and s.state == "stopped"
    assert r.t[0] == 0.0 and np.all(r["g.k"] == -4.0)
    done = s.last_repeat.result                         # a whole repeat: t from 0 up to the period
    assert done.t[0] == 0.0 and done.t[-1] == pytest.approx(0.2)
    # each repeat runs from x = 1 with the knob in force since it began: x = exp(k t)
    np.testing.assert_allclose(done["x.y"], np.exp(-4.0 * done.t), rtol=1e-6)
    assert "g: {type: gain, k: -4.0}" in s.diagram_text()


def test_the_drawing_follows_the_knobs_once_they_are_still():
    from gflow.panel import session as session_mod
    from gflow.panel.session import Session
    s = Session(MAGLEV_PID)
    assert "0 → 0.5" in s.svg and "kp 6.55" in s.svg      # the panel's starting values, drawn
    v = s.svg_version
    for kp in (7.0, 7.5, 8.25):                            # a drag: one drawing after it
        assert s.set_knob("pid.kp", kp) is None
    deadline = time.monotonic() + 10
    while s.svg_version == v and time.monotonic() < deadline:
        time.sleep(0.02)
    time.sleep(2 * session_mod.REDRAW_AFTER_S)
    assert s.svg_version == v + 1 and "kp 8.25" in s.svg and "kp 6.55" not in s.svg
