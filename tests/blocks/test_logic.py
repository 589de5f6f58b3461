"""Logic blocks against truth tables and the signals they route, analytically."""

import itertools

import numpy as np
import pytest

from helpers import codes, diagnostics, diagram, make, out, problems, run


@pytest.mark.parametrize("op,fn", [("<", np.less), ("<=", np.less_equal), (">", np.greater),
                                   (">=", np.greater_equal), ("==", np.equal), ("!=", np.not_equal)])
def test_relational_of_two_inputs_and_of_a_constant(op, fn):
    two = make("relational", operator=op)
    one = make("relational", operator=op, value=0.5)
    assert [p.name for p in one.inputs] == ["u1"] and [p.name for p in two.inputs] == ["u1", "u2"]
    for a, b in itertools.product((-1.0, 0.5, 2.0), repeat=2):
        assert out(two, 0.0, a, b) == (1.0 if fn(a, b) else 0.0)
        assert out(one, 0.0, a) == (1.0 if fn(a, 0.5) else 0.0)


@pytest.mark.parametrize("function,n,truth", [
    ("and", 2, lambda v: all(v)), ("or", 3, lambda v: any(v)), ("xor", 3, lambda v: sum(v) % 2 == 1),
    ("nand", 2, lambda v: not all(v)), ("nor", 2, lambda v: not any(v)), ("not", 1, lambda v: not v[0])])
def test_logic_truth_tables(function, n, truth):
    info = make("logic", function=function, n=n)
    for values in itertools.product((0.0, 1.0, -3.5), repeat=n):  # anything not 0 is true
        assert out(info, 0.0, *values) == (1.0 if truth([v != 0.0 for v in values]) else 0.0), values


def test_not_takes_one_input():
    [(name, text)] = problems("logic", function="not", n=2)
    assert name == "n" and "one input" in text


def test_switch_routes_by_the_control():
    """A sine picks +1 or -1: the output is the sign of the sine (>= 0 passes u_true), exact on the grid."""
    r = run(diagram("""
        up:   {type: constant, value: 1.0}
        down: {type: constant, value: -1.0}
        c:    {type: sine, frequency: 1.0, phase: 0.1}
        sw:   {type: switch}
    """, "- up -> sw.u_true\n- c -> sw.control\n- down -> sw.u_false", stop=2.0, solver="rk4", step=0.01,
        output_step=0.01))
    s = np.sin(2 * np.pi * r.t + 0.1)
    np.testing.assert_array_equal(r["sw.y"], np.where(s >= 0.0, 1.0, -1.0))


@pytest.mark.parametrize("criterion,threshold,control,passes", [
    (">=", 1.0, 1.0, True), (">", 1.0, 1.0, False), ("!=0", None, 0.0, False), ("!=0", None, -2.0, True)])
def test_switch_criteria(criterion, threshold, control, passes):
    raw = {"criterion": criterion} | ({"threshold": threshold} if threshold is not None else {})
    assert out(make("switch", **raw), 0.0, 5.0, control, 7.0) == (5.0 if passes else 7.0)


def test_a_thermostat_from_relational_and_switch_holds_the_band(tmp_path):
    """A heater on (20 W) while the temperature is below 20, off above: bang-bang around 20 degrees.

    The room: C T' = P - (T - 10)/R with C = 1, R = 1 (to the 10-degree outside). From 15 with
    the heater on it rises as 30 - 15 e^-t until it crosses 20 (t = ln 1.5); from then on it is
    held at the switching point within one step's change (+-10 degrees/s for 1 ms).
    """
    r = run(diagram("""
        temp:  {type: integrator, x0: 15.0}
        cold:  {type: relational, operator: "<", value: 20.0}
        heat:  {type: switch, criterion: "!=0"}
        on:    {type: constant, value: 20.0}
        off:   {type: constant, value: 0.0}
        loss:  {type: bias, bias: -10.0}
        net:   {type: sum, signs: "+-"}
    """, """- temp -> cold
- cold -> heat.control
- on -> heat.u_true
- off -> heat.u_false
- temp -> loss
- heat -> net.u1
- loss -> net.u2
- net -> temp""", stop=3.0, solver="rk4", step=1e-3, output_step=1e-3))
    t, y = r.t, r["temp.y"]
    before = t < np.log(1.5) - 2e-3
    np.testing.assert_allclose(y[before], 30.0 - 15.0 * np.exp(-t[before]), rtol=0, atol=1e-9)
    after = t > np.log(1.5) + 2e-3
    assert np.all(np.abs(y[after] - 20.0) < 0.011)


def test_a_wrong_operator_is_reported_with_the_choices():
    [d] = diagnostics(diagram("r: {type: relational, operator: '=<'}"))
    assert d.code == "E106" and "=<" in d.what and "<=" in (d.fix or "") + d.what


def test_blocks_named_on_and_off_stay_names():
    """YAML 1.1 reads on/off/yes/no as booleans; a diagram reads them as the names they are."""
    assert codes(diagram("""
        on:  {type: constant, value: 1.0}
        off: {type: gain, k: 2.0}
    """, "- on -> off")) == []
