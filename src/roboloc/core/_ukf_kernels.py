"""Compiled (numba, cached) kernels of the unscented Kalman filter, in place, allocation-free.

Notation: ``n = 15`` state variables, ``c = alpha^2 (n + kappa)`` (``= n + lambda``), sigma points
``x +- sqrt(c) L[:, j]`` with ``P = L L'``, the weight ``w = 1 / (2 c)`` of each of the ``2n`` outer
points and ``Wm0 = 1 - 2n w``, ``Wc0 = Wm0 + 1 - alpha^2 + beta`` of the central one.

Everything is computed from *deviations from the central sigma point* ``d_i = f(x_i) - f(x)``,
never from absolute sigma points.  With the peer's default ``alpha = 0.001`` the central weight is
about ``-1e6``; summing absolute values with such weights cancels away most significant digits and
makes the predicted covariance indefinite (the peer's NaN).  With deviations the same sums are
exact algebraic rearrangements that need no large weight:

* mean: ``x' = f(x) + s`` with ``s = w sum_i d_i`` (``sum_i Wm_i d_i``, since ``d_0 = 0``);
* covariance: ``P' = w sum_i d_i d_i' + (beta - alpha^2) s s' + dt Q``, a sum of positive
  semidefinite terms for ``beta >= alpha^2`` (the default ``beta = 2``);
* angles: ``d_i`` is computed as ``delta_i + g(x_i) - g(x)`` where ``f(x) = x + g(x)`` before
  wrapping, so an angle deviation never jumps by ``2 pi``; the mean of roll, pitch and yaw is the
  circular mean ``atan2(sum W sin d, sum W cos d)`` of the deviations, with
  ``sum W cos d = 1 - w sum 2 sin^2(d / 2)`` (no cancellation).  The covariance uses the linear
  mean ``s`` of the deviations, which differs from the circular one only at third order in the
  spread and keeps the sum above positive semidefinite by construction.

The kernels take their scratch arrays packed into a few arrays (see :data:`MATS`, :data:`VECS`),
because each array argument costs a noticeable fraction of a microsecond to pass into numba.
Workspaces are sized from ``n``: ``mats`` (MATS, n, n), ``Dt`` (1, n, 2n), ``vecs`` (VECS, n).
Each public kernel inlines its body for the constant ``n = 15`` (loop bounds known to the
compiler, which unrolls and vectorises them: no bias states cost nothing) and once for any ``n``
(the prediction in the same function; the correction in a function of its own, because a second
inlined copy of the larger update body slows the first).
Every kernel computes into scratch arrays and writes ``x`` and ``P`` only when the result is
finite, so a failure leaves the caller's state as it was.  The Cholesky factor of ``P`` is kept
with a copy of the ``P`` it factors; a step refactors only when ``P`` was changed from outside.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from roboloc.core._kernels import (
    ANGLE_VARIANCE_CAP,
    _increment_trig,
    _symmetrize_and_flush,
    _trig,
    cap_angle_variances,
    cap_angle_variances_at,
    increment,
)
from roboloc.core._motion_kernels import omni_increment
from roboloc.core._update_kernels import (
    _PEER_ANGLES,
    ACCEPTED,
    NON_FINITE,
    NOT_POSITIVE_DEFINITE,
    REJECTED,
    ROLLED_BACK,
    _wrap,
    cholesky,
    direct_innovation,
    linear_update,
)

__all__ = [
    "ACCEPTED",
    "ACCEPTED_NEEDS_REPAIR",
    "ANGLE_VARIANCE_CAP",
    "INNOVATION",
    "MATS",
    "NEEDS_REPAIR",
    "NON_FINITE",
    "NOT_POSITIVE_DEFINITE",
    "REJECTED",
    "ROLLED_BACK",
    "VECS",
    "cholesky",
    "correct_inplace",
    "correct_layout_inplace",
    "increment",
    "predict_inplace",
    "predict_layout_inplace",
]

# The update's codes (ACCEPTED: predict done, correct fused; REJECTED: correct only, NIS >=
# threshold^2; NOT_POSITIVE_DEFINITE: correct only, S not positive definite; NON_FINITE: the
# result was not finite) are those of roboloc.core._update_kernels; the state is untouched in
# all but ACCEPTED and ACCEPTED_NEEDS_REPAIR.
NEEDS_REPAIR = 4  # P could not be factored on entry; nothing done
ACCEPTED_NEEDS_REPAIR = 5  # done, but the new P could not be factored


_M = 15  # the motion variables: the motion model moves x[:15]; bias states keep their value

#: Number of (n, n) scratch matrices: L, Pf (the matrix L factors), Pn, R, S, Ls, Bt.
MATS = 7
_L, _PF, _PN, _R, _S, _LS, _BT = range(MATS)
#: Number of (n,) scratch vectors: g0, sig, gi, sx, xn, y, v, trig, out.
VECS = 9
_G0, _SIG, _GI, _SX, _XN, _Y, _V, _TRIG, _OUT = range(VECS)
#: the row of ``vecs`` that holds a direct update's innovation (its first m entries) after it
INNOVATION = _Y


@njit(cache=True, error_model="numpy", inline="always")
def _ensure_factor(
    P: np.ndarray, L: np.ndarray, Pf: np.ndarray, n: int
) -> bool:  # pragma: no cover - compiled
    """Make ``L`` the factor of ``P`` (``Pf`` is the matrix ``L`` currently factors)."""
    same = True
    for i in range(n):
        for j in range(n):
            if P[i, j] != Pf[i, j]:
                same = False
                break
        if not same:
            break
    if same:
        return True
    if not cholesky(P, n, L):
        Pf[0, 0] = math.nan  # never equal: the next step tries again
        return False
    for i in range(n):
        for j in range(n):
            Pf[i, j] = P[i, j]
    return True


@njit(cache=True, error_model="numpy", inline="always")
def _commit(
    x: np.ndarray,
    P: np.ndarray,
    xn: np.ndarray,
    Pn: np.ndarray,
    L: np.ndarray,
    Pf: np.ndarray,
    n: int,
) -> int:  # pragma: no cover - compiled
    """Write ``xn, Pn`` into ``x, P`` if finite; refactor. Returns a status code."""
    for i in range(n):
        if not math.isfinite(xn[i]):
            return NON_FINITE
        for j in range(n):
            if not math.isfinite(Pn[i, j]):
                return NON_FINITE
    for i in range(n):
        x[i] = xn[i]
        for j in range(n):
            P[i, j] = Pn[i, j]
    return _refactor(P, L, Pf, n)


@njit(cache=True, error_model="numpy", inline="always")
def _refactor(
    P: np.ndarray, L: np.ndarray, Pf: np.ndarray, n: int
) -> int:  # pragma: no cover - compiled
    """Factor the new ``P`` into ``L`` (and copy it into ``Pf``): ACCEPTED, or
    ACCEPTED_NEEDS_REPAIR when it cannot be factored."""
    if cholesky(P, n, L):
        for i in range(n):
            for j in range(n):
                Pf[i, j] = P[i, j]
        return ACCEPTED
    Pf[0, 0] = math.nan
    return ACCEPTED_NEEDS_REPAIR


@njit(cache=True, error_model="numpy", inline="always")
def _circular_offset(d: np.ndarray, w: float, count: int) -> float:  # pragma: no cover
    """Circular weighted mean of the ``count`` angle deviations ``d`` (the central one is 0)."""
    s = 0.0
    c = 0.0
    for k in range(count):
        a = d[k]
        s += math.sin(a)
        h = math.sin(0.5 * a)
        c += 2.0 * h * h
    return math.atan2(w * s, 1.0 - w * c)


@njit(cache=True, error_model="numpy", inline="always")
def _weighted_sum(d: np.ndarray, w: float, count: int) -> float:  # pragma: no cover - compiled
    acc = 0.0
    for k in range(count):
        acc += d[k]
    return w * acc


#: The peer's layout for the dynamic process noise: 6 pose variables, the twist at 6..11.
_PEER_SPANS = np.array([6, 6, 12], dtype=np.int64)


@njit(cache=True, error_model="numpy", inline="always")
def _sigma_covariance(
    x: np.ndarray,
    D: np.ndarray,
    sx: np.ndarray,
    Q: np.ndarray,
    dt: float,
    dynamic_noise: bool,
    w: float,
    beta_term: float,
    Pn: np.ndarray,
    n: int,
    spans: np.ndarray,
) -> None:  # pragma: no cover - compiled
    """``Pn = w sum_k d_k d_k' + (beta - alpha^2) s s' + dt Q`` (upper triangle, mirrored);
    with ``dynamic_noise`` the pose block of ``Q`` (the first ``spans[0]`` variables) is scaled
    by the squared twist ``x[spans[1]:spans[2]]``, as robot_localization does."""
    n_sigma = 2 * n
    noise_scale = 1.0
    if dynamic_noise:
        noise_scale = 0.0
        for i in range(spans[1], spans[2]):
            noise_scale += x[i] * x[i]
    n_pose = spans[0]
    for i in range(n):
        for j in range(i, n):
            q = Q[i, j] * dt
            if dynamic_noise and i < n_pose and j < n_pose:
                q *= noise_scale
            acc = 0.0
            for k in range(n_sigma):
                acc += D[i, k] * D[j, k]
            Pn[i, j] = w * acc + beta_term * sx[i] * sx[j] + q
            Pn[j, i] = Pn[i, j]


@njit(cache=True, error_model="numpy", inline="always")
def _predict(
    x: np.ndarray,
    P: np.ndarray,
    dt: float,
    Q: np.ndarray,
    dynamic_noise: bool,
    gamma: float,
    w: float,
    beta_term: float,
    mats: np.ndarray,
    Dt: np.ndarray,
    vecs: np.ndarray,
    n: int,
) -> int:  # pragma: no cover - compiled
    """:func:`predict_inplace` for a state of ``n`` variables."""
    n_sigma = 2 * n
    L = mats[_L]
    Pf = mats[_PF]
    Pn = mats[_PN]
    D = Dt[0]  # D[i, k]: state variable i of the deviation of sigma point k
    g0 = vecs[_G0]
    sig = vecs[_SIG]
    gi = vecs[_GI]
    sx = vecs[_SX]
    xn = vecs[_XN]
    t0 = vecs[_TRIG]
    ti = vecs[_Y]
    vecs[_OUT, 0] = 0.0
    if not _ensure_factor(P, L, Pf, n):
        return NEEDS_REPAIR
    _trig(x, t0)
    _increment_trig(x, t0, dt, g0)  # g0[:15]; a bias state's increment is 0
    for j in range(n):
        for h in range(2):
            sign = gamma if h == 0 else -gamma
            k = 2 * j + h
            if j >= _M:  # L is lower triangular: the point differs from x in bias states only,
                for i in range(n):  # which the motion model does not read: gi = g0 exactly
                    D[i, k] = sign * L[i, j]
                continue
            for i in range(_M):
                sig[i] = x[i] + sign * L[i, j]
            if j < 6:
                _trig(sig, ti)
                _increment_trig(sig, ti, dt, gi)
            else:  # L is lower triangular: these sigma points share the angles of x
                _increment_trig(sig, t0, dt, gi)
            for i in range(_M):
                D[i, k] = sign * L[i, j] + (gi[i] - g0[i])
            for i in range(_M, n):
                D[i, k] = sign * L[i, j]
    for i in range(_M):
        sx[i] = _weighted_sum(D[i], w, n_sigma)
        xn[i] = x[i] + g0[i] + sx[i]
    for i in range(_M, n):  # a bias state: sx is 0, its +- deviations cancel exactly
        sx[i] = _weighted_sum(D[i], w, n_sigma)
        xn[i] = x[i] + sx[i]
    for a in range(3, 6):
        xn[a] = _wrap(x[a] + g0[a] + _circular_offset(D[a], w, n_sigma))
    _sigma_covariance(x, D, sx, Q, dt, dynamic_noise, w, beta_term, Pn, n, _PEER_SPANS)
    vecs[_OUT, 0] += cap_angle_variances(Pn, n)
    _symmetrize_and_flush(Pn)
    return _commit(x, P, xn, Pn, L, Pf, n)


@njit(cache=True, error_model="numpy")
def predict_inplace(
    x: np.ndarray,
    P: np.ndarray,
    dt: float,
    Q: np.ndarray,
    dynamic_noise: bool,
    gamma: float,
    w: float,
    beta_term: float,
    mats: np.ndarray,
    Dt: np.ndarray,
    vecs: np.ndarray,
) -> int:  # pragma: no cover - compiled
    """Unscented prediction of ``x, P`` (n >= 15) over ``dt`` through the motion model, + ``dt Q``.

    ``Q`` (n, n) is the noise per second over all n variables: the motion noise on the 15x15
    block, each bias state's random-walk variance on its diagonal entry.  ``gamma = sqrt(c)``,
    ``w = 1 / (2c)``, ``beta_term = beta - alpha^2``.  Workspaces: ``mats`` (MATS, n, n), ``Dt``
    (1, n, 2n), ``vecs`` (VECS, n); ``vecs[OUT, 0]`` returns the number of angle variances capped
    at :data:`ANGLE_VARIANCE_CAP`.  Returns ACCEPTED, ACCEPTED_NEEDS_REPAIR, NON_FINITE or
    NEEDS_REPAIR.
    """
    if x.shape[0] == _M:  # a constant size: the compiler unrolls the 15-variable loops
        return _predict(x, P, dt, Q, dynamic_noise, gamma, w, beta_term, mats, Dt, vecs, _M)
    return _predict(x, P, dt, Q, dynamic_noise, gamma, w, beta_term, mats, Dt, vecs, x.shape[0])


@njit(cache=True, error_model="numpy", inline="always")
def _correct(
    x: np.ndarray,
    P: np.ndarray,
    packed: np.ndarray,
    threshold: float,
    mats: np.ndarray,
    vecs: np.ndarray,
    idx: np.ndarray,
    bias: np.ndarray,
    n: int,
    angles: np.ndarray,
) -> int:  # pragma: no cover - compiled
    """:func:`correct_inplace` for a state of ``n`` variables with ``angles`` wrapped: the
    linear update of :mod:`roboloc.core._update_kernels`, then the factor of the new ``P``."""
    L = mats[_L]
    Pf = mats[_PF]
    R = mats[_R]
    rows = idx[0]
    y = vecs[_Y]
    if not _ensure_factor(P, L, Pf, n):
        vecs[_OUT, 0] = math.nan
        return NEEDS_REPAIR
    m = direct_innovation(packed, x, rows, bias, R, y, angles)
    status = linear_update(
        x, P, m, rows, bias, L, False, y, R, threshold, math.inf, mats[_LS], mats[_BT],
        mats[_S], mats[_PN], vecs[_OUT], n, angles,
    )  # fmt: skip
    if status != ACCEPTED:
        return status
    return _refactor(P, L, Pf, n)


@njit(cache=True, error_model="numpy")
def correct_inplace(
    x: np.ndarray,
    P: np.ndarray,
    packed: np.ndarray,
    threshold: float,
    mats: np.ndarray,
    vecs: np.ndarray,
    idx: np.ndarray,
    bias: np.ndarray,
) -> int:  # pragma: no cover - compiled
    """Unscented update with one packed measurement ``[m, indices, z, R]`` of state variables.

    ``idx`` (1, n) int64: scratch for the measured indices.  ``bias``: the measurement's bias
    terms packed ``[k, row, index, coefficient, ...]``
    (:meth:`~roboloc.core.measurement.Measurement.bias_terms`; the caller checks them, the
    kernel does not): row ``a`` reads ``x[i_a]`` plus ``coefficient * x[index]`` for each of
    its terms.

    The measurement function selects state variables (plus their bias states), so it is linear,
    and the unscented transform of a linear function is exact: the symmetric sigma points
    ``x +- gamma L[:, j]`` give the predicted measurement ``H x`` (also as a circular mean: the
    angle deviations cancel in pairs), ``Pzz = H P H'`` and ``Pxz = P H'``.  The kernel takes
    these closed forms instead of summing 2n sigma points to the same values with more rounding:
    it is the EKF's linear update (:func:`roboloc.core._update_kernels.linear_update`, Joseph
    form), after which the cached factor of ``P`` is renewed.
    The squared Mahalanobis distance goes to ``vecs[OUT, 0]``.  Returns ACCEPTED,
    ACCEPTED_NEEDS_REPAIR, REJECTED (NIS >= threshold^2), NOT_POSITIVE_DEFINITE, NON_FINITE,
    ROLLED_BACK (the result failed the update's integrity check) or NEEDS_REPAIR; in all but
    the first two the state is untouched.
    """
    if x.shape[0] == _M:  # a constant size: the compiler unrolls the 15-variable loops
        return _correct(x, P, packed, threshold, mats, vecs, idx, bias, _M, _PEER_ANGLES)
    # any other size in a function of its own: a second inlined copy here would slow the first
    return correct_layout_inplace(x, P, packed, threshold, mats, vecs, idx, bias, _PEER_ANGLES)


@njit(cache=True, error_model="numpy")
def correct_layout_inplace(
    x: np.ndarray,
    P: np.ndarray,
    packed: np.ndarray,
    threshold: float,
    mats: np.ndarray,
    vecs: np.ndarray,
    idx: np.ndarray,
    bias: np.ndarray,
    angles: np.ndarray,
) -> int:  # pragma: no cover - compiled
    """:func:`correct_inplace` for a state of any layout, its angles at the indices ``angles``."""
    return _correct(x, P, packed, threshold, mats, vecs, idx, bias, x.shape[0], angles)


@njit(cache=True, error_model="numpy", inline="always")
def _layout_increment(
    x: np.ndarray, dt: float, at: np.ndarray, emb: np.ndarray, out: np.ndarray
) -> None:  # pragma: no cover - compiled
    """``out = g(x)`` for a state of a layout (``at``: its motion variables among the 18; bias
    states do not move): the 18-variable model on the embedded state."""
    s = emb[0]
    g = emb[1]
    for i in range(s.shape[0]):
        s[i] = 0.0
    m = at.shape[0]
    for i in range(m):
        s[at[i]] = x[i]
    omni_increment(s, dt, g)
    for i in range(m):
        out[i] = g[at[i]]
    for i in range(m, x.shape[0]):
        out[i] = 0.0


@njit(cache=True, error_model="numpy")
def predict_layout_inplace(
    x: np.ndarray,
    P: np.ndarray,
    dt: float,
    Q: np.ndarray,
    dynamic_noise: bool,
    gamma: float,
    w: float,
    beta_term: float,
    mats: np.ndarray,
    Dt: np.ndarray,
    vecs: np.ndarray,
    at: np.ndarray,
    angles: np.ndarray,
    spans: np.ndarray,
    emb: np.ndarray,
) -> int:  # pragma: no cover - compiled
    """:func:`predict_inplace` over any layout of the omnidirectional model.

    ``at``, ``angles`` and ``spans`` describe the layout as in
    :mod:`roboloc.core._motion_kernels`; ``emb`` (2, 18) is scratch for the embedded state and
    its increment.  Deviations from the central point, circular means of the angles and the
    commit-if-finite rule are those of :func:`predict_inplace`.
    """
    n = x.shape[0]
    m = at.shape[0]
    n_sigma = 2 * n
    L = mats[_L]
    Pf = mats[_PF]
    Pn = mats[_PN]
    D = Dt[0]
    g0 = vecs[_G0]
    sig = vecs[_SIG]
    gi = vecs[_GI]
    sx = vecs[_SX]
    xn = vecs[_XN]
    vecs[_OUT, 0] = 0.0
    if not _ensure_factor(P, L, Pf, n):
        return NEEDS_REPAIR
    _layout_increment(x, dt, at, emb, g0)
    for j in range(n):
        for h in range(2):
            sign = gamma if h == 0 else -gamma
            k = 2 * j + h
            if j >= m:  # L is lower triangular: the point differs from x in bias states only
                for i in range(n):
                    D[i, k] = sign * L[i, j]
                continue
            for i in range(n):
                sig[i] = x[i] + sign * L[i, j]
            _layout_increment(sig, dt, at, emb, gi)
            for i in range(n):
                D[i, k] = sign * L[i, j] + (gi[i] - g0[i])
    for i in range(n):
        sx[i] = _weighted_sum(D[i], w, n_sigma)
        xn[i] = x[i] + g0[i] + sx[i]
    for a in angles:
        xn[a] = _wrap(x[a] + g0[a] + _circular_offset(D[a], w, n_sigma))
    _sigma_covariance(x, D, sx, Q, dt, dynamic_noise, w, beta_term, Pn, n, spans)
    vecs[_OUT, 0] += cap_angle_variances_at(Pn, angles)
    _symmetrize_and_flush(Pn)
    return _commit(x, P, xn, Pn, L, Pf, n)
