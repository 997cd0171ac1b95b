"""The one linear Kalman update of roboloc (numba, cached), and its entry points.

Both filters fuse a linear measurement ``z = H x + v`` (``v ~ N(0, R)``) with the same body,
:func:`linear_update`: the innovation covariance ``S = H P H' + R`` factored in place (an
in-kernel Cholesky), the gate on the NIS ``y' S^-1 y`` against ``threshold^2``, the robust
(Huber) inflation of ``R`` above ``robust_threshold^2``, the gain ``K = P H' S^-1`` by forward
and back substitution, the Joseph form ``P = (I - K H) P (I - K H)' + K R K'`` evaluated as
``P + G K' + K G'`` with ``G = K S / 2 - P H'`` (equal to it for any gain ``K``, symmetric by
construction, and cheaper than forming ``I - K H``), the layout's angles wrapped, ``P``
symmetrised and its subnormal entries flushed; ``x`` and ``P`` are written only when the result
passes the integrity check (finite, each variance and each 2x2 principal minor not negative),
else the update is rolled back (ROLLED_BACK).

``H`` comes in one of two forms, fixed at each call site (the body is inlined there, so the
compiler drops the other form's code):

* *selection*: row ``a`` reads the state variable ``idx[a]`` plus its bias terms (a direct
  measurement and its bias terms): ``bias`` packs ``[k, row, index, coefficient, ...]``, and
  each term adds ``coefficient * x[index]`` to the reading of ``row`` (``k = 0``: none); no
  ``H`` is formed, ``H P`` is a copy of rows of ``P`` plus the terms' scaled rows;
* *dense*: ``H`` (m, n) given (a measurement model's Jacobian).

The entry points: :func:`correct_inplace` (the peer's 15 variables: the body inlined with the
constant size 15, so its loops unroll), :func:`correct_layout_inplace` (any layout, bias terms),
:func:`dense_correct_inplace` (a dense ``H``); the UKF's :func:`roboloc.core._ukf_kernels.
correct_inplace` inlines the same body for its direct measurements.  Each is also callable
uncompiled through ``.py_func``.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = [
    "ACCEPTED",
    "NON_FINITE",
    "NOT_POSITIVE_DEFINITE",
    "OUTSIDE_STATE",
    "REJECTED",
    "ROLLED_BACK",
    "ROUNDING_TOLERANCE",
    "SUBNORMAL_FLUSH",
    "cholesky",
    "correct_inplace",
    "correct_layout_inplace",
    "dense_correct_inplace",
    "direct_innovation",
    "linear_update",
    "unpack_innovation",
    "unpack_innovation_at",
]

ACCEPTED = 0
REJECTED = 1  # NIS >= threshold^2; state untouched
NOT_POSITIVE_DEFINITE = 2  # S could not be factored; state untouched
NON_FINITE = 3  # the NIS was not finite; state untouched
OUTSIDE_STATE = 4  # a measured index is not a state variable (or too many); nothing read
ROLLED_BACK = 6  # the updated state or covariance failed the integrity check; state untouched

# The integrity check's allowance for rounding, relative to each variable's variance before the
# update: a new variance may be as low as -ROUNDING_TOLERANCE P[i, i], and each 2x2 principal
# minor is checked with the variances raised by as much.  The rounding of an update is about
# 1e-16 n of its largest entries (so an update that shrinks a variance of 1e12 to 1e-3 may leave
# it at -1e-4), far below this; a covariance that was not one (an entry beyond the root of its
# two variances) or an overflow is far above it.
ROUNDING_TOLERANCE = 1e-9

# Covariance entries smaller than this are set to zero: they would decay into subnormal floats
# (below 2.2e-308) when a state is never observed, and arithmetic on subnormals is 2-17x slower.
SUBNORMAL_FLUSH = 1e-280

_TWO_PI = 2.0 * math.pi
_N = 15
_PEER_ANGLES = np.array([3, 4, 5], dtype=np.int64)
_NO_BIAS = np.zeros(1)  # packed bias terms: none


@njit(cache=True, error_model="numpy")
def _wrap(angle: float) -> float:  # pragma: no cover - compiled
    """``angle`` wrapped into [-pi, pi] in constant time, for any finite value.

    ``fmod`` is exact, so the result is ``angle - k 2 pi`` as the old loop of subtractions
    gave it wherever that loop was exact (up to about 4 pi); a loop over 1e17 rad never ended.
    A NaN or infinite angle gives NaN, which every caller rejects as not finite.
    """
    if -math.pi <= angle <= math.pi:
        return angle
    r = float(np.fmod(angle, _TWO_PI))
    if r > math.pi:
        r -= _TWO_PI
    elif r < -math.pi:
        r += _TWO_PI
    return r


@njit(cache=True, error_model="numpy", inline="always")
def _is_angle(i: int, angles: np.ndarray) -> bool:  # pragma: no cover - compiled
    for a in angles:  # noqa: SIM110 - a plain loop compiles to the fastest code
        if a == i:
            return True
    return False


@njit(cache=True, error_model="numpy")
def cholesky(A: np.ndarray, m: int, L: np.ndarray) -> bool:  # pragma: no cover - compiled
    """Lower Cholesky factor of the leading ``m x m`` block of ``A`` (lower triangle read).

    Returns False on a pivot that is not positive and finite (``L`` is then garbage).
    """
    for j in range(m):
        s = A[j, j]
        for k in range(j):
            s -= L[j, k] * L[j, k]
        if not s > 0.0 or not math.isfinite(s):
            return False
        d = math.sqrt(s)
        L[j, j] = d
        for i in range(j + 1, m):
            t = A[i, j]
            for k in range(j):
                t -= L[i, k] * L[j, k]
            L[i, j] = t / d
        for i in range(j):
            L[i, j] = 0.0
    return True


@njit(cache=True, error_model="numpy", inline="always")
def unpack_innovation_at(
    packed: np.ndarray,
    x: np.ndarray,
    idx: np.ndarray,
    R: np.ndarray,
    y: np.ndarray,
    angles: np.ndarray,
) -> int:  # pragma: no cover - compiled
    """Unpack ``[m, indices, z, R]`` into ``idx`` and ``R`` and the innovation ``y = z - x[idx]``
    (wrapped where the index is one of ``angles``); returns ``m``."""
    m = int(packed[0])
    z_at = 1 + m
    r_at = 1 + 2 * m
    for k in range(m):
        idx[k] = int(packed[1 + k])
    for a in range(m):
        for b in range(m):
            R[a, b] = packed[r_at + a * m + b]
    for k in range(m):
        i = idx[k]
        v = packed[z_at + k] - x[i]
        y[k] = _wrap(v) if _is_angle(i, angles) else v
    return m


@njit(cache=True, error_model="numpy")
def unpack_innovation(
    packed: np.ndarray, x: np.ndarray, idx: np.ndarray, R: np.ndarray, y: np.ndarray
) -> int:  # pragma: no cover - compiled
    """:func:`unpack_innovation_at` for the peer's state (roll, pitch, yaw at 3, 4, 5)."""
    return unpack_innovation_at(packed, x, idx, R, y, _PEER_ANGLES)


