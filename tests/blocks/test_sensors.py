"""The Hall sensor blocks: the paper's calibration table, its inverse, pchip against scipy, ADC quantization."""

import numpy as np
import pytest

from helpers import diagnostics, diagram, make, problems, run

Y_MM = np.array([0, 0.25, 0.5, 0.75, 1.0, 1.25, 1.5, 1.75, 2.0, 2.25, 2.5, 2.75, 3.0])  # the paper's table
V = np.array([0.93, 0.976, 1.4, 1.9, 2.2, 2.33, 2.38, 2.43, 2.45, 2.46, 2.48, 2.49, 2.51])


def call(info, u):
    return info.block.output(0.0, None, (u,), info.params)


@pytest.mark.parametrize("method", ["linear", "pchip"])
def test_calibration_defaults_are_the_paper_table_end_points_and_nodes(method):
    cal = make("hall_calibration", method=method)
    np.testing.assert_allclose(call(cal, V), Y_MM, rtol=0, atol=1e-12)  # every node, as a batch
    assert call(cal, 0.93) == 0.0 and call(cal, 2.51) == pytest.approx(3.0, abs=1e-12)
    assert call(cal, 0.2) == 0.0 and call(cal, 4.0) == pytest.approx(3.0, abs=1e-12)  # clipped outside
    sensor = make("hall_sensor", method=method)
    np.testing.assert_allclose(call(sensor, Y_MM), V, rtol=0, atol=1e-12)


def test_linear_calibration_between_nodes_and_extrapolated():
    cal = make("hall_calibration", extrapolate=True)
    np.testing.assert_allclose(call(cal, 1.65), 0.5 + 0.25 * (1.65 - 1.4) / (1.9 - 1.4), rtol=1e-12)
    slope_lo, slope_hi = 0.25 / (0.976 - 0.93), 0.25 / (2.51 - 2.49)
    np.testing.assert_allclose(call(cal, 0.9), slope_lo * (0.9 - 0.93), rtol=1e-12)
    np.testing.assert_allclose(call(cal, 2.52), 3.0 + slope_hi * 0.01, rtol=1e-12)


def test_pchip_matches_scipy_inside_the_table():
    from scipy import interpolate
    v = np.linspace(0.93, 2.51, 1001)
    np.testing.assert_allclose(call(make("hall_calibration", method="pchip"), v),
                               interpolate.PchipInterpolator(V, Y_MM)(v), rtol=0, atol=1e-12)
    y = np.linspace(0, 3, 777)
    np.testing.assert_allclose(call(make("hall_sensor", method="pchip"), y),
                               interpolate.PchipInterpolator(Y_MM, V)(y), rtol=0, atol=1e-12)
    # extrapolated along the end slopes of the same interpolant
    f = interpolate.PchipInterpolator(V, Y_MM)
    cal = make("hall_calibration", method="pchip", extrapolate=True)
    np.testing.assert_allclose(call(cal, 3.0), 3.0 + f.derivative()(2.51) * 0.49, rtol=1e-12)
    assert np.all(np.diff(call(cal, np.linspace(0, 4, 400))) > 0)  # still monotonic


def test_a_decreasing_table_works_the_same():
    cal = make("hall_calibration", displacement=list(Y_MM[::-1]), volts=list(V[::-1]))
    np.testing.assert_allclose(call(cal, V), Y_MM, atol=1e-12)


def test_table_must_be_monotonic_in_volts_and_of_equal_lengths():
    bad = [float(v) for v in V]
    bad[7] = 2.30  # 2.38 -> 2.30 -> 2.45: a dip
    found = problems("hall_calibration", volts=bad)
    assert found[0][0] == "volts" and "not strictly monotonic in volts" in found[0][1] \
        and "2.38 at point 6 is followed by 2.3 at point 7" in found[0][1]
    flat = list(V)
    flat[10] = flat[9]
    assert problems("hall_calibration", volts=flat)[0][0] == "volts"
    assert problems("hall_calibration", volts=list(V[:-1]))[0][0] == "volts"  # 12 volts for 13 points
    assert problems("hall_calibration", volts=[1.0], displacement=[0.0])[0][0] == "displacement"
    # the forward model needs monotonic displacements; a flat volts stretch is fine for it
    assert problems("hall_sensor", volts=flat) == []
    assert problems("hall_sensor", displacement=[0, 1, 1, 2], volts=[1, 2, 3, 4])[0][0] == "displacement"
    found = diagnostics(diagram(f"""
        u: {{type: constant, value: 2.0}}
        cal: {{type: hall_calibration, volts: {bad}}}
    """, "- u -> cal", stop=1.0))
    assert [dg.code for dg in found] == ["E107"] and found[0].pos.line == 7


