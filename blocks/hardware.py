"""Hardware I/O blocks (analog_in, pwm_out, digital_out, serial_in): sampled blocks that talk to a device under --target hardware and compute their simulation twin otherwise.

Each names a device of the diagram's `devices:` section and runs at its `sample_time`,
which is the tick of a real-time run (gflow/hardware/realtime.py). The block code is the
twin: the same ports, the same quantization. Each declares what it needs of its device in
`hardware_io(p)` (an IODecl, gflow/iodecl.py); under --target hardware the runner hands an
input block the tick's readings as its state, which it outputs at its hit, and sends an
output block's command, its state (a signed duty, a level), so the block functions stay pure.

Actuation timing of the output blocks (`actuation`):
- same_tick (default): the command computed at tick k is written right after it is
  computed, in the tick's write exchange: read, compute, write. The twin applies it at
  t_k; on the rig it lands the link's round trip later (a few ms), which is not modelled.
- next_tick: the command computed at tick k is written at tick k+1, in the same frame as
  that tick's read (gflow's 0xFC00 where the board has it): one frame a tick and output
  changes exactly on the ticks, at the price of one period of delay, which the twin has too.
"""

from __future__ import annotations

import numpy as np

from gflow.block import Block, Param, Port
from gflow.codegen.literals import float_text
from gflow.kernel import Kernel
from gflow.iodecl import ANALOG_IN, AT_ONCE, DIGITAL_OUT, LINE_IN, NEXT_TICK, PWM_OUT, IODecl
from gflow.params import FLOAT, INT, STR, VECTOR

ACTUATION = ("same_tick", "next_tick")
UNITS = ("volts", "counts")
DECODES = ("floor", "mid")  # analog_in's counts to volts: c * q, or (c + 0.5) * q
DUTY_MAX = 255  # 8-bit PWM (Arduino analogWrite, LINX 0x0083)


def device_param() -> Param:
    return Param("device", STR, doc="the device it talks to: a name from the diagram's devices: section",
                 pattern=r"[A-Za-z_][A-Za-z0-9_]*")


def tick_param() -> Param:
    return Param("sample_time", FLOAT, "s", gt=0,
                 doc="the I/O period: the tick of a real-time run (every hardware block of a diagram has the same)")


def actuation_param() -> Param:
    return Param("actuation", STR, default="same_tick", choices=ACTUATION,
                 doc="same_tick: written as soon as computed (read, compute, write); next_tick: written with "
                     "the next tick's read, one frame a tick, one period later (the twin delays it too)")


def whole_numbers(values, name: str, what: str):
    """(param, what, fix) when a list meant as pin or channel numbers is not whole and >= 0."""
    arr = np.asarray(values, dtype=float)
    if not np.all(np.isfinite(arr)) or np.any(arr != np.round(arr)) or np.any(arr < 0):
        yield name, f"{what} must be whole numbers >= 0, got {np.asarray(values).tolist()}", \
            f"write {what} as e.g. [0]"
    elif len(set(arr.tolist())) != len(arr):
        yield name, f"{what} {[int(v) for v in arr]} names one twice", f"list each {what[:-1]} once"


def signed_duty(u, supply: float, bidirectional: bool):
    """The MDD3A's mapping: D = round(min(|u| 255/Vs, 255)), signed by u (one pin: u <= 0 gives 0).
    A product, not a quotient: on the chip (gflow/deploy) a float division is three multiplications'
    time, and the duty is on the path from the sample to the write."""
    mag = np.abs(u) if bidirectional else np.maximum(u, 0.0)
    d = np.floor(np.minimum(mag * (DUTY_MAX / supply), float(DUTY_MAX)) + 0.5)
    return np.where(u < 0, -d, d) if bidirectional else d


