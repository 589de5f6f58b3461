"""`gflow run DIAGRAM --target deployed`: the diagram's hardware variant compiled into the Nano's
firmware (gflow.deploy.emit, gflow.deploy.image), loaded, started, watched and stopped.

    gflow run diagrams/maglev_pid_deployed.yaml --target deployed --device nano=sim --stop 2 --out d.csv

The device: `sim` (the simulated ATmega328P of firmware/sim, with the seed paper's beam on
D9/D10 -> A0; `sim?speed=0` runs it as fast as it goes), a port path (the image is flashed with
avrdude first, where avrdude exists) or a pyserial URL such as socket://HOST:PORT (the board
must already run this model: its name carries the model's id). The model is built with the
diagram's own values; `--set` values are written into its parameter slots before the start and
`--set-at T:block.param=value` at time T, so a changed gain needs no rebuild. The log streams
at the board's rate (every tick when the rows fit the wire, else every d-th tick, said so); t
is the tick count over the rate. The stop time, Ctrl-C, SIGTERM and every fault stop the loop:
every output 0 (for `sim`, checked on the simulated pins).
"""

from __future__ import annotations

import importlib.util
import math
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

from ..errors import UsageError
from ..hardware.realtime import StopNow, StopSignals
from .board import BAUD, CMD_SYNC, BoardError, DeployedBoard
from .image import FIRMWARE_DIR, Image, build, flash

SIM_STEP_US = 100                # nano=sim: the beam's step (firmware/sim/harness.c TICK_US_DEFAULT)
PLANT_COLUMN = "sim.beam_y_mm"   # nano=sim: the simulated beam's deflection at each tick, unquantized
WIRE_SHARE = 0.6          # of the link's bytes/s the stream may take (answers need the rest)
HEARTBEAT_S = 0.1         # a sync this often feeds the board's host-silence watch
SILENT_ROWS_S = 0.5       # no row for this long while running: ask the board what happened


@dataclass
class DeployedRun:
    """A finished deployed run, as gflow.commands.run.report reads a real-time run."""

    result: object
    ended: str                        # done | interrupted | terminated | failed
    message: str
    exit_status: int
    lines: list[str] = field(default_factory=list)
    safety: list[str] = field(default_factory=list)
    driven: bool = False

    def summary(self) -> str:
        return "\n".join(self.lines)


def parse_set_at(items: list[str]) -> list[tuple[float, str, object]]:
    """--set-at T:block.param=value -> (T, key, value), sorted by T."""
    import yaml
    from ..loader import DiagramLoader
    out = []
    for item in items:
        when, sep, rest = item.partition(":")
        key, eq, text = rest.partition("=")
        try:
            t = float(when)
            value = yaml.load(text, Loader=DiagramLoader)
        except (ValueError, yaml.YAMLError):
            t = None
        if not sep or not eq or t is None or not math.isfinite(t) or t < 0:
            raise UsageError(f"gflow run: --set-at '{item}' is not T:BLOCK.PARAM=VALUE\n"
                             "  fix: e.g. --set-at 1.0:pid.kp=8 (at t = 1 s)")
        out.append((t, key.strip(), value))
    return sorted(out, key=lambda e: e[0])


def _device(diagram, devices: dict):
    """(name, DeviceConfig) of the one device the deployed part runs on."""
    from ..errors import DiagramError, Diagnostic
    from ..hardware.device_config import collect_entries, parse_device
    entries = collect_entries(diagram, "hardware")
    if len(entries) != 1:
        raise UsageError(f"gflow run --target deployed: the diagram's hardware variant uses {len(entries)} devices "
                         f"({', '.join(entries) or 'none'})\n  fix: a deployed diagram runs on one board")
    (name, (entry, pos)), = entries.items()
    cfg, problems = parse_device(name, entry, pos, url=devices.get(name))
    if problems:
        raise DiagramError([Diagnostic(p, "E441", what, why=why, fix=fix) for p, what, why, fix in problems])
    return name, cfg


