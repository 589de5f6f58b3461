"""Hardware blocks (blocks/hardware.py): their simulation twins against the LINX/MDD3A arithmetic, and `gflow check --target hardware` (gflow/hardware_check.py).

The expected duties and counts are computed here from shared/LINX.md's formulas, and the
ADC against the virtual board's own converter (gflow.hardware.plants.volts_to_counts,
written for the board, not for these blocks).
"""

from __future__ import annotations

import math
import os
import textwrap

import numpy as np
import pytest

import gflow
from gflow import api, cli
from gflow.hardware.plants import volts_to_counts

HERE = os.path.dirname(__file__)
DIAGRAMS = os.path.abspath(os.path.join(HERE, "..", "diagrams"))
RIG_NANO = os.path.join(DIAGRAMS, "parts", "beam_rig_nano.yaml")
RIG_SIM = os.path.join(DIAGRAMS, "parts", "beam_rig_sim.yaml")


def linx_duty(u: float, supply: float) -> int:
    """LINX.md, MDD3A: D = round(255 min(|u|/Vs, 1)) (half up: never a tie in these tests)."""
    return int(math.floor(255 * min(abs(u) / supply, 1.0) + 0.5))


def write(tmp_path, text: str, name: str = "d.yaml") -> str:
    path = tmp_path / name
    path.write_text(textwrap.dedent(text))
    return str(path)


def one_block(tmp_path, entry: str, source: str = "{type: sine, amplitude: 15.0, frequency: 3.0}",
              stop: float = 0.5, log: str = "[src.y, b.y]") -> gflow.api.Model:
    return gflow.load(write(tmp_path, f"""\
        gflow: 1
        name: one
        simulation: {{stop: {stop}, solver: rk4, step: 1.0e-3}}
        blocks:
          src: {source}
          b:   {entry}
        wires:
          - src -> b
        log: {log}
        """))


# --- twins ------------------------------------------------------------------------------------

def test_pwm_out_twin_quantizes_and_clips_as_the_mdd3a_mapping(tmp_path):
    r = one_block(tmp_path, "{type: pwm_out, device: nano, pins: [9, 10], supply: 12.0, sample_time: 0.01}").run()
    hits = np.isclose((r.t / 0.01) % 1, 0) | np.isclose((r.t / 0.01) % 1, 1)
    for t, u, y in zip(r.t[hits], r["src.y"][hits], r["b.y"][hits]):
        d = linx_duty(u, 12.0)
        assert y == pytest.approx(math.copysign(d, u) * 12.0 / 255, abs=1e-12), (t, u)
    assert np.max(np.abs(r["b.y"])) == pytest.approx(12.0)  # 15 V asked: clipped to the supply
    # held between the hits (zero-order hold), stepping by multiples of 12/255 V
    steps = r["b.y"] / (12.0 / 255)
    np.testing.assert_allclose(steps, np.round(steps), atol=1e-9)
    assert len(np.unique(np.round(r["b.y"][(r.t >= 0.1) & (r.t < 0.11)], 12))) == 1


def test_pwm_out_on_one_pin_drives_only_forward(tmp_path):
    r = one_block(tmp_path, "{type: pwm_out, device: nano, pins: [9], supply: 5.0, sample_time: 0.01}").run()
    assert np.min(r["b.y"]) == 0.0 and np.max(r["b.y"]) == pytest.approx(5.0)
    on = (r["src.y"] > 0.5) & np.isclose(r.t % 0.01, 0, atol=1e-9)
    for u, y in zip(r["src.y"][on], r["b.y"][on]):
        assert y == pytest.approx(linx_duty(u, 5.0) * 5.0 / 255, abs=1e-12)


def test_pwm_out_next_tick_applies_each_command_one_period_later(tmp_path):
    r_now = one_block(tmp_path, "{type: pwm_out, device: nano, pins: [9, 10], sample_time: 0.01}").run()
    r_next = one_block(tmp_path, "{type: pwm_out, device: nano, pins: [9, 10], actuation: next_tick, "
                                 "sample_time: 0.01}").run()
    k = np.round(r_now.t / 0.01, 9) == np.round(r_now.t / 0.01)
    now, later = r_now["b.y"][k], r_next["b.y"][k]
    assert later[0] == 0.0  # the state starts at the safe value
    np.testing.assert_array_equal(later[1:], now[:-1])


