"""Continuous blocks discretized for the chip (gflow/deploy/discretize.py) against python-control.

The discretized block's statements (written as the deployed model writes them, every number a
gf_param slot) run on Python floats for a unit step: the response equals that of
control.sample_system of the block's transfer function at the same period and method, to 1e-6.
"""

from __future__ import annotations

import sys
from pathlib import Path

import control
import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "blocks"))
from test_contract import instance  # noqa: E402

from gflow.codegen.python_floats import NAMESPACE  # noqa: E402
from gflow.deploy import discretize as dz  # noqa: E402
from gflow.deploy.slots import SlotLiterals  # noqa: E402

CONTROL = {"tustin": "tustin", "zoh": "zoh", "backward_euler": "backward_diff"}
PAPER_PID = {"kp": 6.55, "ki": 149.36, "kd": 0.022, "n": 10000.0}
T = 1e-3
STEPS = 400


def _step_response(d: dz.Discrete, steps: int) -> np.ndarray:
    """y[k] for u = 1 from rest, computed by the discrete kernel's statements (gf_param slots as LA)."""
    w = SlotLiterals()
    k = d.kernel(w)
    LA = [s.value for s in w.slots]
    n = d.n_states
    code = ["def tick(x, u0):", *[f"    x{j} = x[{j}]" for j in range(n)]]
    code += [f"    {line}" for line in k.output + k.derivative]
    code.append("    return y0, [" + ", ".join(f"dx{j}" for j in range(n)) + "]")
    ns = {**NAMESPACE, "LA": LA}
    exec("\n".join(code), ns)
    x, out = [0.0] * n, []
    for _ in range(steps):
        y, x = ns["tick"](x, 1.0)
        out.append(y)
    return np.array(out)


def _tf(tname: str, raw: dict):
    s = control.tf("s")
    if tname == "pid":
        d = raw["kd"] * s / (1 + s / raw["n"]) if raw.get("kd") else 0.0
        return raw.get("kp", 0.0) + raw.get("ki", 0.0) / s + d
    if tname == "transfer_function":
        return control.tf(raw["num"], raw["den"])
    info = instance(tname, raw)
    A, B, C, D = (np.atleast_2d(M) for M in info.block.linearize(info.params)[:4])
    return control.ss2tf(control.ss(A, B, C, D))


CASES = [("pid", PAPER_PID), ("pid", {"kp": 2.0, "ki": 3.0, "kd": 0.1, "n": 50.0}), ("pid", {"ki": 3.0}),
         ("lead_lag", {"kc": 11.0, "lead_zero": -180.0, "lead_pole": -750.0, "lag_zero": -0.001, "lag_pole": -0.0001}),
         ("transfer_function", {"num": [337.5], "den": [1.0, 8.1, 5994.0]})]


@pytest.mark.parametrize("method", dz.METHODS)
@pytest.mark.parametrize("tname,raw", CASES)
def test_a_discretized_block_steps_as_python_controls_discretization(tname, raw, method):
    info = instance(tname, raw)
    d = dz.discretize(info.block, info.params, T, method)
    got = _step_response(d, STEPS)
    ref = control.sample_system(_tf(tname, raw), T, method=CONTROL[method])
    _, want = control.step_response(ref, T=np.arange(STEPS) * T)
    want = np.ravel(want)
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-6 * max(1.0, np.max(np.abs(want))),
                               err_msg=f"{tname} {raw} by {method}")


def test_the_summary_says_what_was_done():
    info = instance("pid", PAPER_PID)
    d = dz.discretize(info.block, info.params, T, "tustin")
    assert dz.summary("pid", d, 1000.0) == "pid: continuous, 2 states, discretized by tustin at 1 kHz"
    assert dz.rate_text(250.0) == "250 Hz"


def test_a_limited_pid_and_an_unknown_method_are_refused():
    info = instance("pid", {"kp": 2.0, "ki": 3.0, "lower": -1.0, "upper": 1.0})
    with pytest.raises(dz.NotDiscretizable, match="mode|limits"):
        dz.discretize(info.block, info.params, T)
    with pytest.raises(ValueError, match="tustin, zoh, backward_euler"):
        dz.discretize(instance("pid", PAPER_PID).block, instance("pid", PAPER_PID).params, T, "euler")
