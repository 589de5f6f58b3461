"""Math: memoryless arithmetic on signals (gain, sum, product, abs, min/max, sign, bias, functions)."""

from __future__ import annotations

import numpy as np

from gflow.block import Block, Icon, Param, Port
from gflow.kernel import Kernel, KernelMethods, LinearKernel
from gflow.notation import num, text
from gflow.params import FLOAT, INT, MAX_PORTS, STR, VECTOR


def _numbered_inputs(docs) -> tuple[Port, ...]:
    """Ports u1..un, one per doc."""
    return tuple(Port(f"u{i + 1}", doc=d) for i, d in enumerate(docs))


def _sum_inputs(signs: str) -> tuple[Port, ...]:
    return _numbered_inputs(f"term {i + 1}, {'added' if c == '+' else 'subtracted'}"
                            for i, c in enumerate(signs))


def _product_inputs(ops: str) -> tuple[Port, ...]:
    return _numbered_inputs(f"input {i + 1}, {'a factor (*)' if c == '*' else 'a divisor (/)'}"
                            for i, c in enumerate(ops))


def _min_max_inputs(n: int) -> tuple[Port, ...]:
    return _numbered_inputs(f"candidate {i + 1}" for i in range(n))


class Gain(LinearKernel, Block):
    """Multiplies its input by a constant: y = k u."""

    type_name = "gain"
    inputs = (Port("u", doc="the signal to scale"),)
    outputs = (Port("y", doc="the scaled signal k u"),)
    params = (Param("k", FLOAT, doc="the gain: output units per input unit"),)
    linear = True

    def output(self, t, x, u, p):
        return p.k * u[0]

    def linearize(self, p):
        return np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), np.array([[p.k]])

    def icon(self, p):
        return Icon((text(num(p.k), True),), shape="triangle")


class Sum(LinearKernel, Block):
    """Adds and subtracts its inputs, one sign per input: signs "+-" gives y = u1 - u2, "+-+" y = u1 - u2 + u3."""

    type_name = "sum"
    inputs = _sum_inputs("++")
    outputs = (Port("y", doc="the signed sum of the terms (which share one unit)"),)
    params = (Param("signs", STR, default="++", pattern=r"[+-]+",
                    doc="one + or - per input, in order; the number of signs is the number of inputs"),)
    linear = True

    def validate(self, p):
        if len(p.signs) > MAX_PORTS:
            yield "signs", f"{len(p.signs)} signs: a sum takes at most {MAX_PORTS} inputs", "add the terms in several sums"

    def input_ports(self, p):
        return _sum_inputs(p.signs)

    def prepare(self, p):
        p.plus = [i for i, c in enumerate(p.signs) if c == "+"]
        p.minus = [i for i, c in enumerate(p.signs) if c == "-"]
        p.two = p.signs if len(p.signs) == 2 else ""
        return p

    def output(self, t, x, u, p):
        # the common two-input cases without a loop: this runs in every solver stage
        if p.two == "+-":
            return u[0] - u[1]
        if p.two == "++":
            return u[0] + u[1]
        y = 0.0
        for i in p.plus:
            y = y + u[i]
        for i in p.minus:
            y = y - u[i]
        return y

    def linearize(self, p):
        n = len(p.signs)
        d = np.array([[1.0 if c == "+" else -1.0 for c in p.signs]])
        return np.zeros((0, 0)), np.zeros((0, n)), np.zeros((1, 0)), d

    def icon(self, p):
        return Icon(shape="junction", signs=p.signs)

    def input_signs(self, p):
        return tuple(1 if c == "+" else -1 for c in p.signs)


class Product(KernelMethods, Block):
    """Multiplies and divides its inputs, one operator per input: ops "*/" gives y = u1 / u2, "**/" y = u1 u2 / u3.

    Division by zero gives +-Inf (0/0 gives NaN), as in IEEE arithmetic; when such a value
    reaches a state the run stops with an error naming this block. A leading '/' divides
    1 by that input ("/" alone is the reciprocal 1/u1).
    """

    type_name = "product"
    inputs = _product_inputs("**")
    outputs = (Port("y", doc="the product of the factors divided by the product of the divisors"),)
    params = (Param("ops", STR, default="**", pattern=r"[*/]+",
                    doc="one * (multiply) or / (divide) per input, in order; their number is the number of inputs"),)

    def validate(self, p):
        if len(p.ops) > MAX_PORTS:
            yield "ops", f"{len(p.ops)} ops: a product takes at most {MAX_PORTS} inputs", "multiply in several products"

    def input_ports(self, p):
        return _product_inputs(p.ops)

    def prepare(self, p):
        p.mul = [i for i, c in enumerate(p.ops) if c == "*"]
        p.div = [i for i, c in enumerate(p.ops) if c == "/"]
        return p

    def output(self, t, x, u, p):
        if not p.div:
            return super().output(t, x, u, p)  # the arithmetic's numpy rendering
        num = 1.0
        for i in p.mul:
            num = num * u[i]
        den = 1.0
        for i in p.div:
            den = den * u[i]
        with np.errstate(divide="ignore", invalid="ignore"):  # IEEE results; the engine reports Inf/NaN
            return np.divide(num, den)

    def arithmetic(self, p, w):
        if p.div:  # a float division by zero raises where numpy gives Inf: output divides
            return None
        return Kernel(output=("y0 = " + " * ".join(f"u{i}" for i in p.mul),))

    def icon(self, p):
        words = [(f"u{k + 1}" if op == "*" else f"1/u{k + 1}") if k == 0 else
                 (f" × u{k + 1}" if op == "*" else f" ÷ u{k + 1}") for k, op in enumerate(p.ops)]
        return Icon((text("".join(words)),))


