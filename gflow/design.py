"""Lead-lag design by the root-locus method (angle and magnitude conditions), checked and reported.

The method is the textbook one (Ogata, Modern Control Engineering, ch. 6, "lead-lag
compensation"): for a desired closed-loop pole s_d,
1. the angle deficiency phi = -180 deg - angle G(s_d) (mod 360) is what the lead must add;
2. the lead zero z_c is placed (Ogata's bisector construction, or given), and its pole p_c
   follows from the angle condition angle(s_d - z_c) - angle(s_d - p_c) = phi;
3. kc follows from the magnitude condition |kc Gc(s_d) G(s_d)| = 1;
4. the lag (optional) multiplies the static error constant by beta = K_required / K_lead,
   its zero at 1/tau_lag placed a decade below |Re s_d| (so its angle at s_d stays small),
   its pole at 1/(beta tau_lag); kc is recomputed with the lag in place.
The result is checked with python-control: the closed-loop poles of feedback(Gc G, 1).
Plants and compensators are read from text by gflow.rational.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .errors import UsageError
from .rational import parse_complex, parse_rational

__all__ = ["LeadLag", "Check", "Design", "design_lead_lag", "check", "closed_loop_poles", "nearest_on_locus",
           "bisector_lead", "pole_for_zero", "plant_type", "error_constant", "compensator_text",
           "compensator_from_text", "format_check", "format_design", "parse_rational", "parse_complex",
           "LAG_ZERO_DECADE", "POLE_MATCH_RTOL", "MAX_LEAD_DEG", "FIXED_POINT_ITERATIONS"]

LAG_ZERO_DECADE = 10.0      # lag zero at |Re s_d| / this
POLE_MATCH_RTOL = 0.01      # the desired pole is achieved when a closed-loop pole is this close (relative)
MAX_LEAD_DEG = 75.0         # one lead stage beyond this needs an alpha so small it is impractical
FIXED_POINT_ITERATIONS = 20


# --- the design ----------------------------------------------------------------------------

def _angle_deg(v: complex) -> float:
    return math.degrees(math.atan2(v.imag, v.real))


def _wrap(deg: float) -> float:
    """Into (-180, 180]."""
    d = (deg + 180.0) % 360.0 - 180.0
    return 180.0 if d == -180.0 else d


def _eval(num, den, s: complex) -> complex:
    return complex(np.polyval(num, s) / np.polyval(den, s))


def plant_type(den) -> int:
    """How many poles at s = 0."""
    k = 0
    for c in np.asarray(den, dtype=float)[::-1]:
        if c != 0:
            break
        k += 1
    return k


def error_constant(num, den, order: int) -> float:
    """lim s->0 s^order G(s): Kp (order 0), Kv (1), Ka (2)."""
    num = np.asarray(num, dtype=float)
    den = np.asarray(den, dtype=float)
    t = plant_type(den)
    if t > order:
        return math.inf
    if t < order:
        return 0.0
    return float(num[-1] / den[len(den) - 1 - t])


def bisector_lead(sd: complex, phi: float) -> tuple[float, float]:
    """Ogata's construction: (zero, pole) on the real axis for a lead of phi degrees at sd."""
    psi = _angle_deg(sd)             # angle APO of the construction (A: left of P, O: origin)
    bis = 180.0 + psi / 2.0          # direction of the bisector from P
    zero = sd.real - sd.imag / math.tan(math.radians(bis + phi / 2.0))
    pole = sd.real - sd.imag / math.tan(math.radians(bis - phi / 2.0))
    return zero, pole


def pole_for_zero(sd: complex, zero: float, phi: float) -> float:
    """The lead pole that makes a lead with this zero add phi degrees at sd (angle condition)."""
    theta_p = _angle_deg(sd - zero) - phi  # the angle the pole's vector must have
    if theta_p <= 0.0:
        raise UsageError(f"a lead zero at {zero:g} adds at most {_angle_deg(sd - zero):.4g} deg at {sd:g}, "
                         f"less than the {phi:.4g} deg needed: move the zero to the right (closer to "
                         f"{sd.real:g}) or leave it out to use the bisector construction")
    return sd.real - sd.imag / math.tan(math.radians(theta_p))


