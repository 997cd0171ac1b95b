"""Compiled (numba, cached) parts of the full-log optimisation (:mod:`roboloc.core.batch`).

The normal equations of the problem are block tridiagonal: every factor is a prior or a
reading of one node, or a motion factor between two consecutive nodes.  They are held as the
diagonal blocks ``D`` (N, n, n), the blocks below the diagonal ``B`` (N - 1, n, n; ``B[k]`` is
the block of row ``k + 1`` and column ``k``) and the gradient ``g`` (N, n).

* :func:`motion_terms` and :func:`direct_terms` add the motion factors and the direct readings
  (and return their cost ``1/2 r' W r``); the measurement models are added in Python.
* :func:`block_solve` factors the matrix (block Cholesky, ``D`` and ``B`` overwritten by the
  factor) and solves for the Gauss-Newton step ``-H^-1 g``.
* :func:`block_marginals` then gives the diagonal blocks of ``H^-1`` (the marginal covariances)
  from the factor.

Each costs ``O(N n^3)``.  A test checks them against dense numpy.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from roboloc.core._motion_kernels import layout_jacobian, omni_increment
from roboloc.core._smoother_kernels import cho_solve_inplace, forward_solve_inplace
from roboloc.core._update_kernels import _wrap, cholesky

__all__ = ["block_marginals", "block_solve", "direct_terms", "motion_terms"]


@njit(cache=True, error_model="numpy", inline="always")
def _ab(
    A: np.ndarray, B: np.ndarray, out: np.ndarray, n: int, transpose: bool
) -> None:  # pragma: no cover - compiled
    """``out = A B`` (n x n), or ``A' B`` with ``transpose``."""
    for i in range(n):
        for j in range(n):
            out[i, j] = 0.0
    for c in range(n):
        for i in range(n):
            a = A[c, i] if transpose else A[i, c]
            if a != 0.0:  # the Jacobians and informations are sparse
                for j in range(n):
                    out[i, j] += a * B[c, j]


@njit(cache=True, error_model="numpy", inline="always")
def _av(
    A: np.ndarray, x: np.ndarray, out: np.ndarray, n: int, transpose: bool
) -> None:  # pragma: no cover - compiled
    """``out = A x``, or ``A' x`` with ``transpose``."""
    for i in range(n):
        acc = 0.0
        for c in range(n):
            acc += (A[c, i] if transpose else A[i, c]) * x[c]
        out[i] = acc


@njit(cache=True, error_model="numpy")
def motion_terms(
    X: np.ndarray,
    dts: np.ndarray,
    info: np.ndarray,
    at: np.ndarray,
    pattern: np.ndarray,
    is_angle: np.ndarray,
    ws: np.ndarray,
    D: np.ndarray,
    B: np.ndarray,
    g: np.ndarray,
    assemble: bool,
) -> float:  # pragma: no cover - compiled
    """The motion factors ``r_k = X[k+1] - f(X[k], dts[k])`` (angles wrapped) with information
    ``info[k]``: their cost, and (``assemble``) their terms added to ``D``, ``B`` and ``g``.

    ``at``, ``pattern`` are the process model's index arrays and ``ws`` its Jacobian workspace
    (see :func:`roboloc.core._motion_kernels.layout_jacobian`); ``is_angle`` (n,) flags angles.
    """
    K = dts.shape[0]
    n = X.shape[1]
    m = at.shape[0]
    r = np.empty(n)
    v = np.empty(n)
    Fv = np.empty(n)
    WF = np.empty((n, n))
    FWF = np.empty((n, n))
    cost = 0.0
    for k in range(K):
        inc = ws[4, 0]
        if assemble:
            layout_jacobian(X[k], dts[k], at, pattern, ws)
        else:  # the cost needs only f: the increment of the embedded 18 motion variables
            emb = ws[3, 0]
            emb[:] = 0.0
            for i in range(m):
                emb[at[i]] = X[k, i]
            omni_increment(emb[:18], dts[k], inc)
        F = ws[1]
        for i in range(n):
            f = X[k, i] + inc[at[i]] if i < m else X[k, i]
            d = X[k + 1, i] - f
            r[i] = _wrap(d) if is_angle[i] else d
        W = info[k]
        _av(W, r, v, n, False)
        for i in range(n):
            cost += 0.5 * r[i] * v[i]
        if not assemble:
            continue
        # B[k] = -W F; D[k] += F' W F; D[k+1] += W; g[k] -= F' v; g[k+1] += v
        _ab(W, F, WF, n, False)
        _ab(F, WF, FWF, n, True)
        _av(F, v, Fv, n, True)
        for i in range(n):
            for j in range(n):
                B[k, i, j] = -WF[i, j]
                D[k, i, j] += FWF[i, j]
                D[k + 1, i, j] += W[i, j]
            g[k, i] -= Fv[i]
            g[k + 1, i] += v[i]
    return cost


