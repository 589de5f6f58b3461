"""Control-cycle rate over the LINX link against the virtual Nano, beside the rate the wire allows, and the time each kind of fault costs.

One control cycle = one analog read of A0 plus one PWM set of D9 and D10 (the MDD3A's two
inputs). Against stock LINX firmware that is two stop-and-wait round trips (0x0064 then
0x0083); against gflow's firmware one 0xFC00 exchange. The limit printed beside each
measurement is computed from the frame sizes: bytes * 10 / baud on the wire, plus the modelled
USB latency each way of each round trip, plus the ADC conversion; the wire-only rate is
LINX.md's table.

The recovery table injects one fault into one cycle and reports what that cycle cost beyond
the median cycle (the median of several trials): a corrupted checksum byte, a garbled start
byte (garbage instead of an answer), a byte dropped from an answer (cut short), a wrong packet
number, a lost command byte (silence: the board answers nothing), a stall of 0.3 s, and an
unplugged board (the time until the client raises E405).

    python benchmarks/bench_link.py [--seconds 3] [--latency-ms 1.0] [--listen pty|tcp://127.0.0.1:0]
                                    [--trials 5] [--skip-rates] [--skip-recovery]
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

from gflow.errors import HardwareError  # noqa: E402
from gflow.hardware import linx  # noqa: E402
from gflow.hardware.client import LinxClient  # noqa: E402
from gflow.hardware.plants import FixedPlant  # noqa: E402
from gflow.hardware.virtual_nano import ADC_CONVERSION_S, VirtualNano  # noqa: E402

AI = [0]
PWM = {9: 128, 10: 0}
FIRMWARES = ("stock", "gflow")
STALL_S = 0.3


def frame_bytes(custom: bool) -> list[tuple[int, int]]:
    """(command bytes, response bytes) of each round trip of one cycle."""
    if custom:
        cmd = len(linx.build_command(0, linx.CMD_GFLOW_EXCHANGE, linx.encode_exchange(AI, list(PWM), list(PWM.values()))))
        return [(cmd, linx.MIN_RESPONSE_SIZE + linx.analog_data_length(len(AI)))]
    read = len(linx.build_command(0, linx.CMD_ANALOG_READ, linx.encode_analog_read(AI)))
    pwm = len(linx.build_command(0, linx.CMD_PWM_SET_DUTY, linx.encode_pwm_duty(list(PWM), list(PWM.values()))))
    return [(read, linx.MIN_RESPONSE_SIZE + linx.analog_data_length(len(AI))), (pwm, linx.MIN_RESPONSE_SIZE)]


def cycle_limit_s(baud: int, latency_s: float, custom: bool) -> tuple[float, float, int]:
    """(wire-only cycle time, cycle time with latency and ADC, bytes a cycle)."""
    trips = frame_bytes(custom)
    n = sum(c + r for c, r in trips)
    wire = linx.wire_time_s(n, baud)
    return wire, wire + 2 * latency_s * len(trips) + ADC_CONVERSION_S * len(AI), n


def open_pair(baud: int, latency_ms: float, firmware: str, listen: str, **faults):
    board = VirtualNano(listen=listen, baud=baud, latency_ms=latency_ms, firmware=firmware,
                        plant=FixedPlant({0: 300})).start()
    nano = LinxClient.open(board.url, baud, negotiate_baud=False)
    if nano.exchange_supported is not (firmware == "gflow"):
        raise RuntimeError(f"the client chose {'0xFC00' if nano.exchange_supported else 'plain LINX'} on {firmware}")
    return board, nano


def measure(baud: int, latency_ms: float, firmware: str, seconds: float, listen: str):
    """(mean cycle rate, median cycle time) over `seconds` of back-to-back cycles."""
    board, nano = open_pair(baud, latency_ms, firmware, listen)
    try:
        for _ in range(5):      # warm up: first frames, caches
            nano.exchange(AI, PWM)
        cycles = []
        t0 = last = time.perf_counter()
        while last - t0 < seconds:
            nano.exchange(AI, PWM)
            now = time.perf_counter()
            cycles.append(now - last)
            last = now
        nano.safe_zero(list(PWM))       # leave the coil off, as a real run must
        return len(cycles) / (last - t0), statistics.median(cycles)
    finally:
        nano.close()
        board.stop()


def print_rates(args) -> None:
    lat = args.latency_ms / 1000.0
    print(f"control cycle = analog read A0 + PWM set D9, D10; virtual Nano on {args.listen}, "
          f"{args.latency_ms:g} ms latency each way, {args.seconds:g} s a case")
    print(f"{'baud':>7} {'firmware':<18} {'bytes':>6} {'wire-only':>9} {'limit':>7} {'limit':>6} "
          f"{'achieved':>8} {'ratio':>6} {'median':>7} {'ratio':>6}")
    print(f"{'':>7} {'':<18} {'/cycle':>6} {'Hz':>9} {'ms':>7} {'Hz':>6} {'Hz':>8} {'':>6} {'Hz':>7} {'':>6}")
    for baud in (9600, 115200):
        for firmware in FIRMWARES:
            custom = firmware == "gflow"
            wire, limit, n = cycle_limit_s(baud, lat, custom)
            rate, median = measure(baud, args.latency_ms, firmware, args.seconds, args.listen)
            name = "gflow (0xFC00)" if custom else "stock (0x64+0x83)"
            print(f"{baud:>7} {name:<18} {n:>6} {1 / wire:>9.1f} {limit * 1e3:>7.2f} {1 / limit:>6.1f} "
                  f"{rate:>8.1f} {rate * limit:>6.3f} {1 / median:>7.1f} {limit / median:>6.3f}")
    print("limit = bytes*10/baud on the wire + 2 x latency a round trip + one 104 us ADC conversion;\n"
          "achieved = cycles / elapsed (mean rate); median = 1 / median cycle time; ratio = rate / limit rate\n")


def inject(board, nano, kind: str) -> None:
    """Arm one fault of `kind` for the next cycle's first answer (or command)."""
    answer = linx.MIN_RESPONSE_SIZE + linx.analog_data_length(len(AI))
    if kind == "bad checksum":
        board.corrupt_next(1, "tx", after=answer - 1)
    elif kind == "garbage (start byte)":
        board.corrupt_next(1, "tx")
    elif kind == "cut short":
        board.drop_next(1, "tx", after=answer // 2)
    elif kind == "wrong packet":
        board.misnumber_next(1)
    elif kind == "lost command":
        board.drop_next(1, "rx")
    elif kind == f"stall {STALL_S:g} s":
        board.stall(STALL_S)
    else:
        raise ValueError(kind)


KINDS = ("bad checksum", "garbage (start byte)", "cut short", "wrong packet", "lost command", f"stall {STALL_S:g} s")


def recovery(baud: int, latency_ms: float, firmware: str, listen: str, kind: str, trials: int) -> float:
    """Median extra time of a cycle with one fault over a clean cycle."""
    board, nano = open_pair(baud, latency_ms, firmware, listen)
    try:
        clean, hit = [], []
        for _ in range(trials):
            for _ in range(5):
                t0 = time.perf_counter()
                nano.exchange(AI, PWM)
                clean.append(time.perf_counter() - t0)
            inject(board, nano, kind)
            t0 = time.perf_counter()
            nano.exchange(AI, PWM)
            hit.append(time.perf_counter() - t0)
        return statistics.median(hit) - statistics.median(clean)
    finally:
        nano.close()
        board.stop()


def unplug_detection(baud: int, latency_ms: float, listen: str) -> float:
    board, nano = open_pair(baud, latency_ms, "stock", listen)
    try:
        nano.exchange(AI, PWM)
        board.disconnect()
        t0 = time.perf_counter()
        try:
            while time.perf_counter() - t0 < 10:
                nano.exchange(AI, PWM)
        except HardwareError:
            return time.perf_counter() - t0
        raise RuntimeError("the unplug was never noticed")
    finally:
        nano.close()
        board.stop()


def print_recovery(args) -> None:
    print(f"recovery: extra time of the cycle that met one fault (median of {args.trials}), client defaults "
          f"(timeout 0.5 s, frame gap 5 ms)")
    cols = [(b, f) for b in (9600, 115200) for f in FIRMWARES]
    print(f"{'fault':<22}" + "".join(f"{f'{f} {b}':>16}" for b, f in cols))
    for kind in KINDS:
        cells = [recovery(b, args.latency_ms, f, args.listen, kind, args.trials) for b, f in cols]
        print(f"{kind:<22}" + "".join(f"{c * 1e3:>13.1f} ms" for c in cells))
    cells = [unplug_detection(b, args.latency_ms, args.listen) for b, _ in cols]
    print(f"{'unplugged (to E405)':<22}" + "".join(f"{c * 1e3:>13.1f} ms" for c in cells))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=3.0, help="measuring time per case (default 3)")
    ap.add_argument("--latency-ms", type=float, default=1.0, help="modelled USB latency each way (default 1)")
    ap.add_argument("--listen", default="pty", help="pty or tcp://127.0.0.1:0 (default pty)")
    ap.add_argument("--trials", type=int, default=5, help="faults a recovery case (default 5)")
    ap.add_argument("--skip-rates", action="store_true", help="only the recovery table")
    ap.add_argument("--skip-recovery", action="store_true", help="only the rate table")
    args = ap.parse_args(argv)
    if not args.skip_rates:
        print_rates(args)
    if not args.skip_recovery:
        print_recovery(args)
    return 0


if __name__ == "__main__":
    sys.exit(main())
