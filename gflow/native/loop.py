"""The integration loop of an explicit tableau in C: whole steps of one segment between two events.

`loop_source(tab, n_x, n_log)` is the C appended to a system's emitted functions (gf_rhs,
gf_signals, gf_mode_check: gflow.native.emit) in one translation unit. Its entry point

    int gf_segment(double *S, const double *P, double *X, double *K, double *XN, double *ROWS,
                   const double *H, const double *M, double *ST, const double *LA, const double *ALIVE)

integrates B variants (P[B]; 1 for a single run) from S[T] (variant v's state at X + v n, its
stages at K + v s n, its held values, modes and swept values at H + v P[NH], M + v P[NM],
LA + v P[NLA]; ALIVE: which still run, NULL for all) step after step, as the Python loop
(gflow.simulate) does, operation for operation: the trial step of the tableau straight-line
from its non-zero coefficients (as rkcode's float step), its error norm, accept or reject,
step_factor, min-step forcing (solvers.StepController), or the grid t0 + j step of a
fixed-step method (solvers.FixedStep), one step shared by the variants of a batch (the error
the worst running variant's), the logging grid (events.LogGrid: rows on the method's
dense output inside adaptive steps, at step ends otherwise), t_cap, FSAL, and the counts of
runstats.RunStats. It stops, saying why (the return value, one of STOP below):

- after a committed step that reached S[GUARD] (the earliest time an event the Python loop
  knows could be due: a sample hit, a breakpoint, the command's end), whose mode check (fixed
  step) is true, whose logged row is not finite, or that makes a progress report due: the
  events at its end are the Python loop's (`committed`);
- before a step, when the log buffer (rows of t and each variant's signals) lacks room for it (`room`);
- with an accepted trial step not committed (XN, the stages in K, S[H_TRY], S[T_NEW], ...): its
  state is not finite, a mode switches inside it (adaptive), or a row inside it is not finite;
  the Python loop goes on from there with its own functions (mode location, diagnosis);
- after STUCK_STEPS tiny steps in a row where blocks switch (the step's rows committed).

The layouts of S, P and ST are the lists below (one description for the C and its driver).
"""

from __future__ import annotations

from ..runstats import CHATTER, COLLAPSED, MAX_MIN_STEP_TIMES, STUCK_STEPS
from ..solvers import MAX_FACTOR, MIN_FACTOR, SAFETY

# the segment's state, in and out
S_FIELDS = ("T", "T_EV", "GUARD", "NEXT_BP", "H", "J", "LOG_K", "LOG_NEXT", "N_ROWS", "CAP", "PROGRESS_LEFT",
            "H_TRY", "T_NEW", "T_CAP", "VERDICT", "COMMITTED", "PROGRESS_DUE", "NEED")
# the run's constants
P_FIELDS = ("RTOL", "ATOL", "MIN_STEP", "MAX_STEP", "TOL", "F_T0", "F_STEP", "L_T0", "L_TF", "L_DT", "L_NGRID",
            "L_N", "TINY_LIMIT", "STUCK_RAISES", "MODES", "B", "NH", "NM", "NLA")
# RunStats' counts (FORCED_TIMES: room for MAX_MIN_STEP_TIMES times, FORCED_ROOM of them still free)
ST_FIELDS = ("STEPS", "REJECTED", "NFEV", "MIN_USED", "MAX_USED", "FORCED", "LAST_REJ", "TINY", "CHATTER_T",
             "TINY_RUN", "FORCED_ROOM", "FORCED_NEW")
ST_SIZE = len(ST_FIELDS) + MAX_MIN_STEP_TIMES
S = {k: i for i, k in enumerate(S_FIELDS)}
P = {k: i for i, k in enumerate(P_FIELDS)}
ST = {k: i for i, k in enumerate(ST_FIELDS)}

