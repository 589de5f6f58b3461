"""The figures of a linear analysis report: root locus, Bode, Nyquist and step response, as PNG, SVG or PDF.

Each plot_* takes an analysis Report (gflow.analysis.analyze) and a file name and returns the
name written; the numbers behind them (rlocus_data, step_data) are python-control's. Drawn
with matplotlib's object API (no pyplot, no window); control and matplotlib are imported
inside the functions.
"""

from __future__ import annotations

import math

import numpy as np

from .analysis import Report, _omega

DIPOLE_RTOL = 0.2       # a closed-loop pole this near (relative) a zero of L is a dipole
ZOOM_SPREAD = 4.0       # root locus: add a zoomed panel when the view is this much wider than the slow poles
NYQUIST_VIEW_MAX = 5.0  # Nyquist window: the curve where |L| <= this, scaled 1.3; far arcs run off


def _figure(w_in: float, h_in: float, ncols: int = 1, nrows: int = 1, **kw):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    fig = Figure(figsize=(w_in, h_in), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(nrows, ncols, squeeze=False, **kw)
    return fig, axes


def _save(fig, path: str) -> str:
    from .plotting import DPI, _check_path
    _check_path(path)
    fig.savefig(path, dpi=DPI)
    return path


def _style():
    from matplotlib import rc_context

    from .plotting import STYLE
    return rc_context(STYLE)


def _window(points, pad: float = 0.15):
    pts = np.array([complex(p) for p in points if np.isfinite(p)])
    if pts.size == 0:
        return (-1, 1), (-1, 1)
    x0, x1 = pts.real.min(), pts.real.max()
    y0, y1 = pts.imag.min(), pts.imag.max()
    span = max(x1 - x0, y1 - y0, 1e-3 * max(1.0, np.abs(pts).max()), 1e-6)
    cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
    half = span * (0.5 + pad)
    return (cx - half, cx + half), (cy - half, cy + half)


def rlocus_data(rep: Report) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(gains, loci [gain, branch], closed-loop poles at k = 1) of k L."""
    import control
    L = rep.loop_tf
    # control's adaptive gains, densified around k = 1 so the branches pass through the marks
    gains = np.union1d(control.root_locus_map(L).gains, np.logspace(-4, 4, 1601))
    loci = np.asarray(control.root_locus_map(L, gains=gains).loci)
    return gains, loci, np.asarray(control.poles(control.feedback(L, 1)))


def plot_rlocus(rep: Report, path: str) -> str:
    """Root locus of k L for k >= 0: open-loop poles x, zeros o, the closed loop at k = 1 marked."""
    lin = rep.lin
    _, loci, cl = rlocus_data(rep)
    ol_p, ol_z = np.asarray(rep.loop_poles), np.asarray(rep.loop_zeros)
    key = np.concatenate([ol_p, ol_z, cl])
    full = _window(key)
    # a second, zoomed view when fast poles squash the slow ones (the PID's derivative filter)
    # a closed-loop pole next to a zero of L (a lag's dipole) hardly shows in the response: not a reason to zoom
    shown = [p for p in cl if abs(p) > 0 and not any(abs(p - z) < DIPOLE_RTOL * abs(p) for z in ol_z)]
    mags = np.abs(np.array(shown)) if lin.dt is None and shown else np.array([])
    views = [("", full)]
    if mags.size:
        slow = np.array(shown)[mags <= 50 * mags.min()]
        near = [p for p in key if abs(p) <= 1.5 * np.abs(slow).max()]
        zoom = _window(near + [0j])
        if (full[0][1] - full[0][0]) > ZOOM_SPREAD * (zoom[0][1] - zoom[0][0]):
            views.append((" (near the slow closed-loop poles)", zoom))
    with _style():
        fig, axes = _figure(6.0 * len(views), 5.0, ncols=len(views))
        for ax, (suffix, (xl, yl)) in zip(axes[0], views):
            for k in range(loci.shape[1]):
                ax.plot(loci[:, k].real, loci[:, k].imag, "-", color="C0", lw=1.4)
            ax.plot(ol_p.real, ol_p.imag, "x", color="k", ms=9, mew=2, label="poles of L")
            if ol_z.size:
                ax.plot(ol_z.real, ol_z.imag, "o", mfc="none", color="k", ms=8, mew=1.5, label="zeros of L")
            ax.plot(cl.real, cl.imag, "s", color="C3", ms=7, label="closed loop (k = 1)")
            if lin.dt is not None:
                th = np.linspace(0, 2 * np.pi, 400)
                ax.plot(np.cos(th), np.sin(th), ":", color="0.4", lw=1)
            ax.axhline(0, color="0.5", lw=0.6)
            ax.axvline(0, color="0.5", lw=0.6)
            ax.set_xlim(*xl)
            ax.set_ylim(*yl)
            ax.set_aspect("equal", adjustable="box")
            re, im = ("Re z", "Im z") if lin.dt is not None else ("Re s (1/s)", "Im s (rad/s)")
            ax.set_xlabel(re)
            ax.set_ylabel(im)
            ax.set_title(f"root locus of k L, L broken at {lin.loop_at}{suffix}")
        axes[0][0].legend(loc="best")
        return _save(fig, path)


def _near_right(w, at: float) -> bool:
    """Whether `at` lies in the right quarter of the log-frequency axis (labels then go to its left)."""
    lo, hi = math.log(w[0]), math.log(w[-1])
    return (math.log(at) - lo) / (hi - lo) > 0.75


def plot_bode(rep: Report, path: str) -> str:
    """Bode plot of L (margins marked) when the loop is broken, else of the closed loop."""
    import control
    lin = rep.lin
    sys = rep.loop_tf if rep.loop_tf is not None else rep.tf
    what = f"L, loop broken at {lin.loop_at}" if rep.loop_tf is not None else f"closed loop {lin.input} -> {lin.output}"
    w = _omega([sys], lin.dt)
    resp = control.frequency_response(sys, w)
    mag = np.abs(resp.complex).reshape(-1)
    phase = np.degrees(np.unwrap(np.angle(resp.complex).reshape(-1)))
    with _style():
        fig, axes = _figure(7.5, 6.0, nrows=2, sharex=True)
        am, ap = axes[0][0], axes[1][0]
        am.semilogx(w, 20 * np.log10(np.maximum(mag, 1e-300)), color="C0")
        ap.semilogx(w, phase, color="C0")
        am.set_ylabel("magnitude (dB)")
        ap.set_ylabel("phase (deg)")
        ap.set_xlabel("frequency (rad/s)")
        am.set_title(f"Bode plot of {what}")
        mg = rep.margins
        if mg is not None:
            am.axhline(0, color="0.4", lw=0.8, ls="--")
            # the -180 line nearest the plotted phase (unwrapping may shift it by 360)
            ref = -180 + 360 * round((np.median(phase) + 180) / 360)
            ap.axhline(ref, color="0.4", lw=0.8, ls="--")
            if math.isfinite(mg.phase) and math.isfinite(mg.w_gain):
                ph = np.interp(np.log(mg.w_gain), np.log(w), phase)
                ap.plot([mg.w_gain, mg.w_gain], [ph - mg.phase, ph], color="C3", lw=2)
                right = _near_right(w, mg.w_gain)
                ap.annotate(f"PM {mg.phase:.3g} deg\nat {mg.w_gain:.4g} rad/s", (mg.w_gain, ph),
                            textcoords="offset points", xytext=(-8 if right else 8, 8), color="C3", fontsize=9,
                            ha="right" if right else "left")
                am.axvline(mg.w_gain, color="C3", lw=0.8, ls=":")
            if math.isfinite(mg.gain) and math.isfinite(mg.w_phase):
                m_db = np.interp(np.log(mg.w_phase), np.log(w), 20 * np.log10(np.maximum(mag, 1e-300)))
                am.plot([mg.w_phase, mg.w_phase], [m_db, 0], color="C2", lw=2)
                right = _near_right(w, mg.w_phase)
                am.annotate(f"GM {mg.gain_db:.3g} dB\nat {mg.w_phase:.4g} rad/s", (mg.w_phase, m_db / 2),
                            textcoords="offset points", xytext=(-8 if right else 8, 0), color="C2", fontsize=9,
                            ha="right" if right else "left", va="center")
        if lin.dt is not None:
            for ax in (am, ap):
                ax.axvline(np.pi / lin.dt, color="0.3", lw=0.8, ls="-.")
        return _save(fig, path)


def plot_nyquist(rep: Report, path: str) -> str:
    """Nyquist plot of L(jw), w > 0 solid and w < 0 dashed, with -1 and the unit circle."""
    import control
    lin = rep.lin
    L = rep.loop_tf
    w = _omega([L], lin.dt)
    w = np.logspace(np.log10(w[0]) - 2, np.log10(w[-1]), 6000) if lin.dt is None else w
    val = control.frequency_response(L, w).complex.reshape(-1)
    mg = rep.margins
    with _style():
        fig, axes = _figure(6.0, 6.0)
        ax = axes[0][0]
        ax.plot(val.real, val.imag, color="C0", label="w > 0")
        ax.plot(val.real, -val.imag, color="C0", ls="--", lw=1, label="w < 0")
        th = np.linspace(0, 2 * np.pi, 400)
        ax.plot(np.cos(th), np.sin(th), ":", color="0.5", lw=0.8, label="|L| = 1")
        ax.plot([-1], [0], "+", color="C3", ms=14, mew=2, label="-1")
        if mg is not None and math.isfinite(mg.w_gain):
            g = control.frequency_response(L, [mg.w_gain]).complex.reshape(-1)[0]
            ax.plot([g.real], [g.imag], "o", color="C3", ms=5)
            ax.annotate(f"PM {mg.phase:.3g} deg", (g.real, g.imag), textcoords="offset points",
                        xytext=(6, -14), color="C3", fontsize=9)
        # a window around -1 that shows where the curve passes it; far arcs run off the axes
        near = np.abs(val)[np.abs(val) <= NYQUIST_VIEW_MAX]
        r = min(max(1.3 * (near.max() if near.size else 1.0), 1.6), NYQUIST_VIEW_MAX * 1.3)
        ax.set_xlim(-r, r)
        ax.set_ylim(-r, r)
        ax.set_aspect("equal")
        ax.axhline(0, color="0.5", lw=0.6)
        ax.axvline(0, color="0.5", lw=0.6)
        ax.set_xlabel("Re L")
        ax.set_ylabel("Im L")
        ax.set_title(f"Nyquist plot of L, loop broken at {lin.loop_at}")
        ax.legend(loc="lower right")
        return _save(fig, path)


def step_data(rep: Report, stop: float, n: int = 2001):
    """(t, y) of the linear closed loop's unit step response over [0, stop]."""
    import control
    lin = rep.lin
    if lin.dt is None:
        t = np.linspace(0.0, stop, n)
    else:
        t = np.arange(0.0, stop + lin.dt / 2, lin.dt)
    resp = control.step_response(rep.tf, t)
    return np.asarray(resp.time), np.asarray(resp.outputs).reshape(-1)


def plot_step(rep: Report, path: str, stop: float) -> str:
    lin = rep.lin
    t, y = step_data(rep, stop)
    with _style():
        fig, axes = _figure(7.5, 4.5)
        ax = axes[0][0]
        if lin.dt is None:
            ax.plot(t, y, color="C0", label=f"{lin.output} (linear model)")
        else:
            ax.step(t, y, where="post", color="C0", label=f"{lin.output} (linear model, T = {lin.dt:g} s)")
        ax.axhline(rep.dc_gain if math.isfinite(rep.dc_gain) else 0, color="0.5", lw=0.8, ls="--",
                   label=f"DC gain {rep.dc_gain:.4g}")
        ax.set_xlabel("time (s)")
        ax.set_ylabel(lin.output)
        ax.set_title(f"unit step at {lin.input}: response of the linearized loop")
        ax.legend(loc="best")
        return _save(fig, path)
