"""The C renderer (gflow/codegen/c.py): every construct of the kernel form, compiled with the machine's C
compiler and evaluated, equals the Python-floats evaluation of the same statement bit for bit (random
inputs, infinities, NaN, signed zeros; a NaN's sign and payload aside, which IEEE 754 leaves open and the
compiler may change, writing -a + b as b - a); on float, literals are the floats nearest the doubles and the
arithmetic is float arithmetic (numpy's float32, the reference)."""

from __future__ import annotations

import ctypes
import math
import random
import struct

import numpy as np
import pytest

from gflow.codegen import c, form, python_floats
from gflow.native import build

pytestmark = pytest.mark.skipif(build.compiler() is None, reason="no C compiler on this machine")

N_U, N_M, N_LA = 4, 2, 2
NAMES = {f"u{k}": f"u[{k}]" for k in range(N_U)} | {f"m{k}": f"M[{k}]" for k in range(N_M)}
NAMES |= {"y0": "out[0]"} | {f"w{k}": f"w{k}" for k in range(4)}

# one statement per construct of the form (gflow.codegen.form's docstring), and their nestings
CONSTRUCTS = [
    "y0 = 1.5", "y0 = 3", "y0 = -0.0", "y0 = 0.1", "y0 = 1e-310", "y0 = 1.7976931348623157e308", "y0 = 1e999",
    "y0 = u0", "y0 = t", "y0 = INF", "y0 = NAN", "y0 = -INF", "y0 = LA[0]", "y0 = LA[1] * u0",
    "y0 = u0 + u1", "y0 = u0 - u1", "y0 = u0 * u1", "y0 = u0 / 3", "y0 = u0 / 0.1", "y0 = 1 / 3",
    "y0 = -u0", "y0 = +u0", "y0 = - -u0", "y0 = u0 - u1 - u2", "y0 = u0 - (u1 - u2)", "y0 = u0 * u1 + u2",
    "y0 = u0 + u1 * u2", "y0 = (u0 + u1) * (u2 - u3)", "y0 = 2 * u0 / 7 * u1",
    "y0 = u0 if u0 > u1 else u1", "y0 = u0 if u0 < u1 else u1", "y0 = u0 if u0 >= 0.0 else -u0",
    "y0 = u0 if u0 <= -0.0 else u1", "y0 = 1.0 if u0 == u1 else 0.0", "y0 = 1.0 if u0 != u1 else 0.0",
    "y0 = u0 if m0 else u1", "y0 = (u0 if m1 else -u0) * 2.0",
    "y0 = 1.0 if u0 > 0.0 and u1 > 0.0 else 0.0", "y0 = 1.0 if u0 > 0.0 or u1 > 0.0 else 0.0",
    "y0 = 1.0 if not u0 > 0.0 else 0.0", "y0 = 1.0 if (u0 > 0.0) == (u1 > 0.0) else 0.0",
    "y0 = 1.0 if (u0 > 0.0) != (u1 > 0.0) else 0.0", "y0 = 1.0 if True else 0.0",
    "y0 = 1.0 if u0 > 0 and u1 > 0 and u2 > 0 or not u3 < 1 else 0.0",
    "y0 = -1.0 if u0 < -1.0 else 1.0 if u0 > 1.0 else u0", "y0 = LA[0] if u0 < LA[0] else LA[1] if u0 > LA[1] else u0",
    "y0 = sin(u0)", "y0 = cos(u0)", "y0 = abs(u0)", "y0 = sin(u0 * 2.0) + cos(t) * abs(u1 - u2)",
    "y0 = u0 * INF", "y0 = u0 - NAN", "y0 = 0.0 * u0", "y0 = u0 * -0.0", "y0 = u0 + -0.0", "y0 = -0.0 - u0",
    "y0 = floor(u0)", "y0 = floor(u0 * 0.5 + 0.5) - u1", "y0 = floor(-u0)",
    "y0 = interp(u0, (-1.0, 0.0, 2.5), (3.0, -1.0, 0.5))", "y0 = interp(u0 * 2.0, (0.0, 1.0), (-0.0, 7.0)) + u1",
    "y0 = interp(u0, (-2, -1.5, 0, 1e-3, 4), (0.1, 0.2, 0.3, -0.4, 9)) * interp(u1, (0.0, 1.0), (1.0, 0.0))",
]
VALUES = [0.0, -0.0, 1.0, -1.0, 0.5, 2.0, math.inf, -math.inf, math.nan, 1e308, -1e308, 5e-324, 1e-310, 3.0]


