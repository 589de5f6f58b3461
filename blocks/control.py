"""Controllers: PID (continuous or sampled, with output limits and anti-windup) and lead-lag compensators."""

from __future__ import annotations

import numpy as np

from gflow.block import Block, Icon, Limits, Param, Port
from gflow.kernel import Kernel, KernelMethods
from gflow.notation import factors, frac, limits, num, text
from gflow.params import BOOL, FLOAT, OPT_FLOAT, STR

from .continuous import CompanionForm, companion

ANTI_WINDUP = ("clamping", "back_calculation", "none")


class PID(KernelMethods, Block):
    """A PID controller, parallel form: kp + ki/s + kd s / (1 + s/n), with optional limits.

    Continuous (sample_time none) or sampled. The derivative is always filtered: a pure
    derivative kd s cannot be simulated, so kd != 0 needs the filter bandwidth n (rad/s).
    To reproduce a controller printed as kp + ki/s + kd s (the seed paper's eq. 13) choose
    n far above the loop's bandwidth, e.g. n: 1.0e4 to 1.0e5; from 10 to 100 times kp/kd is
    a good start. The filter starts at rest, so a step in the error gives a derivative kick
    of kd n (e.g. 220 V for kd 0.022, n 1e4) decaying with time constant 1/n.

    Limits: with `lower`/`upper` the output is clipped and the integrator is kept from
    winding up. `anti_windup: clamping` (default, conditional integration) stops
    integrating while the output is beyond a limit and the integrator's input ki e pushes
    it further out; `back_calculation` feeds kb (y - v) into the integrator (v the unclipped
    output, kb the tracking gain in 1/s, required; ki/kp is a common choice); `none`
    integrates regardless (to show windup). Without limits the three are the same.
    In continuous time the clamp is a mode, as in Simulink: held over each solver step, so
    the integrator's right-hand side is smooth inside every step; a variable-step solver ends
    the step in which it switches at the switch, a fixed-step solver at the step's end (an
    integrator overshoot of at most ki e h). Where the output slides along a limit the clamp
    switches from step to step (an error of the order of the step), not inside them.

    Inputs: the error u = r - y by default. With `setpoint_weighting: true` the block takes
    the setpoint `r` and the measurement `ym` instead, and acts with the proportional term
    on b r - ym, the integral on r - ym and the derivative on c r - ym (b = c = 1 is the
    error form; c = 0 avoids the derivative kick on setpoint steps).

    Sampled (sample_time given; offset: first hit): backward Euler throughout, at period T:
    I[k] = I[k-1] + ki T e[k]; D[k] = (D[k-1] + kd n (e[k] - e[k-1])) / (1 + n T) (the
    filter discretised with s = (1 - 1/z)/T, stable for every n T); y[k] = kp e[k] + I[k] + D[k].
    Here n may be left out: D[k] = kd (e[k] - e[k-1]) / T (the limit n -> infinity).
    `linearize` gives the unclipped linear controller (continuous or discrete, as the block runs).
    """

    type_name = "pid"
    inputs = (Port("u", doc="the error r - y (units of the measured signal)"),)
    outputs = (Port("y", doc="the control action (clipped to lower/upper)"),)
    params = (
        Param("kp", FLOAT, default=0.0, doc="proportional gain (output units per input unit)"),
        Param("ki", FLOAT, "1/s", default=0.0, doc="integral gain (output units per input unit-second)"),
        Param("kd", FLOAT, "s", default=0.0, doc="derivative gain (output units per input unit per second)"),
        Param("n", OPT_FLOAT, "rad/s", default=None, doc="derivative filter bandwidth; required when kd != 0 "
              "(continuous form), e.g. 1e4; none in the sampled form: unfiltered backward difference", gt=0),
        Param("lower", OPT_FLOAT, default=None, doc="lowest output (output units); none: unlimited"),
        Param("upper", OPT_FLOAT, default=None, doc="highest output (output units); none: unlimited"),
        Param("anti_windup", STR, default="clamping", choices=ANTI_WINDUP,
              doc="how the integrator behaves while the output is limited"),
        Param("kb", OPT_FLOAT, "1/s", default=None, doc="back-calculation tracking gain (anti_windup: "
              "back_calculation only)", gt=0),
        Param("setpoint_weighting", BOOL, default=False,
              doc="false: one input u (the error); true: inputs r (setpoint) and ym (measurement)"),
        Param("b", FLOAT, default=1.0, doc="setpoint weight of the proportional term (setpoint_weighting only)"),
        Param("c", FLOAT, default=1.0, doc="setpoint weight of the derivative term (setpoint_weighting only)"),
        Param("sample_time", OPT_FLOAT, "s", default=None, doc="none: continuous; else the sample period", gt=0),
        Param("offset", FLOAT, "s", default=0.0, doc="time of the first sample hit (sampled form)", ge=0),
    )
    linear = True  # the unclipped controller; limits are ignored by linearize

    WEIGHTED_INPUTS = (Port("r", doc="the setpoint"), Port("ym", doc="the measurement (units of r)"))

    def validate(self, p):
        if p.kd != 0 and p.n is None and p.sample_time is None:
            guess = 100 * abs(p.kp / p.kd) if p.kp else 1e4
            yield ("n", f"kd = {p.kd:g} needs a derivative filter: a pure derivative kd*s cannot be simulated",
                   f"add 'n: {guess:.3g}' (rad/s, far above the loop's bandwidth; 10 to 100 times kp/kd "
                   "reproduces a pure derivative), or give a sample_time for the discrete form")
        if p.lower is not None and p.upper is not None and p.lower >= p.upper:
            yield "lower", f"lower ({p.lower:g}) is not below upper ({p.upper:g})", "make lower < upper"
        if p.anti_windup == "back_calculation" and p.kb is None:
            guess = f"{abs(p.ki / p.kp):.3g}" if p.kp and p.ki else "1"
            yield ("kb", "anti_windup: back_calculation needs the tracking gain kb (1/s)",
                   f"add 'kb: {guess}' (ki/kp, the inverse of the integral time, is a common choice)")
        if p.kb is not None and p.anti_windup != "back_calculation":
            yield "kb", f"kb is only used with anti_windup: back_calculation (here: {p.anti_windup})", \
                "remove kb, or set anti_windup: back_calculation"
        if not p.setpoint_weighting:
            for w in ("b", "c"):
                if getattr(p, w) != 1.0:
                    yield w, f"the setpoint weight {w} needs two inputs (setpoint and measurement)", \
                        "add 'setpoint_weighting: true' and wire r and ym, or remove " + w
        if p.offset and p.sample_time is None:
            yield "offset", "offset applies to the sampled form only", "give a sample_time, or remove offset"

    def prepare(self, p):
        p.lo = -np.inf if p.lower is None else p.lower
        p.hi = np.inf if p.upper is None else p.upper
        p.limited = p.lower is not None or p.upper is not None
        p.has_p = p.kp != 0.0  # flags, not values, steer the code: kp may be one value per variant
        p.has_d = p.kd != 0.0
        p.has_i = p.ki != 0.0
        p.mode = p.anti_windup if p.limited else "none"
        p.discrete = p.sample_time is not None
        p.kdn = p.kd * p.n if p.n is not None else 0.0  # one factor (stacked per variant in a batch)
        if p.discrete:
            T = p.sample_time
            p.T = T
            # D[k] = fd * D[k-1] + gd * (e[k] - e[k-1])
            p.fd = 1.0 / (1.0 + p.n * T) if p.n is not None else 0.0
            p.gd = p.kd * p.n / (1.0 + p.n * T) if p.n is not None else p.kd / T
            p.kiT = p.ki * T
        return p

    def n_modes(self, p):
        return 1 if p.mode == "clamping" and not p.discrete else 0  # 1.0: the integrator is clamped

    def input_ports(self, p):
        return self.WEIGHTED_INPUTS if p.setpoint_weighting else self.inputs

    def n_states(self, p):
        if p.sample_time is not None:
            return 3  # I[k-1], D[k-1], e_d[k-1]
        return 2 if p.kd != 0.0 else 1  # integral, derivative filter

    def direct_feedthrough(self, p):
        if p.sample_time is not None:
            return p.kp != 0.0 or p.kd != 0.0 or p.ki != 0.0  # backward Euler: I[k] uses e[k]
        return p.kp != 0.0 or p.kd != 0.0

    def arithmetic(self, p, w):
        """The continuous form, x = [I, xf]: I' = ki e (anti-windup aside), xf' = n (e_d - xf),
        D = kd n (e_d - xf); the sampled one (sampled_arithmetic) has the discrete state z."""
        if p.discrete:
            return self.sampled_arithmetic(p, w)
        if p.setpoint_weighting:  # the proportional, integral and derivative errors
            errors = [f"w0 = {w.lit(p.b)} * u0 - u1", "w1 = u0 - u1", f"w2 = {w.lit(p.c)} * u0 - u1"]
            ep, ei, ed = "w0", "w1", "w2"
        else:
            errors, ep, ei, ed = [], "u0", "u0", "u0"
        v = "x0"  # the unclipped output
        if p.has_p:
            v += f" + {w.lit(p.kp)} * {ep}"
        if p.has_d:
            v += f" + {w.lit(p.kdn)} * ({ed} - x1)"
        lo, hi = w.lit(p.lo), w.lit(p.hi)
        if not p.limited:
            out = [f"y0 = {v}"] if u_fed(p) else ["y0 = x0"]
        else:
            out = [f"w3 = {v}" if u_fed(p) else "w3 = x0", f"y0 = {lo} if w3 < {lo} else {hi} if w3 > {hi} else w3"]
        der = [f"w4 = {w.lit(p.ki)} * {ei}"]
        if p.mode == "clamping":
            der.append("dx0 = 0.0 if m0 else w4")  # the clamp, held over the step (modes)
        elif p.mode == "back_calculation":
            der.append(f"dx0 = w4 + {w.lit(p.kb)} * (({lo} if w3 < {lo} else {hi} if w3 > {hi} else w3) - w3)")
        else:
            der.append("dx0 = w4")
        if p.has_d:
            der.append(f"dx1 = {w.lit(p.n)} * ({ed} - x1)")
        # the derivative may run without the output (when nothing in the loop reads it): self-contained
        need_v = p.mode == "back_calculation"
        modes = ()
        if p.mode == "clamping":  # as modes(): clamped when the output is beyond a limit and ki e pushes it on
            modes = tuple(errors + [f"w3 = {v}", f"w4 = {w.lit(p.ki)} * {ei}",

                                    f"nm0 = 1.0 if (w3 > {hi} and w4 > 0) or (w3 < {lo} and w4 < 0) else 0.0"])
        return Kernel(output=tuple((errors if u_fed(p) else []) + out),
                      derivative=tuple(errors + ([f"w3 = {v}"] if need_v else []) + der), modes=modes)

    def sampled_arithmetic(self, p, w):
        """The sampled form, z = [I[k-1], D[k-1], e_d[k-1]], written as the state-space form linearize
        gives: the output v = C z + D e, the past's part C z = I[k-1] + fd D[k-1] - gd e_d[k-1] and the
        present error's, (ki T + kp + gd) e (one gain per error with setpoint weighting), clipped. On a
        chip the past's part is computed before the sample comes (gflow/deploy/phases.py), so the
        sample meets one product and one sum before the output goes out, the computational delay
        Astrom and Wittenmark (Computer-Controlled Systems, 3rd ed., sec. 9.2) say to keep short that way.
        The update: I[k] = I[k-1] + ki T e_i, corrected for anti-windup (clamping: 0 while v is beyond a
        limit and ki T e_i pushes it on; back-calculation: + kb T (clip(v) - v)); D[k] = fd D[k-1] + gd
        (e_d - e_d[k-1]); e_d. The update reads the output's v (w3) and errors (computed again there when
        the output reads no input: kp = ki = kd = 0)."""
        if p.setpoint_weighting:
            errors = [f"w5 = {w.lit(p.b)} * u0 - u1", "w6 = u0 - u1", f"w7 = {w.lit(p.c)} * u0 - u1"]
            ep, ei, ed = "w5", "w6", "w7"
            present = f"{w.lit(p.kp)} * w5 + {w.lit(p.kiT)} * w6 + {w.lit(p.gd)} * w7"
        else:
            errors, ep, ei, ed = [], "u0", "u0", "u0"
            present = f"{w.lit(p.kp + p.kiT + p.gd)} * u0"
        lo, hi = w.lit(p.lo), w.lit(p.hi)
        clip = f"{lo} if w3 < {lo} else {hi} if w3 > {hi} else w3"
        output = errors + [f"w8 = x0 + {w.lit(p.fd)} * x1 - {w.lit(p.gd)} * x2", f"w3 = w8 + {present}"]
        parts = [f"w1 = {w.lit(p.kiT)} * {ei}", f"w2 = {w.lit(p.fd)} * x1 + {w.lit(p.gd)} * ({ed} - x2)"]
        fed = p.has_p or p.has_d or p.has_i
        if fed:
            out = output + [f"y0 = {clip}" if p.limited else "y0 = w3"]
        else:  # no gain: the output is the held integral
            out = [f"y0 = {clip.replace('w3', 'x0')}" if p.limited else "y0 = x0"]
        if p.mode == "clamping":
            step = f"w4 = 0.0 if (w3 > {hi} and w1 > 0.0) or (w3 < {lo} and w1 < 0.0) else w1"
        elif p.mode == "back_calculation":
            step = f"w4 = w1 + {w.lit(p.kb * p.T)} * (({clip}) - w3)"
        else:
            step = "w4 = w1"
        again = [] if fed else output
        return Kernel(output=tuple(out), update=tuple(again + parts + [step, "zn0 = x0 + w4", "zn1 = w2",
                                                                       f"zn2 = {ed}"]))

    def linearize(self, p):
        """Unclipped (A, B, C, D); inputs (u) or (r, ym); discrete matrices in the sampled form."""
        # each error signal as a row of weights on the inputs
        if p.setpoint_weighting:
            wp, wi, wd = np.array([[p.b, -1.0]]), np.array([[1.0, -1.0]]), np.array([[p.c, -1.0]])
        else:
            wp = wi = wd = np.ones((1, 1))
        if p.discrete:
            fd, gd, kiT = p.fd, p.gd, p.kiT
            # y = I + kiT ei + kp ep + fd D + gd (ed - E); next: [I + kiT ei, fd D + gd (ed - E), ed]
            C = np.array([[1.0, fd, -gd]])
            D = kiT * wi + p.kp * wp + gd * wd
            A = np.array([[1.0, 0.0, 0.0], [0.0, fd, -gd], [0.0, 0.0, 0.0]])
            B = np.vstack([kiT * wi, gd * wd, wd])
            return A, B, C, D
        if p.has_d:
            A = np.array([[0.0, 0.0], [0.0, -p.n]])
            B = np.vstack([p.ki * wi, p.n * wd])
            C = np.array([[1.0, -p.kd * p.n]])
            D = p.kp * wp + p.kd * p.n * wd
        else:
            A, B, C, D = np.zeros((1, 1)), p.ki * wi, np.ones((1, 1)), p.kp * wp
        return A, B, C, D

    tuning_gains = ("kp", "ki", "kd")

    def icon(self, p):
        rows = [text(f"{k} {num(getattr(p, k))}") for k in ("kp", "ki", "kd") if getattr(p, k)]
        if p.n is not None and p.kd:
            rows.append(text(f"n {num(p.n)}"))
        if limits(p.lower, p.upper):
            rows.append(text(limits(p.lower, p.upper)))
        if p.sample_time is not None:
            rows.append(text(f"T = {num(p.sample_time)} s"))
        return Icon(tuple(rows))

    def output_limits(self, p):
        return Limits(p.lo, p.hi, f"{p.anti_windup} anti-windup") if p.limited else None

    def setpoint_input(self, p):
        return 0 if p.setpoint_weighting else None  # r, then ym


