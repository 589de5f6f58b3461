"""The deployed model: a diagram's hardware variant as float32 C for the ATmega328P (model.h, model.c).

`deploy(path)` checks the diagram with its `hardware:` swaps applied (as --target hardware),
makes every block a Part (gflow.deploy.parts: its kernel statements, continuous blocks
discretized at the tick), orders them, renders every statement with gflow.codegen.c on float
and writes a tick in two functions (docs: notes/s6/cinterface.md part 4; gf_tick is the two in a
row), as generated controller code splits it so that the duties go out before the states move:
gf_output, the sources' time t = k / rate from the tick count, the ADC counts in (analog_in's
statements turn them into volts), every block's outputs in dependency order, the PWM duties
out (pwm_out's statements), the logged signals into gf_log; gf_update, every state to its next
value (the blocks' next-state statements, which may read the outputs' temporaries and signals:
those are static, not locals) and the tick count. Every parameter-dependent number is a
slot of gf_param (gflow.deploy.slots), so `retune` re-writes the statements with new values and
returns the slots to write, no rebuild. A block with no C form, a block at another rate, an
algebraic loop the discretization made, or a tick that does not fit its period (the estimate of
gflow.deploy.cycles) is refused before anything is built: a DiagramError at the block's
file:line (exit status 2).
"""

from __future__ import annotations

import re
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..codegen import c as c_renderer
from ..errors import DiagnosticSink, Pos
from . import cycles
from . import phases
from . import discretize as dz
from .parts import Part, Refusal, part_of
from .slots import Slot, SlotLiterals

TICK = "E461"   # a tick that does not fit its period
LOOP = "E464"   # an algebraic loop (a discretized block with feedthrough in a loop of the chip's)
METHOD = "E463"  # an unknown discretization method
_TABLE = re.compile(r"\(\(const float\[\]\)\{([^{}]*)\}\)")


@dataclass
class DeployedModel:
    """The C of a deployed diagram and what the host needs to know of it."""

    c_source: str
    header: str
    rate_hz: float
    adc_channels: tuple[int, ...]
    pwm_pins: tuple[int, ...]
    log_names: list[str]
    slots: list[Slot]
    summary: list[str]
    estimate: cycles.Estimate
    statements: list[str] = field(default_factory=list)  # the tick's kernel statements, renamed (C names)
    source: str | None = None      # the diagram's path
    sets: dict = field(default_factory=dict)
    method: str = dz.DEFAULT
    adc_offsets: tuple[float, ...] = ()  # per ADC channel: counts its analog_in adds before scaling (decode: mid)

    @property
    def params(self) -> dict[int, tuple[str, str, float]]:
        """slot -> (block, parameter, value)."""
        return {s.index: (s.block, s.what, s.value) for s in self.slots}

    def write(self, directory) -> tuple[Path, Path]:
        """model.h and model.c in directory."""
        d = Path(directory)
        d.mkdir(parents=True, exist_ok=True)
        (d / "model.h").write_text(self.header, encoding="utf-8")
        (d / "model.c").write_text(self.c_source, encoding="utf-8")
        return d / "model.h", d / "model.c"

    def retune(self, sets: dict) -> dict[int, float]:
        """The slots a `--set block.param=value` changes and their new values (float32), from the
        statements written again with the new parameters; a DiagramError when the change needs a
        rebuild (the statements differ: a gain set to or from 0, another table, another rate)."""
        if self.source is None:
            raise ValueError("retune needs the diagram's path (a model made by deploy())")
        new = deploy(self.source, sets={**self.sets, **sets}, method=self.method, rate_hz=self.rate_hz)
        if new.statements != self.statements or len(new.slots) != len(self.slots):
            sink = DiagnosticSink()
            sink.error(Pos("<command line>"), "E465", "--set " + ", ".join(f"{k}={v}" for k, v in sets.items())
                       + " changes the deployed model's statements, not only its values",
                       why="a value that makes a term appear or vanish (a gain to or from 0), a table or a "
                           "structural setting is compiled into the firmware",
                       fix="rebuild: run gflow run --target deployed again with the --set")
            sink.raise_if_errors()
        return {s.index: float(np.float32(n.value)) for s, n in zip(self.slots, new.slots)
                if np.float32(s.value) != np.float32(n.value)}


