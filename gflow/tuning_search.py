"""The search of gflow tune: a few rounds of candidate gains on their logarithms, each round one batch.

search_gains(ev, start, ...) asks `ev` (tuning's evaluator) for the evaluations of each round's
candidates and returns them all: round 1 a Latin hypercube about the diagram's gains, later
rounds a Latin hypercube about the best so far (in a box that shrinks or grows), minimisers of
quadratic models of the runs in that box, and points chosen on a radial-basis surrogate of
every run so far. Deterministic: the same diagram gives the same candidates (SEED).
"""

from __future__ import annotations

import math

import numpy as np

ROUNDS = 4                    # batches of candidates (each one simulation of the whole batch)
FIRST_ROUND = 48              # round 1: a Latin hypercube in the box about the diagram's gains
LOCAL_PER_ROUND = 48          # later rounds: a Latin hypercube in the box about the best so far ...
GLOBAL_PER_ROUND = 48         # ... and as many chosen on a surrogate of every run so far
DEFAULT_EVALS = 1 + FIRST_ROUND + (ROUNDS - 1) * (LOCAL_PER_ROUND + GLOBAL_PER_ROUND)
BOX = 1.0                     # the first box: each log-gain +-1 (x/÷ e) about the diagram's
SHRINK = 0.35                 # the box about a best that stayed inside its middle shrinks so ...
GROW = 1.5                    # ... and about one that moved out of it grows so (a valley is followed)
REACH = 3.0                   # the surrogate's candidates: within +-3 of the diagram's log-gains (x/÷ 20)
MODEL_CANDIDATES = 6          # minimisers of a quadratic model, with growing safety margins on the bounds
SURROGATE_SAMPLES = 4000      # candidates scored on the surrogate per round
SURROGATE_WEIGHTS = (0.5, 0.8, 0.95)  # surrogate value vs distance from the runs so far, cycled
SEED = 20240611               # the search is deterministic: the same diagram gives the same gains


def _lhs(rng, m: int, n: int) -> np.ndarray:
    """m points of a Latin hypercube in [0, 1)^n: each coordinate's m strata hit once."""
    return (np.argsort(rng.random((n, m)), axis=1).T + rng.random((m, n))) / m


def _quadratic(X: np.ndarray) -> np.ndarray:
    """The terms of a full quadratic in the columns of X: 1, x_a, x_a x_b (a <= b)."""
    n = X.shape[1]
    return np.stack([np.ones(len(X))] + [X[:, a] for a in range(n)]
                    + [X[:, a] * X[:, b] for a in range(n) for b in range(a, n)], axis=1)


