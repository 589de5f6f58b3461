"""Real-time runs of the maglev PID diagram against the virtual Nano: achieved loop rate and period jitter, plain LINX vs gflow's 0xFC00, beside the wire limit.

Each case runs `diagrams/maglev_pid.yaml` under --target hardware (gflow.hardware.realtime.run, this
process) against `gflow device serve` (the beam behind the pins, its own process: a board is
another device). Two measurements a case:

1. at the paper's 10 ms tick (100 Hz): achieved period (mean, p50, p99, max), jitter p99
   (|period - 10 ms|), lateness p99, overruns and skipped ticks;
2. at the fastest tick the loop sustains: the tick is set to what a tick took in (1) (the
   link's exchanges plus the controller's computation, medians) plus 2 % (at least 0.3 ms),
   rounded up to 0.1 ms, and the achieved rate is compared with the wire limit.

The wire limit of a tick is computed from the frame sizes: bytes * 10 / baud on the wire, the
modelled latency each way of each round trip, one 104 us ADC conversion (as bench_link.py).
The "link" rate is 1 / (mean exchange time a tick): how close the runner's I/O comes to the
wire limit whatever the diagram computes. The controller runs as the paper's (a continuous
PID whose 1e4 rad/s derivative filter the solver integrates between ticks) and sampled
(sample_time 10 ms: almost nothing to integrate), to show what the computation costs.

Before the cases the machine's own floor is measured: a bare sleep-and-spin loop at 100 Hz,
nothing else; a VM that is descheduled now and then shows its stalls there too.

    python benchmarks/bench_realtime.py [--seconds 3] [--latency-ms 1] [--listen pty|tcp] [--quick]
"""

from __future__ import annotations

import argparse
import math
import os
import signal
import subprocess
import sys
import tempfile
import time

import numpy as np

ROOT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..")
sys.path.insert(0, ROOT)

from gflow.hardware import realtime  # noqa: E402
from gflow.hardware import linx  # noqa: E402
from gflow.hardware.virtual_nano import ADC_CONVERSION_S  # noqa: E402

MAGLEV_PID = os.path.join(ROOT, "diagrams", "maglev_pid.yaml")
AI, PINS = [0], [9, 10]
TICK_S = 0.01
MARGIN_S = 0.3e-3   # the fastest tick: what a tick needs plus this much (or 2 %) for the wake-up

CASES = [  # (label, board has 0xFC00, actuation)
    ("plain LINX, same_tick (read, compute, write)", False, "same_tick"),
    ("plain LINX, next_tick (write + read at the tick)", False, "next_tick"),
    ("gflow 0xFC00, next_tick (one frame)", True, "next_tick"),
]
CONTROLLERS = [("paper PID", {}), ("sampled PID", {"pid.sample_time": TICK_S})]


def tick_limit_s(baud: int, latency_s: float, custom: bool) -> tuple[float, int, int]:
    """(wire + latency + ADC time of a tick's exchanges, bytes, round trips)."""
    read_resp = linx.MIN_RESPONSE_SIZE + linx.analog_data_length(len(AI))
    if custom:
        cmd = len(linx.build_command(0, linx.CMD_GFLOW_EXCHANGE, linx.encode_exchange(AI, PINS, [0, 0])))
        trips = [(cmd, read_resp)]
    else:
        read = len(linx.build_command(0, linx.CMD_ANALOG_READ, linx.encode_analog_read(AI)))
        pwm = len(linx.build_command(0, linx.CMD_PWM_SET_DUTY, linx.encode_pwm_duty(PINS, [0, 0])))
        trips = [(read, read_resp), (pwm, linx.MIN_RESPONSE_SIZE)]
    n = sum(c + r for c, r in trips)
    return linx.wire_time_s(n, baud) + 2 * latency_s * len(trips) + ADC_CONVERSION_S * len(AI), n, len(trips)


def diagram_copy(folder: str, tick_s: float) -> str:
    """maglev_pid.yaml with absolute subsystem paths, the rig's tick, and a device that opens
    without negotiating (a pty has no rate: the board models its own)."""
    text = open(MAGLEV_PID).read()
    parts = os.path.join(os.path.abspath(os.path.join(ROOT, "diagrams")), "parts") + "/"
    text = text.replace("diagram: parts/", "diagram: " + parts)
    text = text[:text.index("\ndevices:")] + "\ndevices:\n  nano: {protocol: linx, port: /dev/null, baud: 9600}\n"
    path = os.path.join(folder, f"maglev_pid_{tick_s * 1e3:g}ms.yaml")
    with open(path, "w") as f:
        f.write(text)
    return path


