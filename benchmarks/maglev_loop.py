"""The maglev PID loop of diagrams/maglev_pid.yaml written by hand and in the peers, for the benchmarks.

step -> sum -> PID (kp 6.55, ki 149.36, kd 0.022, derivative filter n = 1e4) -> +-12 V
saturation -> beam 337.5/(s^2 + 8.1 s + 5994), unity feedback, 0..2 s, logged every 1 ms.
Used by bench_engine.py and bench_native.py: the hand-written loops (numpy, Python floats, C
through ctypes), scipy's solve_ivp on a hand-written right-hand side, and the peers (bdsim,
PathSim, pycollimator) where installed. A peer that is not installed gives None and says why
(`missing`), so the scripts print it instead of leaving it out.
"""

from __future__ import annotations

import ctypes
import os
import statistics
import subprocess
import sys
import tempfile
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
DIAGRAM = os.path.join(HERE, "..", "diagrams", "maglev_pid.yaml")
STOP, H, DT_OUT = 2.0, 1e-4, 1e-3
RTOL, ATOL = 1e-6, 1e-9
KP, KI, KD, N = 6.55, 149.36, 0.022, 1.0e4
NUM, DEN = 337.5, (1.0, 8.1, 5994.0)
VMAX = 12.0

missing: dict[str, str] = {}  # peer -> why it is not run


def version(dist: str) -> str:
    """'name X.Y' of an installed distribution, for the notes."""
    from importlib.metadata import PackageNotFoundError
    from importlib.metadata import version as v
    try:
        return f"{dist} {v(dist)}"
    except PackageNotFoundError:
        return f"{dist} (version unknown)"


def median_time(fn, repeat: int):
    """(median wall time of repeat warm calls, the last call's result); one call before, not timed."""
    fn()  # warm
    times, out = [], None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times), out


# ---- the closed loop written by hand ------------------------------------------------------
def f_hand(t, x):
    """States: beam (x0, x1: controllable form), PID integral of e (x2), derivative filter (x3)."""
    y = NUM * x[0]
    e = 1.0 - y
    u = KP * e + KI * x[2] + KD * N * (e - x[3])
    u = min(max(u, -VMAX), VMAX)
    return np.array([x[1], u - DEN[2] * x[0] - DEN[1] * x[1], e, N * (e - x[3])])


def hand_rk4():
    x = np.zeros(4)
    n = int(round(STOP / H))
    every = int(round(DT_OUT / H))
    ys = [0.0]
    t = 0.0
    for k in range(n):
        k1 = f_hand(t, x)
        k2 = f_hand(t + H / 2, x + H / 2 * k1)
        k3 = f_hand(t + H / 2, x + H / 2 * k2)
        k4 = f_hand(t + H, x + H * k3)
        x = x + H / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        t = (k + 1) * H
        if (k + 1) % every == 0:
            ys.append(NUM * x[0])
    return ys[-1]


def float_rk4_steps(state, n: int, kp: float = KP, h: float = H):
    """n RK4 steps of the loop on Python floats from state (x0, x1, x2, x3); the new state."""
    x0, x1, x2, x3 = state
    h2, h6 = h / 2, h / 6
    a1, a2, kdn = DEN[1], DEN[2], KD * N

    def f(x0, x1, x2, x3):
        e = 1.0 - NUM * x0
        u = kp * e + KI * x2 + kdn * (e - x3)
        u = -VMAX if u < -VMAX else VMAX if u > VMAX else u
        return x1, u - a2 * x0 - a1 * x1, e, N * (e - x3)

    for _ in range(n):
        p0, p1, p2, p3 = f(x0, x1, x2, x3)
        q0, q1, q2, q3 = f(x0 + h2 * p0, x1 + h2 * p1, x2 + h2 * p2, x3 + h2 * p3)
        r0, r1, r2, r3 = f(x0 + h2 * q0, x1 + h2 * q1, x2 + h2 * q2, x3 + h2 * q3)
        s0, s1, s2, s3 = f(x0 + h * r0, x1 + h * r1, x2 + h * r2, x3 + h * r3)
        x0 += h6 * (p0 + 2 * q0 + 2 * r0 + s0)
        x1 += h6 * (p1 + 2 * q1 + 2 * r1 + s1)
        x2 += h6 * (p2 + 2 * q2 + 2 * r2 + s2)
        x3 += h6 * (p3 + 2 * q3 + 2 * r3 + s3)
    return x0, x1, x2, x3