def _names(part: Part, sig, x_at: int, adc_at: int, pwm_at: int) -> dict[str, str]:
    """Part's kernel names -> the C names of gf_output / gf_update."""
    names = {f"w{k}": f"w{part.atom}_{k}" for k in range(16)}
    if part.adc:
        names.update({f"u{k}": f"((float)adc[{adc_at + k}])" for k in range(len(part.adc))})
    else:
        names.update({f"u{k}": sig(*d) for k, d in enumerate(part.drivers) if d is not None})
    names.update({f"y{j}": sig(part.atom, j) for j in range(part.n_out)})
    names.update({f"y{part.n_out + k}": f"d{pwm_at + k}" for k in range(len(part.pins))})
    names.update({f"x{k}": f"gf_x[{x_at + k}]" for k in range(part.n_x)})
    names.update({f"dx{k}": f"n{x_at + k}" for k in range(part.n_x)})
    return names


def order(parts: dict[int, Part], plan_order: list[int]) -> tuple[list[int], list[int]]:
    """The parts in an order where each feedthrough part comes after its drivers (plan order kept where
    it can be); a part left out is in an algebraic loop (returned second)."""
    done: list[int] = []
    placed: set[int] = set()
    pending = [i for i in plan_order if i in parts]
    progress = True
    while pending and progress:
        progress = False
        for i in list(pending):
            p = parts[i]
            deps = [d[0] for d in p.drivers if d is not None] if p.feedthrough else []
            if all(j in placed or j not in parts for j in deps):
                done.append(i)
                placed.add(i)
                pending.remove(i)
                progress = True
                break
    return done, pending


def _rate(checked, rate_hz: float | None) -> tuple[float, Refusal | None]:
    periods = [a.info.timing[0] for a in checked.atoms if a.info.block.hardware and isinstance(a.info.timing, tuple)]
    if rate_hz:
        return 1.0 / rate_hz, None
    if not periods:
        return 0.0, Refusal(checked.diagram.pos if hasattr(checked.diagram, "pos") else Pos(str(checked.diagram)),
                            "E462", "the diagram's hardware variant has no hardware block",
                            "the chip's tick is the hardware blocks' sample_time, and they are its inputs and outputs",
                            "give the blocks that meet the rig a hardware: entry (analog_in, pwm_out)")
    return min(periods), None


def emit(checked, plan, *, method: str | None = None, rate_hz: float | None = None, source: str | None = None,
         sets: dict | None = None) -> DeployedModel:
    """The deployed model of a checked hardware variant (DiagramError on the first thing it cannot run);
    method None: the diagram's `simulation: discretize:` (tustin by default)."""
    sink = DiagnosticSink()
    method = method or checked.settings.discretize
    if method not in dz.METHODS:
        sink.error(Pos("<command line>"), METHOD, f"unknown discretization method '{method}'",
                   why="methods: " + ", ".join(dz.METHODS), fix=f"use one of them ({dz.DEFAULT} is the default)")
        sink.raise_if_errors()
    T, bad = _rate(checked, rate_hz)
    if bad is not None:
        sink.error(bad.pos, bad.code, bad.what, why=bad.why, fix=bad.fix)
        sink.raise_if_errors()
    rate = 1.0 / T
    rate = float(round(rate)) if abs(rate - round(rate)) < 1e-9 * rate else rate
    w = SlotLiterals()
    parts: dict[int, Part] = {}
    for i, atom in enumerate(checked.atoms):
        made = part_of(i, atom, plan, T, rate, method, w)
        if isinstance(made, Refusal):
            sink.error(made.pos, made.code, made.what, why=made.why, fix=made.fix)
        else:
            parts[i] = made
    sink.raise_if_errors()
    seq, looped = order(parts, list(plan.order))
    if looped:
        a = checked.atoms[looped[0]]
        sink.error(a.spec.pos, LOOP, "an algebraic loop on the chip through " + ", ".join(
            f"'{checked.atoms[i].info.name}'" for i in looped),
            why=f"discretized by {method}, a block passes its input straight to its output, and the loop has no "
                "state between",
            fix="use discretize: zoh (no feedthrough in a strictly proper block), or add a delay")
        sink.raise_if_errors()
    model = _render(checked, parts, seq, rate, w.slots, method)
    model.source, model.sets = source, dict(sets or {})
    if not model.estimate.fits(rate):
        hw = [a for a in checked.atoms if a.info.block.hardware]
        spec = hw[0].spec if hw else checked.atoms[0].spec
        v = spec.params.get("sample_time")
        pos = getattr(v, "pos", spec.pos)
        most = int(cycles.UTILIZATION * cycles.F_CPU / model.estimate.cycles)
        sink.error(pos, TICK, f"the tick does not fit its period: {model.estimate.describe(rate)}",
                   why="the chip must finish a tick before the timer starts the next one, with time left for the link; "
                       "counted: " + ", ".join(f"{v} {k}" for k, v in sorted(model.estimate.ops.items())),
                   fix=f"a slower rate (at most about {most} Hz), or fewer or cheaper blocks on the chip")
        sink.raise_if_errors()
    return model


