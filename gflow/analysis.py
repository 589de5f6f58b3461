"""Linear analysis report: poles, zeros, DC gain, loop margins and their plots, from a Linearization.

The algebra is python-control's (stability_margins, frequency responses); this module
chooses what to show; gflow.analysis_plots draws it. control is imported inside the functions.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .linearize import LinearModel, Linearization

SNAP_TOL = 1e-9         # poles this near s = 0 (z = 1) are integrators: put exactly there
EPS = float(np.finfo(float).eps)
SM_GRID = 4000          # frequencies for min |1 + L| when control reports none


@dataclass
class Pole:
    value: complex
    damping: float
    wn: float            # rad/s (discrete: of the equivalent s-plane pole ln(z)/T)
    hidden: str = ""     # '', 'not excited by the input', 'not seen at the output', 'neither'


@dataclass
class Margins:
    gain: float          # ratio (inf: the phase never crosses -180 deg)
    gain_db: float
    phase: float         # deg (inf: |L| never crosses 1)
    delay: float         # s (pm / wgc)
    stability: float     # min |1 + L|
    w_phase: float       # phase crossover (rad/s), where gain is measured
    w_gain: float        # gain crossover (rad/s), where phase is measured
    w_stability: float
    gain_crossovers: list = field(default_factory=list)    # [(w, pm)] every |L| = 1
    phase_crossovers: list = field(default_factory=list)   # [(w, gm)] every angle L = -180 deg


@dataclass
class Report:
    lin: Linearization
    poles: list[Pole]
    zeros: list[complex]
    dc_gain: float
    tf: object                      # control.TransferFunction, minimal: closed loop input -> output
    stable: bool
    loop_tf: object = None          # L
    loop_poles: list[complex] = field(default_factory=list)
    loop_zeros: list[complex] = field(default_factory=list)
    margins: Margins | None = None


def modal_data(p: complex, dt: float | None) -> tuple[float, float]:
    """(damping, natural frequency rad/s) of a pole; in z through its s-plane equivalent ln(z)/T.

    A pole at s = 0 (z = 1), an integrator, has wn 0 and no damping (nan); a z-pole at 0 (a
    pure delay of one sample, deadbeat) is infinitely fast: damping 1, wn inf.
    """
    if dt is not None:
        if abs(p) == 0:
            return 1.0, math.inf
        p = np.log(complex(p)) / dt
    wn = abs(p)
    return (math.nan if wn == 0 else -p.real / wn), wn


def rounding_tolerance(M: np.ndarray) -> float:
    """The size below which a number computed from the matrix M is zero up to rounding:
    max(M.shape) * eps * ||M||_2, the tolerance numpy's matrix_rank (and scipy's null_space)
    use for singular values. Eigenvalues of M and zeros of a system whose matrix [A B; C D] is M
    are computed by backward-stable methods, exact for a matrix within about eps ||M|| of M, so
    a real or imaginary part smaller than this is shown as 0."""
    M = np.atleast_2d(np.asarray(M, dtype=float))
    if M.size == 0:
        return 0.0
    return max(M.shape) * EPS * float(np.linalg.norm(M, 2))


def _exact(v: complex, tol: float) -> complex:
    """v with a real or imaginary part within tol of 0 put at 0."""
    v = complex(v)
    return complex(0.0 if abs(v.real) <= tol else v.real, 0.0 if abs(v.imag) <= tol else v.imag)


def structure(m: LinearModel) -> tuple[np.ndarray, np.ndarray]:
    """(excited, seen): which states the input reaches and which reach the output, from the sparsity.

    The interconnection keeps exact zeros where no wire path exists (products with exact
    zeros), so this structural test separates the modes of blocks off the input-output path
    (a filter on a side branch, a source's own dynamics) without rank tolerances.
    """
    n = m.A.shape[0]
    G = m.A != 0  # G[i, j]: state j drives state i
    excited = np.zeros(n, dtype=bool)
    frontier = np.flatnonzero(np.any(m.B != 0, axis=1))
    while frontier.size:
        excited[frontier] = True
        frontier = np.flatnonzero(np.any(G[:, frontier], axis=1) & ~excited)
    seen = np.zeros(n, dtype=bool)
    frontier = np.flatnonzero(np.any(m.C != 0, axis=0))
    while frontier.size:
        seen[frontier] = True
        frontier = np.flatnonzero(np.any(G[frontier, :], axis=0) & ~seen)
    return excited, seen


def _hidden_word(excited: bool, seen: bool) -> str:
    return "" if excited and seen else "not excited by the input" if seen else \
        "not seen at the output" if excited else "neither excited nor seen"


def _snap(p: complex, dt: float | None) -> complex:
    """An integrator's pole exactly at s = 0 (z = 1): round-off there makes margins meaningless."""
    at = 0.0 if dt is None else 1.0
    return complex(at) if abs(p - at) < SNAP_TOL else complex(p)


def _evaluate(m: LinearModel, s: complex) -> complex:
    n = m.A.shape[0]
    g = m.D[0, 0] + (m.C @ np.linalg.solve(s * np.eye(n) - m.A, m.B))[0, 0] if n else m.D[0, 0]
    return complex(g)


def minimal_tf(m: LinearModel):
    """The SISO transfer function of m without its hidden modes, built from poles, zeros and gain.

    Going through poles and zeros (not ss2tf) keeps the structure exact: no numerator terms
    of size 1e-12 from round-off, which would give margins at absurd frequencies.
    Returns (tf, poles, zeros).
    """
    import control
    excited, seen = structure(m)
    keep = excited & seen
    r = LinearModel(m.A[np.ix_(keep, keep)], m.B[keep], m.C[:, keep], m.D, m.dt, m.inputs, m.outputs)
    tol_p, tol_z = rounding_tolerance(r.A), rounding_tolerance(np.block([[r.A, r.B], [r.C, r.D]]))
    poles = [_snap(_exact(p, tol_p), m.dt) for p in np.linalg.eigvals(r.A)] if r.A.size else []
    zeros = list(control.zeros(r.ss())) if r.A.size else []
    zeros = [_exact(z, tol_z) for z in zeros if np.isfinite(z)]
    # the gain from one evaluation away from every pole and zero
    mags = [abs(v) for v in poles + zeros] + [1.0]
    s0 = 1j * (1.0 + max(mags)) * 1.37 if m.dt is None else np.exp(1j * 0.73)
    val = _evaluate(r, s0)
    shape = np.prod([s0 - z for z in zeros]) / np.prod([s0 - p for p in poles]) if poles or zeros else 1.0
    k = (val / shape).real if shape != 0 else 0.0
    num = k * np.real(np.poly(zeros)) if zeros else np.array([k])
    den = np.real(np.poly(poles)) if poles else np.array([1.0])
    return control.tf(num, den, 0 if m.dt is None else m.dt), poles, zeros


def _dc_gain(tf, dt) -> float:
    s = 0.0 if dt is None else 1.0
    num, den = tf.num[0][0], tf.den[0][0]
    d = np.polyval(den, s)
    n = np.polyval(num, s)
    if abs(d) <= 1e-14 * max(1.0, np.max(np.abs(den))):
        return math.inf if abs(n) > 0 else math.nan
    return float(n / d)


def margins(L) -> Margins:
    import control
    import warnings
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the 'frd' fallback notice: results are what we report
        gm, pm, sm, wpc, wgc, wms = control.stability_margins(L)
        gms, pms, sms, wpcs, wgcs, wmss = control.stability_margins(L, returnall=True)
    gm, pm, sm = float(gm), float(pm), float(sm)
    # a 'phase crossover' at w = 0 is an integrator's artefact (|L| is infinite there): drop it;
    # in z, L(-1) < 0 is a crossover at the Nyquist frequency, an end point control does not report
    real = [(float(w), float(g)) for w, g in zip(wpcs, gms) if w > 0]
    changed = len(real) != len(gms)
    if L.dt not in (0, None):
        w_nyq = math.pi / L.dt
        at_nyq = complex(L(-1.0))
        if at_nyq.real < 0 and abs(at_nyq.imag) <= 1e-9 * abs(at_nyq) and \
                not any(abs(w - w_nyq) <= 1e-6 * w_nyq for w, _ in real):
            real.append((w_nyq, 1.0 / abs(at_nyq)))
            changed = True
    if changed:
        wpcs, gms = [w for w, _ in real], [g for _, g in real]
        if real:
            wpc, gm = min(real, key=lambda wg: abs(math.log(wg[1])) if wg[1] > 0 else math.inf)
        else:
            wpc, gm = math.nan, math.inf
    discrete = L.dt not in (0, None)
    if not math.isfinite(sm) or (discrete and float(wms) > math.pi / L.dt * (1 + 1e-9)):
        # control found no minimum of |1 + L| (or one past the Nyquist frequency): a dense grid
        w = _omega([L], L.dt if discrete else None)
        w = np.logspace(np.log10(w[0]) - 1, np.log10(w[-1]), SM_GRID)
        if discrete:
            w = np.append(w[w < math.pi / L.dt], math.pi / L.dt)
        d = np.abs(1 + np.asarray(control.frequency_response(L, w).complex).reshape(-1))
        k = int(np.argmin(d))
        sm, wms = float(d[k]), float(w[k])
    dm = math.radians(pm) / float(wgc) if math.isfinite(pm) and wgc and math.isfinite(float(wgc)) else math.inf
    return Margins(gm, 20 * math.log10(gm) if gm > 0 and math.isfinite(gm) else math.inf, pm, dm, sm,
                   float(wpc), float(wgc), float(wms),
                   sorted(zip(map(float, wgcs), map(float, pms))), sorted(zip(map(float, wpcs), map(float, gms))))


def is_stable(poles, dt) -> bool:
    if dt is None:
        return all(p.real < 0 for p in poles)
    return all(abs(p) < 1 for p in poles)


def analyze(lin: Linearization) -> Report:
    """Poles (all modes, each with damping and wn), zeros, DC gain; margins of L when broken."""
    m = lin.closed
    A = m.A
    excited, seen = structure(m)
    eig, words = [], []
    tol = rounding_tolerance(A)
    for keep in (excited & seen, excited & ~seen, ~excited & seen, ~excited & ~seen):
        if keep.any():
            vals = [_exact(v, tol) for v in np.linalg.eigvals(A[np.ix_(keep, keep)])]
            eig += list(vals)
            words += [_hidden_word(*next(zip(excited[keep], seen[keep])))] * len(vals)
    pairs = sorted(zip(eig, words), key=lambda pw: (abs(pw[0]), -pw[0].imag))
    eig = [p for p, _ in pairs]
    poles = [Pole(complex(p), *modal_data(p, lin.dt), hidden=w) for p, w in pairs]
    tf, _, zeros = minimal_tf(m)
    rep = Report(lin, poles, sorted(zeros, key=abs), _dc_gain(tf, lin.dt), tf, is_stable(eig, lin.dt))
    if lin.loop is not None:
        L, lp, lz = minimal_tf(lin.loop)
        rep.loop_tf, rep.loop_poles, rep.loop_zeros = L, sorted(lp, key=abs), sorted(lz, key=abs)
        rep.margins = margins(L)
    return rep


# --- text -------------------------------------------------------------------------------------

def fmt_complex(p: complex, digits: int = 6) -> str:
    if abs(p.imag) <= 1e-12 * max(1.0, abs(p)):
        return f"{p.real:.{digits}g}"
    return f"{p.real:.{digits}g} {'+' if p.imag > 0 else '-'} {abs(p.imag):.{digits}g}j"


def poly_text(c, var: str) -> str:
    c = np.atleast_1d(np.asarray(c, dtype=float))
    n = len(c) - 1
    terms = []
    for k, a in enumerate(c):
        if a == 0 and len(c) > 1:
            continue
        p = n - k
        mag = abs(a)
        coef = "" if (mag == 1 and p > 0) else f"{mag:.5g}"
        v = "" if p == 0 else var if p == 1 else f"{var}^{p}"
        body = f"{coef} {v}".strip() if coef and v else coef or v
        terms.append(("-" if a < 0 else "+", body))
    if not terms:
        return "0"
    text = ("-" if terms[0][0] == "-" else "") + terms[0][1]
    for sign, body in terms[1:]:
        text += f" {sign} {body}"
    return text


def tf_text(tf, var: str) -> str:
    num = poly_text(tf.num[0][0], var)
    den = poly_text(tf.den[0][0], var)
    return f"({num}) / ({den})"


def _freq(w: float) -> str:
    return "-" if not math.isfinite(w) else f"{w:.5g} rad/s ({w / (2 * math.pi):.4g} Hz)"


def format_report(rep: Report, diagram: str = "") -> str:
    lin = rep.lin
    var = lin.domain
    out = []
    head = f"{diagram}: " if diagram else ""
    out.append(f"{head}linear model from {lin.input} to {lin.output}")
    out.append(f"operating point: {lin.op.how}")
    out.append("blocks:")
    w = max(len(b.name) for b in lin.blocks)
    wt = max(len(b.type) for b in lin.blocks)
    for b in lin.blocks:
        how = b.how
        if b.kind == "source" and b.name == lin.input.split(".")[0]:
            how += f"; replaced by the input {lin.input}"
        out.append(f"  {b.name:<{w}}  {b.type:<{wt}}  {how}")
        if b.warning:
            out.append(f"  {'':<{w}}  {'':<{wt}}  warning: {b.warning}")
    n = lin.closed.A.shape[0]
    if lin.dt is None:
        out.append(f"continuous time (s), {n} state{'s' if n != 1 else ''}")
    else:
        out.append(f"discrete time (z), sample time {lin.dt:g} s, {n} state{'s' if n != 1 else ''}; damping and "
                   "wn of each z-pole are those of its s-plane equivalent ln(z)/T")
    for note in lin.closed.notes:
        out.append(f"note: {note}")
    out.append("")
    out.append(f"closed loop {lin.input} -> {lin.output}: {'stable' if rep.stable else 'UNSTABLE'}")
    out.append(f"  poles ({var}){'':<26}damping   wn (rad/s)")
    for p in rep.poles:
        if p.value.imag < -1e-12 * max(1.0, abs(p.value)):
            continue  # shown with its conjugate
        txt = fmt_complex(p.value).replace(" + ", " +/- ") if p.value.imag > 0 else fmt_complex(p.value)
        if not math.isfinite(p.wn):
            line = f"    {txt:<34}{'-':<10}-  (deadbeat: z = 0)"
        elif p.wn == 0:
            line = f"    {txt:<34}{'-':<10}0  (integrator: {var} = {0 if lin.dt is None else 1})"
        else:
            line = f"    {txt:<34}{p.damping:<10.4g}{p.wn:.6g}"
        if p.hidden:
            line += f"   (hidden: {p.hidden})"
        out.append(line)
    out.append(f"  zeros ({var}): " + (", ".join(fmt_complex(z) for z in rep.zeros) if rep.zeros else "none"))
    out.append(f"  DC gain: {rep.dc_gain:.6g}")
    out.append(f"  transfer function: {tf_text(rep.tf, var)}")
    if lin.loop is not None:
        mg = rep.margins
        out.append("")
        out.append(f"loop broken at {lin.loop_at}: L = -({lin.loop_at} / v), v injected where {lin.loop_at} "
                   f"is read; the closed loop at {lin.loop_at} is 1/(1 + L)")
        out.append(f"  L({var}) = {tf_text(rep.loop_tf, var)}")
        out.append("  poles of L: " + (", ".join(fmt_complex(p) for p in rep.loop_poles) or "none"))
        out.append("  zeros of L: " + (", ".join(fmt_complex(z) for z in rep.loop_zeros) or "none"))
        if math.isfinite(mg.gain):
            out.append(f"  gain margin: {mg.gain:.5g} ({mg.gain_db:.4g} dB) at the phase crossover {_freq(mg.w_phase)}")
        else:
            out.append("  gain margin: infinite (the phase of L never crosses -180 deg)")
        if math.isfinite(mg.phase):
            out.append(f"  phase margin: {mg.phase:.5g} deg at the gain crossover {_freq(mg.w_gain)}")
            out.append(f"  delay margin: {mg.delay:.5g} s" if mg.delay >= 0 else
                       f"  delay margin: none (negative phase margin)")
        else:
            out.append("  phase margin: infinite (|L| never crosses 1)")
        out.append(f"  stability margin: min |1 + L| = {mg.stability:.4g} at {_freq(mg.w_stability)}")
        if len(mg.gain_crossovers) > 1:
            out.append("  gain crossovers (|L| = 1): " + ", ".join(
                f"{w:.5g} rad/s (phase margin {pm:.4g} deg)" for w, pm in mg.gain_crossovers))
        if len(mg.phase_crossovers) > 1:
            out.append("  phase crossovers (angle L = -180 deg): " + ", ".join(
                f"{w:.5g} rad/s (gain margin {g:.4g})" for w, g in mg.phase_crossovers))
    return "\n".join(out)


def _omega(systems, dt):
    mags = []
    for sys in systems:
        for v in list(sys.poles()) + list(sys.zeros()):
            v = complex(v)
            if dt is not None:
                v = np.log(v) / dt if v != 0 else 0
            if abs(v) > 0 and np.isfinite(abs(v)):
                mags.append(abs(v))
    if mags:  # round-off around an integrator (|s| ~ 1e-12) is not a frequency worth showing
        mags = [m for m in mags if m > 1e-6 * max(mags)]
    lo = 0.1 * min(mags) if mags else 0.1
    hi = 10 * max(mags) if mags else 10.0
    if dt is not None:  # in z: up to the Nyquist frequency, where the response ends
        hi = np.pi / dt
        lo = min(lo, hi / 1e3)
    return np.logspace(np.log10(lo), np.log10(hi), 800)