def hand_rk4_floats(kp: float = KP):
    """The RK4 loop on Python floats, no arrays, y logged every 1 ms: the fastest pure-Python baseline."""
    every = int(round(DT_OUT / H))
    x = (0.0, 0.0, 0.0, 0.0)
    ys = [0.0]
    for _ in range(int(round(STOP / DT_OUT))):
        x = float_rk4_steps(x, every, kp)
        ys.append(NUM * x[0])
    return ys[-1]


def hand_solve_ivp(method: str = "RK45", rtol: float = RTOL, atol: float = ATOL):
    from scipy.integrate import solve_ivp
    t_eval = np.linspace(0.0, STOP, int(round(STOP / DT_OUT)) + 1)
    sol = solve_ivp(f_hand, (0.0, STOP), np.zeros(4), method=method, rtol=rtol, atol=atol, t_eval=t_eval)
    return NUM * sol.y[0, -1], sol


# ---- the same loop in C, compiled with the machine's cc and called through ctypes ----------
C_LOOP = r"""
#include <math.h>
#define NUM 337.5
#define A1 8.1
#define A2 5994.0
#define KI 149.36
#define KD 0.022
#define NF 1.0e4
#define VMAX 12.0

static void f(double kp, const double *x, double *dx) {
    double e = 1.0 - NUM * x[0];
    double u = kp * e + KI * x[2] + KD * NF * (e - x[3]);
    u = u < -VMAX ? -VMAX : (u > VMAX ? VMAX : u);
    dx[0] = x[1]; dx[1] = u - A2 * x[0] - A1 * x[1]; dx[2] = e; dx[3] = NF * (e - x[3]);
}

/* n RK4 steps of h from x (in place) */
void rk4_advance(double kp, double *x, double h, long n) {
    double k1[4], k2[4], k3[4], k4[4], y[4];
    for (long s = 0; s < n; s++) {
        f(kp, x, k1);
        for (int i = 0; i < 4; i++) y[i] = x[i] + 0.5 * h * k1[i];
        f(kp, y, k2);
        for (int i = 0; i < 4; i++) y[i] = x[i] + 0.5 * h * k2[i];
        f(kp, y, k3);
        for (int i = 0; i < 4; i++) y[i] = x[i] + h * k3[i];
        f(kp, y, k4);
        for (int i = 0; i < 4; i++) x[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
    }
}

/* a run from rest: n steps of h, y logged every `every` steps into ylog (n / every + 1 values) */
double rk4_run(double kp, double h, long n, long every, double *ylog) {
    double x[4] = {0.0, 0.0, 0.0, 0.0};
    long j = 0;
    ylog[j++] = 0.0;
    for (long s = 0; s < n; s += every) {
        rk4_advance(kp, x, h, every);
        ylog[j++] = NUM * x[0];
    }
    return NUM * x[0];
}

/* the variants one after another: run k with kps[k], its log in ylogs[k * (n / every + 1) ...] */
void rk4_sweep(const double *kps, long m, double h, long n, long every, double *ylogs, double *yend) {
    for (long k = 0; k < m; k++) yend[k] = rk4_run(kps[k], h, n, every, ylogs + k * (n / every + 1));
}

/* Dormand-Prince 5(4) as scipy's RK45: error norm RMS over atol + rtol max(|x|, |x_new|), safety
   0.9, factors 0.2..10, steps at most hmax, the last one ending at t_end; y logged on the dt_out
   grid by cubic Hermite interpolation (x0 and its derivative x1 at both ends of the step). */
static const double C2 = 1.0/5, C3 = 3.0/10, C4 = 4.0/5, C5 = 8.0/9;
static const double A21 = 1.0/5, A31 = 3.0/40, A32 = 9.0/40, A41 = 44.0/45, A42 = -56.0/15, A43 = 32.0/9,
    A51 = 19372.0/6561, A52 = -25360.0/2187, A53 = 64448.0/6561, A54 = -212.0/729,
    A61 = 9017.0/3168, A62 = -355.0/33, A63 = 46732.0/5247, A64 = 49.0/176, A65 = -5103.0/18656,
    B1 = 35.0/384, B3 = 500.0/1113, B4 = 125.0/192, B5 = -2187.0/6784, B6 = 11.0/84,
    E1 = 71.0/57600, E3 = -71.0/16695, E4 = 71.0/1920, E5 = -17253.0/339200, E6 = 22.0/525, E7 = -1.0/40;

double rk45_run(double kp, double t_end, double rtol, double atol, double hmax, double dt_out,
                double *ylog, long *counts) {
    double x[4] = {0, 0, 0, 0}, xn[4], y[4], k1[4], k2[4], k3[4], k4[4], k5[4], k6[4], k7[4];
    double t = 0.0, h = 1e-6;
    long steps = 0, rejected = 0, j = 0, nlog = (long)(t_end / dt_out + 0.5);
    ylog[j++] = 0.0;
    f(kp, x, k1);
    while (t < t_end) {
        if (h > hmax) h = hmax;
        int last = t + h >= t_end;
        if (last) h = t_end - t;
        for (int i = 0; i < 4; i++) y[i] = x[i] + h * A21 * k1[i];
        f(kp, y, k2);
        for (int i = 0; i < 4; i++) y[i] = x[i] + h * (A31 * k1[i] + A32 * k2[i]);
        f(kp, y, k3);
        for (int i = 0; i < 4; i++) y[i] = x[i] + h * (A41 * k1[i] + A42 * k2[i] + A43 * k3[i]);
        f(kp, y, k4);
        for (int i = 0; i < 4; i++) y[i] = x[i] + h * (A51 * k1[i] + A52 * k2[i] + A53 * k3[i] + A54 * k4[i]);
        f(kp, y, k5);
        for (int i = 0; i < 4; i++)
            y[i] = x[i] + h * (A61 * k1[i] + A62 * k2[i] + A63 * k3[i] + A64 * k4[i] + A65 * k5[i]);
        f(kp, y, k6);
        for (int i = 0; i < 4; i++)
            xn[i] = x[i] + h * (B1 * k1[i] + B3 * k3[i] + B4 * k4[i] + B5 * k5[i] + B6 * k6[i]);
        f(kp, xn, k7);
        double acc = 0.0;
        for (int i = 0; i < 4; i++) {
            double err = h * (E1 * k1[i] + E3 * k3[i] + E4 * k4[i] + E5 * k5[i] + E6 * k6[i] + E7 * k7[i]);
            double sc = atol + rtol * fmax(fabs(x[i]), fabs(xn[i]));
            acc += (err / sc) * (err / sc);
        }
        double norm = sqrt(acc / 4.0);
        if (norm > 1.0) {
            h *= fmax(0.2, 0.9 * pow(norm, -0.2));
            rejected++;
            continue;
        }
        double t_new = last ? t_end : t + h;
        while (j <= nlog && j * dt_out <= t_new + 1e-12) {  /* the log points inside this step */
            double s = (j * dt_out - t) / h, s2 = s * s, s3 = s2 * s;
            double v = (2*s3 - 3*s2 + 1) * x[0] + (s3 - 2*s2 + s) * h * k1[0]
                     + (-2*s3 + 3*s2) * xn[0] + (s3 - s2) * h * k7[0];
            ylog[j++] = NUM * v;
        }
        for (int i = 0; i < 4; i++) { x[i] = xn[i]; k1[i] = k7[i]; }
        t = t_new;
        steps++;
        h *= norm == 0.0 ? 10.0 : fmin(10.0, 0.9 * pow(norm, -0.2));
    }
    counts[0] = steps;
    counts[1] = rejected;
    return NUM * x[0];
}
"""


