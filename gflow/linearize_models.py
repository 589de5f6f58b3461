"""The small-signal models linearization builds and returns, the operating point they hold about, and its error."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .errors import GflowError


class LinearizationError(GflowError, ValueError):
    """The diagram (or the command) cannot give a linear model; says which blocks and why."""

    exit_status = 2
    code = "E330"

    def __str__(self) -> str:
        return f"error[{self.code}]: {super().__str__()}"


@dataclass
class OperatingPoint:
    """Where the diagram is linearized: time, states and every signal's value there."""

    t: float
    x: np.ndarray                         # continuous states (plan layout)
    z: np.ndarray                         # discrete states (plan layout)
    values: dict[tuple[int, int], float]  # (atom, output) -> value
    how: str                              # 'at rest ...' or 'simulated to t = ...'


@dataclass
class BlockModel:
    """One block's linear model: y = C x + D u, and x' (continuous) or x+ (sampled) = A x + B u."""

    index: int
    name: str
    type: str
    kind: str                 # 'source', 'static', 'continuous' or 'discrete'
    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    dt: float | None = None
    how: str = ""             # 'exact', 'numerical Jacobian', 'slope ...', 'held ...'
    warning: str = ""         # something the user should know (flat, at a corner)

    @property
    def n(self) -> int:
        return self.A.shape[0]


@dataclass
class LinearModel:
    """The interconnected model: x' (or x+) = A x + B w, y = C x + D w."""

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    dt: float | None                     # None: continuous (s); else the sample time (z)
    inputs: list[str]
    outputs: list[str]
    notes: list[str] = field(default_factory=list)
    states: list[str] = field(default_factory=list)  # one per state, in the order of A: 'pid.x[0]'

    def ss(self):
        import control
        # control's signal names may not contain '.', so ours stay on this object
        return control.ss(self.A, self.B, self.C, self.D, 0 if self.dt is None else self.dt)


@dataclass
class Linearization:
    """What `linearize` returns: the closed loop, the loop transfer (if broken), and how."""

    closed: LinearModel                  # input -> output, loop intact
    loop: LinearModel | None             # v -> -b with the loop broken at b: L (SISO)
    blocks: list[BlockModel]
    op: OperatingPoint
    input: str
    output: str
    loop_at: str | None
    dt: float | None

    @property
    def domain(self) -> str:
        return "s" if self.dt is None else "z"