def model_candidates(Z: np.ndarray, evals: list, center, w, bound: float, min_pm: float | None,
                     rng, k: int = MODEL_CANDIDATES) -> list[np.ndarray]:
    """Minimisers in the box of quadratic least-squares models of the log error integral, with the
    overshoot (and phase margin) modelled too and kept within growing margins of their bounds."""
    n = Z.shape[1]
    need = (n + 1) * (n + 2)  # twice the model's coefficients
    f = np.array([e.error_integral for e in evals])
    ov = np.array([e.metrics.overshoot if e.metrics is not None else np.nan for e in evals])
    near = np.all(np.abs(Z - center) <= 2 * w, axis=1)
    inside = near & np.isfinite(f) & (f > 0) & np.isfinite(ov)
    if inside.sum() < need:
        return []
    obj = np.array([e.objective for e in evals])
    S = 2 * rng.random((SURROGATE_SAMPLES * 5, n)) - 1
    Q = _quadratic(S)

    def fit(mask, y):
        """The model of y over the points in mask, the better half weighted more (a local fit), at S."""
        rank = np.argsort(np.argsort(obj[mask]))
        weight = np.where(rank < mask.sum() // 2, 1.0, 0.3)
        A = _quadratic((Z[mask] - center) / w) * weight[:, None]
        return Q @ np.linalg.lstsq(A, y[mask] * weight, rcond=None)[0]

    pf, po = fit(inside, np.log(np.where(inside, f, 1.0))), fit(inside, ov)
    pp = None
    if min_pm is not None:  # the margins known (linearized, and not skipped as hopeless)
        pm = np.array([(e.margins[0] if e.margins[2] else -90.0) if e.margins is not None else np.nan
                       for e in evals])
        known = inside & np.isfinite(pm)
        if known.sum() >= need:
            pp = fit(known, np.clip(np.nan_to_num(pm, nan=0.0), -90.0, 180.0))
    out = []
    for margin in np.linspace(0.0, 0.3, k):
        ok = po <= bound * (1 - margin) - margin
        if pp is not None:
            ok &= pp >= min_pm * (1 + margin) + margin
        if ok.any():
            out.append(center + S[np.flatnonzero(ok)[np.argmin(pf[ok])]] * w)
    return out


def _distances(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """Euclidean distances between the rows of A and of B (through one matrix product)."""
    d2 = np.sum(A * A, axis=1)[:, None] + np.sum(B * B, axis=1)[None, :] - 2.0 * (A @ B.T)
    return np.sqrt(np.maximum(d2, 0.0))


def surrogate_candidates(Z: np.ndarray, objective: np.ndarray, center, sigma: float, m: int, rng,
                         lo, hi) -> np.ndarray:
    """m points chosen on a cubic radial-basis surrogate of log objective fitted to every run so far:
    each the best of a weighted sum of the surrogate's value and closeness to the runs (and to the
    points already chosen), the weight cycled from exploring to exploiting (Regis & Shoemaker's
    stochastic RBF method); the candidates scored are perturbations of the best and points of the box."""
    N, n = Z.shape
    fin = np.isfinite(objective) & (objective > 0)
    y = np.full(N, np.nan)
    y[fin] = np.log(objective[fin])
    top = np.nanmax(y) if fin.any() else 0.0
    y = np.where(fin, y, top + 1.0)              # a failed run: worse than any that ran
    y = np.minimum(y, np.median(y) + 2.0)        # so a few huge values do not flatten the rest
    D = _distances(Z, Z)
    P = np.hstack([np.ones((N, 1)), Z])
    A = np.block([[D ** 3, P], [P.T, np.zeros((n + 1, n + 1))]])
    coef = np.linalg.lstsq(A, np.concatenate([y, np.zeros(n + 1)]), rcond=None)[0]
    lam, lin = coef[:N], coef[N:]
    p = min(1.0, max(0.5, 2.0 / n))             # the share of coordinates each perturbation moves
    C = np.vstack([center + sigma * rng.standard_normal((SURROGATE_SAMPLES, n))
                   * (rng.random((SURROGATE_SAMPLES, n)) < p),
                   lo + (hi - lo) * rng.random((SURROGATE_SAMPLES // 4, n))])
    dC = _distances(C, Z)
    value = dC ** 3 @ lam + lin[0] + C @ lin[1:]
    value = (value - value.min()) / (np.ptp(value) + 1e-300)
    dist = dC.min(axis=1)
    out = []
    for j in range(m):
        wgt = SURROGATE_WEIGHTS[j % len(SURROGATE_WEIGHTS)]
        near = 1 - (dist - dist.min()) / (np.ptp(dist) + 1e-300)
        k = int(np.argmin(wgt * value + (1 - wgt) * near))
        out.append(C[k])
        dist = np.minimum(dist, np.sqrt(np.sum((C - C[k]) ** 2, axis=1)))
    return np.array(out)


def search_gains(ev, start, start_gains: dict, free: list[str], settings, max_evals: int, *,
                 batch: bool = True, progress=None) -> list:
    """Every evaluation of the search on the log gains (start first): ROUNDS batches of candidates.

    Round 1: a Latin hypercube in a box of +-BOX about the diagram's log gains. Each later round:
    a Latin hypercube in a box about the best so far (the box shrinks when the best stayed in its
    middle and grows when it moved out, so a valley is followed) with the minimisers of quadratic
    models fitted in that box, and, but in the last round, points chosen on a surrogate of all
    runs so far (which also explores). Every round is one batched simulation (gflow.batch).
    max_evals caps the simulations (start included); batch=False runs the same candidates one by one.
    ev is gflow.tuning's evaluator: ev(gains, settings) one run, ev.many(candidates, settings) a
    batch; its bound and min_pm shape the models, and its margin_limit is set to the best so far.
    """
    rng = np.random.default_rng(SEED)
    n = len(free)
    z0 = np.log([start_gains[k] for k in free])

    def gains(z) -> dict:
        g = dict(start_gains)
        g.update({k: float(math.exp(v)) for k, v in zip(free, z)})
        return g

    Z, evals = [z0], [start]
    center, w = z0.copy(), np.full(n, BOX)
    sigma, best_so_far = BOX, start.objective
    for r in range(ROUNDS):
        room = max_evals - len(evals)
        if room <= 0:
            break
        if r == 0:
            cand = center + w * (2 * _lhs(rng, min(FIRST_ROUND, room), n) - 1)
        else:
            n_local = min(LOCAL_PER_ROUND, room)
            n_global = min(GLOBAL_PER_ROUND, room - n_local)
            if r == ROUNDS - 1:  # the last round refines: all its candidates about the best
                n_local, n_global = n_local + n_global, 0
            cand = center + w * (2 * _lhs(rng, n_local, n) - 1)
            model = model_candidates(np.array(Z), evals, center, w, ev.bound, ev.min_pm, rng)[:n_local]
            if model:
                cand[len(cand) - len(model):] = model
            if n_global:
                objective = np.array([e.objective for e in evals])
                cand = np.vstack([cand, surrogate_candidates(np.array(Z), objective, center, sigma, n_global, rng,
                                                             z0 - REACH, z0 + REACH)])
        candidates = [gains(z) for z in cand]
        found = ev.many(candidates, settings) if batch else [ev(g, settings) for g in candidates]
        Z += list(cand)
        evals += found
        best = min(range(len(evals)), key=lambda k: (not evals[k].feasible, evals[k].objective))
        if evals[best].feasible:
            ev.margin_limit = evals[best].objective
        moved = np.abs(Z[best] - center) > 0.5 * w
        w = np.where(moved, np.maximum(GROW * w, np.abs(Z[best] - center)), SHRINK * w)
        center = Z[best]
        if not evals[best].objective < best_so_far * (1 - 1e-3):
            sigma *= 0.5  # no progress: the surrogate's perturbations look closer
        best_so_far = min(best_so_far, evals[best].objective)
        if progress:
            progress(len(evals), evals[best])
    return evals
