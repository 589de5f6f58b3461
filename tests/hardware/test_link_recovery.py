"""A rejected answer is resent at once: one corrupted, cut-short or misnumbered answer costs one round trip, never the timeout; silence brings one early resend."""

from __future__ import annotations

import time

import pytest

from gflow.hardware import linx
from gflow.hardware.link import FRAME_GAP_S, QUIET_BYTES, QUIET_MIN_S, RETRY_GAP_S, SILENCE_MIN_S
from gflow.hardware.virtual_nano import ADC_CONVERSION_S

FAST_BAUD = 115200              # as in conftest.py, whose board and nano fixtures these tests use
FAST_LATENCY_MS = 0.2
TIMEOUT_S = 0.25

READ_A0 = len(linx.build_command(0, linx.CMD_ANALOG_READ, b"\x00"))      # 8 bytes
ANSWER = linx.MIN_RESPONSE_SIZE + linx.analog_data_length(1)             # 9 bytes
SCHEDULING_SLACK_S = 0.15       # what a loaded machine may add to the wire model; below TIMEOUT_S
TICK_S = 0.010                  # the paper's 100 Hz loop


def round_trip_s(baud: int = FAST_BAUD) -> float:
    return linx.wire_time_s(READ_A0 + ANSWER, baud) + 2 * FAST_LATENCY_MS / 1000 + ADC_CONVERSION_S


def recovery_model_s(baud: int = FAST_BAUD) -> float:
    """The lost round trip, the wait for the line to go quiet or for a cut-short frame's rest,
    and the round trip of the resend."""
    byte_s = linx.wire_time_s(1, baud)
    wait = max(max(QUIET_MIN_S, QUIET_BYTES * byte_s), FRAME_GAP_S + ANSWER * byte_s)
    return 2 * round_trip_s(baud) + wait


def test_the_recovery_of_one_rejected_answer_fits_in_one_tick_at_115200():
    assert recovery_model_s() < TICK_S
    assert recovery_model_s() + SCHEDULING_SLACK_S < TIMEOUT_S


def check_one_fast_resend(nano, board, elapsed: float) -> None:
    reads = [cmd.cmd for _, cmd in board.frames][-2:]
    assert reads == [linx.CMD_ANALOG_READ, linx.CMD_ANALOG_READ]    # resent, no sync or gap in between
    assert nano.stats.timeouts == 0 and nano.stats.retries == 1 and nano.stats.fast_resends == 1
    assert elapsed < recovery_model_s() + SCHEDULING_SLACK_S


@pytest.mark.parametrize("position", range(ANSWER))
def test_a_corrupted_byte_anywhere_in_an_answer_is_resent_at_once(nano, board, position):
    board.corrupt_next(1, "tx", after=position)
    t0 = time.perf_counter()
    assert nano.analog_read([0]) == [512]
    check_one_fast_resend(nano, board, time.perf_counter() - t0)
    assert nano.stats.rejected >= 1


@pytest.mark.parametrize("position", range(ANSWER))
def test_an_answer_cut_short_anywhere_is_resent_after_the_frame_gap(nano, board, position):
    board.drop_next(1, "tx", after=position)
    t0 = time.perf_counter()
    assert nano.analog_read([0]) == [512]
    check_one_fast_resend(nano, board, time.perf_counter() - t0)


def test_a_misnumbered_answer_is_resent_at_once(nano, board):
    board.misnumber_next(1)
    t0 = time.perf_counter()
    assert nano.analog_read([0]) == [512]
    check_one_fast_resend(nano, board, time.perf_counter() - t0)
    assert nano.stats.mismatches == 1


def test_a_request_for_a_resend_is_resent_at_once(nano, board, monkeypatch):
    answers = iter([(linx.STATUS_RESEND, b"", 0.0)])
    real = board._handlers[linx.CMD_ANALOG_READ]
    monkeypatch.setitem(board._handlers, linx.CMD_ANALOG_READ, lambda a, t: next(answers, None) or real(a, t))
    t0 = time.perf_counter()
    assert nano.analog_read([0]) == [512]
    check_one_fast_resend(nano, board, time.perf_counter() - t0)
    assert nano.stats.resends == 1


def test_garbage_before_a_good_answer_never_costs_a_timeout(nano, board):
    for _ in range(5):
        nano.sync()                                 # a few round trips: when an answer is due
    nano._reader.feed(b"\x00\x13\xff\x02")      # noise already in the host's buffer when the answer comes
    assert nano.analog_read([0]) == [512]
    assert nano.stats.rejected >= 1 and nano.stats.timeouts == 0
    assert nano.stats.retries <= 1                  # 0 unless this answer came 1.5 mean round trips late


def test_silence_brings_one_early_resend_once_the_round_trips_are_known(nano, board):
    early = nano._early_silence_s(TIMEOUT_S)
    assert early is not None and SILENCE_MIN_S <= early < TIMEOUT_S   # the session's opening taught it
    board.drop_next(1, "rx")             # the command's start byte: the board answers nothing
    t0 = time.perf_counter()
    assert nano.analog_read([0]) == [512]
    assert time.perf_counter() - t0 >= RETRY_GAP_S      # the board's partial-frame timeout is waited out
    assert nano.stats.early_resends == 1 and nano.stats.timeouts == 0 and nano.stats.fast_resends == 0
    received = [cmd.cmd for _, cmd in board.frames]
    assert received[-1] == linx.CMD_ANALOG_READ and received.count(linx.CMD_ANALOG_READ) == 1


def test_without_round_trips_to_go_by_silence_waits_for_the_timeout(nano, board):
    nano.stats.rtt_s.clear()
    assert nano._early_silence_s(TIMEOUT_S) is None
    board.drop_next(1, "rx")
    t0 = time.perf_counter()
    assert nano.analog_read([0]) == [512]
    assert time.perf_counter() - t0 >= TIMEOUT_S
    assert nano.stats.timeouts == 1 and nano.stats.early_resends == 0