def test_analog_in_twin_is_the_boards_adc(tmp_path):
    m = gflow.load(write(tmp_path, """\
        gflow: 1
        name: adc
        simulation: {stop: 0.05}
        blocks:
          one:  {type: analog_in, device: nano, sim_volts: [2.2], sample_time: 0.01}
          two:  {type: analog_in, device: nano, channels: [0, 3], unit: counts, sim_volts: [0.93, 7.0],
                 sample_time: 0.01}
          k:    {type: analog_in, device: nano, sim_volts: [2.2], divisor: 1024, sample_time: 0.01}
        log: [one.y, two.a0, two.a3, k.y]
        """))
    r = m.run()
    assert r["one.y"][-1] == pytest.approx(volts_to_counts(2.2) * 5.0 / 1023, abs=1e-12)  # 450 counts
    assert r["two.a0"][-1] == volts_to_counts(0.93) and r["two.a3"][-1] == 1023  # above the reference: full scale
    assert r["k.y"][-1] == pytest.approx(round(2.2 / 5 * 1024) * 5.0 / 1024, abs=1e-12)
    ports = [p.name for p in m.checked.atoms[1].info.outputs]
    assert ports == ["a0", "a3"]


def test_digital_out_and_serial_in_twins(tmp_path):
    r = one_block(tmp_path, "{type: digital_out, device: nano, pin: 7, threshold: 5.0, sample_time: 0.01}").run()
    k = np.isclose(r.t % 0.01, 0, atol=1e-9)
    np.testing.assert_array_equal(r["b.y"][k], (r["src.y"][k] > 5.0).astype(float))
    m = gflow.load(write(tmp_path, """\
        gflow: 1
        name: ser
        simulation: {stop: 0.05}
        blocks:
          s: {type: serial_in, device: scope, field: 2, sim_value: 3.25, sample_time: 0.01}
        log: [s.y]
        """, "ser.yaml"))
    assert np.all(m.run()["s.y"] == 3.25)


def test_the_rig_twin_and_the_rig_have_the_same_ports_and_the_twin_reads_the_tables_inverse(tmp_path):
    sim = gflow.load(RIG_SIM, settings={"stop": 0.5})
    assert [a.info.name for a in sim.checked.atoms if a.info.block.type_name == "pwm_out"] == ["pwm"]
    r = sim.run()
    assert r.ok
    # with the command at 0 the beam rests: y = deflection 0, within one ADC count in mm
    one_count_mm = 5.0 / 1023 / ((2.33 - 2.2) / 0.25)
    assert np.max(np.abs(r["y"])) <= one_count_mm


# --- gflow check --target hardware ---------------------------------------------------------------

def check(capsys, *argv) -> tuple[int, str]:
    status = cli.main(["check", *argv])
    cap = capsys.readouterr()
    return status, cap.err + cap.out


def codes(text: str) -> list[str]:
    import re
    return re.findall(r"error\[(E\d+)\]", text)


@pytest.mark.parametrize("name", ["maglev_pid.yaml", "maglev_leadlag.yaml"])
def test_the_paper_diagrams_check_for_both_targets(capsys, name):
    path = os.path.join(DIAGRAMS, name)
    assert check(capsys, path)[0] == 0
    status, text = check(capsys, "--target", "hardware", path, "--plan")
    assert status == 0, text
    assert "beam/adc (analog_in)" in text and "beam/pwm (pwm_out)" in text
    assert "beam (transfer_function)" not in text


def test_every_hardware_mistake_is_reported_at_once_with_its_place(capsys, tmp_path):
    path = write(tmp_path, f"""\
        gflow: 1
        name: bad
        blocks:
          src:  {{type: constant, value: 1.0}}
          pwm:  {{type: pwm_out, device: nano, pins: [9, 4], sample_time: 0.01}}
          pwm2: {{type: pwm_out, device: nano, pins: [9], sample_time: 0.025}}
          led:  {{type: digital_out, device: nano, pin: 1, sample_time: 0.01}}
          adc:  {{type: analog_in, device: nano, channels: [0, 8], sample_time: 0.01}}
          ser:  {{type: serial_in, device: nano, sample_time: 0.01}}
          gone: {{type: analog_in, device: nanoo, sample_time: 0.01}}
          out:  {{type: gain, k: 2.0}}
        wires:
          - src -> pwm, pwm2, led
          - adc.a0 -> out
        devices:
          nano: {{protocol: linx, port: /dev/ttyUSB0, baud: 115200, retry: 3}}
          scope: {{protocol: serial, baud: fast}}
        """)
    status, text = check(capsys, "--target", "hardware", path)
    assert status == 2
    assert sorted(codes(text)) == sorted(["E442", "E443", "E445", "E442", "E442", "E447", "E440", "E441", "E441"])
    assert f"{path}:5:45: error[E442]: block 'pwm': pin D4 cannot be PWM on a Nano" in text
    assert f"{path}:6:45: error[E443]: pin D9 of device 'nano' is driven by 'pwm' and by 'pwm2'" in text
    assert "hardware block 'pwm2' runs every 0.025 s, which is not a whole number of ticks of 0.01 s" in text
    assert "give it a multiple of 0.01 s (e.g. 0.02)" in text
    assert "pin D1 cannot be written on a Nano" in text and "D0/D1 carry the serial link" in text
    assert "analog channel 8 not on a Nano" in text
    assert "block 'ser' (serial_in) is on device 'nano', whose protocol is linx" in text
    assert f"{path}:10:35: error[E440]: block 'gone' (analog_in) names device 'nanoo'" in text
    assert "did you mean 'nano'?" in text and "did you mean 'retries'?" in text
    assert "device 'scope': bad baud 'fast'" in text
    # the same diagram simulates: the twins need no board
    assert check(capsys, path)[0] == 0


