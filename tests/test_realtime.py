"""The real-time runner without a board: the stepper it shares with simulate(), wall-clock pacing on absolute deadlines, overrun policies, the streamed log, and the safe stop on every way out (gflow/hardware/realtime.py).

Devices here are fakes that record what the runner asks of them, in order; the LINX board
itself is tests/test_hardware_run.py's. Timing assertions are on medians and on what
must hold whatever the machine does: a shared VM stalls a process for 10-100 ms now and
then (measured here with a bare sleep loop), which skips ticks, and the runner must say so.
"""

from __future__ import annotations

import csv
import math
import os
import signal
import time

import numpy as np
import pytest

import gflow
from gflow.hardware import realtime
from gflow.block import REGISTRY, Block, Param, Port
from gflow.errors import HardwareError
from gflow.hardware.device_config import DeviceConfig
from gflow.hardware.io import Device
from gflow.params import FLOAT
from gflow.results import read_run
from gflow.simulate import Simulation, simulate

HERE = os.path.dirname(__file__)
DIAGRAMS = os.path.join(HERE, "..", "diagrams")
TICK = 0.01


class _SlowOnce(Block):
    """A sampled pass-through that sleeps `delay` seconds at its hit at t = at (an overrun on demand)."""

    inputs = (Port("u", doc="in"),)
    outputs = (Port("y", doc="u, sampled"),)
    params = (Param("at", FLOAT, "s", default=-1.0, doc="when to be slow"),
              Param("delay", FLOAT, "s", default=0.0, doc="how slow"),
              Param("fail_at", FLOAT, "s", default=-1.0, doc="when to raise"),
              Param("sample_time", FLOAT, "s", doc="period", gt=0))

    def output(self, t, x, u, p):
        if abs(t - p.at) < 1e-9:
            time.sleep(p.delay)
        if p.fail_at >= 0 and t >= p.fail_at - 1e-9:
            raise ZeroDivisionError("the test block fails on purpose")
        return u[0]


@pytest.fixture
def slow_block(monkeypatch):
    monkeypatch.setattr(_SlowOnce, "type_name", "test_slow_once")
    monkeypatch.setattr(_SlowOnce, "family", "tests")
    monkeypatch.setitem(REGISTRY, "test_slow_once", _SlowOnce)


PACED = """\
gflow: 1
name: paced
simulation: {{stop: {stop}, solver: rk4, step: 1.0e-3}}
blocks:
  src:   {{type: sine, frequency: 2.0}}
  slow:  {{type: test_slow_once, sample_time: {tick}{extra}}}
  plant: {{type: transfer_function, num: [1.0], den: [0.05, 1.0]}}
wires:
  - src -> slow
  - slow -> plant
log: [src.y, slow.y, plant.y]
"""


def paced(tmp_path, stop=0.2, tick=TICK, **extra) -> str:
    text = "".join(f", {k}: {v}" for k, v in extra.items())
    path = tmp_path / "paced.yaml"
    path.write_text(PACED.format(stop=stop, tick=tick, extra=text))
    return str(path)


class FakeDevice(Device):
    """Records the runner's calls; `actions` maps a tick index to a callable run in before_hit."""

    def __init__(self, actions=None):
        super().__init__(DeviceConfig("fake", port="loop://"), [])
        self.calls: list[tuple[str, float | None]] = []
        self.actions = actions or {}
        self.ticks = 0
        self.action_t: float | None = None

    def open(self):
        self.calls.append(("open", None))

    def before_hit(self, Z, t):
        self.calls.append(("before", t))
        action = self.actions.get(self.ticks)
        self.ticks += 1
        if action:
            self.action_t = t
            action()

    def after_hit(self, Z, t):
        self.calls.append(("after", t))

    def safe_stop(self):
        self.calls.append(("safe_stop", None))
        self.outputs_zeroed = True
        return None

    def close(self):
        self.calls.append(("close", None))


def runner(path, devices=(), policy="skip", out=None, status=False):
    checked, plan, system, _, _ = realtime.prepare_run(path, target="simulation")
    T = realtime.tick_period(checked, plan, checked.settings)
    return realtime.RealtimeRun(system, checked.settings, T, devices, policy=policy, out=out, status=status)


# --- the stepper: one loop for simulate() and the real-time runner -----------------------------