def _hoist(body: list[str]) -> tuple[list[str], list[str]]:
    """Compound-literal tables moved into static arrays: (the arrays' definitions, the body)."""
    tables: dict[str, str] = {}

    def name(m: re.Match) -> str:
        values = m.group(1)
        if values not in tables:
            tables[values] = f"gf_table{len(tables)}"
        return tables[values]

    out = [_TABLE.sub(name, line) for line in body]
    defs = [f"static const float {n}[{v.count(',') + 1}] = {{{v}}};" for v, n in tables.items()]
    return defs, out


def _render(checked, parts: dict[int, Part], seq: list[int], rate: float, slots: list[Slot],
            method: str) -> DeployedModel:
    sig_of = checked.signals
    log = [n for n in checked.log if sig_of[n][0] in parts]

    def sig(i: int, j: int) -> str:
        return f"s{i}_{j}"

    x_at, adc_at, pwm_at, n_x, adc, pins, offsets = {}, {}, {}, 0, [], [], []
    for i in seq:
        p = parts[i]
        x_at[i], adc_at[i], pwm_at[i] = n_x, len(adc), len(pins)
        n_x += p.n_x
        adc += list(p.adc)
        offsets += [p.adc_offset] * len(p.adc)
        pins += list(p.pins)
    outputs, duties, updates, statements, x0 = [], [], [], [], []
    for i in seq:
        p = parts[i]
        names = _names(p, sig, x_at[i], adc_at[i], pwm_at[i])
        note = f"  /* {p.name}: {p.type_name} */"
        for line in p.kernel.output:
            outputs.append(phases.Stmt.of(note, "  " + c_renderer.render(line, names, "float"), line, names))
            statements.append(c_renderer.render(line, names, "float"))
        duties += [phases.Stmt.of(note, f"  pwm[{pwm_at[i] + k}] = (GF_PWM_T)d{pwm_at[i] + k};")
                   for k in range(len(p.pins))]
        if p.n_x:
            updates.append(f"  /* {p.name}: the next state */")
            for line in p.kernel.derivative:
                updates.append("  " + c_renderer.render(line, names, "float"))
                statements.append(c_renderer.render(line, names, "float"))
            updates += [f"  gf_x[{x_at[i] + k}] = n{x_at[i] + k};" for k in range(p.n_x)]
            x0 += p.x0
    split = phases.split(outputs, duties)
    logs = ["  /* the logged signals */"] + [f"  gf_log[{k}] = {sig(*sig_of[n])};" for k, n in enumerate(log)]
    bodies = [phases.lines(split.ahead), phases.lines(split.before), phases.lines(split.after) + logs + updates]
    tables, joined = _hoist([ln for b in bodies for ln in b])
    joined, lookups, n_seg = phases.remembered_lookups(joined)
    cut = np.cumsum([len(b) for b in bodies])
    bodies = [joined[:cut[0]], joined[cut[0]:cut[1]], joined[cut[1]:]]
    used = [phases.names(b) for b in bodies]
    shared = _sorted({v for k, u in enumerate(used) for v in u if any(v in o for j, o in enumerate(used) if j != k)})
    heads = [_head(b, u - set(shared), rate) for b, u in zip(bodies, used)]
    uses_t = any(phases.uses_t(b) for b in bodies)
    local = _sorted(set().union(*used))
    all_lines = [ln for i in seq for ln in parts[i].kernel.output + parts[i].kernel.derivative]
    extra = Counter(convert=len(adc) + len(pins) + (2 if uses_t else 0), div=1 if uses_t else 0,
                    store=len(log) + n_x)
    est = cycles.estimate(all_lines, n_adc=len(adc), pins=pins, n_log=len(log), n_state=n_x,
                          n_param=len(slots), n_table=sum(int(t.split("[")[1].split("]")[0]) for t in tables),
                          n_locals=len(local), extra=extra)
    write = cycles.to_write([st.kernel for st in split.before if st.kernel], n_adc=len(adc), pins=pins)
    summary = [p.summary for i in seq if (p := parts[i]).summary]
    summary.append(f"tick: {dz.rate_text(rate)}, {len(seq)} blocks, {n_x} states, {len(slots)} tunable values, "
                   f"{len(adc)} ADC channel{'s' if len(adc) != 1 else ''} in, {len(pins)} PWM pin"
                   f"{'s' if len(pins) != 1 else ''} out, {len(log)} logged")
    summary.append(f"estimate: {est.describe(rate)}; flash about {est.flash_bytes} B, RAM about {est.ram_bytes} B "
                   "(the model alone)")
    summary.append(f"duties: written about {write} cycles ({1e6 * write / cycles.F_CPU:.0f} us) after the tick is due: "
                   f"{_n(len(split.ahead), 'statement')} prepared ahead, {len(split.before) - len(pins)} before the write, "
                   f"{len(split.after)} after it")
    name = getattr(checked.diagram, "name", None) or "diagram"
    header = _header(name, rate, len(adc), len(pins), len(slots), len(log))
    c_source = _source(name, rate, adc, pins, slots, log, x0, tables, shared, list(zip(heads, bodies)),
                       lookups, n_seg, summary)
    return DeployedModel(c_source, header, rate, tuple(adc), tuple(pins), log, slots, summary, est, statements,
                         method=method, adc_offsets=tuple(offsets))