def _random_number(rng: random.Random, depth: int) -> str:
    if depth <= 0 or rng.random() < 0.25:
        return rng.choice([f"u{rng.randrange(N_U)}", "t", repr(rng.choice([0.1, 2.0, 3, 1e-3, 7.5])),
                           f"LA[{rng.randrange(N_LA)}]", "INF", "NAN", "-0.0"])
    k = rng.randrange(8)
    a, b = _random_number(rng, depth - 1), _random_number(rng, depth - 1)
    if k < 3:
        return f"({a} {'+-*'[k]} {b})"
    if k == 3:
        return f"({a} / {rng.choice(['3', '0.1', '1e-300'])})"
    if k == 4:
        return f"(-{a})"
    if k == 5:
        return f"({a} if {_random_truth(rng, depth - 1)} else {b})"
    if k == 6:
        return f"({a} if m{rng.randrange(N_M)} else {b})"
    if rng.random() < 0.2:
        return f"interp({a}, (-1.0, 0.5, 2.0), (0.25, -3.0, 1.5))"
    return f"{rng.choice(['sin', 'cos', 'abs', 'floor'])}({a})"


def _random_truth(rng: random.Random, depth: int) -> str:
    k = rng.randrange(5) if depth > 0 else 0
    if k <= 1:
        op = rng.choice(["<", "<=", ">", ">=", "==", "!="])
        return f"({_random_number(rng, depth - 1)} {op} {_random_number(rng, depth - 1)})"
    a, b = _random_truth(rng, depth - 1), _random_truth(rng, depth - 1)
    return [f"({a} and {b})", f"({a} or {b})", f"(not {a})", f"({a} != {b})", f"({a} == {b})"][k - 2]


def _random_statements(n: int, seed: int) -> list[str]:
    rng = random.Random(seed)
    return [f"y0 = {_random_number(rng, 4)}" for _ in range(n)]


def _library(statements: list[str], real: str):
    """The statements as C functions f<k>(t, u, M, LA, out), compiled and loaded."""
    src = [c.prelude(real)]
    for k, line in enumerate(statements):
        src.append(f"void f{k}({real} t, const {real} *u, const {real} *M, const {real} *LA, {real} *out) "
                   f"{{ {c.render(line, NAMES, real)} }}\n")
    lib = build.load("".join(src))
    ptr = ctypes.POINTER(ctypes.c_double if real == "double" else ctypes.c_float)
    scalar = ctypes.c_double if real == "double" else ctypes.c_float
    fns = []
    for k in range(len(statements)):
        f = getattr(lib, f"f{k}")
        f.argtypes, f.restype = [scalar, ptr, ptr, ptr, ptr], None
        fns.append(f)
    return fns


def _call(f, real: str, t, u, M, LA) -> float:
    ty = ctypes.c_double if real == "double" else ctypes.c_float
    out = (ty * 1)()
    f(t, (ty * N_U)(*u), (ty * N_M)(*M), (ty * N_LA)(*LA), out)
    return out[0]


def _total(fn):
    """math.sin/cos, with C's NaN where Python raises (an infinite argument: the one partial construct)."""
    return lambda v: math.nan if math.isinf(v) else fn(v)


def _python(line: str, t, u, M, LA) -> float:
    ns = dict(python_floats.NAMESPACE, t=t, u=list(u), M=list(M), LA=list(LA), out=[None],
              sin=_total(math.sin), cos=_total(math.cos))
    exec(python_floats.render(line, NAMES), ns)
    return float(ns["out"][0])


def _bits(v: float) -> bytes:
    return struct.pack("<d", v)


def _points(rng: random.Random, n: int):
    for _ in range(n):
        pick = lambda: rng.choice(VALUES) if rng.random() < 0.4 else rng.gauss(0.0, 3.0)  # noqa: E731
        yield (pick(), [pick() for _ in range(N_U)], [rng.choice([0.0, 1.0, -0.0, math.nan, 2.0]) for _ in range(N_M)],
               [pick() for _ in range(N_LA)])


def _same(a: float, b: float) -> bool:
    return _bits(a) == _bits(b)


