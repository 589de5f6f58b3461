"""The I/O declaration of a hardware block: which kind of board I/O it uses, on which channels, how its command is actuated, what is safe.

A hardware block (`hardware = True`) returns one from `hardware_io(p)`; the hardware layer
(gflow/hardware/) reads nothing else of the block. The hand-over goes through the block's
discrete state, which the engine owns:

- an input kind (ANALOG_IN, LINE_IN) keeps its latest reading as its state, one value per
  channel: the real-time runner puts the tick's readings there before the block's hit, the
  block outputs them at the hit and its `update` holds them (in simulation the state keeps
  the twin's reading, its `initial_state`);
- an output kind (PWM_OUT, DIGITAL_OUT) keeps the command it computed at its last hit as its
  state, x[0]; the runner sends it at once (AT_ONCE) or with the next tick's read
  (NEXT_TICK), and sends `safe` on every way out of a run.
"""

from __future__ import annotations

from dataclasses import dataclass

ANALOG_IN = "analog input"      # an ADC channel: counts, or volts = counts * reference / full_scale
LINE_IN = "line field"          # a numbered field of the text lines a board streams
PWM_OUT = "PWM output"          # a signed duty: on one pin, or + on the first of two pins and - on the second
DIGITAL_OUT = "digital output"  # a level, 0 or 1, written when it changes
INPUT_KINDS = (ANALOG_IN, LINE_IN)
OUTPUT_KINDS = (PWM_OUT, DIGITAL_OUT)

AT_ONCE = "at_once"       # written in the tick it is computed in: read, compute, write
NEXT_TICK = "next_tick"   # written with the next tick's read, in one frame with it
ACTUATIONS = (AT_ONCE, NEXT_TICK)


@dataclass(frozen=True)
class IODecl:
    """What a hardware block asks of its device.

    kind: one of INPUT_KINDS or OUTPUT_KINDS; device: the name in the diagram's `devices:`;
    channels: analog channels, pins or line fields (whole numbers); param: the block
    parameter they come from (where a check of them points). Outputs: actuation (AT_ONCE or
    NEXT_TICK) and safe, the command sent on every way out. ANALOG_IN: full_scale, the count
    at the reference (volts = (counts + offset) * reference / full_scale), None for raw counts;
    offset, counts added first (0.5: the middle of a truncating ADC's step).
    LINE_IN: timeout_s, how long without a line with the field ends a run.
    """

    kind: str
    device: str
    channels: tuple[int, ...]
    param: str
    actuation: str = AT_ONCE
    safe: float = 0.0
    full_scale: float | None = None
    offset: float = 0.0
    timeout_s: float | None = None

    def __post_init__(self):
        if self.kind not in INPUT_KINDS + OUTPUT_KINDS:
            raise ValueError(f"unknown I/O kind {self.kind!r}; one of {', '.join(INPUT_KINDS + OUTPUT_KINDS)}")
        if self.actuation not in ACTUATIONS:
            raise ValueError(f"unknown actuation {self.actuation!r}; one of {', '.join(ACTUATIONS)}")
        object.__setattr__(self, "channels", tuple(int(c) for c in self.channels))

    @property
    def is_input(self) -> bool:
        return self.kind in INPUT_KINDS

    @property
    def next_tick(self) -> bool:
        """Whether an output's command goes out with the next tick's read."""
        return self.actuation == NEXT_TICK