@dataclass
class LeadLag:
    """kc (s - lead_zero)/(s - lead_pole) (s - lag_zero)/(s - lag_pole); the lag may be absent."""

    kc: float
    lead_zero: float
    lead_pole: float
    lag_zero: float | None = None
    lag_pole: float | None = None

    @property
    def zeros(self) -> list[float]:
        return [self.lead_zero] + ([self.lag_zero] if self.lag_zero is not None else [])

    @property
    def poles(self) -> list[float]:
        return [self.lead_pole] + ([self.lag_pole] if self.lag_pole is not None else [])

    @property
    def tau_lead(self) -> float:
        return -1.0 / self.lead_zero

    @property
    def alpha(self) -> float:
        return self.lead_zero / self.lead_pole

    @property
    def tau_lag(self) -> float | None:
        return None if self.lag_zero is None else -1.0 / self.lag_zero

    @property
    def beta(self) -> float | None:
        return None if self.lag_zero is None else self.lag_zero / self.lag_pole

    def unit(self, s: complex) -> complex:
        """The zero/pole factors at s (kc excluded)."""
        v = complex(1.0)
        for z in self.zeros:
            v *= s - z
        for p in self.poles:
            v /= s - p
        return v

    def tf_coeffs(self):
        return self.kc * np.real(np.poly(self.zeros)), np.real(np.poly(self.poles))


@dataclass
class Check:
    """The conditions at s_d and what python-control says of the closed loop."""

    angle: float                 # angle of Gc G at s_d, deg (-180 on the locus)
    magnitude: float             # |Gc G| at s_d (1 on the locus at this kc)
    kc_for_magnitude: float      # the kc that makes |Gc G(s_d)| = 1 with these zeros/poles
    poles: np.ndarray            # closed-loop poles, feedback(Gc G, 1)
    nearest: complex             # the closed-loop pole nearest s_d
    achieved: bool
    best_kc: float = math.nan    # the kc whose locus point comes nearest s_d
    best_pole: complex = complex(math.nan)
    poles_at_kc_magnitude: np.ndarray = field(default_factory=lambda: np.zeros(0))


@dataclass
class Design:
    plant: tuple[np.ndarray, np.ndarray]
    sd: complex
    phi: float                   # angle deficiency, deg
    plant_angle: float           # angle G(s_d), deg
    compensator: LeadLag
    method: str
    k_name: str = ""             # 'Kp' / 'Kv' when a lag was designed
    k_required: float = math.nan
    k_lead: float = math.nan     # the constant with the lead alone
    k_achieved: float = math.nan
    lag_angle: float = 0.0       # angle of the lag at s_d, deg
    lag_rule: str = ""           # how the lag zero was chosen
    lag_magnitude: float = 1.0
    notes: list[str] = field(default_factory=list)
    check: Check | None = None


def closed_loop_poles(plant, comp: LeadLag) -> np.ndarray:
    import control
    cn, cd = comp.tf_coeffs()
    G = control.tf(plant[0], plant[1])
    C = control.tf(cn, cd)
    return np.asarray(control.poles(control.feedback(C * G, 1)))


def check(plant, comp: LeadLag, sd: complex, *, search: bool = True) -> Check:
    """Angle and magnitude conditions at sd; closed-loop poles; the kc that comes nearest sd."""
    gs = _eval(plant[0], plant[1], sd) * comp.unit(sd)
    val = comp.kc * gs
    poles = closed_loop_poles(plant, comp)
    nearest = complex(poles[np.argmin(np.abs(poles - sd))])
    achieved = abs(nearest - sd) <= POLE_MATCH_RTOL * abs(sd)
    kc_mag = 1.0 / abs(gs)
    c = Check(_angle_deg(val) if comp.kc >= 0 else _angle_deg(-val), abs(val), kc_mag, poles, nearest, achieved)
    c.poles_at_kc_magnitude = closed_loop_poles(plant, LeadLag(kc_mag, *_rest(comp)))
    if search:
        c.best_kc, c.best_pole = nearest_on_locus(plant, comp, sd, kc_mag)
    return c