# why a segment stopped
STOP = {"committed": 1, "mode_end": 2, "row_end": 3, "progress": 4, "room": 10,
        "nonfinite": 20, "mode": 21, "row_inside": 22, "stuck": 30, "no_room": 90}
COMMITTED = (1, 2, 3, 4)
TRIAL = (20, 21, 22)


def c_double(v: float) -> str:
    """A double as a C literal that reads back as the same double."""
    r = repr(float(v))
    return r if any(ch in r for ch in ".en") else r + ".0"


def _combo(coefs, tag: str, c: str = "c") -> str:
    """sum_j K_j[c] * hw_j in the order of the coefficients, as the float step writes it."""
    return " + ".join(f"K[{j} * GFL_N + {c}] * hw{j}_{tag}" for j, _ in coefs) if coefs else "0.0"


def _hw(coefs, tag: str) -> list[str]:
    return [f"    const double hw{j}_{tag} = h * {c_double(w)};" for j, w in coefs]


def stages_source(tab) -> str:
    """gfl_step: the stages k2..ks into K, the new state into XN; the error norm (adaptive) returned."""
    lines = ["static double gfl_step(double t, const double *restrict x, double h, double t_cap, double *restrict K,",
             "                        double *restrict xn, double *restrict xs, const double *H, const double *M,",
             "                        const double *LA,",
             "                        double rtol, double atol)", "{", "    double ti;", "    int c;",
             "    (void)rtol; (void)atol; (void)xs;"]
    for i, (ci, coefs) in enumerate(tab.rows, start=1):
        tag = f"s{i}"
        last = tab.fsal and i == tab.stages - 1
        out = "xn" if last else "xs"
        lines.append("    {")
        lines += ["    " + h for h in _hw(coefs, tag)]
        if coefs:
            lines.append(f"        for (c = 0; c < GFL_N; c++) {out}[c] = x[c] + ({_combo(coefs, tag)});")
        else:
            lines.append(f"        for (c = 0; c < GFL_N; c++) {out}[c] = x[c];")
        lines.append(f"        ti = t + {c_double(ci)} * h;")
        lines.append(f"        gf_rhs(ti < t_cap ? ti : t_cap, {out}, K + {i} * GFL_N, H, M, LA);")
        lines.append("    }")
    if not tab.fsal:
        lines.append("    {")
        lines += ["    " + h for h in _hw(tab.weights, "b")]
        lines.append(f"        for (c = 0; c < GFL_N; c++) xn[c] = x[c] + ({_combo(tab.weights, 'b')});")
        lines.append("    }")
    if not tab.adaptive:
        lines += ["    return 0.0;", "}"]
        return "\n".join(lines) + "\n"
    lines.append("    {")
    lines += ["    " + h for h in _hw(tab.err_weights, "e")]
    lines += ["        double acc = 0.0;",
              "        for (c = 0; c < GFL_N; c++) {",
              f"            double e = {_combo(tab.err_weights, 'e')};",
              "            double a = fabs(x[c]), b = fabs(xn[c]);",
              "            double r = e / (atol + rtol * (a > b ? a : b));",
              "            acc = acc + r * r;",
              "        }",
              "        return GFL_N ? sqrt(acc / (double)GFL_N) : 0.0;",
              "    }", "}"]
    return "\n".join(lines) + "\n"