def u_fed(p) -> bool:
    """Whether a continuous PID's output reads its input (otherwise output() gets u = None); from the
    prepared flags, which a batch's variants share (their gains may differ)."""
    return p.has_p or p.has_d


TAU_FORM = ("tau_lead", "alpha", "tau_lag", "beta")
ZP_FORM = ("lead_zero", "lead_pole", "lag_zero", "lag_pole")


class LeadLag(CompanionForm):
    """A lead-lag compensator: kc (s - lead_zero)/(s - lead_pole) (s - lag_zero)/(s - lag_pole).

    Two ways to write it, complete, never mixed:
    - the seed paper's (eq. 14): tau_lead, alpha, tau_lag, beta give
      kc (s + 1/tau_lead)/(s + 1/(alpha tau_lead)) (s + 1/tau_lag)/(s + 1/(beta tau_lag));
      a lead has alpha < 1, a lag beta > 1;
    - the zero and pole locations on the real axis of the s-plane (rad/s, negative for
      stable ones): the paper's compensator 11 (s + 180)/(s + 750) (s + 0.001)/(s + 0.0001)
      is kc 11, lead_zero -180, lead_pole -750, lag_zero -0.001, lag_pole -0.0001.
    The lag part is optional in both forms (leave out tau_lag and beta, or lag_zero and
    lag_pole): a lead compensator alone. Note the paper's printed tau_lead = 0.00556 and
    alpha = 0.24 give 179.9 and 749.4 rad/s, the rounded 180 and 750 of its eq. 15.
    Biproper: direct feedthrough (high-frequency gain kc).
    """

    type_name = "lead_lag"
    inputs = (Port("u", doc="the error"),)
    outputs = (Port("y", doc="the control action"),)
    params = (
        Param("kc", FLOAT, doc="gain (output units per input unit): the factor of the monic zero/pole factors"),
        Param("tau_lead", OPT_FLOAT, "s", default=None, doc="lead time constant: zero at -1/tau_lead", gt=0),
        Param("alpha", OPT_FLOAT, default=None, doc="lead ratio: pole at -1/(alpha tau_lead); < 1 for a lead",
              gt=0),
        Param("tau_lag", OPT_FLOAT, "s", default=None, doc="lag time constant: zero at -1/tau_lag", gt=0),
        Param("beta", OPT_FLOAT, default=None, doc="lag ratio: pole at -1/(beta tau_lag); > 1 for a lag", gt=0),
        Param("lead_zero", OPT_FLOAT, "rad/s", default=None, doc="lead zero, s-plane location (e.g. -180)"),
        Param("lead_pole", OPT_FLOAT, "rad/s", default=None, doc="lead pole, s-plane location (e.g. -750)"),
        Param("lag_zero", OPT_FLOAT, "rad/s", default=None, doc="lag zero, s-plane location (e.g. -0.001)"),
        Param("lag_pole", OPT_FLOAT, "rad/s", default=None, doc="lag pole, s-plane location (e.g. -0.0001)"),
    )

    def validate(self, p):
        given = {k for k in TAU_FORM + ZP_FORM if getattr(p, k) is not None}
        tau, zp = given & set(TAU_FORM), given & set(ZP_FORM)
        if tau and zp:
            yield (sorted(zp)[0], f"mixes the two forms: {', '.join(sorted(tau))} (time constants) with "
                   f"{', '.join(sorted(zp))} (zero/pole locations)",
                   "give either tau_lead, alpha (and tau_lag, beta) or lead_zero, lead_pole (and lag_zero, lag_pole)")
            return
        if not given:
            yield ("tau_lead", "no compensator given",
                   "give tau_lead and alpha (and tau_lag, beta), or lead_zero and lead_pole (and lag_zero, lag_pole)")
            return
        form = TAU_FORM if tau else ZP_FORM
        for pair in (form[:2], form[2:]):
            have = [k for k in pair if k in given]
            if len(have) == 1:
                missing = pair[1] if have[0] == pair[0] else pair[0]
                yield missing, f"'{have[0]}' is given without '{missing}'", f"add '{missing}' (or remove '{have[0]}')"
        if form[0] not in given and form[1] not in given:
            yield form[0], f"the lead part ({form[0]}, {form[1]}) is missing", \
                f"add {form[0]} and {form[1]}; the lag part alone is not a lead-lag (use a zpk block)"

    def prepare(self, p):
        p.zeros, p.poles = self.locations(p)
        num = p.kc * np.poly(p.zeros)
        den = np.poly(p.poles)
        p.a_rev, p.c, p.d, p.n = companion(num, den)
        return p

    @staticmethod
    def locations(p) -> tuple[list[float], list[float]]:
        """([zeros], [poles]) in the s-plane, whichever form was given."""
        if p.tau_lead is not None:
            zeros, poles = [-1.0 / p.tau_lead], [-1.0 / (p.alpha * p.tau_lead)]
            if p.tau_lag is not None:
                zeros.append(-1.0 / p.tau_lag)
                poles.append(-1.0 / (p.beta * p.tau_lag))
            return zeros, poles
        zeros, poles = [p.lead_zero], [p.lead_pole]
        if p.lag_zero is not None:
            zeros.append(p.lag_zero)
            poles.append(p.lag_pole)
        return zeros, poles

    def icon(self, p):
        return Icon((frac(f"{num(p.kc)} {factors(p.zeros)}", factors(p.poles)),))
