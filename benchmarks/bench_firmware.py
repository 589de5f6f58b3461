"""Control-cycle rate against gflow's firmware on a simulated ATmega328P (simavr), beside the wire limit.

    make -C firmware all sim && python benchmarks/bench_firmware.py [--seconds 3]

One control cycle is what the hardware runner does per tick: read A0, set D9/D10. Plain LINX
takes two round trips (analog read 8+9 bytes, PWM set of two pins 12+6 bytes: 35 bytes); gflow's
0xFC00 takes one (14+9 = 23 bytes). Each is run at 9600 and 115200 baud with gflow's LinxClient
against the firmware ELF in simavr, throttled to real time, and reported three ways:

  wire limit  an 8N1 link at the nominal baud: bytes * 10 / baud per cycle, nothing else.
  firmware    what the firmware adds, from simavr's UART log in simulated CPU cycles: for each
              frame, from the UART having received its last command byte to the firmware
              writing the first response byte (the rest of the response streams: its header
              covers the ADC conversion). "firmware-limited" is the rate of a real 8N1 wire
              plus that time; it must be within 10 % of the wire limit. "TX stretch" is how
              much longer than its byte times the firmware took to hand a response to the UART;
              most of it is simavr raising UDRE0 a full byte time after each write, where a
              real USART's double buffer raises it at once.
  achieved    cycles/s gflow's client reached in wall-clock time over the pty. A pty ignores
              the baud, but simavr's UART does not: it paces bytes at 11 bits each (it counts a
              parity bit 8N1 has not) at the rate UBRR0 really gives (9615 / 117647 baud), and
              uart_pty hands bytes over on a 1 kHz poll; "simavr wire model" is that limit.
"""

from __future__ import annotations

import argparse
import csv
import statistics
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "firmware" / "sim"))

import simnano  # noqa: E402

F_CPU = 16_000_000
BITS_8N1 = 10
CMD_ANALOG_READ, CMD_PWM_SET_DUTY, CMD_EXCHANGE = 0x0064, 0x0083, 0xFC00
# Frame sizes of one cycle (command, response): analog read of A0 + PWM set of D9/D10, or 0xFC00.
PLAIN = ((8, 9), (12, 6))
CUSTOM = ((14, 9),)