def c_compiler() -> str | None:
    """$CC, else cc, gcc or clang on PATH."""
    import shutil
    for cc in (os.environ.get("CC"), "cc", "gcc", "clang"):
        if cc and shutil.which(cc.split()[0]):
            return cc
    return None


def c_loop(flags: str = "-O2"):
    """The hand-written C loop compiled with the machine's compiler (flags), loaded with ctypes; None
    (and missing['C']) without a compiler."""
    cc = c_compiler()
    if cc is None:
        missing["hand-written C"] = "no C compiler (CC, cc, gcc, clang)"
        return None
    folder = tempfile.mkdtemp(prefix="gflow-bench-c-")
    src, lib = os.path.join(folder, "loop.c"), os.path.join(folder, "loop.so")
    with open(src, "w") as f:
        f.write(C_LOOP)
    subprocess.run(cc.split() + flags.split() + ["-fPIC", "-shared", "-o", lib, src, "-lm"], check=True)
    dll = ctypes.CDLL(lib)
    d, p, i = ctypes.c_double, ctypes.c_void_p, ctypes.c_long
    dll.rk4_run.restype = d
    dll.rk4_run.argtypes = [d, d, i, i, p]
    dll.rk4_advance.restype = None
    dll.rk4_advance.argtypes = [d, p, d, i]
    dll.rk4_sweep.restype = None
    dll.rk4_sweep.argtypes = [p, i, d, i, i, p, p]
    dll.rk45_run.restype = d
    dll.rk45_run.argtypes = [d, d, d, d, d, d, p, p]
    return dll