@njit(cache=True, error_model="numpy")
def direct_terms(
    X: np.ndarray,
    packed: np.ndarray,
    offsets: np.ndarray,
    nodes: np.ndarray,
    term_offsets: np.ndarray,
    terms: np.ndarray,
    is_angle: np.ndarray,
    D: np.ndarray,
    g: np.ndarray,
    assemble: bool,
) -> float:  # pragma: no cover - compiled
    """Direct readings ``r = X[node, idx] + sum(c * X[node, b]) - z`` (angle rows wrapped) with
    information ``R^-1``: their cost, and (``assemble``) their terms added to ``D`` and ``g``.

    Reading ``j`` is ``packed[offsets[j]:]`` (``[m, indices, z, R]``, see
    :func:`roboloc.core.measurement.pack_measurement`) at node ``nodes[j]``; its bias terms are
    the rows ``term_offsets[j]:term_offsets[j + 1]`` of ``terms``, each ``(row, bias state,
    coefficient)`` (:attr:`roboloc.core.measurement.Measurement.biases`).
    """
    cost = 0.0
    size = X.shape[1]
    L = np.empty((size, size))
    R = np.empty((size, size))
    W = np.empty((size, size))
    J = np.zeros((size, size))
    WJ = np.empty((size, size))
    r = np.empty(size)
    u = np.empty(size)
    for j in range(offsets.shape[0]):
        o = offsets[j]
        node = nodes[j]
        m = int(packed[o])
        for a in range(m):
            for b in range(m):
                R[a, b] = packed[o + 1 + 2 * m + a * m + b]
        if not cholesky(R, m, L):
            continue
        # J: the reading's rows of H (a one at each row's variable plus its bias terms)
        for a in range(m):
            for c in range(size):
                J[a, c] = 0.0
            J[a, int(packed[o + 1 + a])] = 1.0
        for q in range(term_offsets[j], term_offsets[j + 1]):
            J[int(terms[q, 0]), int(terms[q, 1])] += terms[q, 2]
        for a in range(m):
            i = int(packed[o + 1 + a])
            d = X[node, i] - packed[o + 1 + m + a]
            for c in range(size):
                if c != i and J[a, c] != 0.0:
                    d += J[a, c] * X[node, c]
            r[a] = _wrap(d) if is_angle[i] else d
        # u = L^-1 r: the whitened residual
        for a in range(m):
            t = r[a]
            for c in range(a):
                t -= L[a, c] * u[c]
            u[a] = t / L[a, a]
        for a in range(m):
            cost += 0.5 * u[a] * u[a]
        if not assemble:
            continue
        Wm = W[:m, :m]  # W = R^-1
        Wm[:, :] = 0.0
        for a in range(m):
            Wm[a, a] = 1.0
        cho_solve_inplace(L, Wm, m)
        # WJ = W J (m, size); g += J' W r, D += J' W J
        for a in range(m):
            for c in range(size):
                t = 0.0
                for e in range(m):
                    t += W[a, e] * J[e, c]
                WJ[a, c] = t
        for c in range(size):
            t = 0.0
            for a in range(m):
                t += WJ[a, c] * r[a]
            if t != 0.0:
                g[node, c] += t
        for c in range(size):
            for e in range(size):
                t = 0.0
                for a in range(m):
                    t += J[a, c] * WJ[a, e]
                if t != 0.0:
                    D[node, c, e] += t
    return cost