@njit(cache=True, error_model="numpy", inline="always")
def direct_innovation(
    packed: np.ndarray,
    x: np.ndarray,
    idx: np.ndarray,
    bias: np.ndarray,
    R: np.ndarray,
    y: np.ndarray,
    angles: np.ndarray,
) -> int:  # pragma: no cover - compiled
    """:func:`unpack_innovation_at`, then ``y[row] -= coefficient * x[index]`` for each packed
    bias term (the reading includes its biases), wrapped again for an angle."""
    m = unpack_innovation_at(packed, x, idx, R, y, angles)
    for t in range(int(bias[0])):
        a = int(bias[1 + 3 * t])
        v = y[a] - bias[3 + 3 * t] * x[int(bias[2 + 3 * t])]
        y[a] = _wrap(v) if _is_angle(idx[a], angles) else v
    return m


@njit(cache=True, error_model="numpy", inline="always")
def _h_times(
    M: np.ndarray,
    m: int,
    idx: np.ndarray,
    bias: np.ndarray,
    H: np.ndarray,
    dense: bool,
    n: int,
    out: np.ndarray,
) -> None:  # pragma: no cover - compiled
    """``out[:m, :n] = H M`` for an (n, n) ``M``."""
    for a in range(m):
        if dense:
            for j in range(n):
                out[a, j] = 0.0
            for k in range(n):
                h = H[a, k]
                if h != 0.0:
                    for j in range(n):
                        out[a, j] += h * M[k, j]
        else:
            i = idx[a]
            for j in range(n):
                out[a, j] = M[i, j]
    if not dense:
        for t in range(int(bias[0])):
            a = int(bias[1 + 3 * t])
            b = int(bias[2 + 3 * t])
            c = bias[3 + 3 * t]
            for j in range(n):
                out[a, j] += c * M[b, j]