class Board:
    """`gflow device serve` in its own process; .url is its pty or socket."""

    def __init__(self, baud: int, latency_ms: float, custom: bool, listen: str):
        cmd = [sys.executable, "-m", "gflow.cli", "device", "serve", "--listen", listen, "--baud", str(baud),
               "--latency-ms", repr(latency_ms), "--firmware", "gflow" if custom else "stock"]
        self.proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
        self.url = self.proc.stdout.readline().strip()

    def close(self) -> None:
        self.proc.send_signal(signal.SIGINT)
        try:
            self.proc.wait(timeout=5)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()


def run_case(folder, baud, latency_ms, custom, actuation, sets, tick_s, seconds, listen):
    path = diagram_copy(folder, tick_s)
    sets = dict(sets)
    sets.update({"beam/pwm.actuation": actuation, "beam/pwm.sample_time": tick_s, "beam/adc.sample_time": tick_s})
    if "pid.sample_time" in sets:
        sets["pid.sample_time"] = tick_s
    board = Board(baud, latency_ms, custom, "pty" if listen == "pty" else "tcp://127.0.0.1:0")
    try:
        rt = realtime.run(path, devices={"nano": board.url}, set=sets, settings={"stop": seconds})
    finally:
        board.close()
    if rt.ended != "done":
        raise RuntimeError(f"the run did not finish: {rt.message}")
    if ("0xFC00" in rt.devices[0]) is not custom:
        raise RuntimeError(f"expected a board {'with' if custom else 'without'} 0xFC00: {rt.devices[0]}")
    return rt


def floor(seconds: float) -> dict:
    perf = time.perf_counter
    w0, late = perf(), []
    for k in range(1, int(seconds / TICK_S)):
        d = w0 + k * TICK_S
        r = d - perf() - realtime.SPIN_S
        if r > 0:
            time.sleep(r)
        while perf() < d:
            pass
        late.append(perf() - d)
    a = np.array(late)
    return dict(p50=np.percentile(a, 50), p99=np.percentile(a, 99), max=a.max(),
                over1=int((a > 1e-3).sum()), n=len(a))


def ms(x: float) -> str:
    return f"{x * 1e3:7.2f}" if math.isfinite(x) else "    nan"