def simavr_byte_s(baud: int) -> float:
    """simavr 1.6's byte time: 1e6 / ((F / (UBRR+1) / 8) / 11) us, integer arithmetic, U2X on."""
    ubrr = round(F_CPU / 8 / baud) - 1          # Arduino's HardwareSerial::begin with U2X
    actual = F_CPU // (ubrr + 1) // 8
    return (1_000_000 // (actual // 11)) * 1e-6


def wire_cycle_s(frames, baud: int) -> float:
    return sum(c + r for c, r in frames) * BITS_8N1 / baud


def split_frames(data: list[tuple[int, int]]) -> list[list[tuple[int, int]]]:
    """(cycle, byte) pairs of one direction -> LINX frames (each a list of pairs)."""
    frames, i = [], 0
    while i + 1 < len(data):
        if data[i][1] != 0xFF:
            i += 1
            continue
        size = data[i + 1][1]
        frames.append(data[i:i + size])
        i += size
    return frames


def firmware_costs(uart_log: Path, baud: int) -> dict[int, list[tuple[float, float]]]:
    """Per command of the measured loop: [(processing_s, tx_stretch_s)], one pair per frame.

    processing: the UART has received the last command byte (its RX interrupt is pending) ->
    the firmware writes the first response byte to UDR0. tx_stretch: how much longer than
    (n - 1) byte times the firmware took to write the n response bytes; simavr raises UDRE0
    only a full byte time after each write (a real USART's double buffer raises it at once),
    so this holds simavr's per-byte interrupt latency as well as any real stall.
    """
    rx, rxc, tx = [], [], []
    with open(uart_log, newline="") as f:
        for row in csv.DictReader(f):
            cycle = int(row["cycle"])
            if row["dir"] == "in":
                rx.append((cycle, int(row["byte"], 16)))
            elif row["dir"] == "rxc":
                rxc.append(cycle)
            else:
                tx.append((cycle, int(row["byte"], 16)))
    if len(rxc) != len(rx):
        raise RuntimeError(f"{len(rx)} bytes in but {len(rxc)} received in {uart_log}")
    received = [(t, b) for t, (_, b) in zip(rxc, rx)]
    bt = simavr_byte_s(baud) * F_CPU
    commands, responses = split_frames(received), split_frames(tx)
    if len(commands) != len(responses):
        raise RuntimeError(f"{len(commands)} commands but {len(responses)} responses in {uart_log}")
    costs: dict[int, list[tuple[float, float]]] = {}
    for cmd, resp in zip(commands, responses):
        code = cmd[4][1] << 8 | cmd[5][1]
        args = [b for _, b in cmd[6:-1]]
        if code not in (CMD_ANALOG_READ, CMD_PWM_SET_DUTY, CMD_EXCHANGE) or args == [0, 0]:
            continue                                # session set-up, an empty exchange
        processing = resp[0][0] - cmd[-1][0]
        stretch = resp[-1][0] - resp[0][0] - (len(resp) - 1) * bt
        costs.setdefault(code, []).append((processing / F_CPU, stretch / F_CPU))
    return costs


def measure(baud: int, seconds: float, workdir: Path) -> list[dict]:
    from gflow.hardware.client import LinxClient

    log = workdir / f"uart_{baud}.csv"
    results = []
    with simnano.SimulatedNano(adc={0: 2.5}, uart_log=log, stderr_path=workdir / f"harness_{baud}.log") as board:
        with LinxClient.open(board.port, boot_wait_s=0, negotiate_baud=baud if baud != 9600 else False,
                             timeout_s=1.0, frame_gap_s=0.05) as nano:    # simavr may lag mid-answer
            for mode, frames in (("plain LINX", PLAIN), ("0xFC00", CUSTOM)):
                def cycle(duty: int) -> None:
                    if mode == "plain LINX":
                        nano.analog_read([0])
                        nano.pwm_set({9: duty, 10: 0})
                    else:
                        nano.exchange([0], pwm={9: duty, 10: 0})
                for k in range(5):
                    cycle(k)                            # warm up
                n, t0 = 0, time.perf_counter()
                while time.perf_counter() - t0 < seconds:
                    cycle(n % 256)
                    n += 1
                wall_hz = n / (time.perf_counter() - t0)
                results.append({"baud": baud, "mode": mode, "frames": frames, "cycles": n, "wall_hz": wall_hz,
                                "timeouts": nano.stats.timeouts, "retries": nano.stats.retries})
    costs = firmware_costs(log, baud)
    for r in results:
        codes = (CMD_ANALOG_READ, CMD_PWM_SET_DUTY) if r["mode"] == "plain LINX" else (CMD_EXCHANGE,)
        r["processing_s"] = {c: statistics.median(p for p, _ in costs[c]) for c in codes}
        r["cost_s"] = sum(r["processing_s"].values())
        r["cost_max_s"] = sum(max(p for p, _ in costs[c]) for c in codes)
        r["stretch_s"] = sum(statistics.median(x for _, x in costs[c]) for c in codes)
        r["frames_measured"] = sum(len(costs[c]) for c in codes)
    return results


def report(results: list[dict]) -> str:
    lines = [
        "| baud | cycle | bytes | wire limit (8N1) | firmware per cycle (median, max) | firmware-limited | "
        "of wire limit | simavr TX stretch | simavr wire model | achieved, client over pty |",
        "|---:|---|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in results:
        baud, frames = r["baud"], r["frames"]
        nbytes = sum(c + s for c, s in frames)
        wire = wire_cycle_s(frames, baud)
        fw_hz = 1.0 / (wire + r["cost_s"])
        sim_wire_hz = 1.0 / (nbytes * simavr_byte_s(baud))
        lines.append(
            f"| {baud} | {r['mode']} | {nbytes} | {1 / wire:.1f} Hz | {r['cost_s'] * 1e6:.0f} us, "
            f"{r['cost_max_s'] * 1e6:.0f} us | {fw_hz:.1f} Hz | {fw_hz * wire:.1%} | {r['stretch_s'] * 1e6:.0f} us | "
            f"{sim_wire_hz:.1f} Hz | {r['wall_hz']:.1f} Hz |")
    lines.append("")
    lines.append("Firmware processing per frame (last command byte received -> first response byte out, median):")
    for r in results:
        parts = ", ".join(f"0x{c:04X} {p * 1e6:.0f} us = {p * F_CPU:.0f} cycles" for c, p in r["processing_s"].items())
        lines.append(f"  {r['baud']:>6} {r['mode']:<10}: {parts}; {r['cycles']} control cycles, client timeouts "
                     f"{r['timeouts']}, retries {r['retries']}")
    return "\n".join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seconds", type=float, default=3.0, help="measuring time per mode and baud (3)")
    args = parser.parse_args(argv)
    missing = simnano.missing_tools()
    if missing:
        print(f"bench_firmware: missing {', '.join(missing)} (run .ci/install-avr.sh)", file=sys.stderr)
        return 2
    simnano.build_firmware(("all", "sim"))
    with tempfile.TemporaryDirectory(prefix="bench_firmware_") as tmp:
        results = []
        for baud in (9600, 115200):
            results += measure(baud, args.seconds, Path(tmp))
    print(report(results))
    worst = min(1.0 / (wire_cycle_s(r["frames"], r["baud"]) + r["cost_s"]) * wire_cycle_s(r["frames"], r["baud"])
                for r in results)
    print(f"\nfirmware-limited rate is {worst:.1%} of the wire limit at worst "
          f"({'within' if worst >= 0.9 else 'NOT within'} 10 %)")
    return 0 if worst >= 0.9 else 1


if __name__ == "__main__":
    sys.exit(main())
