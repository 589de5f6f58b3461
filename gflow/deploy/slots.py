"""The literal writer of the deployed model: every parameter-dependent number a slot of gf_param.

A block's kernel writes its values with `w.lit(v)` and `w.poly(terms)` (gflow.codegen.literals);
here each finite number becomes `LA[k]` (the emitted C defines LA as gf_param), remembered with
the block that wrote it. The layout of the slots depends on the statements only, so a changed
parameter (a `--set pid.kp=8` on the running board) is the same statements written again and a
write of the slots whose values changed. Coefficients exactly 0 are left out of sums (they are
structure: a parameter that makes one nonzero needs a rebuild, which retune says), and so are
coefficients of exactly +-1 that are no parameter's value (a sum's signs, an integrator's 1);
every other number is a slot, a gain of 1 included.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from ..codegen.form import TABLE, NotScalar
from ..codegen.literals import FloatLiterals, _scalar, float_text


@dataclass(frozen=True)
class Slot:
    """One tunable number: its place, its value, the block that wrote it and what it is."""

    index: int
    value: float
    block: str
    what: str  # a parameter's name where the value is one of the block's, else how it was derived


class SlotLiterals(FloatLiterals):
    """Writes each finite number as LA[k] into slots; `owner` is the block being written."""

    def __init__(self):
        self.slots: list[Slot] = []
        self.owner = ""
        self.named: dict[float, list[str]] = {}
        self.derived = "derived"

    def begin(self, block: str, params: dict, derived: str = "derived") -> None:
        """The next numbers are block's; params its declared values (to name a slot by its parameter)."""
        self.owner, self.derived = block, derived
        self.named = {}  # value -> the names of the parameters that have it, in declaration order
        for k, v in params.items():
            if _scalar(v) and not isinstance(v, bool) and math.isfinite(float(v)) and float(v) != 0.0:
                self.named.setdefault(float(v), []).append(k)  # (0 is every absent term's value: not a name)

    def lit(self, v) -> str:
        if not _scalar(v):
            raise NotScalar(repr(v))
        f = float(v)
        if not math.isfinite(f):  # an absent limit, say: structure, not a value
            return float_text(f)
        k = len(self.slots)
        names = self.named.get(f)  # the first parameter of this value not yet named (step: final, t_step, initial)
        self.slots.append(Slot(k, f, self.owner, names.pop(0) if names else self.derived))
        return f"{TABLE}[{k}]"

    def is_one(self, v, sign: float = 1.0) -> bool:
        """v is exactly sign and no parameter of the block has that value: a structural sign (a sum's
        +-1, an integrator's 1), not a number to tune; a gain of 1 stays a slot."""
        return _scalar(v) and float(v) == sign and float(v) not in self.named

    def poly(self, terms) -> str:
        out = ""
        for c, name in terms:
            if self.is_zero(c):
                continue
            if self.is_one(c) or self.is_one(c, -1.0):
                term, sign = name, "+" if float(c) > 0 else "-"
            else:
                term, sign = f"{self.lit(c)} * {name}", "+"
            out = (f"-{term}" if sign == "-" else term) if not out else f"{out} {sign} {term}"
        return out or "0.0"
