"""The LINX request loop: one command out, its checked answer back, resent at once when an answer is rejected and after a timeout when none comes."""

from __future__ import annotations

import itertools
import math
import threading
import time
from collections import deque

from gflow.errors import DeviceTimeout, HardwareError, LinxProtocolError, LinxStatusError
from gflow.hardware import linx
from gflow.hardware.linkstats import LinkStats
from gflow.hardware.transport import DEFAULT_TIMEOUT_S, E_PORT_LOST

RETRY_GAP_S = 0.12          # > the firmware's 100 ms partial-frame timeout, so a resend after silence starts clean
DEFAULT_RETRIES = 3
READ_SLACK_S = 0.005        # a read may wait this much past a request's deadline
FRAME_GAP_S = 0.005         # the rest of a begun answer may come this much later than its bytes need: a
                            # USB adapter holds bytes for its latency timer (CH340 ~1 ms; FTDI 16 ms unless
                            # set to 1 ms, which a 100 Hz loop needs anyway)
QUIET_BYTES = 4             # after a rejected frame the line is quiet once this many byte times pass empty
QUIET_MIN_S = 0.001
ANSWER_DUE_RTTS = 1.5       # garbage before this many mean round trips is not taken for the answer
SILENCE_RTTS = 4            # no byte of an answer for this many recent worst round trips: one early resend
SILENCE_MIN_S = 0.05        # ... but never sooner than this after the command
SILENCE_HISTORY = 64        # the round trips "recent" means
SILENCE_LEARN = 8           # round trips seen before the early resend is used

ANSWERED, SILENT, REJECTED = "answered", "silent", "rejected"