def ticked_run(m, tick):
    sim = Simulation(m.system, m.settings)
    with sim.numerics():
        sim.events()
        n = int(round((sim.settings.stop - sim.settings.start) / tick))
        for k in range(1, n + 1):
            sim.advance_to(sim.settings.start + k * tick)
            sim.events()
    return sim.result()


@pytest.mark.parametrize("name,settings", [("multirate.yaml", {}),
                                           ("maglev_hall.yaml", {"stop": 0.3}),
                                           ("maglev_hall.yaml", {"stop": 0.3, "solver": "rk4", "step": 1e-4})])
def test_advancing_tick_by_tick_is_simulate_exactly(name, settings):
    """Ticks on sample hits (5 ms: the diagrams' rates divide it) are steps' ends anyway: the same run, bit for bit."""
    m = gflow.load(os.path.join(DIAGRAMS, name), settings=settings)
    whole = simulate(m.system, m.settings)
    ticked = ticked_run(m, 0.005)
    assert np.array_equal(whole.t, ticked.t)
    for sig in whole.names:
        assert np.array_equal(whole[sig], ticked[sig]), sig
    assert (whole.stats.steps, whole.stats.nfev, whole.stats.sample_hits) == \
        (ticked.stats.steps, ticked.stats.nfev, ticked.stats.sample_hits)


def test_ticks_between_the_events_of_a_continuous_diagram_only_end_steps_there():
    """A continuous loop ticked every 5 ms: extra step ends, the same solution within the tolerance."""
    m = gflow.load(os.path.join(DIAGRAMS, "maglev_pid.yaml"), settings={"stop": 0.3})
    whole = simulate(m.system, m.settings)
    ticked = ticked_run(m, 0.005)
    np.testing.assert_array_equal(whole.t, ticked.t)
    gap = np.max(np.abs(whole["beam.y"] - ticked["beam.y"]))
    assert 0 < gap < 1e-5  # rtol 1e-6 on values of about 0.7 mm


def test_a_clamped_pid_ticked_keeps_its_clamp_across_ticks():
    """The PID limited to +-1 V (its clamp a mode, set after every accepted step): ticked every 5 ms,
    the same sliding solution as in one run, to the mode's one-step lag."""
    m = gflow.load(os.path.join(DIAGRAMS, "maglev_pid.yaml"), settings={"stop": 0.3, "solver": "rk45"},
                   set={"pid.lower": -1.0, "pid.upper": 1.0})
    whole = simulate(m.system, m.settings)
    ticked = ticked_run(m, 0.005)
    np.testing.assert_array_equal(whole.t, ticked.t)
    assert whole["pid.y"].max() == 1.0 and np.sum(whole["pid.y"] == 1.0) > 50  # at the limit for a while
    assert np.max(np.abs(whole["beam.y"] - ticked["beam.y"])) < 1e-3 * np.max(np.abs(whole["beam.y"]))


def test_a_failed_step_ends_the_stepper_with_the_blocks_error(tmp_path, slow_block):
    m = gflow.load(paced(tmp_path, fail_at=0.05))
    sim = Simulation(m.system, m.settings)
    with pytest.raises(gflow.errors.BlockRuntimeError) as e:
        with sim.numerics():
            sim.events()
            sim.advance_to(0.1)
    assert e.value.block == "slow" and e.value.t == pytest.approx(0.05)
    assert sim.times[-1] < 0.05 and len(sim.times) == len(sim.rows)
    with pytest.raises(RuntimeError, match="has ended"):
        sim.advance_to(0.2)


# --- pacing -------------------------------------------------------------------------------------