@pytest.mark.parametrize("which", ["constructs", "random"])
def test_c_on_double_equals_python_floats_bit_for_bit(which):
    statements = CONSTRUCTS if which == "constructs" else _random_statements(300, 3)
    for line in statements:
        form.parse(line)  # the cases are in the form
    fns = _library(statements, "double")
    rng = random.Random(7)
    points = list(_points(rng, 60))
    for line, f in zip(statements, fns):
        for t, u, M, LA in points:
            want, got = _python(line, t, u, M, LA), _call(f, "double", t, u, M, LA)
            ok = _same(want, got) or (math.isnan(want) and math.isnan(got))
            assert ok, f"{line!r} at t={t}, u={u}, M={M}, LA={LA}: Python {want!r}, C {got!r}"


def _float32(v: float) -> float:
    return struct.unpack("f", struct.pack("f", v))[0]


def test_float_literals_round_to_the_nearest_float():
    """Each literal on float reads back (in C) as numpy's float32 of the double; beyond the float range it is
    an infinity, below it a subnormal or a signed zero."""
    rng = np.random.default_rng(5)
    doubles = [0.1, 1 / 3, 2.0 / 3.0, 1e-3, 3.4028234663852886e38, 3.4028235677973366e38, 1e39, -1e39, 1e-46,
               -1e-46, 1.4e-45, 1e-40, -0.0, 0.0, 16777217.0, 1.0000000596046448, 7.0]
    doubles += [float(v) for v in rng.standard_normal(200) * 10.0 ** rng.integers(-40, 40, 200)]
    body = ", ".join(c.literal(v, "float") for v in doubles)
    lib = build.load(c.prelude("float") + f"const float vals[{len(doubles)}] = {{{body}}};\n")
    got = (ctypes.c_float * len(doubles)).in_dll(lib, "vals")
    with np.errstate(over="ignore"):
        want = np.asarray(doubles).astype(np.float32)
    for d, g, w in zip(doubles, got, want):
        assert _bits(g) == _bits(float(w)), f"{d!r}: C float literal {c.literal(d, 'float')} reads {g!r}, " \
                                            f"the nearest float is {float(w)!r}"
    assert c.literal(0.1, "float") == "0.1f" and c.literal(1e39, "float") == "GF_INF"
    assert "f" not in c.literal(0.1) and c.literal(0.1) == "0.1"


def test_float_arithmetic_is_float32_arithmetic():
    """On float, the statement computes in float (numpy's float32 of each input, literal and result)."""
    statements = [s for s in CONSTRUCTS if not any(f in s for f in ("sin", "cos"))]
    fns = _library(statements, "float")
    rng = random.Random(11)
    for line, f in zip(statements, fns):
        for t, u, M, LA in _points(rng, 30):
            t, u, M, LA = _float32(t), [_float32(v) for v in u], [_float32(v) for v in M], [_float32(v) for v in LA]
            ns = dict(python_floats.NAMESPACE, t=np.float32(t), u=[np.float32(v) for v in u],
                      M=[np.float32(v) for v in M], LA=[np.float32(v) for v in LA], out=[None], abs=np.abs,
                      INF=np.float32(np.inf), NAN=np.float32(np.nan))
            with np.errstate(all="ignore"):
                exec(python_floats.render(line, NAMES), ns)
            with np.errstate(over="ignore"):
                want = float(np.float32(ns["out"][0]))
            got = _call(f, "float", t, u, M, LA)
            assert _same(want, got) or (math.isnan(want) and math.isnan(got)), \
                f"{line!r} on float at u={u}, M={M}: float32 {want!r}, C {got!r}"


def test_render_writes_names_and_refuses_what_it_lacks():
    names = {"u0": "s4", "u1": "s5", "w0": "w3_0", "m0": "M[2]"}
    assert c.render("w0 = u1 if u0 > 1.0 else -2", names) == "w3_0 = ((s4 > 1.0) ? s5 : (-2.0));"
    assert c.render("w0 = u0 if m0 else u1", names) == "w3_0 = ((M[2] != 0.0) ? s4 : s5);"
    assert "sinf(" in c.render("w0 = sin(u0)", names, "float") and "fabs(" in c.render("w0 = abs(u0)", names)
    with pytest.raises(ValueError, match="'x0'"):
        c.render("w0 = x0", names)
    with pytest.raises(form.FormError):
        c.render("w0 = u0 ** 2", names)
    with pytest.raises(ValueError, match="real"):
        c.render("w0 = u0", names, "long double")
