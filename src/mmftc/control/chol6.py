"""The 6 x 6 Cholesky factor and its triangular solves, shared by the Riccati recursion
(``riccati.py``) and the active-set method on its factors (``activeset.py``)."""

from __future__ import annotations

import numpy as np

from mmftc._jit import njit


@njit(cache=True, inline="always")
def chol6(R, L):
    """Cholesky of a 6 x 6 symmetric matrix into L (lower); False if not positive definite.

    The factorisation of ``fastqp._cholesky_solve`` at the one size the recursion needs, kept
    apart on purpose: fixed at 6 and inlined, numba unrolls it for every stage's input block, where
    the general one (any n, with its solve) is the condensed path's."""
    for i in range(6):
        for j in range(i + 1):
            s = R[i, j]
            for k in range(j):
                s -= L[i, k] * L[j, k]
            if i == j:
                if s <= 0.0:
                    return False
                L[i, i] = np.sqrt(s)
            else:
                L[i, j] = s / L[j, j]
        for j in range(i + 1, 6):
            L[i, j] = 0.0
    return True


@njit(cache=True, inline="always")
def fwd6(L, v):
    """v <- L^-1 v (L lower triangular 6 x 6)."""
    for i in range(6):
        s = v[i]
        for k in range(i):
            s -= L[i, k] * v[k]
        v[i] = s / L[i, i]


@njit(cache=True, inline="always")
def bwd6(L, v):
    """v <- L^-T v."""
    for i in range(5, -1, -1):
        s = v[i]
        for k in range(i + 1, 6):
            s -= L[k, i] * v[k]
        v[i] = s / L[i, i]
