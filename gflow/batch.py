"""Batched simulation: variants of one diagram that differ only in parameter values run as one state matrix.

How a batch is made (and when it is not):

1. Each variant's swept blocks are prepared on their own, by the block's own `prepare`
   (scalar code, with every declared check and `validate`), exactly as `gflow check` does.
2. Variants are grouped by structure: state sizes, timing, feedthrough, ports, breakpoints,
   and every prepared attribute that is not a float (flags, modes, ints, shapes). Within
   a group, each prepared float attribute that differs across variants is stacked along a
   trailing batch axis (a scalar becomes shape (B,), an array of shape S becomes S + (B,));
   attributes equal for all variants stay as they are. The states get the same axis:
   x is (n_x, B), the discrete states Z (n_z, B), each column starting from its own x0.
3. Block code written with numpy broadcasting then runs the whole group at once. Whether
   a block's code really takes a stacked attribute is not assumed: before a batch runs, it
   is evaluated (outputs, derivatives, sample-hit updates) at random states at three times
   and compared, for its first, middle and last variant, with that variant compiled alone.
   A batch that disagrees (or raises) is run one variant after another instead, and the
   sweep says so. (gflow.blocks.continuous.coef_dot is how the companion-form blocks take
   stacked polynomial coefficients; a state_space with stacked matrices is run alone.)
4. Step-size control of adaptive solvers: one step sequence is shared by the batch and
   controlled by the worst variant's error norm, so every variant meets its tolerance; a
   variant alone would take steps as large as its own error allows, so batched and alone
   agree to the solver's tolerance (fixed-step solvers: to rounding).
5. A variant whose state or logged signals go NaN/Inf is marked failed by the loop (gflow.
   simulate) and left out of the step control while the others go on; it is then run alone,
   so its error row says exactly what a run of that variant alone says.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from .block import BlockInfo, Params
from .budget import StepGuard
from .check import CheckedDiagram
from .compile import CompiledSystem, compile_plan
from .errors import GflowError
from .plan import build_plan
from .resolve import resolve_block
from .results import Result
from .settings import SimSettings
from .simulate import simulate
from .targets import Target, declared_values, resolve_targets  # noqa: F401 (what is swept; imported from here)

AGREE_RTOL = 1e-9         # a batched evaluation agrees with the variant alone (rounding only differs)
AGREE_ATOL = 1e-12
CHECK_TIME_FRACTIONS = (0.0, 0.37, 1.0)  # where in [start, stop] the consistency check evaluates
CHECK_SEED = 20240601



@dataclass
class Prepared:
    """One variant: its swept blocks prepared (atom -> info), or why they cannot be."""

    index: int
    values: dict
    infos: dict[int, BlockInfo] = field(default_factory=dict)
    error: str = ""
    key: tuple = ()


def prepare_variant(checked: CheckedDiagram, targets: list[Target], index: int, values: dict,
                    base: dict[int, dict], stop: float) -> Prepared:
    """Set the variant's values, check and prepare its swept blocks as `gflow check` would (gflow.resolve)."""
    pv = Prepared(index, values)
    written: dict[int, dict] = {}   # atom -> parameter -> raw value (a whole parameter swept)
    edited: dict[int, dict] = {}    # atom -> parameter -> converted value (the base, elements set)
    for tg in targets:
        v = values[tg.key]
        if tg.index is None:
            written.setdefault(tg.atom, {})[tg.param] = v
            continue
        params = edited.setdefault(tg.atom, {})
        try:
            arr = np.array(params.get(tg.param, base[tg.atom][tg.param]), dtype=float)  # a copy: the base stays
            arr[tg.index] = v
        except (TypeError, ValueError) as e:
            pv.error = f"bad value for '{tg.param}' on block '{tg.block}': {tg.key} = {v!r}: {e}"
            return pv
        params[tg.param] = arr
    for i in dict.fromkeys([tg.atom for tg in targets]):
        atom = checked.atoms[i]
        cls = type(atom.info.block)
        name = atom.info.name
        raw = written.get(i, {})
        res = resolve_block(cls, raw, name=name, checked=edited.get(i, {}), trusted=base[i])
        if not res.ok:
            pv.error = _variant_error(res.problems, [tg for tg in targets if tg.atom == i], values,
                                      f"block '{name}' ({cls.type_name})")
            return pv
        info = res.info
        if ([q.name for q in info.inputs], [q.name for q in info.outputs]) != \
                ([q.name for q in atom.info.inputs], [q.name for q in atom.info.outputs]):
            pv.error = (f"block '{name}' ({cls.type_name}): these values change its ports; a sweep "
                        "changes parameter values, not wiring")
            return pv
        pv.infos[i] = info
    pv.key = tuple(_structure(i, info, stop) for i, info in sorted(pv.infos.items()))
    return pv


