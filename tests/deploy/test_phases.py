"""When the deployed tick's statements run (gflow/deploy/phases.py), and the remembered table lookup.

The split moves statements between gf_prepare (ahead of the tick), gf_output (the duties' cone the
ADC counts reach) and gf_update (the rest): tick for tick, with the host writing parameters in
between, the duties and the log are those of the same statements run in one piece, bit for bit.
gf_interp_at (a table's slopes computed once, its last segment remembered) gives gf_interp's value
bit for bit, on float and double, for inputs that wander, jump, sit on the points, leave the table
and are not numbers.
"""

from __future__ import annotations

import ctypes
import re
import sys
from pathlib import Path

import numpy as np
import pytest

from gflow.codegen import c as c_renderer
from gflow.deploy import phases
from gflow.deploy.emit import deploy
from gflow.native.build import compiler, load

sys.path.insert(0, str(Path(__file__).resolve().parent))
from test_emit import rig_diagram  # noqa: E402

pytestmark = pytest.mark.skipif(compiler() is None, reason="no C compiler")
ROOT = Path(__file__).resolve().parents[2]


def test_the_duties_cone_before_the_write_the_counts_free_part_ahead_the_rest_after():
    note = "  /* b */"
    stmts = [phases.Stmt.of(note, line) for line in (
        "  s0_0 = ((t >= LA[1]) ? LA[0] : LA[2]);",   # a source: no count reaches it
        "  w1_0 = (LA[3] * gf_x[0]);",                 # a gain times a state
        "  s2_0 = (((float)adc[0]) * LA[4]);",          # the reading
        "  s3_0 = ((s0_0 - s2_0) + w1_0);",             # the error and the state's part
        "  s4_0 = (s3_0 * 2.0f);",                      # logged only
        "  d0 = ((s3_0 > 0.0f) ? s3_0 : 0.0f);",
        "  w5_0 = (gf_x[1] * LA[5]);")]                 # neither the duties' nor the counts'
    duty = phases.Stmt.of(note, "  pwm[0] = (GF_PWM_T)d0;")
    split = phases.split(stmts, [duty])
    assert [s.target for s in split.ahead] == ["s0_0", "w1_0"]
    assert [s.target for s in split.before] == ["s2_0", "s3_0", "d0", "pwm[0]"]
    assert [s.target for s in split.after] == ["s4_0", "w5_0"]


LEAD_LAG = """gflow: 1
name: lead_lag_deployed
simulation: {stop: 1.0, solver: rk4, step: 1.0e-4}
blocks:
  ref:  {type: sine, amplitude: 0.2, frequency: 2.0, offset: 0.3}
  err:  {type: sum, signs: "+-"}
  ll:   {type: lead_lag, kc: 11.0, lead_zero: -180.0, lead_pole: -750.0, lag_zero: -0.001, lag_pole: -0.0001}
  lim:  {type: saturation, lower: -12.0, upper: 12.0}
  beam: {type: subsystem, diagram: parts/beam_rig_sim_1khz.yaml,
         hardware: {type: subsystem, diagram: parts/beam_rig_nano_1khz.yaml}}
wires: [ref -> err.u1, beam.y -> err.u2, err -> ll, ll -> lim, lim -> beam.u]
log: [ref.y, beam.y, lim.y, beam/pwm.y]
"""


def lead_lag_diagram(tmp_path: Path) -> Path:
    """The paper's lead-lag (discretized by Tustin on the chip) after a sine reference, on the rig at 1 kHz."""
    (tmp_path / "parts").mkdir(exist_ok=True)
    for name in ("beam_rig_sim_1khz.yaml", "beam_rig_nano_1khz.yaml"):
        (tmp_path / "parts" / name).write_text((ROOT / "diagrams/parts" / name).read_text())
    path = tmp_path / "lead_lag.yaml"
    path.write_text(LEAD_LAG)
    return path


def _one_piece(stmts, duties):
    return phases.Phases([], list(stmts) + list(duties), [])