# ---- peers -----------------------------------------------------------------------------------
def pid_tf():
    """kp + ki/s + kd n s/(s + n) as one transfer function (num, den), for peers' LTI blocks."""
    num = [KP + KD * N, KP * N + KI, KI * N]
    den = [1.0, N, 0.0]
    return num, den


def bdsim_runner():
    """bdsim's RK45 (solve_ivp underneath) on the wired diagram, or None."""
    import contextlib
    import io
    try:
        with contextlib.redirect_stdout(io.StringIO()):  # its notes on the toolboxes it did not find
            import bdsim
    except ImportError as e:
        missing["bdsim"] = f"not installed ({e}); pip install -e '.[bench]'"
        return None
    num, den = pid_tf()

    def run_wired():
        sim = bdsim.BDSim(animation=False, graphics=False, progress=False)
        bd = sim.blockdiagram()
        ref = bd.STEP(T=0.0)
        err = bd.SUM("+-")
        pid = bd.LTI_SISO(num, den)
        sat = bd.CLIP(min=-VMAX, max=VMAX)
        beam = bd.LTI_SISO([NUM], list(DEN))
        bd.connect(ref, err[0])
        bd.connect(beam, err[1])
        bd.connect(err, pid)
        bd.connect(pid, sat)
        bd.connect(sat, beam)
        with contextlib.redirect_stdout(io.StringIO()):
            bd.compile()
            out = sim.run(bd, T=STOP, dt=DT_OUT, solver="RK45", solver_args=dict(rtol=RTOL, atol=ATOL),
                          watch=[beam])
        y = out.y0 if ".y0" in out.data else out.y[:, 0]  # bdsim 1.4 names the watched signal y0; 1.2 keeps y
        return float(np.ravel(y)[-1])

    return run_wired


def pathsim_runner(solver: str = "RK4"):
    """PathSim on the wired diagram with its solver RK4 (fixed step H) or RKDP54 (adaptive, RTOL/ATOL), or None."""
    try:
        import pathsim.solvers
        from pathsim import Connection, Simulation
        from pathsim.blocks import Adder, Function, Scope, StepSource, TransferFunctionNumDen
    except ImportError as e:
        missing["pathsim"] = f"not installed ({e}); pip install -e '.[bench]'"
        return None
    num, den = pid_tf()
    Solver = getattr(pathsim.solvers, solver)

    def run():
        ref = StepSource(amplitude=1.0, tau=0.0)
        err = Adder("+-")
        pid = TransferFunctionNumDen(Num=num, Den=den)
        sat = Function(lambda u: min(max(u, -VMAX), VMAX))
        beam = TransferFunctionNumDen(Num=[NUM], Den=list(DEN))
        sco = Scope(sampling_period=DT_OUT)
        blocks = [ref, err, pid, sat, beam, sco]
        conns = [Connection(ref, err[0]), Connection(beam, err[1], sco), Connection(err, pid),
                 Connection(pid, sat), Connection(sat, beam)]
        sim = Simulation(blocks, conns, dt=H, Solver=Solver, log=False,
                         **({} if solver == "RK4" else dict(tolerance_lte_rel=RTOL, tolerance_lte_abs=ATOL)))
        sim.run(STOP, adaptive=solver != "RK4")
        t, data = sco.read()
        return float(np.ravel(data[0])[-1])

    return run


