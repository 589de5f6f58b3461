"""gflow's own simulation of a deployed diagram: the same model.c, compiled for the host, against the rig's twin.

The model's C (float, as on the chip) is compiled with the host's C compiler
(gflow.native.build.load) and ticked at its rate; between ticks the beam of the simavr harness
(firmware/sim/harness.c --beam: Y(s)/V(s) = 337.5/(s^2 + 8.1 s + 5994) mm/V about an operating
point of 1 mm, the coil at supply * (duty A - duty B) / 255) moves exactly for the coil voltage
held between the duties' writes (the harness takes RK4 steps of at most 100 us between its
events: the two agree to ~1e-12 mm). At each tick the Hall sensor's volts (the paper's calibration
table, linear, as the harness) go through the ADC as simavr converts them: millivolts rounded,
then floor(mV * 1023 / Vcc_mV), at most 1023 (`adc="simavr"`), or unquantized, counts =
V * 1023 / Vcc as a float, less the half count that an analog_in with decode: mid adds (`adc="ideal"`:
the model compiled with GF_ADC_T float; it decodes the volts exactly).

Timing: by default the beam is read at the tick and the duty acts from it (the sampled loop of
the textbook). SIMULATED_CHIP is the timing of gflow's firmware on the simulated chip, as the
harness sees it (it moves the beam to the cycle of each PWM register write and of each
conversion's start): the conversion starts 112 us (28 counts of Timer2: 1,664 cycles and an ADC
clock) before the tick (a tick whose conversion is late waits for it), and the firmware writes the duties as soon as gf_output returns them
(before gf_update and the stream's row), WRITE_CYCLES after the tick is due on average (the
harness's WRITES line over a 2 s run of the maglev loop; the fastest tick 240 cycles sooner, the
slowest about 1,500 later, with the interrupts that land in it).

The result is the logged signals at t = k / rate, sample by sample comparable with the
simulated chip's (gflow run --target deployed --device nano=sim).
"""

from __future__ import annotations

import ctypes
from dataclasses import dataclass

import numpy as np
from scipy.linalg import expm

from ..native.build import load
from .emit import DeployedModel

# the harness's beam and sensor (firmware/sim/harness.c), the paper's calibration table
BEAM_NUM, BEAM_A1, BEAM_A0 = 337.5, 8.1, 5994.0
CAL_MM = (0.0, 0.25, 0.5, 0.75, 1.0, 1.25, 1.5, 1.75, 2.0, 2.25, 2.5, 2.75, 3.0)
CAL_V = (0.93, 0.976, 1.4, 1.9, 2.2, 2.33, 2.38, 2.43, 2.45, 2.46, 2.48, 2.49, 2.51)
ADCS = ("simavr", "ideal")
WRITE_CYCLES = 2684  # gflow_deployed on simavr: the duties written, cycles after the tick is due (see above)
SIMULATED_CHIP = {"adc_lead_s": 1792 / 16e6, "latency_s": WRITE_CYCLES / 16e6}


