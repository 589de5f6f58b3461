"""PID tuning by simulation: the gains that minimise an error integral of the diagram's own closed-loop step, under an overshoot bound.

Method (documented in docs/linear.md):
- the objective is ITAE = integral of (t - t_step) |r - y| dt over the run (or ISE, IAE),
  multiplied by 1 + OVERSHOOT_WEIGHT * (overshoot - bound) when the overshoot (stepinfo's
  definition, % of the final value) exceeds the bound; a run that fails scores infinity;
  the answer is the best run that meets the bound (the best penalised one if none does);
- optionally (min_phase_margin) the linearized loop, broken at the PID's output, must keep that
  phase margin: a run short of it is penalised the same way and is not an answer; the small-
  signal margins of the diagram's and the tuned gains are always reported when the diagram
  can be linearized (an ITAE measured on a saturated step says little about them);
- it is measured on the simulated diagram itself, so saturation blocks and the PID's own
  output limits (with its anti-windup) are honoured exactly as the loop will run;
- the search runs on the logarithms of the non-zero gains (a zero gain stays zero: tune a PI
  by writing kd: 0) in ROUNDS rounds (search_gains): a Latin hypercube about the diagram's
  gains, then about the best so far in a box that shrinks or grows, with the minimisers of
  quadratic models and points chosen on a radial-basis surrogate of every run so far. Each
  round's candidates are simulated together as one batch (gflow.batch: the gains stacked
  along a batch axis, checked against candidates run alone), so the rounds, not the
  candidates, are what is paid for (docs/linear.md gives the figures). The best gains are
  then verified alone, with the diagram's own solver settings.
- the block tuned is one whose type declares `tuning_gains` (gflow.block); the limits honoured
  and reported are those the blocks declare (`output_limits`), the reference is found through
  `setpoint_input` and `input_signs`: nothing here names a block type.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace

import numpy as np

from .errors import UsageError
from .tuning_search import DEFAULT_EVALS, search_gains

METHODS = ("itae", "ise", "iae")
OVERSHOOT_WEIGHT = 20.0       # objective x (1 + this per % of overshoot above the bound): nearly a wall
PHASE_MARGIN_WEIGHT = 0.2     # objective x (1 + this per degree of phase margin short of --min-phase-margin)
UNSTABLE_FACTOR = 1e3         # objective x this when the linearized closed loop is unstable (with that bound)
VERIFY_TRIES = 3              # best candidates verified alone before giving up on the bound


@dataclass
class Evaluation:
    gains: dict
    objective: float          # the penalised objective
    error_integral: float     # ITAE / ISE / IAE alone
    metrics: object = None    # gflow.metrics.StepMetrics (None when the run failed)
    failure: str = ""
    limited: list = field(default_factory=list)  # limits the actuator ends pinned at
    feasible: bool = False    # meets the overshoot bound (and the phase-margin bound, if any)
    margins: tuple | None = None  # small signal: (phase margin deg, gain margin, stable), at the PID's output


@dataclass
class TuneResult:
    block: str
    output: str
    reference: str
    method: str
    overshoot_bound: float
    start: Evaluation
    best: Evaluation
    verified: Evaluation
    evaluations: int          # simulations of the search (the start included; the verification not)
    wall_s: float
    limits: list[str] = field(default_factory=list)
    search_settings: str = ""
    verify_settings: str = ""
    notes: list[str] = field(default_factory=list)
    start_margins: tuple | None = None   # small signal (phase margin deg, gain margin, stable)
    tuned_margins: tuple | None = None
    min_phase_margin: float | None = None
    batches: int = 0          # batches run (0: every candidate alone)
    batch_why: str = ""       # why candidates ran one by one, if they did
    block_type: str = ""      # the tuned block's type
    loop_at: str = ""         # its output, where the small-signal loop is broken

    def set_line(self, diagram: str) -> str:
        sets = " ".join(f"--set {self.block}.{k}={_g(v)}" for k, v in self.best.gains.items())
        return f"gflow run {diagram} {sets}"


def _g(v: float) -> str:
    return f"{v:.6g}"


def error_integral(t: np.ndarray, r: np.ndarray, y: np.ndarray, t_step: float, method: str) -> float:
    e = r - y
    k = t >= t_step
    tw, ew = t[k], e[k]
    if tw.size < 2:
        return math.inf
    f = {"itae": (tw - t_step) * np.abs(ew), "ise": ew * ew, "iae": np.abs(ew)}[method]
    return float(np.sum((f[1:] + f[:-1]) * np.diff(tw)) / 2)


def tuned_atom(model, block: str) -> int:
    """The index of the block to tune: one whose type declares `tuning_gains` (gflow.block)."""
    names = [a.info.name for a in model.plan.checked.atoms]
    if block not in names:
        from .errors import did_you_mean
        raise UsageError(f"gflow tune: no block '{block}' in the diagram"
                         + (f"; {did_you_mean(block, names)}" if did_you_mean(block, names) else
                            f"; blocks: {', '.join(names)}"))
    i = names.index(block)
    b = model.plan.checked.atoms[i].info.block
    if not b.tuning_gains:
        from .block import REGISTRY
        tunable = sorted(n for n, cls in REGISTRY.items() if cls.tuning_gains)
        raise UsageError(f"gflow tune: '{block}' is a {b.type_name} block, which has no gains to tune; tune works "
                         f"on a block of type {' or '.join(tunable)} (replace a controller written as a "
                         "transfer function by one of these)")
    return i


def _signal_key(model, name: str, what: str):
    from .linearize import LinearizationError, _signal
    try:
        return _signal(model.plan, name, what)
    except LinearizationError as e:
        raise UsageError(f"gflow tune: {e}") from None


def find_reference(model, i: int) -> str:
    """The set point of the tuned block's loop: its set-point input when it reads one apart
    (Block.setpoint_input), else a source feeding a '+' input of the sum (Block.input_signs)
    that drives it."""
    plan = model.plan
    atoms = plan.checked.atoms
    info = atoms[i].info
    from .linearize import signal_name
    k = info.block.setpoint_input(info.params)
    if k is not None:
        return signal_name(plan, atoms[i].drivers[k])
    d = atoms[i].drivers[0]
    src = atoms[d[0]].info
    for k, sign in enumerate(src.block.input_signs(src.params) or ()):
        drv = atoms[d[0]].drivers[k]
        if sign > 0 and not atoms[drv[0]].info.inputs:
            return signal_name(plan, drv)
    raise UsageError(f"gflow tune: cannot tell the reference of '{info.name}'s loop; name it with --reference "
                     "(e.g. --reference ref.y)")


def find_limits(model, i: int, output_key) -> list[tuple[str, str, float, float]]:
    """The output limits (Block.output_limits) of the tuned block and of the blocks between it and
    the measured output: (text, signal, lower, upper)."""
    import networkx as nx

    from .linearize import signal_name
    plan = model.plan
    atoms = plan.checked.atoms
    g = plan.graph
    out = []
    for j in [i] + sorted(nx.descendants(g, i)):
        a = atoms[j].info
        lim = a.block.output_limits(a.params)
        if lim is None or (j != i and j != output_key[0] and output_key[0] not in nx.descendants(g, j)):
            continue
        out.append((f"{a.name} ({a.block.type_name}) {'output limits ' if j == i else ''}"
                    f"[{_g(lim.lower)}, {_g(lim.upper)}]" + (f" with {lim.how}" if lim.how else ""),
                    signal_name(plan, (j, 0)), float(lim.lower), float(lim.upper)))
    return out


END_FRACTION = 0.1      # the last 10 % of the run
AT_LIMIT_RTOL = 1e-6


def ends_at_limit(t, u, lo: float, hi: float) -> bool:
    """True when u sits at a limit over most of the last END_FRACTION of the run."""
    k = t >= t[0] + (1 - END_FRACTION) * (t[-1] - t[0])
    tol = AT_LIMIT_RTOL * max(1.0, abs(lo) if math.isfinite(lo) else 0.0, abs(hi) if math.isfinite(hi) else 0.0)
    at = (np.abs(u[k] - lo) <= tol) | (np.abs(u[k] - hi) <= tol)
    return bool(at.mean() > 0.5)


class _Evaluator:
    """Runs the diagram with candidate gains, alone or many as one batch; the plan is built once."""

    def __init__(self, model, i: int, ref_name: str, out_name: str, method: str, bound: float, band: float,
                 limits=(), min_pm: float | None = None):
        self.model, self.i, self.method, self.bound, self.band = model, i, method, bound, band
        atom = model.plan.checked.atoms[i]
        self.cls = type(atom.info.block)
        self.spec = atom.spec
        self.ref_name, self.out_name = ref_name, out_name
        self.limits = list(limits)
        self.min_pm = min_pm
        extra = [sig for _, sig, _, _ in self.limits if sig not in (ref_name, out_name)]
        checked = replace(model.plan.checked, log=[ref_name, out_name] + list(dict.fromkeys(extra)))
        self.plan = replace(model.plan, checked=checked)
        self.count = 0            # simulations, batched or alone
        self.batches = 0          # batches run
        self.batch_why = ""       # why candidates are run one by one ('' while batches pass their check)
        self.margin_limit = math.inf  # with min_pm: margins only of candidates whose objective is below this
        from .batch import declared_values, resolve_targets
        self.name = atom.info.name
        self.keys = tuple(self.cls.tuning_gains)
        self.targets = resolve_targets(checked, [f"{self.name}.{k}" for k in self.keys])
        self.base = {t.atom: declared_values(checked, t.atom) for t in self.targets}

    def params(self, gains: dict):
        """The block's prepared parameters with these gains (gflow.resolve, as the checker does)."""
        from .resolve import resolve_spec
        res = resolve_spec(self.spec, self.cls, name=self.name, overrides=gains)
        if not res.ok:
            raise UsageError(f"gflow tune: block '{self.name}': {res.text()}")
        return res.info.params

    def small_signal(self, gains: dict):
        """(phase margin deg, gain margin, closed loop stable) broken at the PID's output; None if not linear."""
        from types import SimpleNamespace

        from .analysis import analyze
        from .linearize import LinearizationError, linearize, signal_name
        plan = self.model.plan
        atoms = list(plan.checked.atoms)
        a = atoms[self.i]
        atoms[self.i] = replace(a, info=replace(a.info, params=self.params(gains)))
        swapped = SimpleNamespace(plan=replace(plan, checked=replace(plan.checked, atoms=atoms)),
                                  settings=self.model.settings, system=self.model.system)
        try:
            rep = analyze(linearize(swapped, self.ref_name, self.out_name, loop_at=signal_name(plan, (self.i, 0))))
        except LinearizationError:
            return None
        return rep.margins.phase, rep.margins.gain, rep.stable

    def __call__(self, gains: dict, settings) -> Evaluation:
        """One run of the diagram alone with these gains (the reference a batch must agree with)."""
        from .compile import compile_plan
        from .simulate import simulate
        self.count += 1
        system = compile_plan(self.plan, {self.i: self.params(gains)})
        return self.score(gains, simulate(system, settings), settings)

    def many(self, candidates: list[dict], settings) -> list[Evaluation]:
        """Each candidate's evaluation, from one batched simulation of them all (gflow.batch).

        The batch is checked first against candidates compiled alone (gflow.batch.check_batch); a
        batch that fails its check, or stops, runs its candidates one by one (and so do later
        rounds: self.batch_why says why). A candidate whose column diverges scores infinity.
        """
        from .batch import check_batch, make_batch, prepare_variant, variant_result
        from .errors import GflowError
        from .simulate import simulate
        if len(candidates) < 2 or self.batch_why:
            return [self(g, settings) for g in candidates]
        out: list[Evaluation | None] = [None] * len(candidates)
        groups: dict[tuple, list] = {}
        for k, g in enumerate(candidates):
            pv = prepare_variant(self.plan.checked, self.targets, k, {f"{self.name}.{n}": g[n] for n in self.keys},
                                 self.base, settings.stop)
            if pv.error:
                out[k] = Evaluation(dict(g), math.inf, math.inf, failure=pv.error)
            else:
                groups.setdefault(pv.key, []).append(pv)
        for group in groups.values():
            why = "a structure of its own" if len(group) < 2 else ""
            if not why:
                try:
                    system, plan = make_batch(self.plan.checked, group)
                    why, ndims = check_batch(system, plan, group, settings)
                except GflowError as e:
                    why = f"it cannot be planned: {e}"
            if why:
                if len(group) > 1:
                    self.batch_why = why  # the block code is the same for every candidate: stop batching
                for pv in group:
                    out[pv.index] = self(candidates[pv.index], settings)
                continue
            res = simulate(system, settings, batch=len(group))
            if res.interrupted:
                raise KeyboardInterrupt
            self.count += len(group)
            self.batches += 1
            if res.error is not None:  # the batch stopped as a whole: its candidates run alone say why
                self.batch_why = f"the batch stopped: {res.error}"
                for pv in group:
                    out[pv.index] = self(candidates[pv.index], settings)
                continue
            for k, pv in enumerate(group):
                g = candidates[pv.index]
                if k in res.stats.failed_variants:  # diverged: its column went NaN/Inf (the others ran on)
                    out[pv.index] = Evaluation(dict(g), math.inf, math.inf, failure=(
                        f"NaN or Inf at t = {res.stats.failed_variants[k]:g} s"))
                else:
                    out[pv.index] = self.score(g, variant_result(res, k, ndims), settings)
        return out

    def score(self, gains: dict, res, settings) -> Evaluation:
        """The penalised objective of one run's traces."""
        from .metrics import step_metrics
        if res.error is not None or len(res.t) < 3:
            return Evaluation(dict(gains), math.inf, math.inf, failure=str(res.error or "no samples"))
        t, r, y = res.t, res[self.ref_name], res[self.out_name]
        if not (np.all(np.isfinite(y)) and res.t[-1] >= settings.stop - 1e-9 * max(1.0, settings.stop)):
            return Evaluation(dict(gains), math.inf, math.inf, failure="the run did not finish")
        try:
            m = step_metrics(t, y, reference=r, band=self.band)
        except ValueError as e:
            return Evaluation(dict(gains), math.inf, math.inf, failure=str(e))
        with np.errstate(over="ignore", invalid="ignore"):  # a diverging candidate scores inf
            integral = error_integral(t, r, y, m.step_time, self.method)
        excess = max(0.0, m.overshoot - self.bound) if math.isfinite(m.overshoot) else 0.0
        e = Evaluation(dict(gains), integral * (1.0 + OVERSHOOT_WEIGHT * excess), integral, m)
        e.limited = [text.split(" ")[0] for text, sig, lo, hi in self.limits if ends_at_limit(t, res[sig], lo, hi)]
        e.feasible = excess == 0.0
        # the margin can only raise the objective: a candidate already above margin_limit (the best
        # answer so far) cannot become the answer, so its linearization (milliseconds) is skipped;
        # it is then no answer either, and its objective is the lower bound it has
        if self.min_pm is not None and not e.objective < self.margin_limit:
            e.feasible = False
        elif self.min_pm is not None:
            e.margins = self.small_signal(gains)
            if e.margins is not None:
                pm, _, stable = e.margins
                short = self.min_pm - pm if stable else math.inf
                if short > 0:
                    e.objective *= 1.0 + PHASE_MARGIN_WEIGHT * short if math.isfinite(short) else UNSTABLE_FACTOR
                    e.feasible = False
        return e