class LinxLink:
    """Requests over one open port: fresh packet numbers, checked answers, retries.

    How a request recovers depends on what went wrong. An answer that arrives but is rejected
    (bad checksum, a size byte out of range, bytes that are no frame, a frame cut short by more
    than frame_gap_s, a wrong packet number) or that asks for a resend (status 2) proves the
    board has taken the whole command and is listening again: the command is resent at once
    after a whole frame that failed its checksum or echoed a wrong packet, and after mere
    garbage once the line has been quiet QUIET_BYTES byte times and the answer is overdue
    (ANSWER_DUE_RTTS mean round trips), at the cost of one round trip.
    Silence may mean the board holds part of a frame: the resend then waits for the board's
    100 ms partial-frame timeout and is preceded by a sync (see _resynchronise_board). Once the
    session has seen a few round trips, silence for SILENCE_RTTS times the recent worst one
    (at least SILENCE_MIN_S) brings one such resend early, before the 1 + retries attempts of
    timeout_s each, so a lost command costs about 0.15 s rather than timeout_s + 0.12 s.
    """

    def __init__(self, port, *, url: str | None, name: str, timeout_s: float, retries: int, frame_gap_s: float):
        if retries < 0 or timeout_s <= 0 or frame_gap_s < 0:
            raise ValueError(f"need retries >= 0, timeout_s > 0 and frame_gap_s >= 0, got {retries}, {timeout_s} "
                             f"and {frame_gap_s}")
        self._port = port
        self.url = url or getattr(port, "port", None) or "<port>"
        self.name = name
        self.timeout_s = timeout_s
        self.retries = retries
        self.frame_gap_s = frame_gap_s
        self.baud = getattr(port, "baudrate", linx.DEFAULT_BAUD)
        self.stats = LinkStats()
        self._reader = linx.FrameReader("response", device=name)
        self._lock = threading.RLock()
        self._packet = 0
        self._sent = deque(maxlen=32)
        self._last_write = -math.inf
        self._lost = False

    def _next_packet(self) -> int:
        self._packet = (self._packet + 1) & 0xFFFF
        return self._packet

    def _lost_link(self, doing: str, exc: Exception) -> HardwareError:
        self._lost = True
        return HardwareError(f"lost the link on '{self.url}' while {doing}: {exc}", device=self.name, code=E_PORT_LOST)

    def _check_open(self) -> None:
        if self._port is None:
            raise HardwareError(f"the session on '{self.url}' is closed", device=self.name, code=E_PORT_LOST)
        if self._lost:
            raise HardwareError(f"the link on '{self.url}' was lost earlier; open a new session", device=self.name,
                                code=E_PORT_LOST)

    def _flush_input(self) -> None:
        import serial
        try:
            self._port.reset_input_buffer()
        except (serial.SerialException, OSError) as exc:
            raise self._lost_link("flushing its input", exc) from exc
        self._reader.clear()

    def _write(self, frame: bytes, cmd: int) -> None:
        import serial
        try:
            self._port.write(frame)
        except serial.SerialTimeoutException as exc:
            raise DeviceTimeout(f"writing {linx.command_name(cmd)} to '{self.url}' timed out after "
                                f"{self.timeout_s:g} s", device=self.name) from exc
        except (serial.SerialException, OSError) as exc:
            raise self._lost_link(f"sending {linx.command_name(cmd)}", exc) from exc
        self._last_write = time.perf_counter()
        self.stats.bytes_out += len(frame)

    def _read(self, wait: float, cmd: int) -> bytes:
        """What arrives within `wait` seconds (up to the rest of the frame being assembled)."""
        import serial
        port = self._port
        try:
            current = port.timeout
            if current is None or current > wait + READ_SLACK_S or current < 0.5 * wait or (wait == 0 < current):
                port.timeout = wait    # pyserial re-applies the termios settings on this
            data = port.read(self._reader.bytes_needed())
        except (serial.SerialException, OSError) as exc:
            raise self._lost_link(f"waiting for the answer to {linx.command_name(cmd)}", exc) from exc
        if data:
            self.stats.bytes_in += len(data)
            self._reader.feed(data)
        return data

    def _note_rejections(self, seen: int, problems: list[str]) -> int:
        reader = self._reader
        if reader.rejected != seen:
            self.stats.rejected += reader.rejected - seen
            problems.append(str(reader.last_error))
        return reader.rejected

    def _await(self, packet: int, deadline: float, cmd: int, problems: list[str]):
        """(answer, ANSWERED) for the frame echoing `packet`; (None, SILENT) at the deadline;
        (None, REJECTED) once a frame was refused or cut short and the line has gone quiet."""
        reader = self._reader
        seen, skipped = reader.rejected, reader.skipped
        suspect = garbage = damaged = False     # damaged: a whole frame came, but not the answer
        last_rx = time.perf_counter()
        # garbage that comes before the answer could have is no answer: wait for that at least
        answer_due = last_rx + ANSWER_DUE_RTTS * self.stats.rtt_mean_s
        byte_s = linx.wire_time_s(1, self.baud)
        quiet_s = max(QUIET_MIN_S, QUIET_BYTES * byte_s)
        while True:
            frame = reader.next_frame()
            if reader.rejected != seen:
                seen = self._note_rejections(seen, problems)
                suspect = True
                damaged = damaged or reader.last_error.code == linx.E_CHECKSUM
            if reader.skipped != skipped:     # bytes that are no frame: a start byte was lost or garbled
                if not garbage:
                    self.stats.rejected += 1    # one rejection a burst
                    problems.append(f"garbage instead of the answer to {linx.command_name(cmd)}")
                skipped, garbage, suspect = reader.skipped, True, True
            if frame is not None:
                if frame.packet == packet:
                    return frame, ANSWERED
                if frame.packet in self._sent:
                    self.stats.stale += 1       # the late answer to an attempt already given up on
                else:
                    self.stats.mismatches += 1
                    suspect = damaged = True
                    problems.append(f"packet mismatch: the answer to {linx.command_name(cmd)} echoes packet "
                                    f"{frame.packet}, expected {packet}")
                continue
            now = time.perf_counter()
            if now >= deadline:
                return None, SILENT
            wait = deadline - now
            missing = reader.missing()
            if missing or suspect:
                if missing:
                    give_up_at = last_rx + missing * byte_s + self.frame_gap_s
                else:
                    # a whole frame that is not the answer: the board is done, resend now; mere
                    # garbage: once the line is quiet and the answer overdue
                    give_up_at = now if damaged else max(last_rx + quiet_s, answer_due)
                if now >= give_up_at:
                    if self._read(0.0, cmd):    # bytes that came while this thread was not running
                        last_rx = time.perf_counter()
                        continue
                    if missing:
                        self.stats.rejected += 1
                        self.stats.truncated += 1
                        problems.append(f"truncated answer to {linx.command_name(cmd)}: {missing} byte"
                                        f"{'s' if missing != 1 else ''} of a begun frame never came")
                        reader.clear()
                    return None, REJECTED
                wait = min(wait, give_up_at - now)
            if self._read(wait, cmd):
                last_rx = time.perf_counter()

    def _early_silence_s(self, timeout: float) -> float | None:
        """How long silence may last before the early resend, or None (too few round trips
        seen yet, or not sooner than the timeout)."""
        rtts = self.stats.rtt_s
        if len(rtts) < SILENCE_LEARN:
            return None
        recent = max(itertools.islice(reversed(rtts), SILENCE_HISTORY))
        wait = max(SILENCE_MIN_S, SILENCE_RTTS * recent)
        return wait if wait < timeout else None

    def _resynchronise_board(self) -> None:
        """Before a resend after silence: leave the board's listener with an empty buffer, whatever state it is in.

        After a lost or corrupted byte the listener is either idle, waiting for the rest of a
        frame (it gives up after 100 ms: hence the gap), or holding one stray byte: it takes
        bytes in pairs (start, size) and flushes only what has arrived, and a single byte never
        times out. A sync frame (7 bytes, odd) sent first is answered when the listener is idle
        and eaten as garbage pairs when a stray byte is held; either way the resend that follows
        starts on an empty buffer. The sync's answer, if any, is discarded as stale.
        """
        gap = self._last_write + RETRY_GAP_S - time.perf_counter()
        if gap > 0:
            time.sleep(gap)
        self._flush_input()
        packet = self._next_packet()
        self._write(linx.build_command(packet, linx.CMD_SYNC), linx.CMD_SYNC)
        self._sent.append(packet)

    def request(self, cmd: int, args: bytes = b"", *, timeout_s: float | None = None,
                retries: int | None = None) -> linx.Response:
        """Send one command, return its (status 0) Response; retried on silence, garbage or resend.

        With timeout_s or retries=0 given, no early resend: exactly the attempts asked for."""
        timeout = self.timeout_s if timeout_s is None else timeout_s
        attempts = 1 + (self.retries if retries is None else retries)
        problems: list[str] = []
        verdict = ANSWERED
        early = self._early_silence_s(timeout) if timeout_s is None and attempts > 1 else None
        with self._lock:
            self._check_open()
            attempt, first = 0, True
            while attempt < attempts:
                if not first:
                    self.stats.retries += 1
                    if verdict == REJECTED:
                        self.stats.fast_resends += 1
                        self._flush_input()     # the board is listening again: resend at once
                    else:
                        self._resynchronise_board()
                first = False
                packet = self._next_packet()
                self._write(linx.build_command(packet, cmd, args), cmd)
                t0 = self._last_write
                resp, verdict = self._await(packet, t0 + (early or timeout), cmd, problems)
                self._sent.append(packet)
                if resp is None:
                    if verdict == SILENT and early:
                        self.stats.early_resends += 1   # an extra attempt, not one of the 1 + retries
                    else:
                        attempt += 1
                        self.stats.timeouts += verdict == SILENT
                    early = None
                    continue
                self.stats.record_rtt(time.perf_counter() - t0)
                if resp.status == linx.STATUS_RESEND:
                    self.stats.resends += 1
                    problems.append("the board asked for a resend (status 2)")
                    verdict = REJECTED
                    attempt += 1
                    continue
                if resp.status != linx.STATUS_OK:
                    raise LinxStatusError(f"{linx.command_name(cmd)} on '{self.url}' answered status "
                                          f"{linx.status_name(resp.status)}, expected 0 (OK)", resp.status,
                                          device=self.name)
                self.stats.frames += 1
                return resp
        last = f"; last problem: {problems[-1]}" if problems else "; nothing came back"
        message = (f"no valid answer to {linx.command_name(cmd)} from '{self.url}' after {attempts} attempt"
                   f"{'s' if attempts != 1 else ''} of {timeout:g} s{last}")
        if problems and problems[-1].startswith("packet mismatch"):
            raise LinxProtocolError(message, device=self.name, code=linx.E_PACKET)
        raise DeviceTimeout(message, device=self.name)
