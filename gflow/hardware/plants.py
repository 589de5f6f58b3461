"""Plants behind a virtual board's pins: what the PWM outputs drive and the analog inputs read, in real time."""

from __future__ import annotations

from typing import Mapping, Sequence

import numpy as np

from gflow.hardware.boards import NANO

ADC_BITS = NANO.adc_bits                # the virtual board is a Nano: its ADC
ADC_MAX = NANO.adc_max
ADC_REFERENCE_V = NANO.adc_reference_v

# The seed paper's rig (seed/maglev-paper.tex): beam transfer function, eq. (transfer function),
# displacement in mm per coil volt; the Hall sensor calibration table, displacement mm -> volts.
BEAM_NUM = (337.5,)
BEAM_DEN = (1.0, 8.1, 5994.0)
SUPPLY_V = 12.0
PIN_FORWARD = 9             # MDD3A input A: duty drives the coil forward (+u)
PIN_BACKWARD = 10           # MDD3A input B: duty drives it backward (-u)
HALL_CHANNEL = 0
HALL_DISPLACEMENT_MM = (0.0, 0.25, 0.5, 0.75, 1.0, 1.25, 1.5, 1.75, 2.0, 2.25, 2.5, 2.75, 3.0)
HALL_VOLTS = (0.93, 0.976, 1.4, 1.9, 2.2, 2.33, 2.38, 2.43, 2.45, 2.46, 2.48, 2.49, 2.51)
# The operating point: the model is linear about it. 1 mm keeps the whole +-12 V swing
# (+-0.68 mm at the plant's DC gain 337.5/5994 mm/V) inside the calibration table.
DEFAULT_OFFSET_MM = 1.0


def volts_to_counts(volts: float, reference_v: float = ADC_REFERENCE_V, bits: int = ADC_BITS) -> int:
    """An ideal ADC: round(V / Vref * (2**bits - 1)), clipped to the converter's range."""
    full = (1 << bits) - 1
    return int(min(max(round(volts / reference_v * full), 0), full))


class Plant:
    """What a virtual board's pins are connected to.

    How to add one (the contract the virtual board relies on):
    1. Subclass Plant.
    2. reset() puts the plant at rest; the board calls it when it starts.
    3. advance(dt, pwm) moves the plant dt >= 0 seconds forward with the duties held constant
       over that interval (zero-order hold, as the PWM hardware does); pwm maps pin -> duty
       0..255 for every PWM pin. The board calls it before each command it processes, with
       the wall-clock time since the previous one.
    4. analog_counts(channel) returns the ADC count (0..2**bits - 1) read now;
       digital_level(pin) the level a digital read sees (default 0).
    """

    def reset(self) -> None:
        pass

    def advance(self, dt: float, pwm: Mapping[int, int]) -> None:
        pass

    def analog_counts(self, channel: int) -> int:
        return 0

    def digital_level(self, pin: int) -> int:
        return 0

    def describe(self) -> str:
        return type(self).__name__


class FixedPlant(Plant):
    """Constant readings: analog channel -> counts, digital pin -> level. For protocol tests."""

    def __init__(self, counts: Mapping[int, int] | None = None, levels: Mapping[int, int] | None = None):
        self.counts = dict(counts or {})
        self.levels = dict(levels or {})

    def analog_counts(self, channel: int) -> int:
        return self.counts.get(channel, 0)

    def digital_level(self, pin: int) -> int:
        return self.levels.get(pin, 0)

    def describe(self) -> str:
        return f"fixed {self.counts}"