@njit(cache=True, error_model="numpy")
def block_solve(
    D: np.ndarray, B: np.ndarray, g: np.ndarray, step: np.ndarray
) -> bool:  # pragma: no cover - compiled
    """``step = -H^-1 g`` for the block tridiagonal ``H`` of ``D`` and ``B``.

    ``D[k]`` is overwritten by the lower Cholesky factor ``L_k`` of the block pivot and ``B[k]``
    by ``C_k = B_k L_k^-T`` (``H = L L'`` with ``L`` block bidiagonal).  Returns False when a
    pivot is not positive definite (the outputs are then garbage).
    """
    N = D.shape[0]
    n = D.shape[1]
    S = np.empty((n, n))
    y = np.empty((N, n))
    for k in range(N):
        S[:, :] = D[k]
        if k > 0:  # S = D_k - C_{k-1} C_{k-1}'
            C = B[k - 1]
            for c in range(n):
                for i in range(n):
                    for j in range(n):
                        S[i, j] -= C[i, c] * C[j, c]
        if not cholesky(S, n, D[k]):
            return False
        L = D[k]
        # y_k = L_k^-1 (-g_k - C_{k-1} y_{k-1})
        for i in range(n):
            t = -g[k, i]
            if k > 0:
                for c in range(n):
                    t -= B[k - 1, i, c] * y[k - 1, c]
            for c in range(i):
                t -= L[i, c] * y[k, c]
            y[k, i] = t / L[i, i]
        if k + 1 < N:
            forward_solve_inplace(L, B[k].T, n)  # C_k' = L_k^-1 B_k', in place
    for k in range(N - 1, -1, -1):
        L = D[k]
        for i in range(n - 1, -1, -1):
            t = y[k, i]
            if k + 1 < N:
                for c in range(n):
                    t -= B[k, c, i] * step[k + 1, c]
            for c in range(i + 1, n):
                t -= L[c, i] * step[k, c]
            step[k, i] = t / L[i, i]
    for k in range(N):
        for i in range(n):
            if not np.isfinite(step[k, i]):
                return False
    return True


@njit(cache=True, error_model="numpy")
def block_marginals(
    L: np.ndarray, C: np.ndarray, out: np.ndarray
) -> None:  # pragma: no cover - compiled
    """The diagonal blocks of ``H^-1`` from :func:`block_solve`'s factor (``L`` = its ``D``,
    ``C`` = its ``B``): ``S_k = L_k^-T L_k^-1 + M_k S_{k+1} M_k'`` with ``M_k = L_k^-T C_k'``."""
    N = L.shape[0]
    n = L.shape[1]
    Li = np.empty((n, n))
    CL = np.empty((n, n))
    T = np.empty((n, n))
    U = np.empty((n, n))
    for k in range(N - 1, -1, -1):
        Lk = L[k]
        # Li = L_k^-1 (lower triangular)
        for c in range(n):
            for i in range(n):
                t = 1.0 if i == c else 0.0
                for e in range(c, i):
                    t -= Lk[i, e] * Li[e, c]
                Li[i, c] = t / Lk[i, i] if i >= c else 0.0
        _ab(Li, Li, out[k], n, True)
        if k + 1 < N:
            # M = L_k^-T C_k' = (C_k Li)'; out[k] += M S_{k+1} M'
            _ab(C[k], Li, CL, n, False)
            _ab(CL, out[k + 1], T, n, True)
            _ab(T, CL, U, n, False)
            for i in range(n):
                for j in range(n):
                    out[k, i, j] += 0.5 * (U[i, j] + U[j, i])