@njit(cache=True, error_model="numpy", inline="always")
def _factor_innovation(
    rows: np.ndarray,
    R: np.ndarray,
    m: int,
    idx: np.ndarray,
    bias: np.ndarray,
    H: np.ndarray,
    dense: bool,
    n: int,
    S: np.ndarray,
    L: np.ndarray,
) -> bool:  # pragma: no cover - compiled
    """``S = H P H' + R`` (symmetrised, from ``rows = H P``) and ``L``, its Cholesky factor.

    ``L`` first holds ``T = rows H'``, a column at a time (the column's form read once)."""
    for c in range(m):
        if dense:
            for a in range(m):
                acc = 0.0
                for k in range(n):
                    acc += rows[a, k] * H[c, k]
                L[a, c] = acc
        else:
            col = idx[c]
            for a in range(m):
                L[a, c] = rows[a, col]
    if not dense:
        for t in range(int(bias[0])):
            c = int(bias[1 + 3 * t])
            b = int(bias[2 + 3 * t])
            coefficient = bias[3 + 3 * t]
            for a in range(m):
                L[a, c] += coefficient * rows[a, b]
    for a in range(m):
        for c in range(a, m):
            v = 0.5 * (L[a, c] + L[c, a]) + 0.5 * (R[a, c] + R[c, a])
            S[a, c] = v
            S[c, a] = v
    return cholesky(S, m, L)


