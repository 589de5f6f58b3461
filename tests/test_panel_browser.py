"""The live panel in a real browser: headless Chromium driven by Selenium against `gflow panel`'s server, in simulation and against the virtual Nano.

Skipped, saying why, without Chromium and its driver (sh .ci/install-browser.sh), selenium or
bokeh. With GFLOW_PANEL_SCREENSHOTS=DIR the page is also saved as DIR/panel_simulation.png
DIR/panel_hardware.png and DIR/panel_deployed.png (docs/panel.md's pictures are made so).
"""

from __future__ import annotations

import os
import shutil
import time

import numpy as np
import pytest

import gflow
from gflow.panel import browser

HERE = os.path.dirname(__file__)
DIAGRAMS = os.path.join(HERE, "..", "diagrams")
MAGLEV_PID = os.path.join(DIAGRAMS, "maglev_pid.yaml")
MAGLEV_DEPLOYED = os.path.join(DIAGRAMS, "maglev_pid_deployed.yaml")
WAIT_S = 45.0
TICK_S = 0.005   # the maglev loop ticks at 200 Hz here (1 kHz by default) to keep the tests' time short

pytestmark = pytest.mark.skipif(bool(browser.missing()), reason=browser.missing() or "")

# a constant through a knob's gain into an integrator: g.y is the knob's value, x.y's slope too
RAMP = """\
gflow: 1
name: ramp
simulation: {solver: rk4, step: 0.01}
blocks:
  one: {type: constant, value: 1.0}
  g:   {type: gain, k: 2.0}
  x:   {type: integrator}
wires:
  - one -> g
  - g -> x
log: [g.y, x.y]
units: {g.y: m/s, x.y: m}
panel:
  window: 2.0
  controls:
    - {param: g.k, range: [0, 10], step: 0.5, label: speed}
"""


def wait_for(predicate, what: str, timeout_s: float = WAIT_S):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(0.05)
    raise AssertionError(f"waited {timeout_s:g} s for {what}")


@pytest.fixture(scope="module")
def chromium():
    with browser.Browser() as b:
        yield b


def open_panel(chromium, session):
    from gflow.panel.server import PanelServer
    server = PanelServer(session, port=0).start_in_thread()
    chromium.console_errors()   # what an earlier page logged is not this one's
    chromium.driver.get(server.url)
    wait_for(lambda: chromium.js("return typeof Bokeh !== 'undefined' && Bokeh.documents.length > 0 && "
                                 "Bokeh.documents[0].get_model_by_name('start') != null"), "the page to load")
    return server


def screenshot(chromium, name: str, tmp_path) -> str:
    path = str(tmp_path / name)
    chromium.driver.save_screenshot(path)
    where = os.environ.get("GFLOW_PANEL_SCREENSHOTS")
    if where:
        shutil.copy(path, os.path.join(where, name))
    return path


def scope_t(chromium, j: int = 0) -> list:
    return chromium.js(f"return Array.from(Bokeh.documents[0].get_model_by_name('scope{j}').data.t);")


def test_a_slider_changes_the_running_loop_and_stop_stops_it(chromium, tmp_path):
    from gflow.panel.session import Session
    path = tmp_path / "ramp.yaml"
    path.write_text(RAMP)
    s = Session(str(path))
    server = open_panel(chromium, s)
    try:
        assert chromium.console_errors() == []
        chromium.click("start")
        wait_for(lambda: len(scope_t(chromium)) > 20, "the scope's first points")
        # the scope keeps up with the run: its last point is the loop's recent time, at one point a tick
        t = np.asarray(scope_t(chromium))
        assert s.sim_time() - t[-1] < 1.0
        np.testing.assert_allclose(np.diff(t), s.period_s, rtol=1e-6)
        chromium.set_model("slider:g.k", "value", 5.0)
        t_set = wait_for(lambda: next((c[0] for c in s.changes[len(s.knobs):] if c[1] == "g.k"), None), "the knob to apply")
        wait_for(lambda: s.sim_time() > t_set + 0.3, "the run to go on")
        assert chromium.model("field:g.k", "value") == 5.0        # the numeric field follows the slider
        chromium.click("stop")
        wait_for(lambda: s.state == "stopped", "the run to stop")
        t_stop = s.sim_time()
        time.sleep(0.3)
        assert s.sim_time() == t_stop and not s.running
        wait_for(lambda: "stopped" in (chromium.model("status", "text") or ""), "the page to say stopped")
        r = s.log_result()
        before, after = r.t < t_set - 1e-9, r.t >= t_set - 1e-9
        np.testing.assert_array_equal(r["g.y"][before], 2.0)      # the logged signal moved with the slider
        np.testing.assert_array_equal(r["g.y"][after], 5.0)
        np.testing.assert_array_equal(r.extra["g.k"], np.where(after, 5.0, 2.0))   # and so does the CSV
        np.testing.assert_allclose(np.diff(r["x.y"][after]), 5.0 * s.period_s, rtol=1e-9)
        assert chromium.console_errors() == []
    finally:
        server.stop()