def _sorted(names) -> list[str]:
    return sorted(names, key=lambda s: (s[0], len(s), s))


def _head(body: list[str], local: set[str], rate: float) -> list[str]:
    """A function's declarations: t from the tick count where its statements read it, its locals."""
    names = _sorted(local)
    head = ([f"  const float t = (float)gf_k / {c_renderer.literal(rate, 'float')};"]
            if any(re.search(r"\bt\b", line) for line in body) else [])
    head += [f"  float {', '.join(names[k:k + 10])};" for k in range(0, len(names), 10)]
    text = "\n".join(body)
    return head + [f"  (void){v};" for v in names if len(re.findall(rf"\b{v}\b", text)) == 1]  # set, never read


def _dim(n: int) -> int:
    return max(n, 1)  # C has no empty arrays: one unused entry


def _header(name: str, rate: float, n_adc: int, n_pwm: int, n_param: int, n_log: int) -> str:
    rate_c = f"{int(rate)}u" if float(rate).is_integer() else f"{rate!r}"
    return f"""/* model.h: the deployed model of '{name}', generated by gflow (gflow/deploy/emit.py). Do not edit. */
#ifndef GF_MODEL_H
#define GF_MODEL_H
#include <stdint.h>
#define GF_RATE_HZ {rate_c}     /* the tick rate */
#define GF_N_ADC {n_adc}           /* analog channels read each tick, in order */
#define GF_N_PWM {n_pwm}           /* PWM pins written each tick, in order */
#define GF_N_PARAM {n_param}        /* tunable literal slots (float) */
#define GF_N_LOG {n_log}           /* logged signals (float) */
#ifndef GF_ADC_T
#define GF_ADC_T uint16_t   /* an ADC count (the host's float twin may define it as float) */
#endif
#ifndef GF_PWM_T
#define GF_PWM_T uint8_t    /* a duty, 0..255 */
#endif
extern const uint8_t gf_adc_channels[{_dim(n_adc)}];  /* 0..7 */
extern const uint8_t gf_pwm_pins[{_dim(n_pwm)}];      /* Arduino pin numbers */
extern float gf_param[{_dim(n_param)}];  /* from the diagram; the host may overwrite between ticks */
extern float gf_log[{_dim(n_log)}];      /* the logged signals after the last tick */
void gf_reset(void);                /* every state to its initial value, tick count 0 */
void gf_param_changed(void);        /* call after writing gf_param: the next gf_output takes the new values */
/* A tick, t = k / GF_RATE_HZ, in two parts (as generated controller code splits it, the duties
 * first): gf_output computes the PWM duties (pwm) from this tick's ADC counts, the states and what
 * the last gf_update prepared for this tick; write the duties to the pins, then call gf_update,
 * which computes the other outputs and gf_log, moves every state to its next value and the tick
 * count k to k + 1, and prepares what the next duties need that no ADC count reaches. Nothing but
 * the parameters (then gf_param_changed) may change between them. */
void gf_output(const GF_ADC_T adc[{_dim(n_adc)}], GF_PWM_T pwm[{_dim(n_pwm)}]);
void gf_update(void);
void gf_tick(const GF_ADC_T adc[{_dim(n_adc)}], GF_PWM_T pwm[{_dim(n_pwm)}]);  /* gf_output, then gf_update */
#endif
"""