def _rest(comp: LeadLag):
    return comp.lead_zero, comp.lead_pole, comp.lag_zero, comp.lag_pole


def nearest_on_locus(plant, comp: LeadLag, sd: complex, k_guess: float) -> tuple[float, complex]:
    """The kc > 0 whose closed-loop pole comes nearest sd, and that pole (a 1-D search in log kc)."""
    from scipy.optimize import minimize_scalar

    def dist(logk):
        p = closed_loop_poles(plant, LeadLag(math.exp(logk), *_rest(comp)))
        return float(np.min(np.abs(p - sd)))

    grid = np.log(k_guess) + np.linspace(-3 * math.log(10), 3 * math.log(10), 61)
    d = [dist(g) for g in grid]
    i = int(np.argmin(d))
    lo, hi = grid[max(i - 1, 0)], grid[min(i + 1, len(grid) - 1)]
    r = minimize_scalar(dist, bounds=(lo, hi), method="bounded", options={"xatol": 1e-10})
    k = math.exp(r.x)
    p = closed_loop_poles(plant, LeadLag(k, *_rest(comp)))
    return k, complex(p[np.argmin(np.abs(p - sd))])


def design_lead_lag(num, den, sd: complex, *, zero: float | None = None, kp: float | None = None,
                    kv: float | None = None, lag_zero: float | None = None) -> Design:
    """The root-locus lead(-lag) design for plant num/den and desired pole sd (Ogata ch. 6)."""
    num, den = np.asarray(num, dtype=float), np.asarray(den, dtype=float)
    if sd.imag <= 0:
        sd = complex(sd.real, abs(sd.imag))
        if sd.imag == 0:
            raise UsageError("the desired pole must be complex (a pair -a +- bj); for a real pole use a gain "
                             "or a lead whose zero cancels a plant pole")
    if sd.real >= 0:
        raise UsageError(f"the desired pole {sd:g} is not in the left half-plane")
    g_sd = _eval(num, den, sd)
    plant_angle = _angle_deg(g_sd)
    phi = _wrap(-180.0 - plant_angle)
    notes = []
    if phi <= 0:
        raise UsageError(f"the plant's angle at {sd:g} is {plant_angle:.4g} deg: it needs {phi:.4g} deg, a lag, "
                         "not a lead (the root locus passes to the right of the desired pole)")
    if phi > MAX_LEAD_DEG:
        notes.append(f"the angle deficiency {phi:.4g} deg is large for one lead stage (alpha will be small); "
                     "consider two lead stages or other desired poles")
    method = "bisector construction (Ogata)" if zero is None else f"lead zero given at {float(zero):g}"

    def lead(phi_lead):
        if zero is None:
            return bisector_lead(sd, phi_lead)
        return float(zero), pole_for_zero(sd, float(zero), phi_lead)

    comp = LeadLag(1.0, *lead(phi))
    comp.kc = 1.0 / abs(g_sd * comp.unit(sd))
    d = Design((num, den), sd, phi, plant_angle, comp, method, notes=notes)
    if kp is not None or kv is not None:
        order, need = (0, kp) if kp is not None else (1, kv)
        d.k_name = "Kp" if order == 0 else "Kv"
        kg = error_constant(num, den, order)
        if kg == 0:
            raise UsageError(f"the plant is of type {plant_type(den)}: its {d.k_name} is 0 for any finite "
                             f"compensator gain; ask for {'--kp' if order == 1 else '--kv'} instead")
        if math.isinf(kg):
            raise UsageError(f"the plant is of type {plant_type(den)}: its {d.k_name} is infinite already")
        d.k_required = float(need)
        zl = -abs(sd.real) / LAG_ZERO_DECADE if lag_zero is None else float(lag_zero)
        d.lag_rule = "given" if lag_zero is not None else "a decade below |Re s_d|; --lag-zero to choose"
        if zl >= 0:
            raise UsageError(f"the lag zero must be negative (left half-plane), got {zl:g}")
        d.k_lead = comp.kc * (comp.lead_zero / comp.lead_pole) * kg  # (0 - z)/(0 - p): the lead's DC gain
        if d.k_lead >= d.k_required:
            notes.append(f"the lead alone gives {d.k_name} = {d.k_lead:.4g} >= {d.k_required:g}: no lag needed")
        else:
            # the lead also makes up the lag's small angle at s_d, so s_d stays exactly on the locus;
            # kc depends on the lag's magnitude at s_d and beta on kc: a fixed point, reached in a few rounds
            beta = d.k_required / d.k_lead
            for _ in range(FIXED_POINT_ITERATIONS):
                lag = (sd - zl) / (sd - zl / beta)
                comp = LeadLag(1.0, *lead(phi - _angle_deg(lag)), zl, zl / beta)
                comp.kc = 1.0 / abs(g_sd * comp.unit(sd))
                k_lead = comp.kc * (comp.lead_zero / comp.lead_pole) * kg
                new_beta = d.k_required / k_lead
                done = abs(new_beta - beta) <= 1e-12 * beta
                beta = new_beta
                if done:
                    break
            comp.lag_pole = zl / beta
            comp.kc = 1.0 / abs(g_sd * comp.unit(sd))
            d.k_lead = comp.kc * (comp.lead_zero / comp.lead_pole) * kg
            lag = (sd - comp.lag_zero) / (sd - comp.lag_pole)
            d.lag_angle, d.lag_magnitude = _angle_deg(lag), abs(lag)
            d.compensator = comp
            if abs(d.lag_angle) > 5.0:
                notes.append(f"the lag's angle at s_d is {d.lag_angle:.3g} deg (more than 5): the lead had to "
                             "make it up; a lag zero closer to the origin (--lag-zero) disturbs less")
        d.k_achieved = comp.kc * (comp.lead_zero / comp.lead_pole) * kg * (comp.beta or 1.0)
    d.check = check((num, den), comp, sd, search=False)
    return d