def dense_source(tab) -> str:
    """gfl_dense: the state at t inside an accepted step t0 -> t1, on the method's continuous
    extension (solvers.dense_output: powers of theta, w = P powers * h, x0 + w K)."""
    if tab.P is None:
        return ("static void gfl_dense(double t0, const double *x0, double t1, const double *K, double t,"
                " double *out)\n{ (void)t0; (void)x0; (void)t1; (void)K; (void)t; (void)out; }\n")
    s, d = tab.P.shape
    lines = ["static void gfl_dense(double t0, const double *x0, double t1, const double *K, double t, double *out)",
             "{", "    double h = t1 - t0;", "    double theta = (t - t0) / h;", "    double p = 1.0;",
             f"    double pw[{d}], w[{s}];", "    int c;"]
    for m in range(d):
        lines.append(f"    p *= theta; pw[{m}] = p;")
    for j in range(s):
        terms = " + ".join(f"{c_double(tab.P[j, m])} * pw[{m}]" for m in range(d))
        lines.append(f"    w[{j}] = ({terms}) * h;")
    acc = " + ".join(f"w[{j}] * K[{j} * GFL_N + c]" for j in range(s))
    lines += [f"    for (c = 0; c < GFL_N; c++) out[c] = x0[c] + ({acc});", "}"]
    return "\n".join(lines) + "\n"


def _defines(tab, n_x: int, n_log: int) -> str:
    out = [f"#define GFL_N {n_x}", f"#define GFL_S {tab.stages}", f"#define GFL_NLOG {n_log}",
           f"#define GFL_ADAPTIVE {int(tab.adaptive)}", f"#define GFL_FSAL {int(tab.fsal)}",
           f"#define GFL_ERR_EXP {c_double(-1.0 / ((tab.err_order or 1) + 1))}",
           f"#define GFL_SAFETY {c_double(SAFETY)}", f"#define GFL_MIN_FACTOR {c_double(MIN_FACTOR)}",
           f"#define GFL_MAX_FACTOR {c_double(MAX_FACTOR)}", f"#define GFL_COLLAPSED {c_double(COLLAPSED)}",
           f"#define GFL_CHATTER {c_double(CHATTER)}", f"#define GFL_STUCK {c_double(STUCK_STEPS)}"]
    for group, prefix in ((S_FIELDS, "S_"), (P_FIELDS, "P_"), (ST_FIELDS, "ST_")):
        out += [f"#define GFL_{prefix}{k} {i}" for i, k in enumerate(group)]
    out.append(f"#define GFL_ST_FORCED_TIMES {len(ST_FIELDS)}")
    out += [f"#define GFL_STOP_{k.upper()} {v}" for k, v in STOP.items()]
    return "\n".join(out) + "\n"


def loop_source(tab, n_x: int, n_log: int) -> str:
    """The C of the loop of tab (an explicit ButcherTableau) for n_x states and n_log logged signals."""
    if tab.adaptive and tab.P is None:
        raise ValueError(f"{tab.name}: an adaptive tableau without a continuous extension has no C loop")
    return ("\n/* --- the integration loop (gflow.native.loop) --- */\n#include <string.h>\n"
            + _defines(tab, n_x, n_log) + stages_source(tab) + dense_source(tab) + _SEGMENT)