def _variant_error(problems, targets: list[Target], values: dict, block: str) -> str:
    """Why a variant's block does not resolve: a bad value names the swept key that gave it."""
    out = []
    for pr in problems:
        tg = next((t for t in targets if t.param == pr.param), None) if pr.stage == "convert" else None
        if tg is not None:
            out.append(f"bad value for '{tg.param}' on block '{tg.block}': {tg.key} = {values[tg.key]!r}: {pr.what}")
        else:
            out.append(f"{block}{' ' if pr.stage == 'prepare' else ': '}{pr.text()}")
    return "; ".join(out)


def _structure(i: int, info: BlockInfo, stop: float) -> tuple:
    """What must be equal for variants to share one batch: everything but float values."""
    bps = tuple(float(b) for b in info.block.breakpoints(info.params, stop))
    attrs = tuple((k, _kind(v)) for k, v in sorted(info.params.as_dict().items()))
    return (i, info.n_states, repr(info.timing), info.feedthrough, bps, attrs)


def _kind(v) -> tuple:
    """('f',) for a stackable float, ('a', shape, kind) for a float/complex array, else the value itself."""
    if isinstance(v, (float, np.floating)) and not isinstance(v, bool):
        return ("f",)
    if isinstance(v, np.ndarray) and v.dtype.kind in "fc":
        return ("a", v.shape, v.dtype.kind)
    return ("v", _hashable(v))


def _hashable(v):
    if v is None or isinstance(v, (bool, int, str, np.bool_, np.integer)):
        return v
    if isinstance(v, np.ndarray):
        return ("array", v.shape, v.dtype.str, v.tobytes())
    if isinstance(v, (tuple, list)):
        return tuple(_hashable(w) for w in v)
    if isinstance(v, np.ufunc):
        return ("ufunc", v.__name__)
    return ("object", id(v))  # an object made by prepare: this variant batches with none other


# --- results ----------------------------------------------------------------------------------

@dataclass
class Outcome:
    """What one variant's run gave: its own traces, an error, and whether it ran in a batch."""

    index: int
    result: Result | None = None
    error: str = ""
    batched: bool = False


@dataclass
class GroupReport:
    """How a group of variants ran: batched, or one by one and why."""

    size: int
    batched: bool
    why: str = ""
    backend: str = ""  # the loop its runs took: "c" or "python" (gflow.native.segment), "" when none ran


def _with_infos(checked: CheckedDiagram, infos: dict[int, BlockInfo]) -> CheckedDiagram:
    atoms = list(checked.atoms)
    for i, info in infos.items():
        atoms[i] = replace(atoms[i], info=info)
    return replace(checked, atoms=atoms)


def run_alone(checked: CheckedDiagram, pv: Prepared, settings: SimSettings, progress=None,
              backend: str | None = None, force: bool = False) -> Outcome:
    """One variant compiled and run by itself: the reference a batch must agree with (past the step
    limit it stops with E150, as a single run does, unless force)."""
    if pv.error:
        return Outcome(pv.index, error=pv.error)
    try:
        system = compile_plan(build_plan(_with_infos(checked, pv.infos)))
    except GflowError as e:
        return Outcome(pv.index, error=str(e))
    _watch(system, settings, progress)
    res = simulate(system, settings, backend=backend, progress=StepGuard(force=force))
    if res.interrupted:
        raise KeyboardInterrupt
    return Outcome(pv.index, res, str(res.error) if res.error is not None else "")


def _watch(system: CompiledSystem, settings: SimSettings, progress) -> None:
    """Report the simulated fraction of the run to progress(f) at each logged row (no change to the loop)."""
    if progress is None:
        return
    inner = system.signals
    t0, span = settings.start, (settings.stop - settings.start) or 1.0

    def signals(t, x):
        progress((t - t0) / span)
        return inner(t, x)
    system.signals = signals


class BatchedSystem(CompiledSystem):
    """A compiled system with stacked parameters whose variants start from their own initial states."""

    batch: int
    x0_batch: np.ndarray
    z0_batch: np.ndarray

    def reset(self, batch: int | None = None) -> np.ndarray:
        super().reset(self.batch)  # fresh held outputs and a Z of shape (n_z, B) in the generated code
        self.Z[...] = self.z0_batch
        return self.x0_batch.copy()


