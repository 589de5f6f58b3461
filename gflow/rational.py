"""A safe parser of transfer functions written as text: rational functions of s, and complex poles (never eval)."""

from __future__ import annotations

import re

import numpy as np

from .errors import UsageError

_TOKEN = re.compile(r"\s*(?:(?P<num>(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?)|(?P<var>[a-zA-Z_]\w*)|(?P<op>\*\*|[-+*/^()]))")


class _Rational:
    """num/den as coefficient arrays, descending powers."""

    def __init__(self, num, den=(1.0,)):
        self.num = np.atleast_1d(np.asarray(num, dtype=float))
        self.den = np.atleast_1d(np.asarray(den, dtype=float))

    def __add__(self, o):
        return _Rational(np.polyadd(np.polymul(self.num, o.den), np.polymul(o.num, self.den)),
                         np.polymul(self.den, o.den))

    def __neg__(self):
        return _Rational(-self.num, self.den)

    def __sub__(self, o):
        return self + (-o)

    def __mul__(self, o):
        return _Rational(np.polymul(self.num, o.num), np.polymul(self.den, o.den))

    def __truediv__(self, o):
        if not np.any(o.num):
            raise ZeroDivisionError
        return _Rational(np.polymul(self.num, o.den), np.polymul(self.den, o.num))

    def power(self, k: int):
        out = _Rational([1.0])
        base = self if k >= 0 else _Rational([1.0]) / self
        for _ in range(abs(k)):
            out = out * base
        return out


class _Parser:
    def __init__(self, text: str, var: str):
        self.text, self.var = text, var
        self.tokens: list[tuple[str, str, int]] = []
        pos = 0
        while pos < len(text):
            if text[pos:].strip() == "":
                break
            m = _TOKEN.match(text, pos)
            if not m:
                self.fail(pos, "unexpected character")
            kind = m.lastgroup
            self.tokens.append((kind, m.group(kind), m.start(kind)))
            pos = m.end()
        self.k = 0

    def fail(self, pos: int, what: str):
        raise UsageError(f"cannot read '{self.text}': {what} at column {pos + 1}\n  {self.text}\n  {' ' * pos}^\n"
                         f"  write a ratio of polynomials in {self.var}, e.g. 337.5/({self.var}^2+8.1{self.var}+5994) "
                         f"or ({self.var}+1)/({self.var}*({self.var}+2))")

    def peek(self):
        return self.tokens[self.k] if self.k < len(self.tokens) else ("end", "", len(self.text))

    def take(self, value=None):
        tok = self.peek()
        if value is not None and tok[1] != value:
            self.fail(tok[2], f"expected '{value}'" + (f", found '{tok[1]}'" if tok[1] else ""))
        self.k += 1
        return tok

    def parse(self) -> _Rational:
        if not self.tokens:
            self.fail(0, "nothing to read")
        r = self.expr()
        tok = self.peek()
        if tok[0] != "end":
            self.fail(tok[2], f"unexpected '{tok[1]}'")
        return r

    def expr(self):
        r = self.term()
        while self.peek()[1] in ("+", "-"):
            op = self.take()[1]
            t = self.term()
            r = r + t if op == "+" else r - t
        return r

    def term(self):
        r = self.unary()
        while True:
            kind, val, pos = self.peek()
            if val in ("*", "/"):
                self.take()
                f = self.unary()
                if val == "*":
                    r = r * f
                else:
                    try:
                        r = r / f
                    except ZeroDivisionError:
                        self.fail(pos, "division by zero")
            elif kind in ("num", "var") or val == "(":  # implicit product: 8.1s, s(s+2), (s+1)(s+2)
                r = r * self.power()
            else:
                return r

    def unary(self):
        if self.peek()[1] in ("+", "-"):
            op = self.take()[1]
            f = self.unary()
            return -f if op == "-" else f
        return self.power()

    def power(self):
        base = self.atom()
        if self.peek()[1] in ("^", "**"):
            self.take()
            sign = 1
            if self.peek()[1] == "-":
                self.take()
                sign = -1
            kind, val, pos = self.take()
            if kind != "num" or not re.fullmatch(r"\d+", val):
                self.fail(pos, "a power must be a whole number")
            return base.power(sign * int(val))
        return base

    def atom(self):
        kind, val, pos = self.take()
        if kind == "num":
            return _Rational([float(val)])
        if kind == "var":
            if val != self.var:
                self.fail(pos, f"unknown name '{val}' (the variable is {self.var})")
            return _Rational([1.0, 0.0])
        if val == "(":
            r = self.expr()
            self.take(")")
            return r
        self.fail(pos, "expected a number, " + self.var + " or '('" + (f", found '{val}'" if val else ""))


def parse_rational(text: str, var: str = "s") -> tuple[np.ndarray, np.ndarray]:
    """(num, den), descending powers, den monic, from text such as '337.5/(s^2+8.1s+5994)'; never eval."""
    r = _Parser(text, var).parse()
    num, den = np.trim_zeros(r.num, "f"), np.trim_zeros(r.den, "f")
    if num.size == 0:
        num = np.zeros(1)
    lead = den[0]
    return num / lead, den / lead


def parse_complex(text: str) -> complex:
    """'-200+450j', '-200+-450j', '-200±450j' or '-200+450i' -> complex (the + sign of a pair)."""
    t = text.strip().replace(" ", "").replace("±", "+").replace("+-", "+").replace("i", "j")
    try:
        return complex(t)
    except ValueError:
        raise UsageError(f"cannot read the pole '{text}': write it like -200+450j") from None

