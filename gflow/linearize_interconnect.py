"""Interconnection: the block models joined by the plan's wiring into the diagram's state-space model."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .linearize_models import BlockModel, LinearizationError, LinearModel


@dataclass
class _Stacked:
    """The block models side by side, their wiring not yet solved.

    Signals s = Cx x + Db u + E w, block inputs u = S s + F v, states x' (or x+) = A x + Bb u;
    the continuous states first (n_c of them), then the sampled ones.
    """

    Cx: np.ndarray
    Db: np.ndarray
    A: np.ndarray
    Bb: np.ndarray
    S: np.ndarray
    F: np.ndarray
    E: np.ndarray
    n_c: int
    discrete_rows: list[int]  # the signals sampled blocks output

    def solve(self, Cx, Db, E, extra=None) -> list[np.ndarray]:
        """The signals in terms of the states, the external inputs (and `extra`): the algebraic part solved."""
        K = np.eye(Cx.shape[0]) - Db @ self.S
        rhs = [Cx, Db @ self.F + E] + ([extra] if extra is not None else [])
        try:
            sol = np.linalg.solve(K, np.hstack(rhs))
        except np.linalg.LinAlgError:
            raise LinearizationError("the linear algebraic equations of the diagram are singular "
                                     "(an algebraic loop whose gain is exactly 1)") from None
        return np.split(sol, np.cumsum([r.shape[1] for r in rhs])[:-1], axis=1)


def _zoh(A: np.ndarray, B: np.ndarray, T: float):
    from scipy.linalg import expm
    n, m = A.shape[0], B.shape[1]
    M = np.zeros((n + m, n + m))
    M[:n, :n], M[:n, n:] = A, B
    E = expm(M * T)
    return E[:n, :n], E[:n, n:]


def _sample_time(plan, models: list[BlockModel]) -> float | None:
    """The one sample time of the sampled blocks (None: all continuous); refuses more than one rate."""
    rates = sorted({(plan.checked.atoms[m.index].info.timing) for m in models if m.kind == "discrete"})
    if len(rates) > 1:
        raise LinearizationError("the diagram has blocks sampled at " + ", ".join(
            f"{T:g} s" + (f" (offset {o:g} s)" if o else "") for T, o in rates)
            + "; analyze handles one sample rate (and offset): resample the slower blocks at the fast rate "
              "or analyse the loops separately")
    return rates[0][0] if rates else None


def state_order(models: list[BlockModel]) -> list[BlockModel]:
    """The blocks in the order their states take in the model: the continuous ones first, then the sampled."""
    return [m for m in models if m.kind == "continuous"] + [m for m in models if m.kind == "discrete"]


def _stack(plan, models: list[BlockModel], inputs: list[tuple[tuple[int, int], bool]],
           break_at: tuple[int, int] | None) -> _Stacked:
    """The block models stacked by the plan's signals, the inputs injected and the loop broken at break_at."""
    sig = plan.signal_index
    N = len(sig)
    atoms = plan.checked.atoms
    # state layout: continuous blocks first, then discrete
    cont = [m for m in models if m.kind == "continuous"]
    xoff, n_tot = {}, 0
    for m in state_order(models):
        xoff[m.index] = n_tot
        n_tot += m.n
    uoff, M_tot = {}, 0
    for m in models:
        uoff[m.index] = M_tot
        M_tot += m.B.shape[1] if m.n else m.D.shape[1]
    n_e = len(inputs) + (1 if break_at is not None else 0)
    st = _Stacked(Cx=np.zeros((N, n_tot)), Db=np.zeros((N, M_tot)), A=np.zeros((n_tot, n_tot)),
                  Bb=np.zeros((n_tot, M_tot)), S=np.zeros((M_tot, N)), F=np.zeros((M_tot, n_e)),
                  E=np.zeros((N, n_e)), n_c=sum(m.n for m in cont), discrete_rows=[])
    for m in models:
        i = m.index
        a, ua = xoff.get(i, 0), uoff[i]
        m_in = len(atoms[i].drivers)
        for j in range(m.C.shape[0]):
            r = sig[(i, j)]
            st.Cx[r, a:a + m.n] = m.C[j]
            st.Db[r, ua:ua + m_in] = m.D[j]
            if m.kind == "discrete":
                st.discrete_rows.append(r)
        st.A[a:a + m.n, a:a + m.n] = m.A
        st.Bb[a:a + m.n, ua:ua + m_in] = m.B
        for k, d in enumerate(atoms[i].drivers):
            st.S[ua + k, sig[d]] = 1.0
    for k, (key, replaces) in enumerate(inputs):
        r = sig[key]
        if replaces:
            st.Cx[r] = 0.0
            st.Db[r] = 0.0
        st.E[r, k] = 1.0
    if break_at is not None:
        b = sig[break_at]
        st.F[:, -1] = st.S[:, b]
        st.S[:, b] = 0.0
    return st


