"""Logic: comparisons, boolean operators and the switch that routes one of two signals by a third.

Booleans are numbers, as in Simulink and LabVIEW's simulation diagrams: a comparison or a
logical operator outputs 1.0 (true) or 0.0 (false), and an input counts as true when it is
not 0. A NaN input compares false (an IEEE comparison) and counts as true (it is not 0).
The outputs jump when their inputs cross: an adaptive solver finds such instants by
rejecting steps, so for crisp switching on a signal that moves slowly, cap max_step.
"""

from __future__ import annotations

import numpy as np

from gflow.block import Block, Param, Port
from gflow.kernel import Kernel, KernelMethods
from gflow.params import INT, MAX_PORTS, OPT_FLOAT, STR

OPERATORS = {"<": np.less, "<=": np.less_equal, ">": np.greater, ">=": np.greater_equal,
             "==": np.equal, "!=": np.not_equal}
FUNCTIONS = ("and", "or", "xor", "nand", "nor", "not")


class Relational(KernelMethods, Block):
    """Compares two signals, or one with a constant: y = 1 when u1 OP u2 (or u1 OP value) holds, else 0.

    OP is one of <, <=, >, >=, ==, != (`operator`). With `value` given the block has one input
    and compares it with that constant (Simulink's Compare To Constant).
    """

    type_name = "relational"
    inputs = (Port("u1", doc="the left operand"), Port("u2", doc="the right operand (units of u1)"))
    outputs = (Port("y", doc="1 when the comparison holds, 0 otherwise (no unit)"),)
    params = (
        Param("operator", STR, default=">=", choices=tuple(OPERATORS), doc="the comparison: u1 OP u2"),
        Param("value", OPT_FLOAT, default=None, doc="a constant right operand; none: the input u2"),
    )

    ONE_INPUT = (Port("u1", doc="the signal compared with value"),)

    def switches(self, p):
        return True  # 0 or 1

    def input_ports(self, p):
        return self.ONE_INPUT if p.value is not None else self.inputs

    def arithmetic(self, p, w):
        right = "u1" if p.value is None else w.lit(p.value)
        return Kernel(output=(f"y0 = 1.0 if u0 {p.operator} {right} else 0.0",))


class Logic(KernelMethods, Block):
    """A logical operator on n inputs, each true when not 0: and, or, xor (true for an odd count), nand, nor, not.

    y is 1.0 (true) or 0.0. `not` takes one input; the others take `n` (default 2).
    """

    type_name = "logic"
    inputs = tuple(Port(f"u{i + 1}", doc=f"operand {i + 1}, true when not 0") for i in range(2))
    outputs = (Port("y", doc="1 when the operator's result is true, 0 otherwise (no unit)"),)
    params = (
        Param("function", STR, default="and", choices=FUNCTIONS, doc="the operator"),
        Param("n", INT, default=2, ge=1, le=MAX_PORTS, doc="number of inputs (not: 1)"),
    )

    def switches(self, p):
        return True

    def validate(self, p):
        if p.function == "not" and p.n != 1:
            yield "n", f"'not' takes one input, not {p.n}", "remove n (or give n: 1)"

    def input_ports(self, p):
        n = 1 if p.function == "not" else p.n
        return tuple(Port(f"u{i + 1}", doc=f"operand {i + 1}, true when not 0") for i in range(n))

    def arithmetic(self, p, w):
        terms = [f"(u{i} != 0.0)" for i in range(1 if p.function == "not" else p.n)]
        f = p.function
        if f == "not":
            expr = f"not {terms[0]}"
        elif f in ("and", "nand", "or", "nor"):
            expr = (" and " if f in ("and", "nand") else " or ").join(terms)
            expr = f"not ({expr})" if f in ("nand", "nor") else expr
        else:  # xor: an odd number of true inputs, one exclusive or (!=) after another
            expr = terms[0]
            for term in terms[1:]:
                expr = f"({expr} != {term})"
        return Kernel(output=(f"y0 = 1.0 if {expr} else 0.0",))


CRITERIA = (">=", ">", "!=0")


class Switch(KernelMethods, Block):
    """Passes u_true while the control meets the criterion, u_false otherwise (Simulink's Switch).

    criterion `>=` (default): control >= threshold; `>`: control > threshold; `!=0`: control is not 0
    (threshold unused). The output jumps between the two inputs when the control crosses.
    """

    type_name = "switch"
    inputs = (Port("u_true", doc="passed while the criterion holds"),
              Port("control", doc="the signal the criterion looks at"),
              Port("u_false", doc="passed otherwise (units of u_true)"))
    outputs = (Port("y", doc="u_true or u_false"),)
    params = (
        Param("criterion", STR, default=">=", choices=CRITERIA, doc="when u_true is passed"),
        Param("threshold", OPT_FLOAT, default=0.0, doc="what the control is compared with (>= and >)"),
    )

    def switches(self, p):
        return True  # the output jumps from one input to the other

    def validate(self, p):
        if p.criterion != "!=0" and p.threshold is None:
            yield "threshold", f"criterion {p.criterion} needs a threshold", "give threshold (e.g. 0)"

    def arithmetic(self, p, w):
        cond = "u1 != 0.0" if p.criterion == "!=0" else f"u1 {p.criterion} {w.lit(p.threshold)}"

        return Kernel(output=(f"y0 = u0 if {cond} else u2",))