def stack_params(infos: list[BlockInfo]) -> Params:
    """One Params for a group: attributes that differ stacked along a trailing batch axis."""
    first = infos[0].params.as_dict()
    out = {}
    for name, v in first.items():
        vals = [inf.params.get(name) for inf in infos]
        if _kind(v)[0] in "fa" and not all(_equal(v, w) for w in vals[1:]):
            out[name] = np.stack([np.asarray(w) for w in vals], axis=-1)
        else:
            out[name] = v  # equal for all (the group key saw to everything but floats)
    return Params(**out)


def _equal(a, b) -> bool:
    return bool(np.array_equal(a, b, equal_nan=True))


def make_batch(checked: CheckedDiagram, group: list[Prepared]) -> tuple[BatchedSystem, Any]:
    """The group's compiled batch and its plan (from the first variant: all share the structure)."""
    plan = build_plan(_with_infos(checked, group[0].infos))
    stacked = {i: stack_params([pv.infos[i] for pv in group]) for i in group[0].infos}
    base = compile_plan(plan, params=stacked, fused=False)
    system = object.__new__(BatchedSystem)
    system.__dict__.update(base.__dict__)
    B = len(group)
    system.batch = B
    x0 = base.reset(B)  # every column from the first variant's initial states; swept blocks' own below
    z0 = base.Z.copy()
    for k, pv in enumerate(group):
        for i, info in pv.infos.items():
            if i in plan.x_slices:
                a, b = plan.x_slices[i]
                x0[a:b, k] = info.x0
            elif i in plan.z_slices:
                a, b = plan.z_slices[i]
                z0[a:b, k] = info.x0
    system.x0_batch, system.z0_batch = x0, z0
    return system, plan