# --- text ------------------------------------------------------------------------------------

def _cx(v: complex) -> str:
    if abs(v.imag) < 1e-12 * max(1.0, abs(v)):
        return f"{v.real:.6g}"
    return f"{v.real:.6g} {'+' if v.imag >= 0 else '-'} {abs(v.imag):.6g}j"


def _factor(root: float) -> str:
    return f"(s {'+' if root <= 0 else '-'} {abs(root):.6g})"


def compensator_text(c: LeadLag) -> str:
    txt = f"{c.kc:.6g} {_factor(c.lead_zero)}/{_factor(c.lead_pole)}"
    if c.lag_zero is not None:
        txt += f" {_factor(c.lag_zero)}/{_factor(c.lag_pole)}"
    return txt


def _poles_text(poles) -> str:
    seen = []
    for p in sorted(poles, key=lambda v: (abs(v), -v.imag)):
        if p.imag < -1e-9 * max(1.0, abs(p)):
            continue
        seen.append(_cx(complex(p)).replace(" + ", " +/- ") if p.imag > 0 else _cx(complex(p)))
    return ", ".join(seen)


def format_check(c: Check, sd: complex, comp: LeadLag) -> list[str]:
    lines = [f"  at s_d = {_cx(sd)}: angle of Gc G = {c.angle:.5g} deg (the angle condition wants +-180), "
             f"|Gc G| = {c.magnitude:.5g} (the magnitude condition wants 1)",
             f"  closed-loop poles (python-control, feedback(Gc G, 1)): {_poles_text(c.poles)}",
             f"  desired pole {'ACHIEVED' if c.achieved else 'NOT achieved'}: the nearest closed-loop pole is "
             f"{_cx(c.nearest)} ({abs(c.nearest - sd):.4g} from s_d, {100 * abs(c.nearest - sd) / abs(sd):.3g} %)"]
    if abs(c.kc_for_magnitude - comp.kc) > 1e-6 * c.kc_for_magnitude:
        lines.append(f"  kc from the magnitude condition with these zeros and poles: {c.kc_for_magnitude:.6g}; "
                     f"closed-loop poles with it: {_poles_text(c.poles_at_kc_magnitude)}")
    if math.isfinite(c.best_kc):
        lines.append(f"  the locus comes nearest s_d at kc = {c.best_kc:.6g}: pole {_cx(c.best_pole)} "
                     f"({abs(c.best_pole - sd):.4g} from s_d)"
                     + ("" if abs(abs(c.angle) - 180) < 0.01 else
                        f"; no kc puts a pole on s_d because the angle there is {c.angle:.4g} deg, not -180"))
    return lines