def test_a_paced_run_follows_the_wall_clock_tick_by_tick(tmp_path, slow_block):
    out = str(tmp_path / "run.csv")
    t0 = time.perf_counter()
    rt = realtime.run(paced(tmp_path, stop=0.3), target="simulation", out=out)
    wall = time.perf_counter() - t0
    assert rt.ended == "done" and rt.exit_status == 0
    assert 0.3 <= wall < 0.3 + 1.0  # paced: never faster than the clock
    r = rt.result
    assert len(r.t) == 31 and np.allclose(r.t, np.arange(31) * TICK, atol=1e-12)
    ta = r.extra["t_actual"]
    ran = np.isfinite(ta)
    assert rt.ticks.ran == ran.sum() and rt.ticks.ran + rt.ticks.skipped == 31
    assert np.all(np.diff(ta[ran]) > 0)
    # each tick starts at (never before) its deadline; the spin keeps it within a fraction of the tick
    late = r.extra["lateness"][ran]
    assert np.all(late >= 0) and np.median(late) < 0.3 * TICK  # (well under 1 ms on a quiet machine)
    # the ticks that ran began on their deadlines, a tick apart (a skipped one leaves a gap of 2)
    assert np.median(np.diff(ta[ran]) / np.diff(np.flatnonzero(ran))) == pytest.approx(TICK, rel=0.02)
    stats = rt.ticks.period_stats()
    # p50 by nearest rank (numpy's inverted_cdf): a period some tick had, not a mean of two
    assert stats["p50"] == pytest.approx(np.percentile(np.diff(ta[ran]), 50, method="inverted_cdf"), rel=1e-9)
    assert stats["p50"] in np.diff(ta[ran])
    np.testing.assert_allclose(stats["max"], np.max(np.diff(ta[ran])), rtol=1e-12)
    # the file holds the same, with the nominal and the actual time of every sample
    back = read_run(out)
    assert list(back.data)[-2:] == ["t_actual", "lateness"]
    np.testing.assert_array_equal(back.t, r.t)
    np.testing.assert_allclose(back["t_actual"], ta, rtol=0, atol=1e-12)
    # and the run computed what simulate() computes for the same diagram and settings
    sim = gflow.load(paced(tmp_path, stop=0.3), settings={"output_step": TICK}).run()
    np.testing.assert_allclose(r["plant.y"], sim["plant.y"], rtol=0, atol=1e-12)


def test_deadlines_are_absolute_so_a_late_tick_does_not_shift_the_ones_after(tmp_path, slow_block):
    rt = realtime.run(paced(tmp_path, stop=0.3, at=0.05, delay=0.035), target="simulation")
    assert rt.ended == "done"
    ticks = rt.ticks
    assert ticks.overruns >= 1
    r = rt.result
    missed = np.isnan(r.extra["t_actual"])
    # the tick at 0.05 s took 35 ms: the deadlines of 0.06, 0.07 and 0.08 s passed meanwhile
    assert {0.06, 0.07, 0.08} <= set(np.round(r.t[missed], 6))
    assert missed.sum() == ticks.skipped and len(r.t) == 31  # skipped ticks are computed and logged
    # after the gap the ticks are back on the original grid: nothing accumulated
    after = (r.t > 0.085) & ~missed
    # (deadlines taken from the late tick's end would leave every later tick 25 ms or more behind)
    assert np.median(np.abs(r.extra["lateness"][after])) < 0.3 * TICK
    # the late tick's period holds its 35 ms sleep (it may itself have started late, so the
    # next tick, on the original grid, can come less than 40 ms after its start)
    assert np.max(ticks.periods()) >= 0.035


def test_overrun_policy_stop_ends_the_run_saying_why(tmp_path, slow_block):
    out = str(tmp_path / "run.csv")
    dev = FakeDevice()
    rt = runner(paced(tmp_path, stop=0.3, at=0.05, delay=0.035), [dev], policy="stop", out=out).run()
    assert rt.ended == "failed" and rt.exit_status == 1
    assert "E450" in rt.message and "overrun" in rt.message
    assert rt.ticks.overruns == 1 and rt.ticks.skipped == 0
    assert [c for c, _ in dev.calls[-2:]] == ["safe_stop", "close"]
    logged = read_run(out).t
    assert logged[-1] <= 0.05 + 1e-9  # the log holds every tick that ran, none after the overrun
    assert f"t = {logged[-1] + TICK:.6g} s" in rt.message
    np.testing.assert_allclose(logged, np.arange(len(logged)) * TICK, atol=1e-12)


def test_a_tick_reads_then_hits_then_writes_and_every_way_out_is_safe(tmp_path, slow_block):
    dev = FakeDevice()
    rt = runner(paced(tmp_path, stop=0.05), [dev]).run()
    assert rt.ended == "done"
    kinds = [c for c, _ in dev.calls]
    assert kinds[0] == "open" and kinds[-2:] == ["safe_stop", "close"]
    ticks = kinds[1:-2]
    assert ticks == ["before", "after"] * rt.ticks.ran
    times = [t for c, t in dev.calls if c == "before"]
    assert times == [t for c, t in dev.calls if c == "after"]
    assert times == pytest.approx(list(np.asarray(rt.ticks.t_nominal)))
    assert times[0] == 0.0 and rt.ticks.ran + rt.ticks.skipped == 6