class Abs(KernelMethods, Block):
    """The absolute value: y = |u|."""

    type_name = "abs"
    inputs = (Port("u", doc="the signal"),)
    outputs = (Port("y", doc="its magnitude |u|, in the units of u"),)

    def arithmetic(self, p, w):
        return Kernel(output=("y0 = abs(u0)",))


class Sign(KernelMethods, Block):
    """The sign of the input: y = -1 for u < 0, 0 for u = 0, +1 for u > 0."""

    type_name = "sign"
    inputs = (Port("u", doc="the signal whose sign is taken"),)
    outputs = (Port("y", doc="-1, 0 or +1 (no unit)"),)

    def switches(self, p):
        return True

    def arithmetic(self, p, w):
        # NaN fails every comparison and comes out as itself, as from np.sign
        return Kernel(output=("y0 = 1.0 if u0 > 0.0 else -1.0 if u0 < 0.0 else 0.0 if u0 == 0.0 else u0",))


class MinMax(KernelMethods, Block):
    """The smallest (function: min) or largest (function: max) of its n inputs, like Simulink's MinMax."""

    type_name = "min_max"
    inputs = _min_max_inputs(2)
    outputs = (Port("y", doc="the smallest (min) or largest (max) candidate (they share one unit)"),)
    params = (
        Param("function", STR, default="min", choices=("min", "max"), doc="which extreme to output"),
        Param("n", INT, default=2, ge=1, le=MAX_PORTS, doc="number of inputs (u1..un)"),
    )

    def input_ports(self, p):
        return _min_max_inputs(p.n)

    def arithmetic(self, p, w):
        # a NaN candidate wins, as with np.minimum/np.maximum
        op = "<=" if p.function == "min" else ">="
        lines = ["y0 = u0"]
        for i in range(1, p.n):
            lines.append(f"y0 = y0 if (y0 {op} u{i} or y0 != y0) else u{i}")
        return Kernel(output=tuple(lines))


class Bias(KernelMethods, Block):
    """Adds a constant: y = u + bias."""

    type_name = "bias"
    inputs = (Port("u", doc="the signal to offset"),)
    outputs = (Port("y", doc="u + bias, in the units of u"),)
    params = (Param("bias", FLOAT, doc="the value added to the input (in the signal's units)"),)

    def arithmetic(self, p, w):
        return Kernel(output=(f"y0 = u0 + {w.lit(p.bias)}",))


def _pow10(v):
    return np.power(10.0, v)


def _reciprocal(v):
    return np.divide(1.0, v)


# The functions `math_function` offers: a closed list of numpy ufuncs (never evaluated text).
FUNCTIONS = {
    "exp": np.exp, "log": np.log, "log10": np.log10, "pow10": _pow10,
    "square": np.square, "sqrt": np.sqrt, "reciprocal": _reciprocal,
    "sin": np.sin, "cos": np.cos, "tan": np.tan,
    "asin": np.arcsin, "acos": np.arccos, "atan": np.arctan,
    "sinh": np.sinh, "cosh": np.cosh, "tanh": np.tanh,
}


class MathFunction(Block):
    """A named function of the input: exp, log, log10, pow10, square, sqrt, reciprocal, or trigonometric.

    log is the natural logarithm, pow10 is 10^u, reciprocal is 1/u; sin, cos, tan take
    radians and asin, acos, atan return radians; sinh, cosh, tanh are hyperbolic. Out of a
    function's domain the result is NaN (sqrt of a negative number, log of a negative
    number) or +-Inf (log 0, 1/0), as in IEEE arithmetic; the run stops with an error when
    such a value reaches a state.
    """

    type_name = "math_function"
    inputs = (Port("u", doc="the argument (radians for sin, cos, tan)"),)
    outputs = (Port("y", doc="the function of u (radians for asin, acos, atan)"),)
    params = (Param("function", STR, choices=tuple(FUNCTIONS), doc="the function to apply"),)

    def prepare(self, p):
        p.f = FUNCTIONS[p.function]
        return p

    def output(self, t, x, u, p):
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            return p.f(u[0])


class Polynomial(KernelMethods, Block):
    """A polynomial of the input, highest power first: coefficients [a, b, c] give y = a u^2 + b u + c."""

    type_name = "polynomial"
    inputs = (Port("u", doc="the polynomial's variable"),)
    outputs = (Port("y", doc="the polynomial's value at u"),)
    params = (Param("coefficients", VECTOR, min_len=1, doc="coefficients, highest power first"),)

    def arithmetic(self, p, w):
        y = "0.0"  # Horner from 0, as np.polyval; coefficients stacked per variant (n, B) give rows of B
        for c in np.asarray(p.coefficients, dtype=float):
            y = f"({y}) * u0 + {w.lit(c)}"
        return Kernel(output=(f"y0 = {y}",))