def _close_sampled(st: _Stacked, Gx: np.ndarray, Ge: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """x+ = Acl x + Bcl w from one instant to the next: the continuous part held (ZOH) between the instants."""
    n_tot, n_e = st.A.shape[0], st.E.shape[1]
    A, Bb, S, F = st.A, st.Bb, st.S, st.F
    # z side: one step of the sampled states from the instant's algebra
    Acl = np.zeros((n_tot, n_tot))
    Bcl = np.zeros((n_tot, n_e))
    dsl = slice(st.n_c, n_tot)
    Acl[dsl] = A[dsl] + Bb[dsl] @ S @ Gx
    Bcl[dsl] = Bb[dsl] @ (S @ Ge + F)
    if st.n_c:
        # continuous part between the instants: discrete outputs held at h
        rows = st.discrete_rows
        P = np.zeros((st.Cx.shape[0], len(rows)))
        Cc, Dc, Ec = st.Cx[:, :st.n_c].copy(), st.Db.copy(), st.E.copy()
        for k, r in enumerate(rows):
            Cc[r], Dc[r], Ec[r] = 0.0, 0.0, 0.0
            P[r, k] = 1.0
        Gxc, Gec, Ghc = st.solve(Cc, Dc, Ec, P)
        csl = slice(0, st.n_c)
        Abar = A[csl, csl] + Bb[csl] @ S @ Gxc
        Bbar = np.hstack([Bb[csl] @ (S @ Gec + F), Bb[csl] @ S @ Ghc])
        Phi, Gam = _zoh(Abar, Bbar, dt)
        Ge_part, Gh_part = Gam[:, :n_e], Gam[:, n_e:]
        H_x, H_e = Gx[rows], Ge[rows]
        Acl[csl] = Gh_part @ H_x
        Acl[csl, csl] += Phi
        Bcl[csl] = Ge_part + Gh_part @ H_e
    return Acl, Bcl


def interconnect(plan, models: list[BlockModel], inputs: list[tuple[tuple[int, int], bool]],
                 outputs: list[tuple[int, int]], break_at: tuple[int, int] | None = None,
                 names: tuple[list[str], list[str]] | None = None) -> LinearModel:
    """The diagram's model from the injected inputs (signal, replaces?) (and v at the break) to outputs."""
    dt = _sample_time(plan, models)
    st = _stack(plan, models, inputs, break_at)
    Gx, Ge = st.solve(st.Cx, st.Db, st.E)
    notes = []
    if dt is None:
        Acl = st.A + st.Bb @ st.S @ Gx
        Bcl = st.Bb @ (st.S @ Ge + st.F)
    else:
        Acl, Bcl = _close_sampled(st, Gx, Ge, dt)
        if st.n_c:
            cont = [m for m in models if m.kind == "continuous"]
            notes.append(f"the continuous part ({', '.join(m.name for m in cont)}) is discretised with a "
                         f"zero-order hold at T = {dt:g} s: exact at the sample instants when its inputs "
                         "are held between them (a step input is)")
    out_rows = [plan.signal_index[o] for o in outputs]
    n_e = st.E.shape[1]
    in_names, out_names = names or ([f"w{k}" for k in range(n_e)], [f"y{k}" for k in range(len(outputs))])
    states = [f"{m.name}.x[{k}]" for m in state_order(models) for k in range(m.n)]
    return LinearModel(Acl, Bcl, Gx[out_rows], Ge[out_rows], dt, list(in_names), list(out_names), notes, states)
