"""The deployed model (gflow/deploy/emit.py): the paper's loop as model.h / model.c, its refusals, retune.

The maglev PID with its rig part at 1 ms: the header is the agreed interface (notes/s6
cinterface.md part 4), the C compiles as plain C99 for the host without a warning and for the
ATmega328P with avr-gcc, the summary says what was discretized and how, every number of the
diagram is a gf_param slot that retune recomputes, and what the chip cannot run is refused at
its file:line before anything is built.
"""

from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from gflow.deploy.emit import deploy
from gflow.errors import DiagramError

ROOT = Path(__file__).resolve().parents[2]


def rig_diagram(tmp_path: Path, *, sample_time: float = 0.001, main_edit=None, part_edit=None) -> Path:
    """diagrams/maglev_pid.yaml beside a copy of its Nano part at sample_time (edits: text -> text)."""
    (tmp_path / "parts").mkdir(exist_ok=True)
    part = (ROOT / "diagrams/parts/beam_rig_nano.yaml").read_text().replace("sample_time: 0.01",
                                                                         f"sample_time: {sample_time}")
    main = (ROOT / "diagrams/maglev_pid.yaml").read_text()
    (tmp_path / "parts/beam_rig_nano.yaml").write_text(part_edit(part) if part_edit else part)
    path = tmp_path / "maglev.yaml"
    path.write_text(main_edit(main) if main_edit else main)
    return path


@pytest.fixture(scope="module")
def model(tmp_path_factory):
    return deploy(str(rig_diagram(tmp_path_factory.mktemp("rig"))))


def test_the_header_is_the_agreed_interface(model):
    h = model.header
    for line in ("#define GF_RATE_HZ 1000u", "#define GF_N_ADC 1", "#define GF_N_PWM 2",
                 f"#define GF_N_PARAM {len(model.slots)}", "#define GF_N_LOG 4",
                 "extern float gf_param[", "extern float gf_log[", "void gf_reset(void);",
                 "extern const uint8_t gf_adc_channels[1];", "extern const uint8_t gf_pwm_pins[2];"):
        assert line in h, line
    assert re.search(r"void gf_tick\(const GF_ADC_T adc\[1\], GF_PWM_T pwm\[2\]\);", h)
    assert re.search(r"void gf_output\(const GF_ADC_T adc\[1\], GF_PWM_T pwm\[2\]\);", h)
    assert "void gf_update(void);" in h
    assert "#define GF_ADC_T uint16_t" in h and "#define GF_PWM_T uint8_t" in h
    assert (model.rate_hz, model.adc_channels, model.pwm_pins) == (1000.0, (0,), (9, 10))
    assert model.log_names == ["ref.y", "beam.y", "pid.y", "sat.y"]
    assert "double" not in model.c_source  # float only on the AVR


def test_the_summary_says_what_was_discretized(model):
    assert "pid: continuous, 2 states, discretized by tustin at 1 kHz" in model.summary
    assert any(s.startswith("tick: 1 kHz, 8 blocks, 2 states") for s in model.summary)
    assert any("cycles a tick" in s for s in model.summary)


def test_every_number_of_the_diagram_is_a_slot(model):
    named = {(b, w): v for b, w, v in model.params.values()}
    assert named[("ref", "final")] == 1.0 and named[("sat", "lower")] == -12.0
    assert named[("beam/rest", "bias")] == -1.0
    for k, (_, _, v) in model.params.items():  # the C's initial table is the slots' values
        assert f"/* {k}: " in model.c_source