def format_design(d: Design) -> str:
    c = d.compensator
    num, den = d.plant
    from .analysis import poly_text
    out = [f"plant G(s) = ({poly_text(num, 's')}) / ({poly_text(den, 's')})",
           f"desired closed-loop poles s_d = {_cx(d.sd)} and its conjugate "
           f"(damping {-d.sd.real / abs(d.sd):.4g}, wn {abs(d.sd):.5g} rad/s)",
           f"angle of G(s_d) = {d.plant_angle:.5g} deg; angle deficiency phi = -180 - angle G(s_d) = "
           f"{d.phi:.5g} deg (the lead must add it)",
           f"lead: {d.method}: zero {c.lead_zero:.6g}, pole {c.lead_pole:.6g} "
           f"(angle condition: angle(s_d - zero) - angle(s_d - pole) = {d.phi - d.lag_angle:.5g} deg"
           + (f" = phi minus the lag's {d.lag_angle:.3g} deg)" if c.lag_zero is not None else ")")]
    if c.lag_zero is not None:
        out.append(f"lag: {d.k_name} required {d.k_required:g}, without the lag {d.k_lead:.5g}, so beta = "
                   f"{c.beta:.5g}; zero {c.lag_zero:.6g} ({d.lag_rule}), pole "
                   f"{c.lag_pole:.6g}; its angle at s_d {d.lag_angle:.3g} deg, magnitude {d.lag_magnitude:.5g}")
    out.append(f"kc from the magnitude condition |kc Gc(s_d) G(s_d)| = 1: {c.kc:.6g}")
    if d.k_name:
        out.append(f"achieved {d.k_name} = {d.k_achieved:.5g}")
    out += ["", f"compensator: Gc(s) = {compensator_text(c)}",
            f"  kc = {c.kc:.6g}, tau_lead = {c.tau_lead:.6g} s, alpha = {c.alpha:.6g}"
            + (f", tau_lag = {c.tau_lag:.6g} s, beta = {c.beta:.6g}" if c.lag_zero is not None else ""),
            "  as a block: {type: lead_lag, kc: %.6g, lead_zero: %.6g, lead_pole: %.6g%s}" % (
                c.kc, c.lead_zero, c.lead_pole,
                f", lag_zero: {c.lag_zero:.6g}, lag_pole: {c.lag_pole:.6g}" if c.lag_zero is not None else ""),
            "", "check:"]
    out += format_check(d.check, d.sd, c)
    for n in d.notes:
        out.append(f"note: {n}")
    return "\n".join(out)


def compensator_from_text(text: str) -> LeadLag:
    """A given compensator 'k (s+a)/(s+b) [(s+c)/(s+d)]' as a LeadLag (first zero/pole pair: the lead)."""
    num, den = parse_rational(text)
    zeros, poles = np.roots(num), np.roots(den)
    if len(zeros) not in (1, 2) or len(poles) != len(zeros) or np.any(np.abs(np.imag(zeros)) > 0) \
            or np.any(np.abs(np.imag(poles)) > 0):
        raise UsageError(f"'{text}' is not a lead or lead-lag compensator: it needs one or two real zeros "
                         "and as many real poles")
    zeros, poles = sorted(np.real(zeros), key=abs, reverse=True), sorted(np.real(poles), key=abs, reverse=True)
    kc = float(num[0] / den[0]) if len(num) == len(den) else 0.0
    return LeadLag(kc, zeros[0], poles[0], *( (zeros[1], poles[1]) if len(zeros) == 2 else (None, None)))