_SEGMENT = r"""
static double gfl_factor(double err)
{
    double f;
    if (err == 0.0) return GFL_MAX_FACTOR;
    f = GFL_SAFETY * pow(err, GFL_ERR_EXP);
    f = (f > GFL_MIN_FACTOR) ? f : GFL_MIN_FACTOR;   /* max(MIN_FACTOR, f) */
    return (f < GFL_MAX_FACTOR) ? f : GFL_MAX_FACTOR; /* min(MAX_FACTOR, f) */
}

static double gfl_log_time(const double *P, double k)
{
    if (!(k < P[GFL_P_L_N])) return INFINITY;
    return (k <= P[GFL_P_L_NGRID]) ? P[GFL_P_L_T0] + k * P[GFL_P_L_DT] : P[GFL_P_L_TF];
}

static int gfl_finite(const double *v, int n)
{
    int c;
    for (c = 0; c < n; c++)
        if (!isfinite(v[c])) return 0;
    return 1;
}

/* the variants of one run: their count, the strides of their H, M and LA, which still run */
typedef struct {
    int B, nh, nm, nla;
    const double *H, *M, *LA, *alive;
} gfl_vars;

#define GFL_H(V, v) ((V)->H + (long)(v) * (V)->nh)
#define GFL_M(V, v) ((V)->M + (long)(v) * (V)->nm)
#define GFL_LA(V, v) ((V)->LA ? (V)->LA + (long)(v) * (V)->nla : NULL)
#define GFL_ALIVE(V, v) (!(V)->alive || (V)->alive[v] != 0.0)

/* a row (t, each variant's signals) into the buffer, at state x (B x N); 0 when a signal of a
   running variant is not finite (nothing counted then) */
static int gfl_row(double t, const double *x, double *ROWS, double *S, const gfl_vars *V)
{
    double *row = ROWS + (long)S[GFL_S_N_ROWS] * (1 + (long)V->B * GFL_NLOG);
    int v;
    for (v = 0; v < V->B; v++) {
        double *out = row + 1 + (long)v * GFL_NLOG;
        gf_signals(t, x + (long)v * GFL_N, out, GFL_H(V, v), GFL_M(V, v), GFL_LA(V, v));
        if (GFL_ALIVE(V, v) && !gfl_finite(out, GFL_NLOG)) return 0;
    }
    row[0] = t;
    S[GFL_S_N_ROWS] += 1.0;
    return 1;
}

static int gfl_modes(double t, const double *x, const gfl_vars *V)
{
    int v;
    for (v = 0; v < V->B; v++)  /* every variant, as the Python check's any over the batch */
        if (gf_mode_check(t, x + (long)v * GFL_N, GFL_H(V, v), GFL_M(V, v), GFL_LA(V, v))) return 1;
    return 0;
}

static int gfl_state_finite(const double *x, const gfl_vars *V)
{
    int v;
    for (v = 0; v < V->B; v++)
        if (GFL_ALIVE(V, v) && !gfl_finite(x + (long)v * GFL_N, GFL_N)) return 0;
    return 1;
}

int gf_segment(double *S, const double *P, double *X, double *K, double *XN, double *ROWS,
               const double *H, const double *M, double *ST, const double *LA, const double *ALIVE)
{
    const double tol = P[GFL_P_TOL], min_step = P[GFL_P_MIN_STEP], max_step = P[GFL_P_MAX_STEP];
    const double rtol = P[GFL_P_RTOL], atol = P[GFL_P_ATOL], t_ev = S[GFL_S_T_EV], guard = S[GFL_S_GUARD];
    const double next_bp = S[GFL_S_NEXT_BP], dt = P[GFL_P_L_DT];
    const int modes = P[GFL_P_MODES] != 0.0;
    const long xs_n = (long)GFL_N, ks_n = (long)GFL_S * GFL_N;
    gfl_vars V;
    double t = S[GFL_S_T], hc = S[GFL_S_H], j = S[GFL_S_J];
    double log_k = S[GFL_S_LOG_K], log_next = S[GFL_S_LOG_NEXT], left = S[GFL_S_PROGRESS_LEFT];
    double xs[GFL_N + 1], xi[GFL_N + 1];
    double *xd = NULL;
    double st[GFL_ST_FORCED_TIMES];
    int why = 0, v;
    V.B = (int)P[GFL_P_B]; V.nh = (int)P[GFL_P_NH]; V.nm = (int)P[GFL_P_NM]; V.nla = (int)P[GFL_P_NLA];
    V.H = H; V.M = M; V.LA = LA; V.alive = ALIVE;
    memcpy(st, ST, sizeof(st));  /* the counts in locals (registers) while the loop runs */
    S[GFL_S_COMMITTED] = 0.0;
    S[GFL_S_PROGRESS_DUE] = 0.0;
    for (;;) {
        double t_event = t_ev, h, t_new, t_cap = INFINITY, err = 0.0, need;
        double rows0 = S[GFL_S_N_ROWS], k0 = log_k, next0 = log_next;
        int clamped, on_grid = 0, verdict = 0, nan = 0;
        /* the step size: clock.next_event (the log grid ends fixed steps), control.propose */
        if (!GFL_ADAPTIVE && log_next < t_event) t_event = log_next;
        if (GFL_ADAPTIVE) {
            double hh = (max_step < hc) ? max_step : hc;
            if (t + hh >= t_event - tol) { h = t_event - t; clamped = 1; }
            else {
                if (t + 2.0 * hh > t_event && t_event - t >= 2.0 * min_step) hh = 0.5 * (t_event - t);
                h = hh; clamped = 0;
            }
        } else {
            double t_grid = P[GFL_P_F_T0] + (j + 1.0) * P[GFL_P_F_STEP];
            if (t_grid <= t_event + tol) { on_grid = 1; h = t_grid - t; clamped = fabs(t_grid - t_event) <= tol; }
            else { h = t_event - t; clamped = 1; }
        }
        t_new = clamped ? t_event : t + h;
        if (clamped && fabs(t_new - next_bp) <= tol) t_cap = nextafter(t_new, -INFINITY);
        /* room in the log for the rows the step may write */
        need = (log_next <= t_new + tol) ? floor((t_new + tol - log_next) / dt) + 3.0 : 1.0;
        if (!(need < 1e15)) need = 1e15;
        if (S[GFL_S_N_ROWS] + need > S[GFL_S_CAP]) {
            S[GFL_S_NEED] = need;
            why = S[GFL_S_N_ROWS] > 0.0 ? GFL_STOP_ROOM : GFL_STOP_NO_ROOM;
            break;
        }
        /* the step of every variant; the error norm the worst running variant's (control.error) */
        for (v = 0; v < V.B; v++) {
            double e = gfl_step(t, X + v * xs_n, h, t_cap, K + v * ks_n, XN + v * xs_n, xs,
                                GFL_H(&V, v), GFL_M(&V, v), GFL_LA(&V, v), rtol, atol);
            if (GFL_ALIVE(&V, v)) {
                if (e != e) nan = 1;
                else if (e > err) err = e;
            }
        }
        if (nan) err = NAN;
        st[GFL_ST_NFEV] += (double)(GFL_S - 1);
        /* accept or reject: control.judge */
        if (GFL_ADAPTIVE) {
            double factor, h_next;
            if (!(err <= 1.0)) {
                if (h > min_step * (1 + 1e-9)) {
                    factor = isfinite(err) ? gfl_factor(err) : GFL_MIN_FACTOR;
                    hc = h * factor;
                    if (min_step > hc) hc = min_step;
                    st[GFL_ST_REJECTED] += 1.0;
                    st[GFL_ST_LAST_REJ] = t;
                    continue;
                }
                verdict = isfinite(err) ? 2 : 0;
            }
            factor = isfinite(err) ? gfl_factor(err) : 1.0;
            h_next = h * factor;
            if (clamped) h_next = (h_next > hc) ? h_next : hc;   /* max(self.h, h * factor) */
            if (min_step > h_next) h_next = min_step;
            hc = (max_step < h_next) ? max_step : h_next;
            if (verdict == 2) {
                st[GFL_ST_FORCED] += 1.0;
                if (st[GFL_ST_FORCED_ROOM] > 0.0) {
                    ST[GFL_ST_FORCED_TIMES + (int)st[GFL_ST_FORCED_NEW]] = t_new;
                    st[GFL_ST_FORCED_NEW] += 1.0;
                    st[GFL_ST_FORCED_ROOM] -= 1.0;
                }
            }
        } else if (on_grid) {
            j += 1.0;
        }
        S[GFL_S_H_TRY] = h; S[GFL_S_T_NEW] = t_new; S[GFL_S_T_CAP] = t_cap; S[GFL_S_VERDICT] = verdict;
        if (!gfl_state_finite(XN, &V)) { why = GFL_STOP_NONFINITE; break; }
        if (GFL_ADAPTIVE && modes && gfl_modes(t_new, XN, &V)) { why = GFL_STOP_MODE; break; }
        /* the rows inside the step, on its dense output */
        if (GFL_ADAPTIVE && log_next < t_new - tol) {
            int bad = 0;
            if (!xd) xd = XN + (long)V.B * xs_n;  /* the scratch after XN: B x N */
            while (log_next < t_new - tol) {
                for (v = 0; v < V.B; v++) gfl_dense(t, X + v * xs_n, t_new, K + v * ks_n, log_next, xd + v * xs_n);
                if (!gfl_row(log_next, xd, ROWS, S, &V)) { bad = 1; break; }
                log_k += 1.0;
                log_next = gfl_log_time(P, log_k);
            }
            if (bad) {
                S[GFL_S_N_ROWS] = rows0; log_k = k0; log_next = next0;
                why = GFL_STOP_ROW_INSIDE;
                break;
            }
        }
        /* stats.record_step(t_new, t_new - t) */
        {
            double hs = t_new - t;
            st[GFL_ST_STEPS] += 1.0;
            if (hs < P[GFL_P_TINY_LIMIT] && hs < GFL_COLLAPSED * st[GFL_ST_MAX_USED]) {
                st[GFL_ST_TINY] += 1.0;
                if (st[GFL_ST_TINY] == GFL_CHATTER) st[GFL_ST_CHATTER_T] = t_new;
                if (st[GFL_ST_TINY_RUN] >= 0.0) {
                    st[GFL_ST_TINY_RUN] += 1.0;
                    if (st[GFL_ST_TINY_RUN] >= GFL_STUCK) {
                        if (P[GFL_P_STUCK_RAISES] != 0.0) { why = GFL_STOP_STUCK; break; }
                        st[GFL_ST_TINY_RUN] = -1.0;
                    }
                }
            } else if (st[GFL_ST_TINY_RUN] > 0.0) {
                st[GFL_ST_TINY_RUN] = 0.0;
            }
            if (hs < st[GFL_ST_MIN_USED]) st[GFL_ST_MIN_USED] = hs;
            if (hs > st[GFL_ST_MAX_USED]) st[GFL_ST_MAX_USED] = hs;
        }
        /* committed: t, x = t_new, x_new */
        t = t_new;
        memcpy(X, XN, sizeof(double) * GFL_N * V.B);
        S[GFL_S_COMMITTED] += 1.0;
        left -= 1.0;
        if (left <= 0.0) { S[GFL_S_PROGRESS_DUE] = 1.0; why = GFL_STOP_PROGRESS; break; }
        if (t >= guard) { why = GFL_STOP_COMMITTED; break; }
        /* the events at t, when none is the Python loop's: the modes, the row, k1 */
        if (!GFL_ADAPTIVE && modes && gfl_modes(t, X, &V)) { why = GFL_STOP_MODE_END; break; }
        if (fabs(log_next - t) <= tol) {
            if (!gfl_row(t, X, ROWS, S, &V)) { why = GFL_STOP_ROW_END; break; }
            log_k += 1.0;
            log_next = gfl_log_time(P, log_k);
        }
        for (v = 0; v < V.B; v++) {
            double *kv = K + v * ks_n;
            if (GFL_FSAL) memcpy(kv, kv + (GFL_S - 1) * GFL_N, sizeof(double) * GFL_N);
            else gf_rhs(t, X + v * xs_n, kv, GFL_H(&V, v), GFL_M(&V, v), GFL_LA(&V, v));
        }
        if (!GFL_FSAL) st[GFL_ST_NFEV] += 1.0;
    }
    (void)xi;
    memcpy(ST, st, sizeof(st));
    S[GFL_S_T] = t; S[GFL_S_H] = hc; S[GFL_S_J] = j; S[GFL_S_LOG_K] = log_k; S[GFL_S_LOG_NEXT] = log_next;
    S[GFL_S_PROGRESS_LEFT] = left;
    return why;
}
"""
