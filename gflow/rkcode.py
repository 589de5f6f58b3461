"""Generated step code: one explicit Runge-Kutta step of a tableau as straight-line Python, on arrays or on floats."""

from __future__ import annotations


def stepper_source(tab) -> str:
    """The code of one step of tab (a ButcherTableau) with its coefficients folded in (non-zero ones only)."""
    def combo(coefs):
        return " + ".join(f"k{j + 1} * (h * {w!r})" for j, w in coefs)
    lines = ["def step(f, t, x, h, k1, t_cap):"]
    xi = "x"
    for i, (ci, coefs) in enumerate(tab.rows, start=2):
        xi = f"x + ({combo(coefs)})" if coefs else "x"
        lines.append(f"    ti = t + {ci!r} * h")
        lines.append(f"    x{i} = {xi}")
        lines.append(f"    k{i} = f(ti if ti < t_cap else t_cap, x{i})")
    ks = ", ".join(f"k{j}" for j in range(1, tab.stages + 1))
    if tab.fsal:
        lines.append(f"    return x{tab.stages}, [{ks}]")
    else:
        lines.append(f"    return x + ({combo(tab.weights)}), [{ks}]")
    return "\n".join(lines) + "\n"


def float_stepper_source(tab, n: int, rtol: float, atol: float) -> str:
    """One step of tab for n states in Python floats, unrolled per state, the error norm included.

    step(t, x, h, k1, t_cap) -> (x_new, stages, err): F(t, q0, ..., q<n-1>) is the system's
    right-hand side on floats (a single run's fused code), the stages come back as arrays for
    the dense output and FSAL, err is the RMS norm of error_norm (None for fixed-step methods).
    The same operations in the same order as stepper_source and error_norm, on floats: for
    the few states of a diagram several times cheaper than numpy's per-call cost.
    """
    def combo(coefs, c):
        return " + ".join(f"k{j + 1}_{c} * hw{j + 1}_{tag}" for j, _ in coefs) if coefs else "0.0"
    qs = lambda name: ", ".join(f"{name}_{c}" for c in range(n)) + ","  # noqa: E731
    lines = ["def step(t, x, h, k1, t_cap):", f"    {qs('x')} = x.tolist()", f"    {qs('k1')} = k1.tolist()"]
    for i, (ci, coefs) in enumerate(tab.rows, start=2):
        tag = f"s{i}"
        for j, w in coefs:
            lines.append(f"    hw{j + 1}_{tag} = h * {w!r}")
        args = ", ".join(f"x_{c} + ({combo(coefs, c)})" if coefs else f"x_{c}" for c in range(n))
        if tab.fsal and i == tab.stages:
            lines += [f"    n_{c} = x_{c} + ({combo(coefs, c)})" for c in range(n)]
            args = ", ".join(f"n_{c}" for c in range(n))
        lines.append(f"    ti = t + {ci!r} * h")
        lines.append(f"    {qs(f'k{i}')} = F(ti if ti < t_cap else t_cap, {args})")
    if not tab.fsal:
        tag = "b"
        for j, w in tab.weights:
            lines.append(f"    hw{j + 1}_{tag} = h * {w!r}")
        lines += [f"    n_{c} = x_{c} + ({combo(tab.weights, c)})" for c in range(n)]
    stages = ", ".join(["k1"] + [f"array(({qs(f'k{j}')}), float)" for j in range(2, tab.stages + 1)])
    out = f"array(({qs('n')}), float)"
    if not tab.adaptive:
        lines.append(f"    return {out}, [{stages}], None")
        return "\n".join(lines) + "\n"
    tag = "e"
    for j, w in tab.err_weights:
        lines.append(f"    hw{j + 1}_{tag} = h * {w!r}")
    for c in range(n):
        lines.append(f"    e_{c} = {combo(tab.err_weights, c)}")
        # atol + rtol * max(|x|, |x_new|), a NaN kept as np.maximum keeps it
        lines.append(f"    a_{c} = abs(x_{c})")
        lines.append(f"    b_{c} = abs(n_{c})")
        lines.append(f"    r_{c} = e_{c} / ({atol!r} + {rtol!r} * (a_{c} if a_{c} > b_{c} else b_{c}))")
    total = " + ".join(f"r_{c} * r_{c}" for c in range(n))
    lines.append(f"    return {out}, [{stages}], sqrt(({total}) / {n})")
    return "\n".join(lines) + "\n"
