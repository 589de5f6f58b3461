"""Faults a virtual board injects on demand: lost and corrupted bytes, stalls, an unplug, a refused PWM set."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass
class Faults:
    """Faults a virtual board injects: per-byte drop/corrupt probabilities (both directions),
    a stall of stall_s seconds starting stall_at_s after start, an unplug after disconnect_after_s,
    and refuse_pwm: the status PWM set (0x0083) answers instead of 0, setting nothing (0: none)."""

    drop_rate: float = 0.0
    corrupt_rate: float = 0.0
    stall_at_s: float | None = None
    stall_s: float = 0.0
    disconnect_after_s: float | None = None
    seed: int | None = 0
    refuse_pwm: int = 0


def parse_fault(text: str, faults: Faults | None = None) -> Faults:
    """'drop=0.01', 'corrupt=0.001', 'stall=2@5' (2 s from t=5 s), 'disconnect=30', 'seed=7',
    'refuse-pwm=1' (PWM set answers status 1)."""
    faults = faults or Faults()
    kind, sep, value = text.partition("=")
    kinds = ("drop", "corrupt", "stall", "disconnect", "seed", "refuse-pwm")
    if not sep or kind not in kinds:
        raise ValueError(f"'{text}': expected one of {', '.join(k + '=...' for k in kinds)}")
    try:
        if kind in ("drop", "corrupt"):
            rate = float(value)
            if not 0.0 <= rate <= 1.0:
                raise ValueError
            setattr(faults, f"{kind}_rate", rate)
        elif kind == "stall":
            length, _, start = value.partition("@")
            faults.stall_s, faults.stall_at_s = float(length), float(start or 0.0)
        elif kind == "disconnect":
            faults.disconnect_after_s = float(value)
        elif kind == "refuse-pwm":
            faults.refuse_pwm = int(value)
            if not 1 <= faults.refuse_pwm <= 255:
                raise ValueError
        else:
            faults.seed = int(value)
    except ValueError:
        hint = {"drop": "a probability 0..1", "corrupt": "a probability 0..1", "stall": "SECONDS[@START_S]",
                "disconnect": "seconds after start", "seed": "an integer", "refuse-pwm": "a status 1..255"}[kind]
        raise ValueError(f"'{text}': {kind} takes {hint}") from None
    return faults