@njit(cache=True, error_model="numpy", inline="always")
def linear_update(
    x: np.ndarray,
    P: np.ndarray,
    m: int,
    idx: np.ndarray,
    bias: np.ndarray,
    H: np.ndarray,
    dense: bool,
    y: np.ndarray,
    R: np.ndarray,
    threshold: float,
    robust_threshold: float,
    L: np.ndarray,
    rows: np.ndarray,
    Kt: np.ndarray,
    A: np.ndarray,
    out_nis: np.ndarray,
    n: int,
    angles: np.ndarray,
) -> int:  # pragma: no cover - compiled
    """The linear update of ``x`` (n,), ``P`` (n, n) by an innovation ``y`` (m,), noise ``R``.

    ``H`` is a selection (``idx`` and the packed bias terms ``bias``; ``dense`` False) or
    dense (``H``; ``dense`` True),
    see the module docstring; the arrays of the other form are not read.  ``R`` (m, m) is
    scaled in place by the robust step.  Workspaces: ``L`` (m, m), ``rows`` and ``Kt`` (m, n),
    ``A`` (n, n); ``A[:m, :m]`` holds ``S`` and ``Kt[0, :m]`` is scratch for the NIS, so with
    ``m > n`` they need ``max(m, n)`` columns.  ``out_nis[0]`` gets the NIS (NaN when ``S``
    cannot be factored).  Returns ACCEPTED, REJECTED, NOT_POSITIVE_DEFINITE, NON_FINITE (the
    NIS is not finite) or ROLLED_BACK (the result failed the integrity check: a new mean or
    covariance entry not finite, a negative variance, or a 2x2 principal minor below zero);
    ``x`` and ``P`` change only on ACCEPTED.
    """
    out_nis[0] = math.nan
    _h_times(P, m, idx, bias, H, dense, n, rows)  # rows = H P
    if not _factor_innovation(rows, R, m, idx, bias, H, dense, n, A, L):  # S in A[:m, :m]
        return NOT_POSITIVE_DEFINITE
    # NIS = |L^-1 y|^2 (Kt[0] is scratch until the gain is formed)
    nis = 0.0
    for i in range(m):
        s = y[i]
        for k in range(i):
            s -= L[i, k] * Kt[0, k]
        s /= L[i, i]
        Kt[0, i] = s
        nis += s * s
    out_nis[0] = nis
    if not math.isfinite(nis):
        return NON_FINITE
    if nis >= threshold * threshold:
        return REJECTED
    if nis > robust_threshold * robust_threshold:  # the robust (Huber) step: inflate R
        scale = math.sqrt(nis) / robust_threshold
        for a in range(m):
            for c in range(m):
                R[a, c] *= scale
        if not _factor_innovation(rows, R, m, idx, bias, H, dense, n, A, L):
            return NOT_POSITIVE_DEFINITE
    # K' = S^-1 rows (m x n), by forward and back substitution on whole rows
    for i in range(m):
        for j in range(n):
            Kt[i, j] = rows[i, j]
        for k in range(i):
            lik = L[i, k]
            for j in range(n):
                Kt[i, j] -= lik * Kt[k, j]
        d = 1.0 / L[i, i]
        for j in range(n):
            Kt[i, j] *= d
    for i in range(m - 1, -1, -1):
        for k in range(i + 1, m):
            lki = L[k, i]
            for j in range(n):
                Kt[i, j] -= lki * Kt[k, j]
        d = 1.0 / L[i, i]
        for j in range(n):
            Kt[i, j] *= d
    # Joseph: (I - K H) P (I - K H)' + K R K' = P - K H P - P H' K' + K S K' = P + G K' + K G'
    # with G = K S / 2 - P H', for any K; G' (m x n) in place of rows = H P, S still in A[:m, :m]
    for a in range(m):
        for b in range(m):
            hs = 0.5 * A[a, b]
            for i in range(n):
                rows[a, i] -= hs * Kt[b, i]
    for a in range(m):
        for i in range(n):
            rows[a, i] = -rows[a, i]
    # the new P, its upper triangle, in A
    for i in range(n):
        for j in range(i, n):
            A[i, j] = P[i, j]
        for a in range(m):
            gi = rows[a, i]
            ki = Kt[a, i]
            for j in range(i, n):
                A[i, j] += gi * Kt[a, j] + ki * rows[a, j]
    # the integrity check, before anything is written: the new x[i] = x[i] + sum_k K[i, k] y[k]
    # and every entry of the new P finite, each variance not below zero and each 2x2 principal
    # minor not below zero (|P[i, j]| <= sqrt(P[i, i] P[j, j]): necessary for positive
    # semi-definiteness, at one multiply per entry where a Cholesky would cost n^3 / 6), both
    # with ROUNDING_TOLERANCE of the old variances allowed.  The new P is symmetric by
    # construction (its upper triangle is mirrored when written).
    for i in range(n):
        v = x[i]
        for k in range(m):
            v += Kt[k, i] * y[k]
        if not math.isfinite(v):
            return ROLLED_BACK
        slack = ROUNDING_TOLERANCE * abs(P[i, i])
        pii = A[i, i] + slack
        if not (pii >= 0.0 and pii < math.inf):
            return ROLLED_BACK
        for j in range(i + 1, n):
            pij = A[i, j]
            if not pij * pij <= pii * (A[j, j] + ROUNDING_TOLERANCE * abs(P[j, j])):
                return ROLLED_BACK  # also for a NaN or infinite entry
    for k in range(m):
        yk = y[k]
        for i in range(n):
            x[i] += Kt[k, i] * yk
    for a in angles:
        x[a] = _wrap(x[a])
    for i in range(n):
        for j in range(i, n):
            v = A[i, j]
            if abs(v) < SUBNORMAL_FLUSH:
                v = 0.0
            P[i, j] = v
            P[j, i] = v
    return ACCEPTED


@njit(cache=True, error_model="numpy", inline="always")
def _ekf_status(status: int) -> int:  # pragma: no cover - compiled
    """The EKF's codes: a result that is not finite is reported as NOT_POSITIVE_DEFINITE."""
    return NOT_POSITIVE_DEFINITE if status == NON_FINITE else status


