"""A block's output, derivative, modes and update methods, made from the numpy rendering of its kernel.

`methods(kernel, n_in, n_x, n_out, table)` compiles the functions of (t, x, u[, m]) from the
kernel's statements (gflow.codegen.numpy), with the writer's table as LA: they run one point
(floats), a batch of variants (rows of arrays, per-variant parameters in LA) or vector signals
with the arithmetic the single run's float code runs. The update (a block with discrete state)
runs the output statements, then the update statements (which may read the output's
temporaries), and returns the next state zn<k> as an array like x. gflow.kernel.KernelMethods
gives a block these as its methods; they are compiled once per prepared parameters.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Callable

import numpy as np

from . import numpy as numpy_renderer
from .form import Kernel, names_read

_FILE = "<gflow block: "
_BARE = re.compile(r"y\d+ = x\d+")


@dataclass(frozen=True)
class Methods:
    """The derived methods of one block with one set of parameters."""

    output: Callable            # (t, x, u) -> y, or a tuple of one value per output
    derivative: Callable | None  # (t, x, u, m) -> dx (m None: the modes decided at this point)
    modes: Callable | None      # (t, x, u) -> tuple of mode values
    source: str
    update: Callable | None = None  # (t, x, u) -> the next discrete state (an array like x)


def _unpack(prefix: str, count: int, arg: str, lines) -> list[str]:
    """`u0, u1, = u` when the lines read any of them (an input not read may be None)."""
    used = names_read(lines)
    if not any(f"{prefix}{k}" in used for k in range(count)):
        return []
    return ["".join(f"{prefix}{k}, " for k in range(count)) + f"= {arg}"]


def _may_alias(lines) -> bool:
    """Whether an output may be a state's row itself (`y0 = x0`, or a conditional kept as it stands)."""
    return any(_BARE.fullmatch(line) or " if " in numpy_renderer.rewrite(line) for line in lines)


def _body(lines) -> list[str]:
    return [numpy_renderer.rewrite(line) for line in lines]


def methods(kernel: Kernel, name: str, n_in: int, n_x: int, n_out: int, n_m: int, table: list) -> Methods:
    """Compile the kernel's numpy rendering into a block's methods (name: for tracebacks)."""
    src: list[str] = []
    out = list(kernel.output)
    src.append("def output(t, x, u):")
    # a discrete state is updated in place after the output is held: y0 = x0 must not be a view of it
    xs = "array(x, dtype=float)" if kernel.update and _may_alias(out) else "x"
    src += ["    " + s for s in _unpack("u", n_in, "u", out) + _unpack("x", n_x, xs, out) + _body(out)]
    ys = "".join(f"y{k}, " for k in range(n_out))
    src.append(f"    return {'y0' if n_out == 1 else '(' + ys + ')'}")
    if kernel.derivative:
        der, mod = list(kernel.derivative), list(kernel.modes)
        src.append("def derivative(t, x, u, m=None):")
        every = der + mod
        src += ["    " + s for s in _unpack("u", n_in, "u", every) + _unpack("x", n_x, "x", every)]
        if n_m:
            src.append("    if m is None:")
            src += ["        " + s for s in _body(mod)]
            src.append("        " + "".join(f"m{k}, " for k in range(n_m)) + "= " + "".join(f"nm{k}, " for k in range(n_m)))
            src.append("    else:")
            src.append("        " + "".join(f"m{k}, " for k in range(n_m)) + "= m")
        src += ["    " + s for s in _body(der)]
        src.append("    dx = empty_like(x)")
        src += [f"    dx[{k}] = dx{k}" for k in range(n_x)]
        src.append("    return dx")
    if kernel.modes:
        mod = list(kernel.modes)
        src.append("def modes(t, x, u):")
        src += ["    " + s for s in _unpack("u", n_in, "u", mod) + _unpack("x", n_x, "x", mod) + _body(mod)]
        src.append("    return (" + "".join(f"nm{k}, " for k in range(n_m)) + ")")
    if kernel.update:
        every = out + list(kernel.update)
        src.append("def update(t, x, u):")
        src += ["    " + s for s in _unpack("u", n_in, "u", every) + _unpack("x", n_x, "x", every) + _body(every)]
        src.append("    z = empty_like(x)")
        src += [f"    z[{k}] = zn{k}" for k in range(n_x)]
        src.append("    return z")
    code = "\n".join(src) + "\n"
    ns = {**numpy_renderer.NAMESPACE, "empty_like": _empty_like, "array": np.array, "LA": table}
    exec(compile(code, f"{_FILE}{name}>", "exec"), ns)
    return Methods(ns["output"], ns.get("derivative"), ns.get("modes"), code, ns.get("update"))


def _empty_like(x):
    return np.empty_like(x, dtype=float)