def test_a_block_that_raises_ends_the_run_with_where_and_when(tmp_path, slow_block):
    dev = FakeDevice()
    rt = runner(paced(tmp_path, fail_at=0.05), [dev]).run()
    assert rt.ended == "failed" and rt.exit_status == 1
    assert "block 'slow'" in rt.message and "t = 0.05" in rt.message and "ZeroDivisionError" in rt.message
    assert [c for c, _ in dev.calls[-2:]] == ["safe_stop", "close"]
    assert rt.result.t[-1] == pytest.approx(0.04) and rt.result.error.block == "slow"


def test_a_device_failure_ends_the_run_naming_the_tick(tmp_path, slow_block):
    def unplug():
        raise HardwareError("lost the link on 'loop://' while testing", device="fake", code="E405")

    dev = FakeDevice({4: unplug})
    rt = runner(paced(tmp_path), [dev]).run()
    assert rt.ended == "failed" and rt.exit_status == 1
    assert "E405" in rt.message and "device 'fake'" in rt.message and f"t = {dev.action_t:.6g} s" in rt.message
    assert [c for c, _ in dev.calls[-2:]] == ["safe_stop", "close"]
    assert rt.result.t[-1] == pytest.approx(dev.action_t - TICK)  # the tick that failed is not logged


def test_ctrl_c_stops_at_the_tick_with_the_outputs_safe(tmp_path, slow_block):
    before = signal.getsignal(signal.SIGINT)  # SIG_IGN where pytest itself runs in the background
    dev = FakeDevice({5: lambda: os.kill(os.getpid(), signal.SIGINT)})
    rt = runner(paced(tmp_path, stop=1.0), [dev]).run()
    assert rt.ended == "interrupted" and rt.exit_status == 130
    assert f"interrupted at t = {dev.action_t:.6g} s" in rt.message
    assert rt.result.t[-1] == pytest.approx(dev.action_t) and rt.result.interrupted  # that tick is finished
    assert [c for c, _ in dev.calls[-2:]] == ["safe_stop", "close"]
    assert signal.getsignal(signal.SIGINT) is before  # restored


def test_sigterm_is_a_stop_too(tmp_path, slow_block):
    dev = FakeDevice({3: lambda: os.kill(os.getpid(), signal.SIGTERM)})
    rt = runner(paced(tmp_path, stop=1.0), [dev]).run()
    assert rt.ended == "terminated" and rt.exit_status == 143
    assert [c for c, _ in dev.calls[-2:]] == ["safe_stop", "close"]


@pytest.mark.parametrize("signals,ended,status", [
    ((signal.SIGTERM, signal.SIGTERM), "terminated", 143),
    ((signal.SIGINT, signal.SIGINT), "interrupted", 130),
    ((signal.SIGTERM, signal.SIGINT), "terminated", 143),
])
def test_a_second_signal_stops_at_once_with_the_first_ones_status(tmp_path, slow_block, signals, ended, status):
    """The second signal interrupts the tick in progress (the first only asks to stop); the
    exit status is the first one's: a second SIGTERM is still 143."""
    def twice():
        for sig in signals:
            os.kill(os.getpid(), sig)

    dev = FakeDevice({3: twice})
    rt = runner(paced(tmp_path, stop=1.0), [dev]).run()
    assert rt.ended == ended and rt.exit_status == status
    kinds = [c for c, _ in dev.calls]
    # cut short inside tick 3's read: its write never happened; the outputs were still set safe
    assert kinds.count("before") == 4 and kinds.count("after") == 3
    assert kinds[-2:] == ["safe_stop", "close"]


def test_a_signal_during_the_open_runs_no_tick_and_writes_no_log(tmp_path, slow_block):
    out = tmp_path / "run.csv"

    class SignalledInOpen(FakeDevice):
        def open(self):
            super().open()
            os.kill(os.getpid(), signal.SIGINT)

    first, second = SignalledInOpen(), FakeDevice()
    rt = runner(paced(tmp_path, stop=1.0), [first, second], out=str(out)).run()
    assert rt.ended == "interrupted" and rt.exit_status == 130
    assert rt.message == "interrupted while opening the devices, before the first tick"
    assert [c for c, _ in first.calls] == ["open", "safe_stop", "close"]
    assert [c for c, _ in second.calls] == ["close"]    # not opened once the stop was asked for
    assert len(rt.result.t) == 0 and rt.ticks.ran == 0
    assert not out.exists() and not rt.logged