def _settings_text(s) -> str:
    s = s.resolved()
    step = f"step {s.step:g} s" if not s.tableau.adaptive else f"rtol {s.rtol:g}, max_step {s.max_step:g} s"
    return f"{s.solver}, {step}, 0..{s.stop:g} s"


def tune(model, block: str, output: str, *, reference: str | None = None, overshoot: float = 5.0,
         method: str = "itae", max_evals: int = DEFAULT_EVALS, search: dict | None = None,
         band: float = 0.02, min_phase_margin: float | None = None, progress=None,
         batch: bool = True) -> TuneResult:
    """Tune the gains (its type's `tuning_gains`) of `block` in `model` (a gflow Model) for the step
    from `reference` to `output`.

    progress(n, best), if given, hears after each round the simulations so far and the best
    evaluation; batch=False runs the same candidates one by one (as a check, or to compare).
    """
    from .settings import SimSettings
    if method not in METHODS:
        raise UsageError(f"gflow tune: unknown method '{method}'; methods: {', '.join(METHODS)}")
    if not overshoot >= 0:
        raise UsageError("gflow tune: --overshoot must be >= 0 (percent)")
    i = tuned_atom(model, block)
    out_key = _signal_key(model, output, "--output")
    ref = reference or find_reference(model, i)
    ref_key = _signal_key(model, ref, "--reference")
    from .linearize import signal_name
    ref_name, out_name = signal_name(model.plan, ref_key), signal_name(model.plan, out_key)
    p0 = model.plan.checked.atoms[i].info.params
    gains = model.plan.checked.atoms[i].info.block.tuning_gains
    start_gains = {k: float(getattr(p0, k)) for k in gains}
    free = [k for k in gains if start_gains[k] != 0.0]
    if not free:
        raise UsageError(f"gflow tune: every gain of '{block}' is 0; give starting gains (e.g. --set {block}.kp=1)")
    if any(start_gains[k] < 0 for k in free):
        raise UsageError(f"gflow tune: negative gains cannot be searched in log scale; the start is "
                         + ", ".join(f"{k} = {start_gains[k]:g}" for k in free))
    limits = find_limits(model, i, out_key)
    ev = _Evaluator(model, i, ref_name, out_name, method, overshoot, band, limits, min_phase_margin)
    base = model.settings
    s_search = SimSettings(**{**base.__dict__, **{k: v for k, v in (search or {}).items() if v is not None}})
    t0 = time.perf_counter()
    start = ev(start_gains, s_search)
    if not math.isfinite(start.objective):
        raise UsageError(f"gflow tune: the diagram's own gains give no usable run ({start.failure}); "
                         "start from gains that simulate")
    evals = search_gains(ev, start, start_gains, free, s_search, max_evals, batch=batch, progress=progress)
    searched = ev.count  # the verification below is not part of the --max-evals budget
    ev.margin_limit = math.inf
    # the bound is a constraint: among runs that meet it the smallest error integral wins; a batch
    # agrees with a run alone only to the solver's tolerance, so the answer is the best one that
    # meets the bound alone too, run with the diagram's own settings
    same = s_search.__dict__ == base.__dict__
    ranked = sorted((e for e in evals if e.feasible), key=lambda e: e.objective) or \
        [min(evals, key=lambda e: e.objective)]
    best, verified = ranked[0], None
    for e in ranked[:VERIFY_TRIES]:
        v = e if e is start and same else ev(e.gains, base)
        if verified is None or (v.feasible and not verified.feasible):
            best, verified = e, v
        if v.feasible or not e.feasible:
            break
    start_v = start if same else ev(start_gains, base)
    res = TuneResult(block, out_name, ref_name, method, overshoot, start_v, best, verified, searched,
                     time.perf_counter() - t0, [text for text, _, _, _ in limits], _settings_text(s_search),
                     _settings_text(base), batches=ev.batches, batch_why=ev.batch_why,
                     block_type=ev.cls.type_name, loop_at=signal_name(model.plan, (i, 0)))
    if verified.metrics is not None and verified.metrics.overshoot > overshoot + 1e-9:
        res.notes.append(f"the best gains overshoot {verified.metrics.overshoot:.3g} % > {overshoot:g} %: "
                         "the bound could not be met within the search (raise --max-evals or the bound)")
    res.start_margins, res.tuned_margins = ev.small_signal(start_gains), ev.small_signal(best.gains)
    res.min_phase_margin = min_phase_margin
    if min_phase_margin is not None and not verified.feasible:
        res.notes.append(f"no run met both the overshoot bound and the phase margin of {min_phase_margin:g} deg")
    for e, who in ((start_v, "the diagram's gains"), (verified, "the tuned gains")):
        if e.limited:
            res.notes.append(f"with {who} the actuator ends pinned at its limit ({', '.join(e.limited)}): the "
                             f"reference is not reachable within the limits, so no gains can remove the error")
    if best is start:
        res.notes.append("no better gains found than the diagram's")
    if ev.batch_why:
        res.notes.append(f"candidates were run one by one, not batched: {ev.batch_why}")
    return res


