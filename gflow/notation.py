"""How a person writes a block's numbers on a drawing: values, polynomials, factored roots, limits, and the rows an Icon holds.

    num(-0.000123)               -> '−1.23·10⁻⁴'
    poly([1, 8.1, 5994])         -> 's² + 8.1 s + 5994'
    factors([-180, -4+77j, -4-77j]) -> '(s + 180)(s² + 8 s + 5945)'
    limits(-12, 12)              -> '±12'
    frac(poly(num), poly(den)), text('kp 6.55')   the two kinds of row (gflow.block.Icon)

Pure string functions (numpy only), so a block's `icon` can use them without the drawing code.
"""

from __future__ import annotations

import numpy as np

SUPERSCRIPT = str.maketrans("0123456789-", "⁰¹²³⁴⁵⁶⁷⁸⁹⁻")
MINUS = "−"
REAL_RTOL = 1e-12       # a root whose imaginary part is this small (relative) is real
CONJUGATE_RTOL = 1e-9   # two roots this near conjugates are a pair


def text(s: str, bold: bool = False) -> tuple:
    """A row of text."""
    return ("text", s, bold)


def frac(numerator: str, denominator: str) -> tuple:
    """A row that is a fraction: numerator over a bar over denominator."""
    return ("frac", numerator, denominator)


def num(v: float) -> str:
    """A parameter value as a person writes it: 4 significant digits, a real minus sign."""
    if v == 0:
        return "0"
    a = abs(v)
    txt = f"{v:.4g}" if 1e-3 <= a < 1e5 else f"{v:.3g}"
    if "e" in txt:
        m, e = txt.split("e")
        txt = f"{m}·10{str(int(e)).translate(SUPERSCRIPT)}"
    return txt.replace("-", MINUS)


def poly(c, var: str = "s") -> str:
    """A polynomial from its coefficients in descending powers of var."""
    c = np.trim_zeros(np.atleast_1d(np.asarray(c, dtype=float)), "f")
    if c.size == 0:
        return "0"
    n = len(c) - 1
    parts = []
    for k, a in enumerate(c):
        if a == 0:
            continue
        p = n - k
        v = "" if p == 0 else var if p == 1 else var + str(p).translate(SUPERSCRIPT)
        coef = num(abs(a))
        body = v if (coef == "1" and v) else f"{coef}{' ' if v else ''}{v}"
        parts.append((a < 0, body))
    out = (MINUS if parts[0][0] else "") + parts[0][1]
    for neg, body in parts[1:]:
        out += f" {MINUS if neg else '+'} {body}"
    return out


def factors(roots, var: str = "s") -> str:
    """prod (var - r) with conjugate pairs as quadratics, e.g. (s + 2)(s² + 8.1 s + 5994)."""
    roots = [complex(r) for r in np.atleast_1d(roots)]
    out = []
    used = [False] * len(roots)
    for i, r in enumerate(roots):
        if used[i]:
            continue
        used[i] = True
        if abs(r.imag) < REAL_RTOL * max(1.0, abs(r)):
            out.append(var if r.real == 0 else f"({var} {'+' if r.real < 0 else MINUS} {num(abs(r.real))})")
            continue
        for j in range(i + 1, len(roots)):
            if not used[j] and abs(roots[j] - r.conjugate()) < CONJUGATE_RTOL * max(1.0, abs(r)):
                used[j] = True
                break
        out.append(f"({poly([1.0, -2 * r.real, abs(r) ** 2], var)})")
    return "".join(out) or "1"


def limits(lo, hi) -> str:
    """'±12', '[0, 5]', '[−∞, 3]'; '' when both are None (no limit)."""
    if lo is None and hi is None:
        return ""
    if lo is not None and hi is not None and lo == -hi:
        return f"±{num(hi)}"
    return f"[{num(lo) if lo is not None else MINUS + '∞'}, {num(hi) if hi is not None else '∞'}]"