def test_a_failed_open_leaves_an_earlier_log_as_it_was(tmp_path, slow_block):
    out = tmp_path / "run.csv"
    out.write_text("t\n0.0\n")

    class Absent(FakeDevice):
        def open(self):
            raise HardwareError("cannot open '/dev/ttyUSB9': no such port", device="fake", code="E401")

    rt = runner(paced(tmp_path), [Absent()], out=str(out)).run()
    assert rt.ended == "failed" and "before the first tick" in rt.message
    assert out.read_text() == "t\n0.0\n" and not rt.logged
    out.unlink()
    rt = runner(paced(tmp_path), [Absent()], out=str(out)).run()
    assert not out.exists()


def test_a_log_that_cannot_be_written_is_refused_before_the_run(tmp_path, slow_block):
    with pytest.raises(gflow.errors.UsageError, match="cannot write"):
        runner(paced(tmp_path), [FakeDevice()], out=str(tmp_path / "no" / "such" / "run.csv")).run()


def test_the_log_is_on_disk_as_the_run_goes(tmp_path, slow_block):
    out = tmp_path / "run.csv"
    seen = []

    def look():
        with open(out, newline="") as f:
            seen.append(len(list(csv.reader(f))) - 1)

    dev = FakeDevice({5: look})
    rt = runner(paced(tmp_path, stop=0.5), [dev], out=str(out)).run()
    assert rt.ended == "done" and dev.action_t is not None
    # when tick k reads its inputs, the rows of ticks 0..k-1 (run or skipped) are in the file already
    assert seen == [round(dev.action_t / TICK)]


def test_the_live_status_line_goes_to_stderr(tmp_path, slow_block, capsys, monkeypatch):
    monkeypatch.setattr(realtime, "STATUS_PIPE_S", 0.05)
    rt = runner(paced(tmp_path, stop=0.6), status=True).run()
    assert rt.ended == "done"
    import re
    lines = [ln for ln in capsys.readouterr().err.splitlines() if ln.startswith("t ")]
    # one line every 0.05 s of wall time: at least two even when this shared machine stalls
    assert len(lines) >= 2
    form = re.compile(r"t +([\d.]+) / 0.6 s +period +([\d.]+|nan) ms +late +[\d.]+ ms +overruns (\d+) +skipped (\d+)")
    found = [form.fullmatch(ln.strip()) for ln in lines]
    assert all(found), lines
    times = [float(m.group(1)) for m in found]
    assert times == sorted(times) and times[-1] <= 0.6
    assert all(int(m.group(3)) <= rt.ticks.overruns for m in found)
    periods = [float(m.group(2)) for m in found if m.group(2) != "nan"]
    assert np.median(periods) >= 9.9  # the mean over the last ticks: 10 ms, more after a skip


def test_tick_statistics_are_those_of_the_actual_times():
    s = realtime.TickStats(0.01, planned=5)
    s.t_nominal = [0.0, 0.01, 0.02, 0.03, 0.04]
    s.t_actual = [0.0001, 0.0102, 0.0201, 0.0305, 0.0401]
    p = s.period_stats()
    d = np.diff(s.t_actual)
    assert p["mean"] == pytest.approx(d.mean()) and p["max"] == pytest.approx(d.max())
    assert p["p50"] == pytest.approx(np.sort(d)[1])      # nearest rank: the 2nd of 4 (numpy's median: 2nd and 3rd)
    a = s.lateness_stats()
    assert a["max"] == pytest.approx(0.0005) and a["mean"] == pytest.approx(np.mean([1, 2, 1, 5, 1]) * 1e-4)
    assert "period: mean" in s.summary("skip")


def test_cli_realtime_simulation(tmp_path, slow_block):
    from gflow import cli
    out = str(tmp_path / "r.csv")
    assert cli.main(["run", paced(tmp_path, stop=0.1), "--realtime", "--out", out, "-q"]) == 0
    r = read_run(out)
    assert len(r.t) == 11 and np.isfinite(r["t_actual"][0])
    assert cli.main(["run", paced(tmp_path, stop=0.1, at=0.03, delay=0.03), "--realtime", "--overrun", "stop",
                     "-q"]) == 1


