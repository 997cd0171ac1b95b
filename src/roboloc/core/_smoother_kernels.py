"""Compiled (numba, cached) backward pass of the Rauch-Tung-Striebel smoother.

:func:`rts_step` is :func:`roboloc.core.smoother.rts_smooth`'s step for one recorded prediction;
a test checks it against the numpy reference (``.py_func`` and a textbook formula).
:func:`rts_rows` runs it backward over a block of packed steps
(:class:`roboloc.core.smoother.StepStore`'s rows) of the omnidirectional model, the Jacobian
and the transition of each step from :func:`roboloc.core._motion_kernels.layout_jacobian`.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from roboloc.core._motion_kernels import layout_jacobian
from roboloc.core._update_kernels import _wrap, cholesky

__all__ = ["cho_solve_inplace", "forward_solve_inplace", "rts_rows", "rts_step"]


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


@njit(cache=True, error_model="numpy")
def rts_rows(
    rows: np.ndarray,
    count: int,
    full: np.ndarray,
    at: np.ndarray,
    pattern: np.ndarray,
    angles: np.ndarray,
    x_next: np.ndarray,
    P_next: np.ndarray,
    xs: np.ndarray,
    Ps: np.ndarray,
    ws: np.ndarray,
    work: np.ndarray,
) -> int:  # pragma: no cover - compiled
    """The backward pass over ``rows[count - 1]`` down to ``rows[0]``, from the smoothed state
    ``x_next, P_next`` at the end of the last one (both updated in place as it goes): the
    smoothed state at the start of row ``i`` into ``xs[i]``, ``Ps[i]``.

    A row is ``t0, dt, x0, x1``, the upper triangle of ``P0``, that of ``P1`` (``full[i, j]``
    the index of entry ``(i, j)`` in a triangle).  Each step is linearised at its filtered
    state ``x0`` (``at``, ``pattern`` and the workspace ``ws`` as for
    :func:`~roboloc.core._motion_kernels.layout_jacobian`, ``ws[1]`` zero outside the pattern);
    its predicted mean is the transition of ``x0``.  ``work`` (4, n, n) is scratch.  Returns -1
    when every row is done, else the row whose step :func:`rts_step` could not take (the rows
    after it done, ``x_next, P_next`` the smoothed state at its end).
    """
    n = x_next.shape[0]
    m = at.shape[0]
    t = n * (n + 1) // 2
    a = 2 + 2 * n
    x0 = np.empty(n)
    mean = np.empty(n)
    P0 = np.empty((n, n))
    P1 = np.empty((n, n))
    F = np.empty((n, n))
    for k in range(count - 1, -1, -1):
        r = rows[k]
        for i in range(n):
            x0[i] = r[2 + i]
            for j in range(n):
                P0[i, j] = r[a + full[i, j]]
                P1[i, j] = r[a + t + full[i, j]]
        layout_jacobian(x0, r[1], at, pattern, ws)
        for i in range(n):
            for j in range(n):
                F[i, j] = ws[1, i, j]
            mean[i] = x0[i] + ws[4, 0, at[i]] if i < m else x0[i]
        if not rts_step(x0, P0, mean, P1, F, x_next, P_next, angles, xs[k], Ps[k], work):
            return k
        for i in range(n):
            x_next[i] = xs[k, i]
            for j in range(n):
                P_next[i, j] = Ps[k, i, j]
    return -1