def _source(name, rate, adc, pins, slots, log, x0, tables, shared, funcs, lookups, n_seg, summary) -> str:
    lit = [c_renderer.literal(s.value, "float") for s in slots] or ["0.0f"]
    params = "\n".join(f"  {v},  /* {k}: {s.block}.{s.what} */" for k, (v, s) in enumerate(zip(lit, slots))) \
        or "  0.0f"
    x0_text = ", ".join(c_renderer.literal(v, "float") for v in x0) or "0.0f"
    logs = "\n".join(f" *   gf_log[{k}] = {n}" for k, n in enumerate(log))
    statics = "\n".join(["/* the values computed in one function and read in another (gf_prepare, gf_output, gf_update) */"]
                        + [f"static float {', '.join(shared[k:k + 10])};" for k in range(0, len(shared), 10)]) \
        if shared else ""
    lookup = "\n".join([f"static float {s}[{n - 1}];  /* the slopes of {x} -> {y} (gf_interp_slopes) */"
                        for x, y, n, s in lookups]
                       + ([f"static uint16_t gf_seg[{n_seg}];  /* each lookup's last segment */"] if n_seg else []))
    slopes = "".join(f"  gf_interp_slopes({x}, {y}, {s}, {n});\n" for x, y, n, s in lookups)
    segs = f"  for (int i = 0; i < {n_seg}; ++i) gf_seg[i] = 0;\n" if n_seg else ""
    (prep_head, prep), (out_head, out), (upd_head, upd) = funcs
    ready = "  if (!gf_ready) gf_prepare();\n" if prep else ""
    said = "\n".join(f" *   {s}" for s in summary)
    helpers = c_renderer.prelude("float") + (c_renderer.interp_at_helper("float") if lookups else "")
    return f"""/* model.c: the deployed model of '{name}' at {dz.rate_text(rate)}, generated by gflow from the
 * blocks' kernel statements (gflow/deploy/emit.py, gflow/deploy/phases.py). Do not edit.
{said}
 * logged:
{logs}
 */
#include "model.h"
{helpers}#define LA gf_param

const uint8_t gf_adc_channels[{_dim(len(adc))}] = {{{", ".join(map(str, adc)) or "0"}}};
const uint8_t gf_pwm_pins[{_dim(len(pins))}] = {{{", ".join(map(str, pins)) or "0"}}};
float gf_param[{_dim(len(slots))}] = {{
{params}
}};
float gf_log[{_dim(len(log))}];
static const float gf_x0[{_dim(len(x0))}] = {{{x0_text}}};
static float gf_x[{_dim(len(x0))}];
static uint32_t gf_k;
static uint8_t gf_ready;  /* what gf_prepare computes is this tick's */
{chr(10).join(tables)}
{lookup}
{statics}

void gf_reset(void) {{
  for (int i = 0; i < {len(x0)}; ++i) gf_x[i] = gf_x0[i];
  for (int i = 0; i < {_dim(len(log))}; ++i) gf_log[i] = 0.0f;
{slopes}{segs}  gf_k = 0;
  gf_ready = 0;
}}

void gf_param_changed(void) {{
  gf_ready = 0;
}}

/* what this tick's duties need that does not depend on its ADC counts */
static void gf_prepare(void) {{
{chr(10).join(prep_head + prep)}
  gf_ready = 1;
}}

void gf_output(const GF_ADC_T adc[{_dim(len(adc))}], GF_PWM_T pwm[{_dim(len(pins))}]) {{
  (void)adc;
  (void)pwm;
{ready}{chr(10).join(out_head + out)}
}}

void gf_update(void) {{
{chr(10).join(upd_head + upd)}
  ++gf_k;
  gf_prepare();
}}

void gf_tick(const GF_ADC_T adc[{_dim(len(adc))}], GF_PWM_T pwm[{_dim(len(pins))}]) {{
  gf_output(adc, pwm);
  gf_update();
}}
"""


def deploy(path: str, *, sets: dict | None = None, method: str | None = None, rate_hz: float | None = None,
           device_overrides: dict | None = None) -> DeployedModel:
    """The deployed model of the diagram at path: its hardware variant checked (as --target hardware,
    devices and pins included), then emit(); a DiagramError lists what is wrong. method (a --discretize
    flag) overrides the diagram's `simulation: discretize:`."""
    from ..api import check
    from ..hardware_check import check_hardware
    sink = DiagnosticSink()
    diagram, checked, plan = check(path, target="hardware", set=sets, sink=sink)
    check_hardware(checked, sink, device_overrides, diagram=diagram)
    sink.raise_if_errors()
    return emit(checked, plan, method=method, rate_hz=rate_hz, source=path, sets=sets)


def _n(k: int, what: str) -> str:
    return f"{k} {what}{'' if k == 1 else 's'}"