def test_adc_counts_of_a_10_bit_5_volt_converter():
    sensor = make("hall_sensor", bits=10, vref=5.0)
    q = 5.0 / 1024
    assert sensor.params.q == pytest.approx(4.8828125e-3) and abs(sensor.params.q - 4.88e-3) < 5e-6
    y = np.linspace(0, 3, 2001)
    out = call(sensor, y)
    counts = out / q
    np.testing.assert_allclose(counts, np.round(counts), atol=1e-9)              # whole counts
    np.testing.assert_allclose(counts, np.floor(np.interp(y, Y_MM, V) / q + 0.5), atol=1e-9)  # the nearest
    assert call(sensor, 0.0) == pytest.approx(round(0.93 / q) * q)               # 190 counts
    assert round(call(sensor, 3.0) / q) == round(2.51 / q) == 514
    lsb = np.diff(np.unique(np.round(counts)))
    assert lsb.min() == 1  # consecutive codes are one step (4.88 mV) apart where the table is steep
    full = make("hall_sensor", bits=10, vref=5.0, divisor=1023)
    assert full.params.q == pytest.approx(5.0 / 1023)


def test_adc_clips_to_its_range_and_resolution_mode():
    hot = make("hall_sensor", displacement=[0, 1], volts=[-1.0, 7.0], bits=8, vref=5.0, extrapolate=True)
    q = 5.0 / 256
    assert call(hot, 0.0) == 0.0 and call(hot, 1.0) == pytest.approx(255 * q)
    res = make("hall_sensor", resolution=0.02)
    out = call(res, np.linspace(0, 3, 301))
    np.testing.assert_allclose(out / 0.02, np.round(out / 0.02), atol=1e-9)
    assert np.max(np.abs(out - np.interp(np.linspace(0, 3, 301), Y_MM, V))) <= 0.01 + 1e-12
    big = make("hall_sensor", displacement=[0, 1], volts=[0.0, 9.0], resolution=0.3, vref=5.0)
    assert call(big, 1.0) == pytest.approx(4.8)  # the largest multiple of 0.3 V within vref
    assert call(make("hall_sensor"), 1.1) == pytest.approx(2.2 + 0.4 * 0.13)  # no ADC: ideal volts


def test_adc_parameters_are_checked():
    assert problems("hall_sensor", bits=10, resolution=0.01)[0][0] == "resolution"
    assert problems("hall_sensor", divisor=1024)[0][0] == "divisor"
    assert problems("hall_sensor", bits=10, divisor=1000)[0][0] == "divisor"
    assert problems("hall_sensor", bits=0)[0][0] == "bits"
    assert problems("hall_sensor", method="cubic")[0][0] == "method"


@pytest.mark.parametrize("method", ["linear", "pchip"])
def test_round_trip_through_sensor_and_calibration_within_the_quantization(method):
    # displacement -> hall_sensor (10-bit ADC) -> hall_calibration: back within half a step of
    # the ADC, seen through the table's steepest mm-per-volt segment
    r = run(diagram(f"""
        y: {{type: ramp, slope: 1.0}}
        sensor: {{type: hall_sensor, bits: 10, vref: 5.0, method: {method}}}
        cal: {{type: hall_calibration, method: {method}}}
    """, "- y -> sensor\n- sensor -> cal", stop=3.0, solver="rk4", step=1e-3, output_step=1e-3))
    y, back = r["y.y"], r["cal.y"]
    q = 5.0 / 1024
    bound = q / 2 * np.max(np.diff(Y_MM) / np.diff(V))
    if method == "pchip":
        bound *= 1.5  # the pchip of the inverse table is not the exact inverse of the pchip of the table
    err = np.abs(back - y)
    assert err.max() <= bound and err.max() > 0.1 * bound  # the quantization shows, within its bound
    assert np.all(np.diff(r["sensor.y"]) >= 0) and np.all(np.diff(back) >= -1e-12)  # monotonic both ways
    exact = make("hall_calibration", method="linear")
    np.testing.assert_allclose(call(exact, call(make("hall_sensor"), y)), y, atol=1e-12)  # no ADC: exact
