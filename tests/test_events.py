"""The event clock (gflow/events.py): sample hits from their index, breakpoints, the logging grid and where a step must end."""

import math

import pytest

from gflow.events import EventClock, LogGrid, echo, hit_times, time_tol
from gflow.samplegrid import HIT_TOL

TOL = time_tol(1.0)


def clock(rates=(), bps=(), t0=0.0, tf=1.0, dt=0.1, log_ends_steps=False):
    log = LogGrid(t0, tf, dt, TOL)
    return EventClock(list(rates), list(bps), log, t0, TOL, log_ends_steps=log_ends_steps)


def test_each_hit_is_due_once_at_its_instant_computed_from_its_index():
    c = clock(rates=[(0.01, 0.0), (0.015, 0.002)])
    due = []
    t = 0.0
    while t < 0.05:
        d = c.due(t)
        due.append((t, sorted(d)))
        t = c.next_event(1.0)
    # the 0.01 s rate at 0, 0.01, ...; the 0.015 s rate at 0.002, 0.017, 0.032, 0.047: each from its k
    want = sorted({(k * 0.01, (0.01, 0.0)) for k in range(5)} | {(0.002 + k * 0.015, (0.015, 0.002)) for k in range(4)})
    got = sorted((t, r) for t, rs in due for r in rs)
    assert got == want
    assert c.due(0.05 - 1e-3) == frozenset()  # not a hit: nothing due, nothing skipped
    assert c.due(0.05 + 0.5 * HIT_TOL * 0.01) == {(0.01, 0.0)}  # a hit to the grid's tolerance
    assert c.next_hit == pytest.approx(0.06, abs=1e-15)


def test_a_run_starting_between_hits_waits_for_the_next():
    c = clock(rates=[(0.1, 0.0)], t0=0.25, tf=1.0)
    assert c.due(0.25) == frozenset() and c.next_event(1.0) == pytest.approx(0.3, abs=1e-15)


def test_the_next_event_is_the_earliest_of_hits_breakpoints_logging_and_the_end():
    c = clock(rates=[(0.1, 0.0)], bps=[0.05, 0.37], dt=0.03)
    c.due(0.0)
    c.log.advance()  # the row at 0 is logged
    assert c.next_event(1.0) == 0.05 and c.next_event(0.02) == 0.02
    c.pass_breakpoints(0.05)
    assert c.next_event(1.0) == pytest.approx(0.1, abs=1e-15)   # the log grid does not end variable steps
    fixed = clock(rates=[(0.1, 0.0)], bps=[0.05], dt=0.03, log_ends_steps=True)
    fixed.due(0.0)
    fixed.log.advance()
    assert fixed.next_event(1.0) == 0.03                        # a fixed-step run steps onto it


def test_a_step_ending_on_a_breakpoint_integrates_up_to_just_before_it():
    c = clock(bps=[0.37, 0.5])
    assert c.cap(0.37) == math.nextafter(0.37, 0.0) and c.cap(0.3) == math.inf
    assert not c.pass_breakpoints(0.3) and c.pass_breakpoints(0.37 + 0.5 * TOL)
    assert c.next_bp == 0.5 and c.pass_breakpoints(2.0) and c.next_bp == math.inf


def test_the_log_grid_ends_on_the_stop_time():
    g = LogGrid(0.0, 1.0, 0.3, TOL)
    times = []
    while g.next_t < math.inf:
        times.append(g.next_t)
        g.advance()
    assert times == pytest.approx([0.0, 0.3, 0.6, 0.9, 1.0], abs=1e-15) and times[-1] == 1.0
    g = LogGrid(0.0, 1.0, 0.1, TOL)  # 10 * 0.1 lands on the stop time: no extra row
    assert g.n == 11 and g.time(10) == 1.0


def test_hit_times_are_the_hits_strictly_inside_the_span():
    assert hit_times([(0.25, 0.0)], 0.0, 1.0) == [0.25, 0.5, 0.75]
    assert hit_times([(0.25, 0.1)], 0.1, 1.1) == pytest.approx([0.35, 0.6, 0.85], abs=1e-15)
    assert hit_times([(1e-6, 0.0)], 0.0, 1.0) == []  # too many to echo


def test_an_echo_through_a_delay_is_the_first_float_past_the_jump():
    for tb, d in ((0.1, 0.2), (0.3, 0.005), (1.0 / 3.0, 0.07)):
        te = echo(tb, d)
        assert te - d >= tb and math.nextafter(te, -math.inf) - d < tb
