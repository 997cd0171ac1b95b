"""Compiled (numba, cached) backward step of the Rauch-Tung-Striebel smoother.

:func:`rts_step` is :func:`roboloc.core.smoother.rts_smooth`'s step for one recorded prediction;
a test checks it against the numpy reference (``.py_func`` and a textbook formula).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from roboloc.core._update_kernels import _wrap, cholesky

__all__ = ["cho_solve_inplace", "forward_solve_inplace", "rts_step"]


@njit(cache=True, error_model="numpy")
def forward_solve_inplace(L: np.ndarray, M: np.ndarray, n: int) -> None:  # pragma: no cover
    """``M <- L^-1 M`` for a lower triangular ``L`` (n x n), column by column."""
    for j in range(M.shape[1]):
        for i in range(n):
            t = M[i, j]
            for k in range(i):
                t -= L[i, k] * M[k, j]
            M[i, j] = t / L[i, i]


@njit(cache=True, error_model="numpy")
def cho_solve_inplace(L: np.ndarray, M: np.ndarray, n: int) -> None:  # pragma: no cover
    """``M <- (L L')^-1 M`` for the lower Cholesky factor ``L`` (n x n), column by column."""
    forward_solve_inplace(L, M, n)
    for j in range(M.shape[1]):
        for i in range(n - 1, -1, -1):
            t = M[i, j]
            for k in range(i + 1, n):
                t -= L[k, i] * M[k, j]
            M[i, j] = t / L[i, i]


@njit(cache=True, error_model="numpy")
def rts_step(
    x0: np.ndarray,
    P0: np.ndarray,
    x1: np.ndarray,
    P1: np.ndarray,
    J: np.ndarray,
    xs_next: np.ndarray,
    Ps_next: np.ndarray,
    angles: np.ndarray,
    xs: np.ndarray,
    Ps: np.ndarray,
    work: np.ndarray,
) -> bool:  # pragma: no cover - compiled
    """One backward step: ``G = P0 J' P1^-1``, ``xs = x0 + G (xs_next - x1)``,
    ``Ps = P0 + G (Ps_next - P1) G'`` (angles of ``angles`` wrapped).

    ``work`` (4, n, n) is scratch.  Returns False (outputs unset) when ``P1`` cannot be
    factored or the result is not finite; the caller then takes the least-squares path.
    """
    n = x0.shape[0]
    L = work[0]
    Gt = work[1]  # G' = P1^-1 (P0 J')' = P1^-1 J P0
    D = work[2]
    T = work[3]
    for i in range(n):
        for j in range(n):
            L[i, j] = 0.5 * (P1[i, j] + P1[j, i])
    if not cholesky(L, n, L):
        return False
    # Gt = J P0 (P0 symmetric)
    for i in range(n):
        for j in range(n):
            acc = 0.0
            for k in range(n):
                acc += J[i, k] * P0[k, j]
            Gt[i, j] = acc
    cho_solve_inplace(L, Gt, n)  # Gt <- L^-T L^-1 Gt
    # the mean: d = xs_next - x1 (wrapped), xs = x0 + G d
    d = T[0]
    for i in range(n):
        d[i] = xs_next[i] - x1[i]
    for a in angles:
        d[a] = _wrap(d[a])
    for i in range(n):
        acc = 0.0
        for k in range(n):
            acc += Gt[k, i] * d[k]
        xs[i] = x0[i] + acc
    for a in angles:
        xs[a] = _wrap(xs[a])
    # the covariance: D = Ps_next - P1; T = G D; Ps = P0 + T G'
    for i in range(n):
        for j in range(n):
            D[i, j] = Ps_next[i, j] - P1[i, j]
    for i in range(n):
        for j in range(n):
            acc = 0.0
            for k in range(n):
                acc += Gt[k, i] * D[k, j]
            T[i, j] = acc
    for i in range(n):
        for j in range(i, n):
            acc = 0.0
            for k in range(n):
                acc += T[i, k] * Gt[k, j]
            v = 0.5 * (P0[i, j] + P0[j, i]) + acc
            Ps[i, j] = v
    for i in range(n):
        for j in range(i + 1, n):
            Ps[j, i] = Ps[i, j]
    for i in range(n):
        if not math.isfinite(xs[i]):
            return False
        for j in range(n):
            if not math.isfinite(Ps[i, j]):
                return False
    return True