class ExactLTI:
    """A SISO transfer function stepped exactly under a zero-order-held input.

    Diagonalised once (x = V z, z' = L z + V^-1 B u), so a step of any length dt is
    z <- exp(L dt) z + (exp(L dt) - 1)/L * V^-1 B u: no matrix exponential per step. This is
    the exact ZOH discretisation for distinct poles; repeated poles fall back to scipy's expm.
    """

    def __init__(self, num: Sequence[float], den: Sequence[float]):
        num = np.atleast_1d(np.asarray(num, dtype=float))
        den = np.atleast_1d(np.asarray(den, dtype=float))
        if den[0] == 0:
            raise ValueError("transfer function denominator must have a non-zero leading coefficient")
        n = len(den) - 1
        if len(num) > n + 1:
            raise ValueError(f"transfer function is improper: numerator degree {len(num) - 1} > denominator degree {n}")
        num = np.concatenate([np.zeros(n + 1 - len(num)), num]) / den[0]
        den = den / den[0]
        self.d = float(num[0])
        # controllable canonical form
        a = np.zeros((n, n))
        if n:
            a[0, :] = -den[1:]
            a[1:, :-1] = np.eye(n - 1)
        b = np.zeros(n)
        if n:
            b[0] = 1.0
        c = num[1:] - num[0] * den[1:]
        self.a, self.b, self.c, self.n = a, b, c, n
        self._modal = False
        if n:
            lam, vec = np.linalg.eig(a)
            if np.linalg.cond(vec) < 1e8 and len(np.unique(np.round(lam, 9))) == n:
                self._modal = True
                self._lam = lam
                self._lam_zero = lam == 0
                self._lam_safe = np.where(self._lam_zero, 1.0, lam)
                self._bz = np.linalg.solve(vec, b.astype(complex))
                self._cz = c @ vec
                self._vinv = np.linalg.inv(vec)
        self.reset()

    def reset(self, x0: Sequence[float] | None = None) -> None:
        x = np.zeros(self.n) if x0 is None else np.asarray(x0, dtype=float)
        self._z = self._vinv @ x if self._modal else None
        self._x = x.copy()

    def step(self, dt: float, u: float) -> None:
        if dt <= 0 or not self.n:
            return
        if self._modal:
            e = np.exp(self._lam * dt)
            gain = np.where(self._lam_zero, dt, (e - 1) / self._lam_safe)    # integral of exp(L s) over [0, dt]
            self._z = e * self._z + gain * self._bz * u
        else:
            from scipy.linalg import expm
            m = np.zeros((self.n + 1, self.n + 1))
            m[:self.n, :self.n] = self.a
            m[:self.n, self.n] = self.b
            phi = expm(m * dt)
            self._x = phi[:self.n, :self.n] @ self._x + phi[:self.n, self.n] * u

    def output(self, u: float) -> float:
        if self._modal:
            return float(np.real(self._cz @ self._z)) + self.d * u
        return float(self.c @ self._x) + self.d * u

    @property
    def state(self) -> np.ndarray:
        if self._modal:
            return np.real(np.linalg.solve(self._vinv, self._z))
        return self._x.copy()


class HallCalibration:
    """Displacement -> sensor volts by linear interpolation of a calibration table, clipped at its ends."""

    def __init__(self, displacement: Sequence[float] = HALL_DISPLACEMENT_MM, volts: Sequence[float] = HALL_VOLTS):
        self.displacement = np.asarray(displacement, dtype=float)
        self.volts = np.asarray(volts, dtype=float)
        if self.displacement.shape != self.volts.shape or len(self.displacement) < 2:
            raise ValueError("calibration needs two equally long tables of at least two points")
        if np.any(np.diff(self.displacement) <= 0):
            raise ValueError("calibration displacements must be strictly increasing")

    def __call__(self, y: float) -> float:
        return float(np.interp(y, self.displacement, self.volts))


class BeamPlant(Plant):
    """The seed paper's magnetically levitated beam behind an MDD3A driver and a Hall sensor.

    Coil volts u = Vs * (duty[A] - duty[B]) / 255 (MDD3A dual-PWM: A forward, B backward);
    displacement y = offset + G(s) u with G = 337.5 / (s^2 + 8.1 s + 5994) (mm per volt);
    the Hall sensor gives volts from y through the calibration table; the ADC on the Hall
    channel turns them into 10-bit counts, round(V / 5 * 1023).
    """

    def __init__(self, *, num: Sequence[float] = BEAM_NUM, den: Sequence[float] = BEAM_DEN,
                 supply_v: float = SUPPLY_V, pin_forward: int = PIN_FORWARD, pin_backward: int = PIN_BACKWARD,
                 hall_channel: int = HALL_CHANNEL, offset_mm: float = DEFAULT_OFFSET_MM,
                 calibration: HallCalibration | None = None, reference_v: float = ADC_REFERENCE_V):
        self.model = ExactLTI(num, den)
        self.supply_v = float(supply_v)
        self.pin_forward = pin_forward
        self.pin_backward = pin_backward
        self.hall_channel = hall_channel
        self.offset_mm = float(offset_mm)
        self.calibration = calibration or HallCalibration()
        self.reference_v = reference_v
        self.t = 0.0
        self.u = 0.0

    def reset(self) -> None:
        self.model.reset()
        self.t = 0.0
        self.u = 0.0

    def coil_volts(self, pwm: Mapping[int, int]) -> float:
        return self.supply_v * (pwm.get(self.pin_forward, 0) - pwm.get(self.pin_backward, 0)) / 255.0

    def advance(self, dt: float, pwm: Mapping[int, int]) -> None:
        self.u = self.coil_volts(pwm)
        self.model.step(dt, self.u)
        self.t += dt

    @property
    def displacement_mm(self) -> float:
        return self.offset_mm + self.model.output(self.u)

    @property
    def hall_volts(self) -> float:
        return self.calibration(self.displacement_mm)

    def analog_counts(self, channel: int) -> int:
        if channel != self.hall_channel:
            return 0
        return volts_to_counts(self.hall_volts, self.reference_v)

    def describe(self) -> str:
        return (f"beam: u = {self.supply_v:g} V * (D{self.pin_forward} - D{self.pin_backward}) / 255, "
                f"y = {self.offset_mm:g} mm + 337.5/(s^2+8.1s+5994) u, Hall on A{self.hall_channel}")


