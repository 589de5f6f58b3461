"""What the tools ask every block (gflow.block, item 11): its icon, output limits, input signs, set-point input and tunable gains, each checked against what the block computes."""

from __future__ import annotations

import numpy as np
import pytest

from gflow.block import ICON_SHAPES, Icon, Limits

from test_contract import REGISTRY, RUNNABLE, TYPES, instance, variants

LIMITED = [("saturation", {"lower": -2.0, "upper": 3.0}),
           ("pid", {"kp": 5.0, "ki": 40.0, "kd": 0.1, "n": 100.0, "lower": -1.5, "upper": 2.5}),
           ("pid", {"kp": 5.0, "lower": -1.5, "upper": 2.5, "sample_time": 0.01}),
           ("integrator", {"lower": -1.0, "upper": 4.0})]


@pytest.mark.parametrize("tname,raw", variants(RUNNABLE))
def test_icon_is_a_shape_with_rows_of_text(tname, raw):
    info = instance(tname, raw)
    icon = info.block.icon(info.params)
    assert isinstance(icon, Icon) and icon.shape in ICON_SHAPES
    for row in icon.rows:
        kind, *rest = row
        assert (kind == "text" and isinstance(rest[0], str) and isinstance(rest[1], bool)) or \
            (kind == "frac" and all(isinstance(s, str) and s for s in rest)), f"{tname}: bad row {row!r}"
    if icon.shape == "junction":
        assert len(icon.signs) == len(info.inputs)


def test_icons_show_the_parameters_as_written():
    pid = instance("pid", {"kp": 6.55, "ki": 149.36, "kd": 0.022, "n": 1e4, "lower": -12.0, "upper": 12.0})
    assert [r[1] for r in pid.block.icon(pid.params).rows] == ["kp 6.55", "ki 149.4", "kd 0.022", "n 1·10⁴", "±12"]
    ll = instance("lead_lag", {"kc": 11.0, "lead_zero": -180.0, "lead_pole": -750.0})
    assert ll.block.icon(ll.params).rows == (("frac", "11 (s + 180)", "(s + 750)"),)
    s = instance("sum", {"signs": "+-+"})
    assert s.block.icon(s.params) == Icon(shape="junction", signs="+-+")
    g = instance("pulse", {"amplitude": 2.0, "period": 0.5})  # no icon of its own: the parameters set
    assert [r[1] for r in g.block.icon(g.params).rows] == ["amplitude 2", "period 0.5"]


@pytest.mark.parametrize("tname,raw", LIMITED, ids=[f"{t}-{i}" for i, (t, _) in enumerate(LIMITED)])
def test_declared_output_limits_bound_the_output(tname, raw):
    info = instance(tname, raw)
    lim = info.block.output_limits(info.params)
    assert isinstance(lim, Limits) and (lim.lower, lim.upper) == (raw["lower"], raw["upper"])
    rng = np.random.default_rng(3)
    for _ in range(50):
        x = None if info.n_states == 0 else rng.normal(0, 1e3, info.n_states)
        u = tuple(rng.normal(0, 1e3, len(info.inputs)))
        y = float(info.block.output(0.0, x, u, info.params))
        assert lim.lower <= y <= lim.upper


def test_limits_are_declared_only_where_given():
    for tname, raw in (("pid", {"kp": 1.0}), ("integrator", {}), ("gain", {"k": 2.0})):
        info = instance(tname, raw)
        assert info.block.output_limits(info.params) is None, tname
    one_sided = instance("pid", {"kp": 1.0, "upper": 2.0})
    assert one_sided.block.output_limits(one_sided.params) == Limits(-np.inf, 2.0, "clamping anti-windup")


@pytest.mark.parametrize("tname,raw", variants(RUNNABLE))
def test_input_signs_are_the_outputs_unit_responses(tname, raw):
    info = instance(tname, raw)
    signs = info.block.input_signs(info.params)
    if signs is None:
        return
    assert len(signs) == len(info.inputs)
    for k, sign in enumerate(signs):
        u = tuple(1.0 if j == k else 0.0 for j in range(len(info.inputs)))
        assert info.block.output(0.0, None, u, info.params) == sign


def test_setpoint_input_is_the_weighted_pids_r():
    plain = instance("pid", {"kp": 1.0})
    assert plain.block.setpoint_input(plain.params) is None
    w = instance("pid", {"kp": 1.0, "setpoint_weighting": True})
    assert w.inputs[w.block.setpoint_input(w.params)].name == "r"


@pytest.mark.parametrize("tname", TYPES)
def test_tuning_gains_are_float_parameters(tname):
    cls = REGISTRY[tname]
    for name in cls.tuning_gains:
        decl = cls.param(name)
        assert decl is not None and decl.type.name == "float", f"{tname}.{name}"
    assert ("pid" in TYPES) and REGISTRY["pid"].tuning_gains == ("kp", "ki", "kd")