def collimator_runners():
    """pycollimator (JAX) with its Dormand-Prince at RTOL/ATOL: (jit excluded, jit included) runners, or None.

    Jit excluded: Simulator.advance_to jitted once, called again (what repeated runs of one model
    cost). Jit included: one collimator.simulate call, which traces and compiles every time."""
    try:
        import jax
        from scipy import signal

        import collimator
        from collimator.library import PID, Adder, Saturate, Step, TransferFunction
    except ImportError as e:
        missing["pycollimator"] = f"not installed ({e}); pip install pycollimator (a scratch environment)"
        return None
    import logging
    logging.getLogger("collimator").setLevel(logging.WARNING)
    builder = collimator.DiagramBuilder()
    ref = builder.add(Step(start_value=0.0, end_value=1.0, step_time=0.0, name="ref"))
    err = builder.add(Adder(2, operators="+-", name="err"))
    pid = builder.add(PID(kp=KP, ki=KI, kd=KD, n=N, name="pid"))
    sat = builder.add(Saturate(upper_limit=VMAX, lower_limit=-VMAX, name="sat"))
    beam = builder.add(TransferFunction([NUM], list(DEN), name="beam"))
    for a, b in ((ref, (err, 0)), (beam, (err, 1)), (err, (pid, 0)), (pid, (sat, 0)), (sat, (beam, 0))):
        builder.connect(a.output_ports[0], b[0].input_ports[b[1]])
    diagram = builder.build()
    context = diagram.create_context()
    opts = collimator.SimulatorOptions(rtol=RTOL, atol=ATOL, ode_solver_method="dopri5",
                                       max_major_step_length=STOP / 50)
    c_out = signal.tf2ss([NUM], list(DEN))[2][0]
    sim = collimator.Simulator(diagram, options=opts)
    advance = jax.jit(lambda ctx: sim.advance_to(STOP, ctx).context)

    def jitted():
        ctx = advance(context)
        return float(c_out @ np.asarray(ctx[beam.system_id].continuous_state))

    def traced():
        res = collimator.simulate(diagram, context, (0.0, STOP), options=opts,
                                  recorded_signals={"y": beam.output_ports[0]})
        return float(res.outputs["y"][-1])

    return jitted, traced, f"pycollimator {collimator.__version__}, jax {jax.__version__}"


def startup_time(repeat: int, *args: str, env: dict | None = None) -> float:
    """A whole `gflow run diagrams/maglev_pid.yaml [args]` process, median wall time."""
    cmd = [sys.executable, "-m", "gflow.cli", "run", DIAGRAM, "--quiet", *args]
    return process_time(cmd, repeat, env)


def bytecode_env(**extra: str) -> dict:
    """The environment with Python's bytecode cache on, as an installed package has it, kept out of
    the tree (PYTHONPYCACHEPREFIX): with PYTHONDONTWRITEBYTECODE set, every process would compile
    gflow's modules anew, and none of numpy's."""
    env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
    env["PYTHONPYCACHEPREFIX"] = os.path.join(tempfile.gettempdir(), "gflow-bench-pycache")
    return dict(env, **extra)


def process_time(cmd: list[str], repeat: int, env: dict | None = None) -> float:
    """Median wall time of running cmd to its end, repeat times (one run before, not timed), in env
    (bytecode_env() when None)."""
    env = bytecode_env() if env is None else env
    subprocess.run(cmd, check=True, capture_output=True, env=env)
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        subprocess.run(cmd, check=True, capture_output=True, env=env)
        times.append(time.perf_counter() - t0)
    return statistics.median(times)