@pytest.mark.parametrize("which", ["maglev_pid_deployed", "continuous_pid_tustin", "lead_lag_sine"])
def test_the_split_tick_computes_what_the_tick_in_one_piece_computes(which, tmp_path, monkeypatch):
    from gflow.deploy.hostsim import HostModel
    path = {"maglev_pid_deployed": lambda: str(ROOT / "diagrams/maglev_pid_deployed.yaml"),
            "continuous_pid_tustin": lambda: str(rig_diagram(tmp_path)),
            "lead_lag_sine": lambda: str(lead_lag_diagram(tmp_path))}[which]()
    split = deploy(path)
    with monkeypatch.context() as m:
        m.setattr(phases, "split", _one_piece)
        whole = deploy(path)
    assert "static void gf_prepare(void) {\n}" not in split.c_source  # something is prepared ahead
    assert "if (!gf_ready) gf_prepare();" not in whole.c_source
    prepare = split.c_source[split.c_source.index("static void gf_prepare"):split.c_source.index("void gf_output")]
    if which == "maglev_pid_deployed":  # the sampled PID's past part: a statement of its own
        assert "/* pid: pid */" in prepare
    else:  # a part of a statement the counts reach, computed ahead
        assert re.search(r"w\d+_100 = ", prepare)
    if which == "lead_lag_sine":
        assert "sinf(" in prepare
    a, b = HostModel(split), HostModel(whole)
    rng = np.random.default_rng(3)
    counts = np.clip(np.cumsum(rng.integers(-6, 7, 3000)) + 480, 0, 1023)
    counts[rng.integers(0, 3000, 40)] = rng.choice([0, 1023, 200, 800], 40)  # jumps, the table's ends
    slots = {k: s.value for k, s in enumerate(split.slots)}
    for k, c in enumerate(counts):
        if k % 97 == 50:  # the host writes a value between two ticks
            slot = int(rng.integers(0, len(slots)))
            new = float(np.float32(slots[slot] * rng.uniform(0.5, 1.5) + rng.uniform(-0.1, 0.1)))
            a.set({slot: new})
            b.set({slot: new})
        assert a.tick([c]) == b.tick([c]), k
        assert a.logged() == b.logged(), k


HELPERS = {real: c_renderer.prelude(real) + c_renderer.interp_at_helper(real) for real in ("float", "double")}


def _driver(real: str) -> str:
    return HELPERS[real].replace("#include <math.h>", "#include <math.h>\n#include <stdint.h>") + f"""
void run(const {real} *x, const {real} *y, int n, const {real} *v, int m, {real} *plain, {real} *at) {{
  {real} s[64];
  uint16_t seg = 0;
  gf_interp_slopes(x, y, s, n);
  for (int i = 0; i < m; ++i) {{
    plain[i] = gf_interp(v[i], x, y, n);
    at[i] = gf_interp_at(v[i], x, y, s, &seg, n);
  }}
}}
"""


@pytest.mark.parametrize("real", ["float", "double"])
def test_the_remembered_lookup_is_gf_interp_bit_for_bit(real):
    lib = load(_driver(real))
    ct, dt = (ctypes.c_float, np.float32) if real == "float" else (ctypes.c_double, np.float64)
    rng = np.random.default_rng(11)
    tables = [(np.array([0.93, 0.976, 1.4, 1.9, 2.2, 2.33, 2.38, 2.43, 2.45, 2.46, 2.48, 2.49, 2.51]),
               np.arange(13) * 0.25), (np.array([-1.0, 2.0]), np.array([3.0, -1.0]))]
    for n in (3, 5, 9, 40):
        x = np.sort(rng.choice(rng.uniform(-5, 5, 400), n, replace=False))
        tables.append((x, rng.uniform(-3, 3, n)))
    for x, y in tables:
        x, y = x.astype(dt), y.astype(dt)
        walk = np.cumsum(rng.normal(0, 0.02 * (x[-1] - x[0]), 600)) + x[len(x) // 2]
        special = np.concatenate([x, y, [np.nan, np.inf, -np.inf, -0.0, 0.0, x[0] - 1, x[-1] + 1]])
        v = np.concatenate([walk, rng.uniform(x[0] - 1, x[-1] + 1, 300), rng.permutation(special), walk[::-1]])
        v = v.astype(dt)
        m = len(v)
        plain, at = (ct * m)(), (ct * m)()
        arr = lambda a: (ct * len(a))(*a.tolist())  # noqa: E731
        lib.run(arr(x), arr(y), len(x), arr(v), m, plain, at)
        p, q = np.array(plain[:], dtype=dt), np.array(at[:], dtype=dt)
        assert np.array_equal(np.isnan(p), np.isnan(q))
        ok = ~np.isnan(p)
        assert np.array_equal(p[ok].view(np.uint32 if real == "float" else np.uint64),
                              q[ok].view(np.uint32 if real == "float" else np.uint64))
