"""A linear block's kernel from its state-space form: dx = A x + B u, y = C x + D u.

Entries may carry a trailing batch axis (one value per variant): the writer then writes them
as LA[k]. Zero entries leave their term out and entries of +-1 are written as a sign, so a
companion form costs what its hand-written statements would.
"""

from __future__ import annotations

import numpy as np

from .form import Kernel


def statements(A, B, C, D, w, *, derivative: bool = True) -> Kernel:
    """The Kernel of x' = A x + B u, y = C x + D u, written with w (a literal writer).

    A (n, n), B (n, m), C (q, n), D (q, m), each possibly with a trailing batch axis.
    derivative False: a block without continuous state (only y = D u).
    """
    A, B, C, D = (np.asarray(M, dtype=float) for M in (A, B, C, D))
    n, m, q = C.shape[1], D.shape[1], D.shape[0]
    xs = [f"x{j}" for j in range(n)]
    us = [f"u{j}" for j in range(m)]
    out = tuple(f"y{i} = " + w.poly([(C[i, j], xs[j]) for j in range(n)] + [(D[i, j], us[j]) for j in range(m)])
                for i in range(q))
    dx = ()
    if derivative and n:
        dx = tuple(f"dx{i} = " + w.poly([(A[i, j], xs[j]) for j in range(n)] + [(B[i, j], us[j]) for j in range(m)])
                   for i in range(n))
    return Kernel(output=out, derivative=dx)