def check_batch(system: BatchedSystem, plan, group: list[Prepared], settings: SimSettings):
    """('' or what disagrees, the logged signals' dimensions alone): the batch evaluated as each variant alone is.

    Outputs, derivatives and sample-hit updates at random states and three times, for the
    first, middle and last variant compiled alone with its own parameters.
    """
    B = system.batch
    s = settings.resolved()
    rng = np.random.default_rng(CHECK_SEED)
    columns = sorted({0, B // 2, B - 1})
    singles = {k: compile_plan(plan, params={i: info.params for i, info in group[k].infos.items()})
               for k in columns}
    ndims: list[int] = []
    with np.errstate(all="ignore"):
        for frac in CHECK_TIME_FRACTIONS:
            t = s.start + frac * (s.stop - s.start)
            X = system.reset() + rng.standard_normal((plan.n_x, B))
            Zp = system.Z + rng.standard_normal(system.Z.shape)
            system.Z[...] = Zp
            for k, one in singles.items():
                one.reset()
                one.Z[...] = Zp[:, k]
            if plan.n_m:  # modes held at random values (0 or 1) for the derivatives, then decided
                Mp = rng.integers(0, 2, system.M.shape).astype(float)
                system.M[...] = Mp
                for k, one in singles.items():
                    one.M[...] = Mp[:, k]
            calls = [("outputs", lambda sys, x: sys.init(t, x)), ("derivatives", lambda sys, x: sys.rhs(t, x))]
            if plan.n_m:
                calls.append(("mode updates", lambda sys, x: (sys.mode_update(t, x), sys.M.copy())[1]))
            if plan.major:
                calls.append(("each-step updates", lambda sys, x: (sys.major_update(t, x), sys.Z)[1]))
            for r in plan.rates:
                calls.append((f"updates at the {r[0]:g} s hits",
                              lambda sys, x, r=r: (sys.hit(frozenset([r]))(t, x), sys.Z)))
            for what, call in calls:
                try:
                    got = call(system, X)
                except Exception as e:  # noqa: BLE001 - a block that cannot take stacked parameters
                    return f"its {what} raised {type(e).__name__}: {e}", ndims
                for k, one in singles.items():
                    try:
                        want = call(one, X[:, k].copy())
                    except Exception as e:  # noqa: BLE001 - alone it fails where the batch did not
                        return (f"its {what} raised {type(e).__name__} for variant {group[k].index} run alone, "
                                f"not in the batch: {e}"), ndims
                    if what == "outputs" and not ndims:
                        ndims = [int(np.ndim(v)) for v in want]
                    if not _agree(got, want, k):
                        return f"its {what} at t = {t:g} s differ from variant {group[k].index} run alone", ndims
    return "", ndims


def _agree(got, want, k: int) -> bool:
    if isinstance(want, tuple):
        return isinstance(got, tuple) and len(got) == len(want) and all(_agree(g, w, k) for g, w in zip(got, want))
    g = np.asarray(got, dtype=float)
    w = np.asarray(want, dtype=float)
    if g.ndim == w.ndim + 1:
        g = g[..., k]
    return g.shape == w.shape and bool(np.allclose(g, w, rtol=AGREE_RTOL, atol=AGREE_ATOL, equal_nan=True))


def variant_result(res: Result, k: int, ndims: list[int]) -> Result:
    """Variant k's own traces from a batch's result (signals equal for all stay as logged)."""
    data = {}
    for (name, v), nd in zip(res.data.items(), ndims):
        data[name] = v[..., k] if v.ndim == nd + 2 else v
    return Result(res.t, data, stats=res.stats, settings=res.settings, name=res.name)


def run_group(checked: CheckedDiagram, group: list[Prepared], settings: SimSettings, *,
              batch: bool = True, progress=None, emit=None,
              backend: str | None = None, force: bool = False) -> tuple[list[Outcome], GroupReport]:
    """Run variants of one structure: as one batch when it agrees with its variants alone, else one by one.

    emit(outcome), if given, hears each outcome as soon as it is final; backend: the loop's, as
    gflow.simulate.simulate's (None: $GFLOW_BACKEND, else auto: C where the batch has a C form);
    a run past the step limit stops with E150 (gflow.budget.StepGuard) unless force.
    """
    emit = emit or (lambda o: None)
    why = "" if batch else "batching off"
    if batch and len(group) > 1:
        try:
            system, plan = make_batch(checked, group)
            why, ndims = check_batch(system, plan, group, settings)
        except GflowError as e:
            why = f"it cannot be planned: {e}"
        if not why:
            _watch(system, settings, progress)
            res = simulate(system, settings, batch=len(group), backend=backend, progress=StepGuard(force=force))
            if res.interrupted:
                raise KeyboardInterrupt
            if res.error is None:
                failed = res.stats.failed_variants
                outcomes = [Outcome(pv.index, variant_result(res, k, ndims), batched=True)
                            for k, pv in enumerate(group) if k not in failed]
                for o in outcomes:
                    emit(o)
                for k in sorted(failed):
                    outcomes.append(run_alone(checked, group[k], settings, backend=backend, force=force))
                    emit(outcomes[-1])
                return outcomes, GroupReport(len(group), True, backend=res.stats.backend)
            why = f"the batch stopped: {res.error}"
    elif len(group) == 1:
        why = why or "a structure of its own"
    n = len(group)
    outcomes = []
    for k, pv in enumerate(group):
        outcomes.append(run_alone(checked, pv, settings, None if progress is None else
                                  (lambda f, k=k: progress((k + f) / n)), backend=backend, force=force))
        emit(outcomes[-1])
    ran = next((o.result.stats.backend for o in outcomes if o.result is not None and o.result.stats), "")
    return outcomes, GroupReport(n, False, why, backend=ran)


def run_variants(checked: CheckedDiagram, targets: list[Target], variants: list[tuple[int, dict]],
                 settings: SimSettings, *, batch: bool = True, progress=None,
                 emit=None, backend: str | None = None, force: bool = False) -> tuple[list[Outcome], list[GroupReport]]:
    """Prepare, group and run variants (index, {key: value}); outcomes in the order given; a run
    past the step limit stops with E150 (its outcome an error) unless force.

    progress(f), if given, hears the fraction f of these variants done (by simulated time);
    emit(outcome) each outcome as soon as it is final (so a Ctrl-C loses only runs in progress).
    """
    base = {t.atom: declared_values(checked, t.atom) for t in targets}
    stop = settings.stop
    outcomes: dict[int, Outcome] = {}
    groups: dict[tuple, list[Prepared]] = {}
    for index, values in variants:
        pv = prepare_variant(checked, targets, index, values, base, stop)
        if pv.error:
            outcomes[index] = Outcome(index, error=pv.error)
            if emit:
                emit(outcomes[index])
        else:
            groups.setdefault(pv.key, []).append(pv)
    reports = []
    done = len(outcomes)
    for group in groups.values():
        sub = None if progress is None else \
            (lambda f, d=done, n=len(group): progress((d + f * n) / len(variants)))
        outs, rep = run_group(checked, group, settings, batch=batch, progress=sub, emit=emit, backend=backend,
                              force=force)
        done += len(group)
        reports.append(rep)
        for o in outs:
            outcomes[o.index] = o
    return [outcomes[i] for i, _ in variants], reports


def group_keys(checked: CheckedDiagram, targets: list[Target], variants: list[tuple[int, dict]],
               settings: SimSettings) -> dict[int, tuple | None]:
    """Each variant's structure key (None when its values are invalid), to chunk variants that batch together."""
    base = {t.atom: declared_values(checked, t.atom) for t in targets}
    out = {}
    for index, values in variants:
        pv = prepare_variant(checked, targets, index, values, base, settings.stop)
        out[index] = None if pv.error else pv.key
    return out