def test_the_maglev_panel_shows_probes_scopes_in_units_and_the_kp_slider_acts(chromium, tmp_path):
    from gflow.panel.session import Session
    s = Session(MAGLEV_PID, settings={"output_step": TICK_S})
    # the diagram's panel: a set point the +-12 V can hold, and the step answered again every second
    assert s.values["ref.final"] == 0.5 and s.repeat == 1.0
    server = open_panel(chromium, s)
    try:
        assert chromium.js("return Bokeh.documents[0].get_model_by_name('figure1').title.text;") == "coil voltage"
        labels = chromium.js("const d = Bokeh.documents[0]; return [0, 1].map(j => { const f = "
                             "d.get_model_by_name('figure' + j); return [String(f.left[0].axis_label), String(f.below[0].axis_label)]; });")
        assert labels == [["beam [mm]", "t [s]"], ["coil voltage [V]", "t [s]"]]
        chromium.click("start")
        wait_for(lambda: s.repeats >= 1, "the first response whole")
        before = s.last_repeat.result
        probe = "const m = Bokeh.documents[0].get_model_by_name('diagram'); " \
                "return Bokeh.index.find_one(m).shadow_el.getElementById('probe-beam.y').textContent;"
        wait_for(lambda: chromium.js(probe) not in ("…", None), "the beam's probe")
        float(chromium.js(probe))
        chromium.set_model("slider:pid.kp", "value", 18.0)
        wait_for(lambda: any(c[1] == "pid.kp" and c[2] == 18.0 for c in s.changes), "kp to reach the loop")
        # applied at a tick of the running response, the next one (at most 1 s of run later) starts with it
        n = s.repeats
        wait_for(lambda: s.repeats >= n + 2, "the next response whole")
        after = s.last_repeat.result
        assert np.all(s.log_result().extra["pid.kp"] == 18.0)
        wait_for(lambda: 0.6 < s.sim_time() < 0.8, "the scope to fill")
        chromium.click("pause")                # the scopes keep this response while the loop runs on
        time.sleep(0.5)
        assert max(scope_t(chromium)) > 0.5
        screenshot(chromium, "panel_simulation.png", tmp_path)
        # the beam answers differently: an independent run of the diagram with each gain says how much
        ref = {kp: gflow.load(MAGLEV_PID, set={"ref.final": 0.5, "pid.kp": kp}, settings={"stop": 1.0}).run()
               for kp in (6.55, 18.0)}
        for got, kp in ((before, 6.55), (after, 18.0)):
            np.testing.assert_allclose(got["beam.y"], np.interp(got.t, ref[kp].t, ref[kp]["beam.y"]), atol=2e-3)
        assert np.max(np.abs(np.interp(after.t, before.t, before["beam.y"]) - after["beam.y"])) > 0.1
        assert chromium.console_errors() == []
    finally:
        server.stop()
    text = s.diagram_text()
    assert s.state == "stopped" and "pid:   {type: pid, kp: 18.0, ki: 149.36" in text and "final: 0.5" in text