def link_tick_s(rt, trips: int) -> float:
    """The exchanges of one tick as the link did them: median round trip x round trips a tick
    (the median: a stall of the machine is not the link's)."""
    stats = next(iter(rt.links.values()))
    return float(np.median(list(stats.rtt_s))) * trips


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=3.0, help="run time of each measurement (default 3)")
    ap.add_argument("--latency-ms", type=float, default=1.0, help="the board's modelled USB latency each way")
    ap.add_argument("--listen", choices=("pty", "tcp"), default="pty")
    ap.add_argument("--quick", action="store_true", help="the sampled PID only")
    args = ap.parse_args(argv)
    lat = args.latency_ms / 1e3
    controllers = CONTROLLERS[1:] if args.quick else CONTROLLERS
    f = floor(args.seconds)
    print(f"machine floor: a bare sleep+spin loop at 100 Hz for {args.seconds:g} s, lateness p50 {ms(f['p50']).strip()} ms, "
          f"p99 {ms(f['p99']).strip()} ms, max {ms(f['max']).strip()} ms; {f['over1']} of {f['n']} ticks over 1 ms late")
    print(f"virtual Nano ({args.listen}, {args.latency_ms:g} ms latency each way) in its own process; "
          f"{args.seconds:g} s a run; load average {os.getloadavg()[0]:.2f}")
    rows = []
    with tempfile.TemporaryDirectory() as folder:
        for baud in (9600, 115200):
            for label, custom, actuation in CASES:
                limit_s, nbytes, trips = tick_limit_s(baud, lat, custom)
                for cname, sets in controllers:
                    rt = run_case(folder, baud, args.latency_ms, custom, actuation, sets, TICK_S, args.seconds,
                                  args.listen)
                    t = rt.ticks
                    link = link_tick_s(rt, trips)
                    compute = float(np.median(np.asarray(t.busy_s) - np.asarray(t.io_s)))
                    fastest = math.ceil((link + compute + max(MARGIN_S, 0.02 * (link + compute))) * 1e4) / 1e4
                    rt2 = run_case(folder, baud, args.latency_ms, custom, actuation, sets, fastest, args.seconds,
                                   args.listen)
                    rows.append((baud, label, cname, limit_s, nbytes, rt, link, compute, fastest, rt2))
                    print(".", end="", flush=True)
    print()
    print()
    print("At the paper's 10 ms tick (100 Hz):")
    print(f"{'baud':>6}  {'case':<48} {'controller':<11} {'limit':>6} | {'mean':>7} {'p50':>7} {'p99':>7} {'max':>7} "
          f"{'jit99':>7} {'late99':>7} {'over':>5} {'skip':>5}")
    print(f"{'':>6}  {'':<48} {'':<11} {'Hz':>6} | {'ms':>7} {'ms':>7} {'ms':>7} {'ms':>7} {'ms':>7} {'ms':>7} {'':>5} {'':>5}")
    for baud, label, cname, limit_s, nbytes, rt, link, compute, fastest, rt2 in rows:
        t = rt.ticks
        p, late = t.period_stats(), t.lateness_stats()
        jitter = float(np.percentile(np.abs(t.periods() - TICK_S), 99))
        print(f"{baud:>6}  {label:<48} {cname:<11} {1 / limit_s:6.1f} | {ms(p['mean'])} {ms(p['p50'])} {ms(p['p99'])} "
              f"{ms(p['max'])} {ms(jitter)} {ms(late['p99'])} {t.overruns:>5} {t.skipped:>5}")
    print()
    print("At the fastest tick the loop sustains (link + compute + 2 % or 0.3 ms, rounded up to 0.1 ms):")
    print(f"{'baud':>6}  {'case':<48} {'controller':<11} {'bytes':>5} {'limit':>6} {'limit':>6} | {'link':>6} "
          f"{'link':>6} {'/lim':>5} {'comp':>6} {'loop':>6} {'/lim':>5} | {'tick':>6} {'mean':>6} {'/lim':>5} "
          f"{'p50':>6} {'/lim':>5} {'over':>4}")
    print(f"{'':>6}  {'':<48} {'':<11} {'/tick':>5} {'ms':>6} {'Hz':>6} | {'ms':>6} {'Hz':>6} {'':>5} {'ms':>6} "
          f"{'Hz':>6} {'':>5} | {'ms':>6} {'Hz':>6} {'':>5} {'Hz':>6} {'':>5} {'':>4}")
    for baud, label, cname, limit_s, nbytes, rt, link, compute, fastest, rt2 in rows:
        t2 = rt2.ticks
        mean_rate = (t2.ran - 1) / (t2.t_actual[-1] - t2.t_actual[0])
        p50_rate = 1 / t2.period_stats()["p50"]
        print(f"{baud:>6}  {label:<48} {cname:<11} {nbytes:>5} {limit_s * 1e3:6.2f} {1 / limit_s:6.1f} | "
              f"{link * 1e3:6.2f} {1 / link:6.1f} {limit_s / link:5.2f} {compute * 1e3:6.2f} "
              f"{1 / (link + compute):6.1f} {limit_s / (link + compute):5.2f} | {fastest * 1e3:6.1f} "
              f"{mean_rate:6.1f} {mean_rate * limit_s:5.2f} {p50_rate:6.1f} {p50_rate * limit_s:5.2f} {t2.overruns:>4}")
    print()
    print("limit: wire (bytes * 10 / baud) + the latency each way of each round trip + one ADC conversion;")
    print("10 ms: the achieved period between the ticks run; jit99 = p99 of |period - 10 ms|; late99 = p99 lateness;")
    print("link: median round trip x round trips a tick; /lim = link rate / limit rate;")
    print("comp: median time a tick computes (hit and integration to the next tick); loop = 1 / (link + comp);")
    print("fastest run: mean = ticks run / elapsed, p50 = 1 / median period; /lim = rate / limit rate; over = overruns.")
    return 0


if __name__ == "__main__":
    sys.exit(main())