@njit(cache=True, error_model="numpy")
def correct_inplace(
    x: np.ndarray,
    P: np.ndarray,
    packed: np.ndarray,
    threshold: float,
    idx: np.ndarray,
    R: np.ndarray,
    L: np.ndarray,
    rows: np.ndarray,
    K: np.ndarray,
    A: np.ndarray,
    y: np.ndarray,
    out_nis: np.ndarray,
) -> int:  # pragma: no cover - compiled
    """Fuse one packed measurement ``[m, indices, z, R]`` (see ``pack_measurement``) into the
    peer's 15-variable state.

    Workspaces: ``idx`` (15,) int64, ``R``, ``L``, ``rows``, ``K``, ``A`` (15, 15), ``y`` (15,).
    The squared Mahalanobis distance (NIS) is written to ``out_nis[0]``.  Returns ACCEPTED,
    REJECTED (NIS >= threshold^2), NOT_POSITIVE_DEFINITE (``S`` not positive definite, or a
    result that is not finite) or OUTSIDE_STATE (more than 15 rows, or an index of 15 or more:
    nothing is read); the state changes only on ACCEPTED.
    """
    m = int(packed[0])
    if m > _N or int(packed[m]) >= _N:  # the indices ascend: the last is the largest
        out_nis[0] = math.nan
        return OUTSIDE_STATE
    m = unpack_innovation_at(packed, x, idx, R, y, _PEER_ANGLES)
    status = linear_update(
        x, P, m, idx, _NO_BIAS, L, False, y, R, threshold, math.inf, L, rows, K, A, out_nis,
        _N, _PEER_ANGLES,
    )  # fmt: skip
    return _ekf_status(status)


@njit(cache=True, error_model="numpy")
def correct_layout_inplace(
    x: np.ndarray,
    P: np.ndarray,
    packed: np.ndarray,
    threshold: float,
    angles: np.ndarray,
    idx: np.ndarray,
    bias: np.ndarray,
    R: np.ndarray,
    L: np.ndarray,
    rows: np.ndarray,
    K: np.ndarray,
    A: np.ndarray,
    y: np.ndarray,
    out_nis: np.ndarray,
) -> int:  # pragma: no cover - compiled
    """:func:`correct_inplace` for a state of any layout: ``x`` (n,), ``P`` (n, n), the state
    indices of its angles in ``angles``; the workspaces are (n,) and (n, n).

    ``bias``: the measurement's bias terms packed ``[k, row, index, coefficient, ...]``
    (:meth:`~roboloc.core.measurement.Measurement.bias_terms`; the caller checks them, the
    kernel does not).
    """
    n = x.shape[0]
    m = direct_innovation(packed, x, idx, bias, R, y, angles)
    status = linear_update(
        x, P, m, idx, bias, L, False, y, R, threshold, math.inf, L, rows, K, A, out_nis, n,
        angles,
    )  # fmt: skip
    return _ekf_status(status)


@njit(cache=True, error_model="numpy")
def dense_correct_inplace(
    x: np.ndarray,
    P: np.ndarray,
    H: np.ndarray,
    y: np.ndarray,
    R: np.ndarray,
    threshold: float,
    robust_threshold: float,
    nis_out: np.ndarray,
    angles: np.ndarray,
) -> int:  # pragma: no cover - compiled
    """The update of ``x`` (n,), ``P`` (n, n) by a dense ``H`` (m, n), innovation ``y``, noise
    ``R`` (neither changed): :func:`linear_update`, with its own workspaces.

    Gated (NIS ``>= threshold^2``: REJECTED), robust (NIS above ``robust_threshold^2``: ``R``
    scaled by ``sqrt(NIS) / robust_threshold``, the Huber step of
    :func:`roboloc.core.models.huber_noise_scale`).  Returns ACCEPTED, REJECTED, or
    NOT_POSITIVE_DEFINITE (``S`` not positive definite, or a result that is not finite).
    """
    m, n = H.shape
    w = max(m, n)  # S lives in A[:m, :m] and Kt[0, :m] is scratch
    Rw = np.empty((m, m))
    for a in range(m):
        for c in range(m):
            Rw[a, c] = R[a, c]
    L = np.empty((m, m))
    rows = np.empty((m, n))
    Kt = np.empty((m, w))
    A = np.empty((w, w))
    no_rows = np.empty(0, dtype=np.int64)
    status = linear_update(
        x, P, m, no_rows, _NO_BIAS, H, True, y, Rw, threshold, robust_threshold, L, rows, Kt, A,
        nis_out, n, angles,
    )  # fmt: skip
    return _ekf_status(status)