def test_a_hardware_entry_with_other_ports_is_named_even_when_its_wires_break(capsys, tmp_path):
    path = write(tmp_path, """\
        gflow: 1
        name: swap
        blocks:
          src:  {type: constant, value: 1.0}
          rig:  {type: gain, k: 1.0, hardware: {type: constant, value: 0.0}}
          out:  {type: gain, k: 2.0}
        wires:
          - src -> rig
          - rig -> out
        """)
    status, text = check(capsys, "--target", "hardware", path)
    assert status == 2 and "E444" in codes(text)
    assert "the hardware entry of block 'rig' has other ports than the block" in text
    assert "inputs: u in simulation, none on hardware" in text
    assert check(capsys, path)[0] == 0


def test_device_overrides_and_missing_ports(capsys, tmp_path):
    path = write(tmp_path, """\
        gflow: 1
        name: noport
        blocks:
          adc: {type: analog_in, device: nano, sample_time: 0.01}
        log: [adc.y]
        devices:
          nano: {protocol: linx}
        """)
    status, text = check(capsys, "--target", "hardware", path)
    assert status == 2 and "device 'nano' has no port" in text and "--device nano=URL" in text
    assert check(capsys, "--target", "hardware", path, "--device", "nano=socket://127.0.0.1:5555")[0] == 0
    status, text = check(capsys, "--target", "hardware", path, "--device", "nanno=/dev/ttyUSB1")
    assert status == 2 and "E446" in codes(text) and "did you mean 'nano'?" in text


def test_set_reaches_into_the_hardware_entry_under_target_hardware():
    path = os.path.join(DIAGRAMS, "maglev_pid.yaml")
    _, checked, _ = api.check(path, target="hardware", set={"beam/pwm.supply": 24.0})
    pwm = next(a for a in checked.atoms if a.info.name == "beam/pwm")
    assert pwm.info.params.supply == 24.0
    with pytest.raises(gflow.errors.DiagramError, match="'beam' is not a subsystem"):
        api.check(path, set={"beam/pwm.supply": 24.0})  # in simulation beam is the model: no pwm inside


def test_block_reference_lists_the_hardware_blocks(capsys):
    assert cli.main(["blocks", "pwm_out"]) == 0
    text = capsys.readouterr().out
    assert "MDD3A" in text and "actuation" in text and "next_tick" in text


# --- what the blocks declare, and the board they are checked against --------------------------

def test_each_hardware_block_declares_its_io_kind_channels_and_actuation():
    from gflow.block import REGISTRY, convert_params
    from gflow.iodecl import ANALOG_IN, AT_ONCE, DIGITAL_OUT, LINE_IN, NEXT_TICK, PWM_OUT, IODecl

    def decl(type_name, **raw):
        cls = REGISTRY[type_name]
        params, problems = convert_params(cls, raw)
        assert not problems
        block = cls()
        return block.hardware_io(block.prepare(params))

    assert decl("analog_in", device="nano", channels=[0, 3], sample_time=0.01) == \
        IODecl(ANALOG_IN, "nano", (0, 3), "channels", full_scale=1023.0)
    assert decl("analog_in", device="nano", unit="counts", sample_time=0.01).full_scale is None
    assert decl("pwm_out", device="nano", pins=[9, 10], sample_time=0.01) == \
        IODecl(PWM_OUT, "nano", (9, 10), "pins", actuation=AT_ONCE, safe=0.0)
    assert decl("pwm_out", device="nano", pins=[9], actuation="next_tick", sample_time=0.01).actuation == NEXT_TICK
    assert decl("digital_out", device="nano", pin=7, actuation="next_tick", sample_time=0.01) == \
        IODecl(DIGITAL_OUT, "nano", (7,), "pin", actuation=NEXT_TICK, safe=0.0)
    assert decl("serial_in", device="scope", field=2, timeout=0.5, sample_time=0.01) == \
        IODecl(LINE_IN, "scope", (2,), "field", timeout_s=0.5)
    assert REGISTRY["gain"]().hardware_io(None) is None
    with pytest.raises(ValueError, match="unknown I/O kind"):
        IODecl("stepper", "nano", (1,), "pin")
    with pytest.raises(ValueError, match="unknown actuation"):
        IODecl(PWM_OUT, "nano", (9,), "pins", actuation="later")