class AnalogIn(Block):
    """Reads analog inputs of a board (LINX analog read) every sample_time: volts or ADC counts.

    One channel gives the output y; several give one output per channel, a<channel> (a0,
    a1, ...). Volts = counts * reference / divisor (decode: floor), where the reference is the
    board's (it says so when the session opens: 5 V on a Nano) and divisor the full-scale count
    (1023, as gflow's client and virtual board use, or 1024: which LabVIEW uses is not
    confirmed). A count c of an ADC that truncates (the ATmega's, c = floor(V * 1024 / ref);
    simavr's, floor(V * 1023 / ref)) stands for the volts from c to c + 1 steps: decode: mid reads
    it as the middle, (c + 0.5) * reference / divisor, where floor reads it half a step low on
    average (the default, floor, is right for an ADC that rounds).
    The same decoding in simulation, in a LINX run (the runner's, gflow/hardware/io.py) and on
    the chip (arithmetic(), gflow/deploy). Simulation twin: an ADC on sim_volts (what its pins
    would see), clipped to 0 .. 2**bits - 1: with floor the ADC model of hall_sensor,
    counts = round(V / (vref / divisor)); with mid a truncating one, floor(V / (vref / divisor)).
    To close a loop through a modelled sensor in simulation use hall_sensor (a rounding ADC,
    decoded as floor does), and swap it for analog_in with `hardware:` (diagrams/parts/beam_rig_*.yaml).
    """

    type_name = "analog_in"
    hardware = True
    inputs = ()
    outputs = (Port("y", "V", doc="the channel's reading (volts, or counts with unit: counts)"),)
    params = (
        device_param(),
        Param("channels", VECTOR, default=[0], min_len=1, doc="analog channels to read, e.g. [0] for A0 "
              "(a Nano has A0..A7)"),
        Param("unit", STR, default="volts", choices=UNITS, doc="volts, or counts (the raw ADC value)"),
        Param("divisor", INT, default=1023, choices=(1023, 1024),
              doc="counts per reference: volts = counts * reference / divisor"),
        Param("decode", STR, default="floor", choices=DECODES,
              doc="counts to volts: floor, counts * reference / divisor (right for an ADC that rounds); mid, "
                  "(counts + 0.5) * reference / divisor, the middle of the count's step (right for one that "
                  "truncates, as the ATmega's: floor reads it half a count low on average)"),
        Param("bits", INT, default=10, ge=1, le=16, doc="ADC resolution (10 on a Nano): the twin's largest count"),
        Param("vref", FLOAT, "V", default=5.0, gt=0, doc="the twin's ADC reference (on a board: the board's own)"),
        Param("sim_volts", VECTOR, "V", default=[0.0], min_len=1,
              doc="simulation: the voltage on the pins (one value, or one per channel)"),
        tick_param(),
    )
    direct_feedthrough = False

    def n_states(self, p):
        return len(p.channels)

    def validate(self, p):
        yield from whole_numbers(p.channels, "channels", "channels")
        if len(p.sim_volts) not in (1, len(p.channels)):
            yield "sim_volts", f"{len(p.sim_volts)} values for {len(p.channels)} channels", \
                "give one value, or one per channel"

    def output_ports(self, p):
        unit = "V" if p.unit == "volts" else "count"
        if len(p.channels) == 1:
            return (Port("y", unit, doc=f"A{int(p.channels[0])} ({p.unit})"),)
        return tuple(Port(f"a{int(c)}", unit, doc=f"A{int(c)} ({p.unit})") for c in p.channels)

    def prepare(self, p):
        p.channel_list = tuple(int(c) for c in p.channels)
        p.single = len(p.channel_list) == 1
        p.scale = p.vref / p.divisor
        p.count_max = float(2 ** p.bits - 1)
        p.offset = 0.5 if p.decode == "mid" else 0.0  # counts added before scaling
        return p

    def hardware_io(self, p):
        volts = p.unit == "volts"
        return IODecl(ANALOG_IN, p.device, p.channel_list, "channels", full_scale=float(p.divisor) if volts else None,
                      offset=p.offset if volts else 0.0)

    def volts(self, counts, p):
        """ADC counts to volts, as decode says (the runner's and the chip's decoding too)."""
        return (counts + p.offset) * p.scale

    def initial_state(self, p):
        """The twin's reading: sim_volts through the ADC (rounding, or truncating for decode: mid)."""
        volts = np.broadcast_to(np.asarray(p.sim_volts, dtype=float), (len(p.channel_list),))
        counts = np.floor(volts / p.scale + (0.0 if p.decode == "mid" else 0.5))
        counts = np.minimum(np.maximum(counts, 0.0), p.count_max)
        return self.volts(counts, p) if p.unit == "volts" else counts

    def output(self, t, x, u, p):
        return x[0] if p.single else tuple(x)

    def update(self, t, x, u, p):
        return x.copy()  # held: the reading changes only when a device hands in a new one

    def arithmetic(self, p, w):
        """On the chip (gflow/deploy): u<k>, the ADC count of channel k this tick, to y<k> (volts, as
        volts(): counts * vref / divisor, (counts + 0.5) * vref / divisor for decode: mid; or the count)."""
        n = range(len(p.channel_list))
        if p.unit == "counts":
            return Kernel(output=tuple(f"y{k} = u{k}" for k in n))
        if p.offset:
            return Kernel(output=tuple(f"y{k} = (u{k} + {float_text(p.offset)}) * {w.lit(p.scale)}" for k in n))
        return Kernel(output=tuple(f"y{k} = u{k} * {w.lit(p.scale)}" for k in n))