def prepare(path: str, *, devices: dict, settings: dict, sets: dict, set_at: list, method: str | None):
    """Check and emit (with the diagram's own values), the slots of --set and --set-at, the device.
    Returns (checked, model, rebuilt_for_sets, slots_now, [(tick, slots)], name, cfg)."""
    from ..api import check
    from ..errors import DiagnosticSink, DiagramError
    from ..hardware_check import check_hardware
    from .emit import emit
    sink = DiagnosticSink()
    diagram, checked, plan = check(path, target="hardware", settings=settings, set=sets, sink=sink)
    check_hardware(checked, sink, devices, diagram=diagram)
    sink.raise_if_errors()
    name, cfg = _device(diagram, devices)
    d0, c0, p0 = (check(path, target="hardware", settings=settings, sink=DiagnosticSink()) if sets
                  else (diagram, checked, plan))
    model = emit(c0, p0, method=method, source=path)
    slots, rebuilt = {}, False
    if sets:
        try:
            slots = model.retune(sets)
        except DiagramError:          # a structural change: this run's image carries the --set
            model, rebuilt = emit(checked, plan, method=method, source=path, sets=sets), True
    return checked, model, rebuilt, slots, _later(model, sets, slots, set_at), name, cfg


def _later(model, sets: dict, slots: dict, set_at: list) -> list:
    """[(tick, key, value, slots)]: what each --set-at writes, the slots that differ from the board's
    values then (the diagram's, with --set and the earlier --set-at applied)."""
    import numpy as np
    base = {i: float(np.float32(v)) for i, (_, _, v) in model.params.items()}
    now, cumulative, out = {**base, **slots}, dict(sets), []
    for t, key, value in set_at:
        cumulative[key] = value
        new = {**base, **model.retune(cumulative)}
        out.append((round(t * model.rate_hz), key, value, {i: v for i, v in new.items() if v != now[i]}))
        now = new
    return out


def decimation(rate_hz: float, n_log: int, baud: int = BAUD) -> int:
    """The smallest d such that a row every d-th tick takes at most WIRE_SHARE of the link."""
    row_bytes = 6 + 4 + 4 * n_log
    return max(1, math.ceil(rate_hz * row_bytes / (WIRE_SHARE * baud / 10)))


def sim_options(url: str) -> dict:
    """`sim?speed=0&pwm=PATH&step_us=N&pwm_wave=1`: the simulated chip's pace (1 real time, 0 as fast
    as it goes), where its PWM pins' CSV goes (default: a temporary file), the beam's longest step
    (the harness's --tick-us, 100 us by default; it also moves to each PWM write and conversion)
    and whether the coil sees D9/D10 as Timer1's waveform (the harness's --pwm-wave; default: the
    duty's average from its write)."""
    from urllib.parse import parse_qs
    query = parse_qs(url.partition("?")[2], keep_blank_values=True)
    unknown = set(query) - {"speed", "pwm", "step_us", "pwm_wave"}
    try:
        speed = float(query.get("speed", ["1"])[-1])
    except ValueError:
        speed = -1.0
    step = query.get("step_us", [str(SIM_STEP_US)])[-1]
    wave = query.get("pwm_wave", ["0"])[-1]
    if unknown or not math.isfinite(speed) or speed < 0 or not step.isdigit() or not 1 <= int(step) <= 1000 \
            or wave not in ("0", "1"):
        raise UsageError(f"gflow run: --device ...={url}: the simulated chip takes sim, sim?speed=X (X >= 0: "
                         "1 real time, 0 as fast as it goes), &pwm=PATH, &step_us=N (the beam's step, 1..1000 "
                         "us) and &pwm_wave=1 (D9/D10 as Timer1's waveform)\n  fix: e.g. --device nano=sim?speed=0")
    pwm = query.get("pwm", [None])[-1]
    return {"speed": speed, "pwm": Path(pwm) if pwm else None, "step_us": int(step), "pwm_wave": wave == "1"}


