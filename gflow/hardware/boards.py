"""Board descriptions: which channels a board has for each kind of I/O, and its ADC.

The target check (gflow/hardware_check.py) fits the blocks' I/O declarations to the board;
the virtual Nano's plants (gflow/hardware/plants.py) convert volts with its ADC. A board is
data: a new one is one Board constant.
"""

from __future__ import annotations

from dataclasses import dataclass

from gflow.iodecl import ANALOG_IN, DIGITAL_OUT, PWM_OUT


@dataclass(frozen=True)
class Board:
    """What a board offers: analog inputs (A<n>), digital pins (D<n>) of which some carry the
    serial link to the host and some can do PWM, and the ADC's resolution and reference."""

    name: str
    analog_inputs: tuple[int, ...]
    digital_pins: tuple[int, ...]
    serial_pins: tuple[int, ...]
    pwm_pins: tuple[int, ...]
    adc_bits: int
    adc_reference_v: float

    @property
    def digital_outputs(self) -> tuple[int, ...]:
        """The digital pins a run may write: all but the serial link's."""
        return tuple(p for p in self.digital_pins if p not in self.serial_pins)

    @property
    def adc_max(self) -> int:
        """The largest count: 2**bits - 1."""
        return (1 << self.adc_bits) - 1

    def channels(self, kind: str) -> tuple[int, ...] | None:
        """The channels of this kind of I/O, or None when it is not one the board's pins serve."""
        return {ANALOG_IN: self.analog_inputs, PWM_OUT: self.pwm_pins, DIGITAL_OUT: self.digital_outputs}.get(kind)

    def has(self, kind: str) -> str:
        """What the board has of this kind, as a sentence's end: 'analog inputs A0..A7'."""
        if kind == ANALOG_IN:
            return "analog inputs " + _span("A", self.analog_inputs)
        if kind == PWM_OUT:
            pins = [f"D{p}" for p in self.pwm_pins]
            return "PWM on " + ", ".join(pins[:-1]) + " and " + pins[-1]
        serial = "/".join(f"D{p}" for p in self.serial_pins)
        return f"digital pins {_span('D', self.digital_pins)}, and {serial} carry the serial link to the host"


def _span(prefix: str, numbers: tuple[int, ...]) -> str:
    """'A0..A7' for a contiguous range, else 'A0, A2, A5'."""
    if numbers == tuple(range(numbers[0], numbers[-1] + 1)):
        return f"{prefix}{numbers[0]}..{prefix}{numbers[-1]}"
    return ", ".join(f"{prefix}{n}" for n in numbers)


# An Arduino Nano (ATmega328P) as LINX reports it (shared/LINX.md).
NANO = Board(
    name="Nano",
    analog_inputs=tuple(range(8)),
    digital_pins=tuple(range(14)),
    serial_pins=(0, 1),
    pwm_pins=(3, 5, 6, 9, 10, 11),
    adc_bits=10,
    adc_reference_v=5.0,
)