def test_against_the_virtual_nano_stop_leaves_every_pwm_pin_at_0(chromium, tmp_path):
    from gflow.hardware.virtual_nano import VirtualNano
    from gflow.panel.session import Session
    with VirtualNano(listen="tcp://127.0.0.1:0", baud=115200, latency_ms=1.0) as board:
        s = Session(MAGLEV_PID, target="hardware", devices={"nano": board.url})
        server = open_panel(chromium, s)
        try:
            chromium.click("start")
            wait_for(lambda: s.sim_time() > 1.0, "the rig to run a second")
            assert any(any(d != 0 for d in duties.values()) for _, duties in board.pwm_history)  # it was driven
            wait_for(lambda: "frames" in (chromium.model("status", "text") or ""), "the link statistics")
            screenshot(chromium, "panel_hardware.png", tmp_path)
            chromium.click("stop")
            wait_for(lambda: s.state == "stopped", "the run to stop")
            assert "every output set to 0" in s.message
            assert all(v == 0 for v in board.last_pwm.values()), board.last_pwm
            assert chromium.console_errors() == []
        finally:
            server.stop()


def test_sigterm_to_gflow_panel_stops_a_running_rig_with_the_pins_at_0(chromium):
    import re
    import signal
    import subprocess
    import sys
    from gflow.hardware.virtual_nano import VirtualNano
    with VirtualNano(listen="tcp://127.0.0.1:0", baud=115200, latency_ms=1.0) as board:
        proc = subprocess.Popen([sys.executable, "-m", "gflow.cli", "panel", MAGLEV_PID, "--target", "hardware",
                                 "--device", f"nano={board.url}", "--no-browser", "--port", "0"],
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        try:
            line = proc.stderr.readline()
            url = re.search(r"http://127\.0\.0\.1:\d+/", line).group(0)
            chromium.driver.get(url)
            wait_for(lambda: chromium.js("return typeof Bokeh !== 'undefined' && Bokeh.documents.length > 0 && "
                                         "Bokeh.documents[0].get_model_by_name('start') != null"), "the page")
            chromium.click("start")
            wait_for(lambda: any(any(d != 0 for d in duties.values()) for _, duties in board.pwm_history),
                     "the rig to be driven")
            proc.send_signal(signal.SIGTERM)
            out, err = proc.communicate(timeout=WAIT_S)
        finally:
            if proc.poll() is None:
                proc.kill()
        assert proc.returncode == 0, err
        assert "every output set to 0" in out, out + err
        assert all(v == 0 for v in board.last_pwm.values()), board.last_pwm


@pytest.mark.avr
def test_the_deployed_panel_streams_the_board_takes_a_slider_and_stop_leaves_every_pwm_pin_at_0(chromium, tmp_path):
    import sys
    sys.path.insert(0, os.path.join(HERE, "deploy", "fixtures"))
    import deployed_sim as ds
    from gflow.panel.deployed import DeployedSession
    ds.require_avr()
    pwm = tmp_path / "pwm.csv"
    s = DeployedSession(MAGLEV_DEPLOYED, devices={"nano": f"sim?pwm={pwm}"})   # the simulated chip, real time
    server = open_panel(chromium, s)
    try:
        assert chromium.console_errors() == []
        chromium.click("start")
        wait_for(lambda: len(scope_t(chromium)) > 100, "the board's rows on the scope")
        t = np.asarray(scope_t(chromium))
        assert np.all(np.diff(t) > 0) and np.allclose(np.diff(t) * 1000, np.round(np.diff(t) * 1000))  # its ticks
        wait_for(lambda: "overruns, longest tick" in (chromium.model("status", "text") or ""), "the board's status")
        chromium.set_model("slider:ref.final", "value", 0.3)
        wait_for(lambda: any(c[1] == "ref.final" and c[2] == 0.3 for c in s.changes), "the slots written")
        t_set = s.changes[-1][0]
        wait_for(lambda: s.sim_time() > t_set + 0.5, "the beam to answer")
        screenshot(chromium, "panel_deployed.png", tmp_path)
        chromium.click("stop")
        wait_for(lambda: s.state == "stopped", "the board to stop")
        assert "every output set to 0 (the simulated pins read 0)" in s.message, s.message
        assert set(ds.last_duties(pwm).values()) == {0}
        r = s.log_result()
        after = r["ref.y"][r.t >= t_set + 0.0015]
        assert after.size and np.all(after == np.float32(0.3)), (t_set, s.changes, np.unique(after))  # the chip moved
        wait_for(lambda: "stopped" in (chromium.model("status", "text") or ""), "the page to say stopped")
        assert chromium.console_errors() == []
    finally:
        server.stop()