def format_result(res: TuneResult, diagram: str) -> str:
    from .metrics import metric_rows
    name = {"itae": "ITAE", "ise": "ISE", "iae": "IAE"}[res.method]
    out = [f"tuning {res.block} ({res.block_type}): minimise {name} of {res.reference} - {res.output} "
           f"with overshoot <= {res.overshoot_bound:g} %"]
    if res.limits:
        out.append("limits honoured (they are in the simulated loop): " + "; ".join(res.limits))
    else:
        out.append("no output limits on the way from the controller to the output")
    how = f"in {res.batches} batch{'es' if res.batches != 1 else ''}" if res.batches else "one by one"
    out.append(f"search: rounds of candidates on log gains about the diagram's, {res.evaluations} simulations "
               f"{how} ({res.search_settings}), the best verified alone, {res.wall_s:.1f} s")
    if res.verify_settings != res.search_settings:
        out.append(f"verified with the diagram's settings ({res.verify_settings})")
    a, b = res.start, res.verified
    w = 34
    out.append(f"  {'':<{w}}{'diagram':>14}{'tuned':>14}")
    for k in a.gains:
        out.append(f"  {k:<{w}}{_g(a.gains[k]):>14}{_g(b.gains[k]):>14}")
    out.append(f"  {name:<{w}}{a.error_integral:>14.5g}{b.error_integral:>14.5g}")
    if a.metrics is not None and b.metrics is not None:
        keep = ("rise_time", "settling_time", "overshoot", "peak_time", "steady_state_error")
        for label, unit, key in metric_rows(b.metrics):
            if key in keep:
                va, vb = getattr(a.metrics, key), getattr(b.metrics, key)
                out.append(f"  {label + (' [' + unit.strip() + ']' if unit.strip() else ''):<{w}}"
                           f"{va:>14.5g}{vb:>14.5g}")
    if res.start_margins is not None and res.tuned_margins is not None:
        for k, label in ((0, "phase margin, small signal [deg]"), (1, "gain margin, small signal")):
            va, vb = res.start_margins[k], res.tuned_margins[k]
            out.append(f"  {label:<{w}}{va:>14.5g}{vb:>14.5g}")
        out.append(f"  (linearized at rest, loop broken at {res.loop_at}; "
                   + ("both closed loops stable)" if res.start_margins[2] and res.tuned_margins[2] else
                      "an UNSTABLE closed loop: it limit-cycles about the set point)"))
    for n in res.notes:
        out.append(f"note: {n}")
    out.append(f"use them: {res.set_line(diagram)}")
    return "\n".join(out)