def _checked_plan(path: str):
    """(diagram, checked, plan) of a diagram file, from the engine's modules; DiagramError lists its mistakes."""
    from gflow.check import check_diagram
    from gflow.errors import DiagnosticSink
    from gflow.library import load_library
    from gflow.loader import load_diagram
    from gflow.plan import build_plan

    load_library()
    sink = DiagnosticSink()
    diagram = load_diagram(path, sink)
    checked = check_diagram(diagram, sink)
    plan = build_plan(checked, sink) if checked is not None else None
    sink.raise_if_errors()
    return diagram, checked, plan


PLANT_HORIZON_S = 1.0e5   # how long a diagram plant can run: after it, its output stays put


class DiagramPlant(Plant):
    """A gflow diagram simulated behind the pins: its inport `u` gets the coil volts, its outport `y` (volts) is read on the Hall channel.

    Coil volts as BeamPlant's: u = Vs * (duty[A] - duty[B]) / 255, held between commands;
    the diagram is advanced with gflow's own hybrid loop (gflow.simulate.Simulation) by the
    wall-clock time the board gives, with the solver settings of its `simulation:` section
    (max_step 1 ms for an adaptive solver that sets none); y is converted as the ADC does:
    round(V / 5 * 1023). The diagram is checked when the plant is made (DiagramError).
    """

    def __init__(self, path: str, *, supply_v: float = SUPPLY_V, pin_forward: int = PIN_FORWARD,
                 pin_backward: int = PIN_BACKWARD, hall_channel: int = HALL_CHANNEL,
                 reference_v: float = ADC_REFERENCE_V):
        from gflow.block import Params
        from gflow.compile import compile_plan
        from gflow.errors import Diagnostic, DiagramError, Pos
        from gflow.settings import replace_settings

        diagram, checked, plan = _checked_plan(path)
        top = diagram.blocks
        missing = [f"an inport 'u'" for _ in [0] if top.get("u") is None or top["u"].type != "inport"]
        missing += [f"an outport 'y'" for _ in [0] if top.get("y") is None or top["y"].type != "outport"]
        if missing:
            raise DiagramError([Diagnostic(Pos(path), "E116", f"a plant diagram needs {' and '.join(missing)}",
                                           why="the virtual board feeds the coil volts to u and reads the Hall "
                                               "sensor's volts from y",
                                           fix="add 'u: {type: inport}' and 'y: {type: outport}' to its blocks")])
        self.path = path
        self.supply_v = float(supply_v)
        self.pin_forward, self.pin_backward = pin_forward, pin_backward
        self.hall_channel = hall_channel
        self.reference_v = reference_v
        index = next(i for i, a in enumerate(checked.atoms) if a.info.name == "u")
        self._u = Params(**checked.atoms[index].info.params.as_dict())
        checked.log = ["y"]  # the plant needs y only: the compiled signals() computes just that
        self.system = compile_plan(plan, params={index: self._u})
        s = checked.settings
        # the board runs until stopped; nothing is logged on the way. The loop's time tolerance
        # grows with the span (8e-12 of it), so the horizon is 1e5 s (27 h): 0.8 us
        horizon = PLANT_HORIZON_S
        extra = {} if not s.tableau.adaptive or s.max_step is not None else {"max_step": 1e-3}
        self.settings = replace_settings(s, start=0.0, stop=horizon, output_step=horizon, **extra)
        self.u = 0.0
        self.reset()

    def reset(self) -> None:
        from gflow.simulate import Simulation
        self._u.value = 0.0
        self.u = 0.0
        self.sim = Simulation(self.system, self.settings)
        with self.sim.numerics():
            self.sim.events()
        self.t = 0.0
        self._y = self._read_y()

    def _read_y(self) -> float:
        return float(self.system.signals(self.sim.t, self.sim.x)[0])

    def advance(self, dt: float, pwm: Mapping[int, int]) -> None:
        self.u = self.supply_v * (pwm.get(self.pin_forward, 0) - pwm.get(self.pin_backward, 0)) / 255.0
        if dt <= 0:
            return
        self._u.value = self.u  # held over [t, t + dt], as the PWM is
        with self.sim.numerics():
            self.sim.advance_to(self.t + dt)
            self.sim.events()
        self.t += dt
        self._y = self._read_y()

    @property
    def hall_volts(self) -> float:
        return self._y

    def analog_counts(self, channel: int) -> int:
        if channel != self.hall_channel:
            return 0
        return volts_to_counts(self._y, self.reference_v)

    def describe(self) -> str:
        return (f"diagram {self.path}: u = {self.supply_v:g} V * (D{self.pin_forward} - D{self.pin_backward}) / 255, "
                f"Hall volts y on A{self.hall_channel}")
