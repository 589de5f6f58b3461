"""analog_in's decoding of ADC counts (decode: floor | mid), one description in every place it runs.

An ADC that truncates (the ATmega's, count = floor(V * 1024 / Vref); simavr's, floor(mV * 1023 /
Vref_mV)) gives count c for the volts from c to c + 1 steps: decode: mid reads it as the middle of
that step, (c + 0.5) * vref / divisor, floor as its lower edge, c * vref / divisor. Checked here:
- the block's volts() (its simulation and, through its IODecl's offset, the LINX runner's decoding)
  and its C form on the chip (arithmetic(), float32, host-compiled) give the same volts for every count;
- over a fine ramp of volts through a truncating ADC the mean decoded error is within 0.05 counts
  of 0 for mid (and half a count low for floor: the bias mid removes), for an exact truncating ADC
  and for simavr's conversion as gflow.deploy.hostsim models it;
- the twin's reading of sim_volts is the truncating ADC's for mid, the rounding one's for floor.
"""

from __future__ import annotations

import ctypes
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "blocks"))
from test_contract import instance  # noqa: E402

from gflow.codegen import c as c_renderer  # noqa: E402
from gflow.deploy.hostsim import BeamRig  # noqa: E402
from gflow.kernel import FLOATS  # noqa: E402
from gflow.native.build import compiler, load  # noqa: E402

VARIANTS = [{"decode": "floor"}, {"decode": "mid"}, {"decode": "mid", "divisor": 1024, "vref": 3.3}]


def _block(**extra):
    return instance("analog_in", {"device": "nano", "channels": [0], "sample_time": 0.001, **extra})


def _truncating(volts, p):
    return np.minimum(np.floor(volts / p.scale), p.count_max)


@pytest.mark.skipif(compiler() is None, reason="no C compiler")
@pytest.mark.parametrize("extra", VARIANTS, ids=lambda e: "-".join(f"{k}={v}" for k, v in e.items()))
def test_the_c_form_and_the_methods_decode_every_count_alike(extra):
    info = _block(**extra)
    b, p = info.block, info.params
    body = [c_renderer.render(line, {"u0": "u", "y0": "*y"}, "float") for line in b.arithmetic(p, FLOATS).output]
    lib = load(c_renderer.prelude("float") + "void decode(float u, float *y) {\n"
               + "".join(f"  {line}\n" for line in body) + "}\n")
    counts = np.arange(0, 2 ** p.bits, dtype=float)
    got = np.empty_like(counts)
    y = ctypes.c_float()
    for k, c in enumerate(counts):
        lib.decode(ctypes.c_float(c), ctypes.byref(y))
        got[k] = y.value
    want = b.volts(counts, p)
    np.testing.assert_allclose(got, want, rtol=2e-7, atol=0)  # float32 rounding of the same arithmetic
    # the LINX runner decodes (counts + offset) * reference / full_scale from the block's IODecl
    decl = b.hardware_io(p)
    np.testing.assert_allclose((counts + decl.offset) * p.vref / decl.full_scale, want, rtol=1e-15, atol=0)


def test_mid_decodes_a_truncating_adc_without_bias():
    p = _block(decode="mid").params
    ramp = np.linspace(0.0, p.vref, 200_001, endpoint=False)
    counts = _truncating(ramp, p)
    err_mid = (_block(decode="mid").block.volts(counts, p) - ramp) / p.scale
    err_floor = (_block(decode="floor").block.volts(counts, _block(decode="floor").params) - ramp) / p.scale
    assert abs(np.mean(err_mid)) < 0.05
    assert np.max(np.abs(err_mid)) <= 0.5 + 1e-9       # the middle of its step: at most half a count off
    assert abs(np.mean(err_floor) + 0.5) < 0.05          # floor reads a truncating ADC half a count low
    # simavr's conversion (millivolts rounded, then floor(mV * 1023 / 5000)), as hostsim models it
    rig = BeamRig()
    sim = np.array([rig.counts(v, "simavr") for v in ramp[::20]])
    err_sim = (_block(decode="mid").block.volts(sim, p) - ramp[::20]) / p.scale
    assert abs(np.mean(err_sim)) < 0.05


def test_the_twin_reads_sim_volts_as_its_decoding_assumes():
    volts = [0.0, 1.2345, 2.38, 4.9999, 7.0]
    for decode, convert in (("mid", np.floor), ("floor", lambda v: np.floor(v + 0.5))):
        info = instance("analog_in", {"device": "nano", "channels": [0, 1, 2, 3, 4], "decode": decode,
                                      "sim_volts": volts, "sample_time": 0.001})
        b, p = info.block, info.params
        counts = np.minimum(np.maximum(convert(np.asarray(volts) / p.scale), 0.0), p.count_max)
        np.testing.assert_allclose(b.initial_state(p), b.volts(counts, p), rtol=1e-15, atol=0)
    counts_unit = instance("analog_in", {"device": "nano", "unit": "counts", "decode": "mid", "sim_volts": [2.38],
                                         "sample_time": 0.001})
    assert counts_unit.block.initial_state(counts_unit.params)[0] == np.floor(2.38 / (5.0 / 1023))  # raw counts
    assert counts_unit.block.hardware_io(counts_unit.params).offset == 0.0