def _simnano():
    spec = importlib.util.spec_from_file_location("gflow_simnano", FIRMWARE_DIR / "sim" / "simnano.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    if not mod.HARNESS.exists():
        mod.build_firmware(("sim",))
    return mod


class BoardConnection:
    """The board (and the simulated chip behind it, for `sim`) of one run, opened and closed for sure."""

    record_period_s = 1e-4    # `sim`: the harness's pin CSV, a row this often (the panel's long runs take fewer)

    def __init__(self, url: str, image: Image, cfg, *, quiet: bool, workdir: Path):
        self.url, self.image, self.cfg, self.quiet, self.workdir = url, image, cfg, quiet, workdir
        self.sim = None
        self.board: DeployedBoard | None = None

    def open(self) -> DeployedBoard:
        url, err = self.url, (None if self.quiet else sys.stderr)
        if url == "sim" or url.startswith("sim?"):
            opts = sim_options(url)
            sn = _simnano()
            self.sim = sn.SimulatedNano(elf=self.image.elf, beam=True, pwm_csv=opts["pwm"] or self.workdir / "pwm.csv",
                                        speed=opts["speed"], stderr_path=self.workdir / "harness.log",
                                        record_period_s=self.record_period_s,
                                        extra_args=("--tick-csv", str(self.workdir / "ticks.csv"),
                                                    "--tick-us", str(opts["step_us"]))
                                        + (("--pwm-wave",) if opts["pwm_wave"] else ()))
            self.sim.start()
            port, boot = self.sim.port, 0.0
        else:
            port = url
            boot = self.cfg.boot_wait_s if self.cfg.boot_wait_s is not None else (0.0 if "://" in url else 2.0)
            if "://" not in url:
                self.board = self._running_this_model(port, boot)
                if self.board is None:
                    import io
                    flash(self.image, url, out=err or io.StringIO())
                elif err is not None:
                    print(f"the board on {url} already runs model {self.image.model_id}: not flashed", file=err)
        if self.board is None:
            self.board = DeployedBoard.open(port, boot_wait_s=boot, timeout_s=self.cfg.timeout_s or 0.5)
        return self.board

    def _running_this_model(self, port: str, boot: float) -> DeployedBoard | None:
        """The board on port, opened, when it already runs this image's model (nothing to flash); else None."""
        try:
            board = DeployedBoard.open(port, boot_wait_s=boot, timeout_s=self.cfg.timeout_s or 0.5, retries=1)
        except (BoardError, OSError):
            return None  # not a deployed image that answers (stock LINX, another rate, nothing): flash it
        try:
            if board.identify()[1] == self.image.model_id:
                return board
        except (BoardError, OSError):
            pass
        board.close(stop=False)
        return None

    def plant_trace(self, ticks: list[int]):
        """For `sim`: the simulated beam's deflection (mm, unquantized) at the due time of each of
        these ticks (the harness marks every tick from the start: tick k is its k-th mark), or None."""
        import numpy as np
        if self.sim is None or not ticks:
            return None
        due = np.loadtxt(self.workdir / "ticks.csv", delimiter=",", skiprows=1, ndmin=2)[:, 0]
        rows = self.sim.pwm_rows()
        if len(due) <= max(ticks) or not rows:
            return None
        t = np.array([r["t_s"] for r in rows])
        y = np.array([r["y_mm"] for r in rows])
        return np.interp(due[np.asarray(ticks)] / 16e6, t, y)

    def close(self) -> list[str]:
        """Stop the board (outputs 0), close it, stop the simulator; the safety problems (none: all 0)."""
        problems = []
        if self.board is not None:
            try:
                self.board.stop()
            except (BoardError, OSError) as e:
                problems.append(f"the board did not confirm the stop: {e}")
            self.board.close(stop=False)
        if self.sim is not None:
            self.sim.stop()
            duties = self.sim.duties()
            high = {p: d for p, d in duties.items() if d}
            if high:
                problems.append(f"the simulated pins are not all 0 after the stop: {high}")
            else:
                problems = [p for p in problems if "did not confirm" not in p]  # the pins say 0
        return problems


def check_board(board: DeployedBoard, image: Image, model) -> str:
    name, model_id = board.identify()
    if model_id != image.model_id:
        raise BoardError(f"the board runs model {model_id}, not this diagram's {image.model_id} ('{name}')\n"
                         f"  fix: flash the image (avrdude -U flash:w:{image.hex}:i) or give its port path")
    info = board.model_info()
    if info.rate_hz != round(model.rate_hz) or info.n_log != len(model.log_names):
        raise BoardError(f"the board's model ticks at {info.rate_hz} Hz with {info.n_log} logged signals, "
                         f"the diagram's at {model.rate_hz:g} Hz with {len(model.log_names)}")
    return name


def _stream(board: DeployedBoard, rate: float, stop_tick: int, later: list, signals: StopSignals, rows: list,
            quiet: bool = False):
    """Rows into `rows` until the stop tick, a signal or a fault; (ended, message)."""
    last_beat = last_row_at = time.monotonic()
    seen = -1
    while True:
        time.sleep(0.02)
        got = board.rows()
        if got:
            last_row_at = time.monotonic()
            rows.extend(r for r in got if r[0] <= stop_tick)
            seen = got[-1][0]
        while later and seen >= later[0][0]:
            tick, key, value, slots = later.pop(0)
            board.set_params(slots)
            if not quiet:
                print(f"t = {seen / rate:.3f} s: {key} = {value} (slots {sorted(slots)})", file=sys.stderr)
        if seen >= stop_tick:
            return "done", f"stopped at t = {stop_tick / rate:g} s"
        if signals.request:
            return signals.request, ("interrupted" if signals.request == "interrupted" else "terminated") + \
                f" at t = {max(seen, 0) / rate:.3f} s"
        now = time.monotonic()
        try:
            if now - last_beat >= HEARTBEAT_S:
                board.request(CMD_SYNC)
                last_beat = now
            if now - last_row_at > SILENT_ROWS_S:
                return silent_board(board.status(), seen, SILENT_ROWS_S)
        except BoardError as e:
            return "failed", f"the board stopped answering at t = {max(seen, 0) / rate:.3f} s: {e}"


def silent_board(st, tick: int, silent_s: float) -> tuple[str, str]:
    """(ended, message) of a stream that sent no row for silent_s, from the board's status st."""
    if st.state != "running":
        why = "a watchdog reset" if st.watchdog_reset else st.state
        return "failed", f"the board stopped at tick {tick} ({why})"
    return "failed", f"no log row for {silent_s:g} s though the board is running (tick {st.ticks})"


def run(path: str, *, devices: dict, settings: dict | None = None, sets: dict | None = None,
        set_at: list | None = None, method: str | None = None, quiet: bool = False) -> DeployedRun:
    """Emit, build, load, start, stream, stop. DiagramError / UsageError before anything is opened."""
    from ..results import Result
    checked, model, rebuilt, slots, later, name, cfg = prepare(
        path, devices=devices, settings=settings or {}, sets=sets or {}, set_at=set_at or [], method=method)
    if cfg.port == "sim" or cfg.port.startswith("sim?"):
        sim_options(cfg.port)           # a mistake in it before the build
    image = build(model.header, model.c_source)
    head = [f"{path}: deployed on '{name}' ({cfg.port}), model {image.model_id}"
            + (" (rebuilt: a --set changes its statements)" if rebuilt else ""),
            "  " + image.summary()] + ["  " + s for s in model.summary]
    if not quiet:
        print("\n".join(head), file=sys.stderr)
    lines = [f"deployed run of model {image.model_id} on '{name}':"]
    rate = model.rate_hz
    stop_tick = round(checked.settings.stop * rate)
    dec = decimation(rate, len(model.log_names))
    silence_ms = host_silence_ms(cfg)
    rows: list = []
    ended, message, safety, driven, plant = "failed", "", [], False, None
    with tempfile.TemporaryDirectory(prefix="gflow-deployed-") as tmp, StopSignals() as signals:
        session = BoardConnection(cfg.port, image, cfg, quiet=quiet, workdir=Path(tmp))
        try:
            board = session.open()
            check_board(board, image, model)
            if slots:
                board.set_params(slots)
            board.start(decimation=dec, silence_ms=silence_ms, on_silent=cfg.on_host_silent)
            driven = True
            if not quiet:
                print(f"{path}: running on the board at {rate:g} Hz, logging every "
                      + ("tick" if dec == 1 else f"{dec} ticks ({rate / dec:g} Hz: the rows fit the wire)")
                      + "; Ctrl-C stops", file=sys.stderr)
            ended, message = _stream(board, rate, stop_tick, list(later), signals, rows, quiet)
            try:
                lines += _report_status(board.status(), rate, dec, len(rows), stop_tick, board.bad_frames)
            except BoardError:
                lines.append("  board: no status (it does not answer)")
        except (BoardError, OSError, RuntimeError, TimeoutError) as e:
            ended, message = "failed", str(e)
        except StopNow:  # a second Ctrl-C or SIGTERM: stop at once, ended as the first one asked
            ended, message = signals.request, f"{signals.request} (a second signal: stopped at once)"
        finally:
            signals.protect = True  # the outputs to 0 are not cut short by another signal
            safety = session.close()
            if session.sim is not None:
                lines += _sim_lines(session.sim.lines, rate)
                plant = session.plant_trace([k for k, _ in rows])
    times = [k / rate for k, _ in rows]
    result = Result.from_rows(model.log_names, times, [v for _, v in rows], name=checked.diagram.name,
                              units=dict(checked.units))
    if plant is not None:       # the simulated beam itself, next to the ADC's view of it
        result.extra[PLANT_COLUMN] = plant
    status = {"done": 0, "interrupted": 130, "terminated": 143}.get(ended, 1)
    return DeployedRun(result, ended, message, status, lines, safety, driven)


def host_silence_ms(cfg) -> int:
    """The board's host-silence timeout in its own milliseconds (0: no watch). The simulated chip's
    time runs `speed` times the wall clock's (sim?speed=0: unbounded, and the chip dies with its
    host anyway: no watch)."""
    if cfg.on_host_silent != "stop":
        return 0
    speed = sim_options(cfg.port)["speed"] if cfg.port == "sim" or cfg.port.startswith("sim?") else 1.0
    return min(round(cfg.host_timeout_s * 1000 * speed), 0xFFFF)


def _report_status(st, rate: float, dec: int, n_rows: int, stop_tick: int, bad_frames: int) -> list[str]:
    period = 16e6 / rate
    expected = min(stop_tick, max(st.ticks - 1, 0)) // dec + 1     # the rows the board made up to the stop
    lost = max(expected - n_rows - st.rows_dropped, 0)
    return [f"  board: {st.ticks:,} ticks, {st.overruns} overruns, longest tick {st.max_tick_cycles:,} cycles "
            f"of {period:,.0f} ({100 * st.max_tick_cycles / period:.0f} %; timer resolution 64 cycles), "
            f"{st.adc_late} ticks waited for their conversion",
            f"  log: {n_rows:,} rows of {expected:,} (every {'tick' if dec == 1 else f'{dec} ticks'}), "
            f"{st.rows_dropped} dropped on the board (the wire was busy), {lost} lost on the link"
            + (f" ({bad_frames} bad frame{'s' if bad_frames != 1 else ''})" if bad_frames else "")]


def _sim_lines(lines: list[str], rate: float) -> list[str]:
    out = []
    for line in lines:
        if line.startswith("TICKS"):
            f = dict(kv.split("=") for kv in line.split()[1:])
            out.append(f"  simulated chip: tick min {int(f['min']):,} / mean {float(f['mean']):,.0f} / max "
                       f"{int(f['max']):,} cycles of {16e6 / rate:,.0f} over {int(f['n']):,} ticks")
        elif line.startswith("WRITES"):
            f = dict(kv.split("=") for kv in line.split()[1:])
            out.append(f"  simulated chip: duties written min {int(f['min']):,} / mean {float(f['mean']):,.0f} / max "
                       f"{int(f['max']):,} cycles after the tick is due")
        elif line.startswith("RESET"):
            out.append(f"  simulated chip: {line}")
    return out
