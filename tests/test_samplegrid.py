"""The sample grid: hits from their index, one tolerance, for every question about hits."""

import math

import pytest

from gflow.samplegrid import HIT_TOL, SampleGrid


def test_hits_are_computed_from_their_index_not_accumulated():
    g = SampleGrid(0.1)
    acc = 0.0
    for _ in range(1000):
        acc += 0.1
    assert g.time(1000) == 100.0 and acc != 100.0
    assert g.index(acc) == 1000 and g.is_hit(acc)


def test_a_time_near_a_hit_within_the_tolerance_is_that_hit():
    g = SampleGrid(0.1, offset=0.05)
    assert g.is_hit(0.1 + 0.2 + 0.05) and g.index(0.35) == 3
    assert not g.is_hit(0.35 + 10 * HIT_TOL * 0.1)
    assert not g.is_hit(0.0)            # before the offset: no hit
    assert g.first_index(0.0) == 0 and g.first_index(0.05) == 0
    assert g.first_index(0.0500001) == 1
    assert g.next_index(0.05) == 1 and g.next_index(0.049) == 0


def test_count_and_times_agree_with_a_brute_force_walk():
    g = SampleGrid(0.003, offset=0.001)
    for t0, t1 in ((0.0, 1.0), (0.001, 0.004), (0.0015, 0.0039), (0.5, 0.4)):
        brute = [g.time(k) for k in range(0, 2000) if t0 - 1e-15 <= g.time(k) <= t1 + 1e-15]
        assert g.count(t0, t1) == len(brute)
        assert g.times(t0, t1) == pytest.approx(brute, abs=0)


@pytest.mark.parametrize("period,offset", [(0.0, 0.0), (-1.0, 0.0), (math.inf, 0.0), (math.nan, 0.0),
                                           (1.0, -0.5), (1.0, math.inf)])
def test_a_grid_refuses_a_period_or_offset_it_cannot_have(period, offset):
    with pytest.raises(ValueError):
        SampleGrid(period, offset)


def test_matches_asks_whether_a_time_is_one_given_hit():
    g = SampleGrid(0.1, offset=0.05)
    assert g.matches(3, 0.1 + 0.2 + 0.05) and g.matches(3, g.time(3) - 0.5 * HIT_TOL * 0.1)
    assert not g.matches(2, 0.35) and not g.matches(3, g.time(3) + 2 * HIT_TOL * 0.1)
    # is_hit is matches at the nearest index
    for t in (0.35, 0.3500000001, 0.05, 0.0):
        assert g.is_hit(t) == (g.index(t) >= 0 and g.matches(g.index(t), t))