@dataclass(frozen=True)
class BeamRig:
    """The harness's --beam twin: beam, driver supply, operating point, pins and the ADC's reference."""

    offset_mm: float = 1.0
    supply_v: float = 12.0
    vcc: float = 5.0
    pin_a: int = 9
    pin_b: int = 10
    channel: int = 0

    def hall_volts(self, y_mm: float) -> float:
        return float(np.interp(self.offset_mm + y_mm, CAL_MM, CAL_V))

    def counts(self, volts: float, adc: str, offset: float = 0.0) -> float:
        """simavr's count of the volts; "ideal": the float count that the model decodes to them
        exactly (less offset, the counts its analog_in adds: 0.5 for decode: mid)."""
        v = min(max(volts, 0.0), self.vcc)
        if adc == "ideal":
            return v * 1023.0 / self.vcc - offset
        mv = int(np.floor(v * 1000.0 + 0.5))  # lround of a non-negative value
        return float(min(mv * 1023 // int(round(self.vcc * 1000.0)), 1023))


def _source(model: DeployedModel, adc: str) -> str:
    """model.h and model.c in one translation unit for the host (GF_ADC_T float for an ideal ADC)."""
    head = "#define GF_ADC_T float\n" if adc == "ideal" else ""
    return head + model.header + model.c_source.replace('#include "model.h"\n', "")


class HostModel:
    """The deployed model's C compiled for the host: reset, tick, its parameters and log."""

    def __init__(self, model: DeployedModel, adc: str = "simavr"):
        if adc not in ADCS:
            raise ValueError(f"adc must be one of {ADCS}, not {adc!r}")
        self.model, self.adc = model, adc
        self.lib = load(_source(model, adc))
        n_adc, n_pwm = max(len(model.adc_channels), 1), max(len(model.pwm_pins), 1)
        self.adc_t = ctypes.c_float if adc == "ideal" else ctypes.c_uint16
        self.adc_buf = (self.adc_t * n_adc)()
        self.pwm_buf = (ctypes.c_uint8 * n_pwm)()
        self.lib.gf_output.argtypes = [ctypes.POINTER(self.adc_t), ctypes.POINTER(ctypes.c_uint8)]
        self.lib.gf_output.restype = self.lib.gf_update.restype = None
        self.lib.gf_update.argtypes = []
        self.param = (ctypes.c_float * max(len(model.slots), 1)).in_dll(self.lib, "gf_param")
        self.log = (ctypes.c_float * max(len(model.log_names), 1)).in_dll(self.lib, "gf_log")
        self.initial = [s.value for s in model.slots]  # not the library's: a loaded library is shared
        self.reset()

    def reset(self) -> None:
        for k, v in enumerate(self.initial):  # one process may hold the library for several runs
            self.param[k] = v
        self.lib.gf_reset()

    def set(self, slots: dict[int, float]) -> None:
        """Write parameter slots (as the host writes them on the board between ticks)."""
        for k, v in slots.items():
            self.param[k] = v
        self.lib.gf_param_changed()

    def tick(self, counts) -> tuple[int, ...]:
        """One tick as the firmware runs it: gf_output (the duties, the log), then gf_update."""
        for k, c in enumerate(counts):
            self.adc_buf[k] = c if self.adc == "ideal" else int(c)
        self.lib.gf_output(self.adc_buf, self.pwm_buf)
        self.lib.gf_update()
        return tuple(self.pwm_buf[k] for k in range(len(self.model.pwm_pins)))

    def logged(self) -> list[float]:
        return [self.log[k] for k in range(len(self.model.log_names))]


def _beam_zoh(h: float) -> tuple[np.ndarray, np.ndarray]:
    """The beam's exact transition over h for a held coil voltage: x <- Phi x + Gamma u, x = (y, y')."""
    A = np.array([[0.0, 1.0], [-BEAM_A0, -BEAM_A1]])
    B = np.array([0.0, BEAM_NUM])
    M = np.zeros((3, 3))
    M[:2, :2], M[:2, 2] = A * h, B * h
    E = expm(M)
    return E[:2, :2], E[:2, 2]


def simulate(model: DeployedModel, stop: float, *, rig: BeamRig = BeamRig(), adc: str = "simavr",
             latency_s: float = 0.0, adc_lead_s: float = 0.0,
             sets: dict[float, dict[int, float]] | None = None) -> dict[str, np.ndarray]:
    """Run the model on the host against the beam for stop seconds: {"t", each log name, "y_mm", "coil_v"}.

    As the harness does: the duty the chip writes latency_s into tick k acts from that instant (the
    beam's coil voltage held between writes; each stretch exact for the held voltage); the ADC
    samples the beam adc_lead_s ahead of the tick (the firmware starts the conversion that early;
    simavr takes the volts at the start). sets: {time: {slot: value}} written before the first
    tick at or after that time."""
    host = HostModel(model, adc)
    T = 1.0 / model.rate_hz
    if not (0.0 <= latency_s < T and 0.0 <= adc_lead_s <= T):
        raise ValueError(f"latency_s and adc_lead_s must be within one tick ({T:g} s)")
    n = int(np.floor(stop * model.rate_hz + 1e-9)) + 1
    pins = list(model.pwm_pins)
    if rig.pin_a not in pins or rig.pin_b not in pins or rig.channel not in model.adc_channels:
        raise ValueError(f"the model writes pins {pins} and reads channels {list(model.adc_channels)}; the beam's "
                         f"driver is on D{rig.pin_a}, D{rig.pin_b} and its sensor on A{rig.channel}: give "
                         "BeamRig(pin_a=..., pin_b=..., channel=...)")
    ia, ib = pins.index(rig.pin_a), pins.index(rig.pin_b)
    where = list(model.adc_channels).index(rig.channel)
    offset = model.adc_offsets[where] if model.adc_offsets else 0.0
    # within a tick: the write at latency_s, the next tick's sample at T - adc_lead_s
    events = sorted([(latency_s, "write"), (T - adc_lead_s, "sample"), (T, "end")])
    stretches, at = [], 0.0
    for when, what in events:
        stretches.append((_beam_zoh(when - at), what))
        at = when
    pending = sorted((sets or {}).items())
    x, u = np.zeros(2), 0.0
    out = np.empty((n, len(model.log_names)))
    ys, coil = np.empty(n), np.empty(n)
    counts = [0.0] * len(model.adc_channels)
    reading = rig.counts(rig.hall_volts(0.0), adc, offset)  # the first tick's sample: the beam at rest
    for k in range(n):
        while pending and pending[0][0] <= k * T + 1e-12:
            host.set(pending.pop(0)[1])
        ys[k] = x[0]
        counts[where] = reading
        duty = host.tick(counts)
        out[k] = host.logged()
        coil[k] = rig.supply_v * (duty[ia] - duty[ib]) / 255.0
        for (Phi, Gamma), what in stretches:
            x = Phi @ x + Gamma * u
            if what == "write":
                u = coil[k]
            elif what == "sample":
                reading = rig.counts(rig.hall_volts(x[0]), adc, offset)
    result = {"t": np.arange(n) * T, "y_mm": ys, "coil_v": coil}
    result.update({name: out[:, j] for j, name in enumerate(model.log_names)})
    return result