class PWMOut(Block):
    """Drives PWM pins from a signed voltage command: one pin, or an MDD3A's two (A forward, B backward).

    duty D = round(min(|u| 255/supply, 255)): with two pins [A, B], u >= 0 sends (A = D, B = 0)
    and u < 0 (A = 0, B = D), both in one frame; with one pin, u <= 0 sends 0. The command is
    thus clipped to +-supply and quantized to supply/255 (47 mV at 12 V). The output y is the
    voltage the driver applies, sign * D/255 * supply, in simulation (the twin) and on the
    rig alike. The state is the last command as a signed duty; on every way out of a
    real-time run the pins are set to 0.
    """

    type_name = "pwm_out"
    hardware = True
    inputs = (Port("u", "V", doc="the command (signed with two pins)"),)
    outputs = (Port("y", "V", doc="the applied voltage: the command clipped and quantized, as the driver sees it"),)
    params = (
        device_param(),
        Param("pins", VECTOR, min_len=1, doc="PWM pins: [pin] (one direction) or [A, B] (MDD3A dual-PWM: "
              "A forward, B backward); on a Nano 3, 5, 6, 9, 10 or 11"),
        Param("supply", FLOAT, "V", default=12.0, gt=0, doc="the driver's supply: the voltage at duty 255"),
        actuation_param(),
        tick_param(),
    )
    n_states = 1

    def validate(self, p):
        yield from whole_numbers(p.pins, "pins", "pins")
        if len(p.pins) > 2:
            yield "pins", f"{len(p.pins)} pins given", "give one pin, or two [A, B] for a dual-PWM driver"

    def direct_feedthrough(self, p):
        return p.actuation == "same_tick"

    def prepare(self, p):
        p.pin_list = tuple(int(v) for v in p.pins)
        p.bidirectional = len(p.pin_list) == 2
        p.volts_per_duty = p.supply / DUTY_MAX
        p.delayed = p.actuation == "next_tick"
        return p

    def hardware_io(self, p):
        return IODecl(PWM_OUT, p.device, p.pin_list, "pins", actuation=NEXT_TICK if p.delayed else AT_ONCE, safe=0.0)

    def output(self, t, x, u, p):
        d = x[0] if p.delayed else signed_duty(u[0], p.supply, p.bidirectional)
        return d * p.volts_per_duty

    def update(self, t, x, u, p):
        z = np.empty_like(x)
        z[0] = signed_duty(u[0], p.supply, p.bidirectional)
        return z

    def arithmetic(self, p, w):
        """On the chip (gflow/deploy): the command u0 to y0, the applied volts (as output), and y1.. the
        duty of each pin (0..255, as signed_duty: A forward, B backward; a NaN command gives 0)."""
        per_volt, top = w.lit(DUTY_MAX / p.supply), float(DUTY_MAX)
        if p.bidirectional:
            mag = [f"w0 = abs(u0) * {per_volt}"]
            duties = ["y1 = w2 if u0 >= 0.0 else 0.0", "y2 = w2 if u0 < 0.0 else 0.0"]
            signed = "w3 = -w2 if u0 < 0.0 else w2"
        else:
            mag = [f"w0 = (0.0 if u0 < 0.0 else u0) * {per_volt}"]
            duties = ["y1 = w2 if w2 >= 0.0 else 0.0"]
            signed = "w3 = w2"
        return Kernel(output=tuple(mag + [f"w1 = {top!r} if w0 > {top!r} else w0", "w2 = floor(w1 + 0.5)",
                                          signed, f"y0 = w3 * {w.lit(p.volts_per_duty)}"] + duties))


