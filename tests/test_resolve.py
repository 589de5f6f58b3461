"""gflow.resolve: a block's parameters converted, validated and prepared, in that order, each stage's problems said."""

from __future__ import annotations

import os

import numpy as np
import pytest

from gflow.block import Block, Param
from gflow.errors import Pos
from gflow.library import load_library
from gflow.model import BlockSpec, Value
from gflow.params import FLOAT
from gflow.resolve import resolve_block, resolve_spec

REGISTRY = load_library()
PID = REGISTRY["pid"]


class _FailsToPrepare(Block):
    """A block whose prepare divides by a parameter its checks let be 0 (not registered: no type_name)."""

    params = (Param("d", FLOAT, default=0.0),)

    def prepare(self, p):
        p.inv = 1.0 / p.d
        return p


def test_convert_fills_defaults_and_converts_written_text():
    res = resolve_block(PID, {"kp": "1e-4", "ki": 2}, upto="convert")  # PyYAML reads 1e-4 as a string
    assert res.ok and res.info is None
    assert res.params.kp == 1e-4 and isinstance(res.params.kp, float)
    assert res.params.ki == 2.0 and res.params.kd == 0.0 and res.params.anti_windup == "clamping"


def test_convert_problems_stop_before_validate():
    res = resolve_block(REGISTRY["transfer_function"], {"den": "x"})
    stages = {(p.stage, p.param) for p in res.problems}
    assert stages == {("convert", "num"), ("convert", "den")}
    assert next(p for p in res.problems if p.param == "num").what == "required"
    assert not res.ok and res.info is None
    assert "num: missing" in res.text()


def test_validate_relates_parameters_and_says_the_fix():
    res = resolve_block(PID, {"kp": 1.0, "lower": 5.0, "upper": 1.0})
    (p,) = res.problems
    assert (p.stage, p.param) == ("validate", "lower") and p.fix == "make lower < upper"
    assert res.text() == "lower (5) is not below upper (1) (fix: make lower < upper)"
    assert resolve_block(PID, {"lower": 1.0, "upper": 5.0}, upto="validate").ok


def test_prepare_gives_the_block_info_or_a_problem_never_a_traceback():
    res = resolve_block(PID, {"kp": 2.0, "ki": 3.0, "upper": 1.0}, name="c")
    assert res.ok and res.info.name == "c" and res.info.n_states == 1 and res.info.feedthrough
    assert res.params is res.info.params and res.params.hi == 1.0 and res.params.limited  # prepared
    bad = resolve_block(_FailsToPrepare, {})
    (p,) = bad.problems
    assert p.stage == "prepare" and p.what.startswith("ZeroDivisionError")
    assert resolve_block(_FailsToPrepare, {"d": 4.0}).params.inv == 0.25


def test_checked_values_are_checked_again_not_converted():
    arr = np.array([1.0, 8.1, 5994.0])
    res = resolve_block(REGISTRY["transfer_function"], {"num": [337.5]}, checked={"den": arr}, upto="convert")
    assert res.ok and res.params.den is arr
    bad = resolve_block(PID, {}, checked={"n": -1.0})
    assert [(p.stage, p.param) for p in bad.problems] == [("convert", "n")] and "must be > 0" in bad.problems[0].what


def test_spec_values_relative_paths_and_overrides(tmp_path):
    where = Pos(str(tmp_path / "sub" / "d.yaml"), 3, 5)
    spec = BlockSpec("src", "from_csv", {"file": Value("data.csv", where), "nonsense": Value(1, where)})
    res = resolve_spec(spec, REGISTRY["from_csv"], upto="convert")  # unknown names: the checker's to report
    assert res.ok and res.params.file == os.path.join(str(tmp_path / "sub"), "data.csv")
    given = resolve_spec(spec, REGISTRY["from_csv"], overrides={"file": "other.csv"}, upto="convert")
    assert given.params.file == "other.csv"  # a value from the command line is not relative to the file


def test_the_checker_reports_each_stage_with_its_code(tmp_path):
    from gflow.api import check
    from gflow.errors import DiagramError
    path = tmp_path / "d.yaml"
    path.write_text("gflow: 1\nblocks:\n  r: {type: step}\n  c: {type: pid, kp: 1, lower: 3, upper: 1}\n"
                    "  t: {type: transfer_function, den: [1, 2]}\nwires: [r -> c, c -> t]\n")
    with pytest.raises(DiagramError) as e:
        check(str(path))
    codes = sorted((d.code, d.what.split(":")[0]) for d in e.value.diagnostics)
    assert codes == [("E105", "block 't' (transfer_function) is missing parameter 'num'"),
                     ("E107", "block 'c' (pid)")]
