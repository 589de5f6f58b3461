"""Mode location (gflow/modelocate.py): where a mode switches inside a step, and the steps that slide instead."""

import math
from types import SimpleNamespace

import numpy as np
import pytest

from gflow.modelocate import SLIDING_SHARE, SWITCH_RESOLUTION, ModeLocator
from gflow.solvers import SOLVERS, DenseStep, rk_step

RK45 = SOLVERS["rk45"]


def ramp_step(h=1.0):
    """One rk45 step of x' = 1 from x = 0: x(t) = t exactly, on the dense output too."""
    f = lambda t, x: np.ones_like(x)  # noqa: E731
    x0 = np.zeros(1)
    x1, K = rk_step(f, 0.0, x0, h, RK45, f(0.0, x0))
    return DenseStep(RK45, f).of(0.0, x0, h, h, x1, K, math.inf)


def locator(level, adaptive=True):
    system = SimpleNamespace(mode_update=lambda t, x: True, mode_check=lambda t, x: bool(x[0] > level))
    return ModeLocator(system, adaptive=adaptive, tol=1e-12)


@pytest.mark.parametrize("level", [0.3, 0.0123, 0.97])
def test_a_switch_inside_a_step_is_located_just_past_it(level):
    modes = locator(level)
    t_sw = modes.switch_in(ramp_step(), 1.0)
    assert level < t_sw <= level + 2 * SWITCH_RESOLUTION  # x = t crosses the level at t = level


def test_no_switch_or_one_at_the_end_keeps_the_step():
    modes = locator(2.0)
    assert modes.switch_in(ramp_step(), 1.0) is None and modes.checked  # checked: no switch at its end
    modes = locator(1.0 - 1e-13)  # the switch within the tolerance of the step's end: the step ends there anyway
    assert modes.switch_in(ramp_step(), 1.0) is None


def test_a_step_that_began_with_a_switch_slides_over_an_early_one():
    modes = locator(0.5 * SLIDING_SHARE)
    assert modes.at_events(0.0, np.zeros(1), fresh=True)  # the modes changed at the step's start
    assert modes.switch_in(ramp_step(), 1.0) is None          # within 1 % of the step: sliding, held
    modes = locator(2 * SLIDING_SHARE)
    modes.at_events(0.0, np.zeros(1), fresh=True)
    assert modes.switch_in(ramp_step(), 1.0) == pytest.approx(2 * SLIDING_SHARE, abs=1e-8)  # later: located


def test_modes_are_not_set_again_when_nothing_changed_since_the_step_end_was_checked():
    calls = []
    system = SimpleNamespace(mode_update=lambda t, x: calls.append(t) or False, mode_check=lambda t, x: False)
    modes = ModeLocator(system, adaptive=True, tol=1e-12)
    assert modes.switch_in(ramp_step(), 1.0) is None and modes.checked
    assert not modes.at_events(1.0, np.ones(1), fresh=False) and calls == []
    modes.at_events(1.0, np.ones(1), fresh=True)  # a hit or a MAJOR update: set them
    assert calls == [1.0]
    assert ModeLocator(system, adaptive=False, tol=1e-12).check is None  # fixed step: held over each step