def test_a_run_shorter_than_a_tick_is_refused(tmp_path, slow_block):
    with pytest.raises(ValueError, match="shorter than one tick"):
        runner(paced(tmp_path, stop=0.005))


def test_no_accumulated_sleep_over_many_ticks(tmp_path, slow_block):
    """2 ms ticks for 0.4 s: 200 sleeps whose overshoots would add up if the deadlines were relative."""
    rt = realtime.run(paced(tmp_path, stop=0.4, tick=0.002), target="simulation")
    late = rt.result.extra["lateness"]
    ran = np.isfinite(late)
    last = late[ran][-50:]
    # 200 overshoots of 50 us or more would add up to 10 ms; a busy machine alone makes a few ms
    assert np.median(last) < 5e-3, f"the last ticks are {np.median(last) * 1e3:.3f} ms off their deadlines"
    assert math.isclose(rt.result.t[-1], 0.4, abs_tol=1e-12)


# --- pace: a factor of real time, or as fast as it goes (the panel's --speed) -------------------

def _paced(speed, devices=()):
    checked, plan, system, _, _ = realtime.prepare_run(os.path.join(DIAGRAMS, "maglev_pid.yaml"), target="simulation",
                                                      settings={"stop": 0.2})
    return realtime.RealtimeRun(system, checked.settings, 0.005, devices, speed=speed)


def test_a_run_at_four_times_real_time_is_never_ahead_of_four_times_the_wall_clock():
    rt = _paced(4.0)
    wall0 = time.perf_counter()
    res = rt.run()
    wall = time.perf_counter() - wall0
    assert res.ended == "done" and 0.2 / 4.0 <= wall      # paced: 0.2 s simulated take at least 50 ms
    ticks = res.ticks
    assert ticks.ran + ticks.skipped == 41
    # a tick's actual time is in simulated seconds: wall time since the start times the speed
    assert all(a >= n - 1e-9 for a, n in zip(ticks.t_actual, ticks.t_nominal))


def test_as_fast_as_it_goes_runs_every_tick_and_equals_the_simulation():
    res = _paced(math.inf).run()
    assert res.ended == "done" and res.ticks.ran == 41 and res.ticks.skipped == 0 and res.ticks.overruns == 0
    m = gflow.load(os.path.join(DIAGRAMS, "maglev_pid.yaml"), settings={"stop": 0.2})
    ticked = ticked_run(m, 0.005)     # logged every 1 ms; the runner logs at its ticks
    on_ticks = np.isin(np.round(ticked.t / 0.005, 9) % 1, 0.0)
    np.testing.assert_allclose(res.result["beam.y"], ticked["beam.y"][on_ticks], rtol=0, atol=1e-12)


def test_a_run_with_hardware_in_it_refuses_another_pace():
    with pytest.raises(ValueError, match="real time"):
        _paced(2.0, devices=[FakeDevice()])
    with pytest.raises(ValueError, match="> 0"):
        _paced(0.0)


def test_a_tick_that_fails_after_logging_still_gives_every_row_its_time_and_csv_line(tmp_path, slow_block,
                                                                                     monkeypatch):
    # an overrun tick logs its row without I/O and integrates on to the next tick still ahead; when
    # that integration raises, the row still gets its t_actual (NaN) and reaches the CSV
    from gflow.errors import SimulationError
    advance = Simulation.advance_to
    calls = []

    def advance_or_fail(self, t_end):
        calls.append(t_end)
        if len(calls) == 3:
            time.sleep(3 * TICK)        # this tick's work ends after the next deadline: an overrun
        if len(calls) == 4:
            raise SimulationError("the integration failed here", t=t_end)
        return advance(self, t_end)

    monkeypatch.setattr(Simulation, "advance_to", advance_or_fail)
    out = str(tmp_path / "log.csv")
    rt = runner(paced(tmp_path), [FakeDevice()], out=out).run()
    assert rt.ended == "failed" and rt.ticks.overruns == 1
    n = len(rt.result.t)
    assert n >= 1 and len(rt.result.extra["t_actual"]) == n
    assert math.isnan(rt.result.extra["t_actual"][-1])          # logged, its exchange never came
    assert len(read_run(out).t) == n                             # and it is in the CSV too