def test_readings_go_in_and_commands_come_out_through_the_blocks_state(tmp_path):
    """What a device does each tick, without one: readings handed in before the hit are what the
    input block outputs at it; the output block's command after the hit is its signed duty."""
    from gflow.hardware.binding import hardware_blocks
    from gflow.simulate import Simulation

    m = gflow.load(write(tmp_path, """\
        gflow: 1
        name: io
        simulation: {stop: 0.05, solver: rk4, step: 1.0e-3}
        blocks:
          adc: {type: analog_in, device: nano, channels: [0, 3], sample_time: 0.01}
          pwm: {type: pwm_out, device: nano, pins: [9, 10], supply: 12.0, sample_time: 0.01}
        wires:
          - adc.a3 -> pwm
        log: [adc.a0, adc.a3, pwm.y]
        devices:
          nano: {protocol: linx, port: /dev/null}
        """))
    bound = {b.name: b for b in hardware_blocks(m.checked, m.plan)}
    assert sorted(bound) == ["adc", "pwm"] and bound["adc"].slot[1] - bound["adc"].slot[0] == 2
    sim = Simulation(m.system, m.settings)
    with sim.numerics():
        for k, volts in enumerate([1.25, -3.0, 30.0]):
            t = 0.01 * k
            if k:
                sim.advance_to(t)
            bound["adc"].hand_in(m.system.Z, [0.5, volts])
            sim.events()
            assert sim.rows[-1][:2] == (0.5, volts)
            duty = bound["pwm"].command(m.system.Z, t)
            assert duty == math.copysign(linx_duty(volts, 12.0), volts)
            assert sim.rows[-1][2] == pytest.approx(duty * 12.0 / 255, abs=1e-12)
    # between the hits the reading is held
    assert sim.rows[-1][1] == 30.0 and not bound["adc"].due(0.015) and bound["adc"].due(0.02)


def test_the_pin_tables_are_the_boards(capsys, tmp_path, monkeypatch):
    """The target check reads the board description: another board, other channels and pins."""
    from gflow import hardware_check
    from gflow.hardware.boards import NANO, Board

    small = Board("Mini", analog_inputs=tuple(range(4)), digital_pins=tuple(range(10)), serial_pins=(0, 1),
                  pwm_pins=(3, 5), adc_bits=12, adc_reference_v=3.3)
    path = write(tmp_path, """\
        gflow: 1
        name: mini
        blocks:
          src: {type: constant, value: 1.0}
          pwm: {type: pwm_out, device: nano, pins: [9], sample_time: 0.01}
          led: {type: digital_out, device: nano, pin: 11, sample_time: 0.01}
          adc: {type: analog_in, device: nano, channels: [5], sample_time: 0.01}
        wires:
          - src -> pwm, led
        devices:
          nano: {protocol: linx, port: /dev/null}
        """)
    assert check(capsys, "--target", "hardware", path)[0] == 0     # all of it is on a Nano
    monkeypatch.setattr(hardware_check, "BOARD", small)
    status, text = check(capsys, "--target", "hardware", path)
    assert status == 2 and sorted(codes(text)) == ["E442", "E442", "E442"]
    assert "pin D9 cannot be PWM on a Mini" in text and "a Mini has PWM on D3 and D5" in text
    assert "pin D11 cannot be written on a Mini" in text and "digital pins D0..D9, and D0/D1 carry" in text
    assert "analog channel 5 not on a Mini" in text and "use channels 0..3" in text
    assert NANO.adc_max == 1023 and small.adc_max == 4095 and NANO.digital_outputs == tuple(range(2, 14))