class DigitalOut(Block):
    """Drives one digital pin: high while the input is above the threshold (a boolean 0/1 with the default 0.5).

    The output y is the level written (0 or 1), in simulation and on the rig. The state is
    the last level; a level is sent when it changes, and 0 on every way out of a real-time run.
    """

    type_name = "digital_out"
    hardware = True
    inputs = (Port("u", doc="the signal: high when u > threshold"),)
    outputs = (Port("y", doc="the level written: 0 or 1"),)
    params = (
        device_param(),
        Param("pin", INT, ge=0, doc="the digital pin (on a Nano 2..13: 0 and 1 carry the serial link)"),
        Param("threshold", FLOAT, default=0.5, doc="high when u > threshold"),
        actuation_param(),
        tick_param(),
    )
    n_states = 1

    def direct_feedthrough(self, p):
        return p.actuation == "same_tick"

    def prepare(self, p):
        p.delayed = p.actuation == "next_tick"
        return p

    def hardware_io(self, p):
        return IODecl(DIGITAL_OUT, p.device, (p.pin,), "pin", actuation=NEXT_TICK if p.delayed else AT_ONCE, safe=0.0)

    def output(self, t, x, u, p):
        return x[0] if p.delayed else np.where(u[0] > p.threshold, 1.0, 0.0)

    def update(self, t, x, u, p):
        z = np.empty_like(x)
        z[0] = np.where(u[0] > p.threshold, 1.0, 0.0)
        return z


class SerialIn(Block):
    """A number from text lines a board streams on a serial port (e.g. Serial.println), for rigs without LINX.

    Each line is split into fields at commas, semicolons, tabs or spaces (a field 'name:1.5'
    or 'name=1.5' gives 1.5); the block outputs field `field` (0 = the first) of the latest
    line that has it, held between lines. If no such line arrives for `timeout` seconds the
    real-time run fails, saying so. Simulation twin: the constant sim_value. Its device has
    `protocol: serial`.
    """

    type_name = "serial_in"
    hardware = True
    inputs = ()
    outputs = (Port("y", doc="the latest value of the field"),)
    params = (
        device_param(),
        Param("field", INT, default=0, ge=0, doc="which field of a line (0 = the first)"),
        Param("timeout", FLOAT, "s", default=1.0, gt=0,
              doc="the run fails when no line with the field arrives for this long"),
        Param("sim_value", FLOAT, default=0.0, doc="simulation: the value it outputs"),
        tick_param(),
    )
    direct_feedthrough = False
    n_states = 1

    def hardware_io(self, p):
        return IODecl(LINE_IN, p.device, (p.field,), "field", timeout_s=float(p.timeout))

    def initial_state(self, p):
        """The twin's reading: sim_value."""
        return np.array([float(p.sim_value)])

    def output(self, t, x, u, p):
        return x[0]

    def update(self, t, x, u, p):
        return x.copy()  # held: the value changes only when a device hands in a new one