@pytest.mark.skipif(shutil.which("gcc") is None, reason="no gcc")
def test_the_c_is_plain_c99_without_a_warning(model, tmp_path):
    model.write(tmp_path)
    done = subprocess.run(["gcc", "-std=c99", "-pedantic", "-Wall", "-Wextra", "-Werror", "-O2", "-c",
                           str(tmp_path / "model.c"), "-o", str(tmp_path / "model.o")], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr


@pytest.mark.skipif(shutil.which("avr-gcc") is None, reason="no avr-gcc")
def test_the_c_builds_for_the_atmega328p(model, tmp_path):
    model.write(tmp_path)
    obj = tmp_path / "model.o"
    done = subprocess.run(["avr-gcc", "-std=c99", "-Wall", "-Wextra", "-Werror", "-mmcu=atmega328p", "-Os", "-c",
                           str(tmp_path / "model.c"), "-o", str(obj)], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    size = subprocess.run(["avr-size", str(obj)], capture_output=True, text=True).stdout.split("\n")[1].split()
    text, data, bss = map(int, size[:3])
    assert text < 32 * 1024 and data + bss < 2 * 1024  # the Nano's flash and RAM


def test_retune_writes_the_rediscretized_slots(model):
    changed = model.retune({"pid.kp": 8.0})
    fresh = deploy(model.source, sets={"pid.kp": 8.0})
    want = {k: float(np.float32(s.value)) for k, s in enumerate(fresh.slots)
            if np.float32(s.value) != np.float32(model.slots[k].value)}
    assert changed == want and len(changed) == 1  # the tustin D term kp + kd n * 2/(2 + n T) ... only
    (k, v), = changed.items()
    assert model.slots[k].block == "pid" and abs(v - (model.slots[k].value + 8.0 - 6.55)) < 1e-5
    assert model.retune({"ref.final": 0.5}) == {0: 0.5}


def test_a_retune_that_changes_the_statements_needs_a_rebuild(model):
    with pytest.raises(DiagramError, match="(?s)E465.*rebuild"):
        model.retune({"pid.kd": 0.0})


def _refused(path: Path, **kw) -> str:
    with pytest.raises(DiagramError) as e:
        deploy(str(path), **kw)
    return str(e.value)


def test_a_block_with_no_c_form_is_refused_at_its_line(tmp_path):
    path = rig_diagram(tmp_path, main_edit=lambda s: s.replace(
        "sat:   {type: saturation, lower: -12.0, upper: 12.0,",
        "sat:   {type: lookup_1d, x: [-12, 0, 12], y: [-12, 0, 12], method: pchip,"))
    text = _refused(path)
    line = next(n for n, t in enumerate(path.read_text().splitlines(), 1) if t.lstrip().startswith("sat:"))
    assert f"maglev.yaml:{line}:" in text and "E460" in text
    assert "block 'sat' (lookup_1d) has no C form" in text and "hand-written" in text


def test_a_tick_that_does_not_fit_is_refused_naming_the_budget(tmp_path):
    text = _refused(rig_diagram(tmp_path, sample_time=0.0001))
    assert "E461" in text and "the tick does not fit its period" in text and "cycles" in text
    assert "beam_rig_nano.yaml:" in text and "10000 Hz" in text


def test_hardware_blocks_off_the_tick_are_refused(tmp_path):
    text = _refused(rig_diagram(tmp_path, sample_time=0.01), rate_hz=1000.0)
    assert "E462" in text and "not at the tick of 0.001 s" in text


def test_a_limited_pid_and_next_tick_actuation_are_refused(tmp_path):
    path = rig_diagram(tmp_path, main_edit=lambda s: s.replace("n: 10000}", "n: 10000, lower: -12, upper: 12}"),
                       part_edit=lambda s: s.replace("supply: 12.0,", "supply: 12.0, actuation: next_tick,"))
    text = _refused(path)
    assert "block 'pid' (pid) has no C form" in text and ("limits" in text or "modes" in text)
    assert "actuation: next_tick" in text


def test_the_diagrams_discretize_setting_chooses_the_method(tmp_path):
    path = rig_diagram(tmp_path, main_edit=lambda s: s.replace("  solver: rk23\n",
                                                               "  solver: rk23\n  discretize: zoh\n"))
    assert "pid: continuous, 2 states, discretized by zoh at 1 kHz" in deploy(str(path)).summary
    assert "discretized by backward_euler" in deploy(str(path), method="backward_euler").summary[0]
    (tmp_path / "bad").mkdir()
    bad = rig_diagram(tmp_path / "bad", main_edit=lambda s: s.replace("  solver: rk23\n",
                                                                      "  solver: rk23\n  discretize: euler\n"))
    text = _refused(bad)
    assert "E123" in text and "discretize" in text and "tustin" in text
    assert "E463" in _refused(path, method="euler")


def test_a_loop_that_tustin_makes_algebraic_is_refused_and_zoh_takes_it(tmp_path):
    """A continuous integrator in a loop of the chip's own blocks: tustin gives it feedthrough (T/2), an
    algebraic loop on the chip (E464); zoh keeps it strictly proper."""
    def edit(s):
        s = s.replace("wires:\n", "  fb:    {type: sum, signs: \"+-\"}\n  lp:    {type: integrator}\nwires:\n")
        return s.replace("  - ref.y -> err.u1\n", "  - ref.y -> err.u1\n  - ref.y -> fb.u1\n  - lp.y -> fb.u2\n"
                                                   "  - fb.y -> lp.u\n")
    path = rig_diagram(tmp_path, main_edit=edit)
    text = _refused(path)
    assert "E464" in text and "algebraic loop on the chip" in text and "'lp'" in text and "'fb'" in text
    model = deploy(str(path), method="zoh")
    assert "lp: continuous, 1 state, discretized by zoh at 1 kHz" in model.summary


@pytest.mark.parametrize("entry,deployed", [
    ("{type: rate_limiter, rising: 100.0, falling: -100.0,", False),  # MAJOR state: the simulation's steps
    ("{type: transport_delay, delay: 0.001,", False),
    ("{type: zero_order_hold, sample_time: 0.001,", True),           # a hold at the tick: its D
    ("{type: unit_delay, sample_time: 0.001,", True),                # its own discrete (A, B, C, D)
    ("{type: lookup_1d, x: [-12, 0, 12], y: [-12, 0, 12], method: nearest,", True)])
def test_blocks_in_place_of_the_saturation(tmp_path, entry, deployed):
    path = rig_diagram(tmp_path, main_edit=lambda s: s.replace(
        "sat:   {type: saturation, lower: -12.0, upper: 12.0,", "sat:   " + entry))
    if deployed:
        assert "/* sat: " in deploy(str(path)).c_source
    else:
        text = _refused(path)
        assert "E460" in text and "block 'sat'" in text and "after each accepted solver step" in text
