"""Compiled (numba, cached) predict and correct kernels of the EKF, in place, allocation-free.

Every kernel writes into arrays its caller owns: the filter keeps the workspaces, so the
per-measurement path allocates nothing.  The kernels exploit the structure of the problem:

* the measurement matrix H is a selection of state rows, so ``H P H'`` is ``P[idx][:, idx]`` and
  ``P H'`` is ``P[:, idx]``; no H is ever formed;
* the innovation covariance (at most 15x15) is factored with an in-kernel Cholesky;
* the covariance update is the Joseph form ``(I - K H) P (I - K H)' + K R K'``, evaluated as
  ``A - (A[:, idx] - K R) K'`` with ``A = P - K P[idx, :]``.

Each function is also callable uncompiled through ``.py_func``; the tests check that the two
agree and that both match a textbook dense implementation.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = [
    "ACCEPTED",
    "ANGLE_VARIANCE_CAP",
    "NOT_POSITIVE_DEFINITE",
    "REJECTED",
    "SUBNORMAL_FLUSH",
    "cap_angle_variances",
    "cap_angle_variances_at",
    "correct_inplace",
    "correct_layout_inplace",
    "dense_correct_inplace",
    "predict_inplace",
    "predict_motion_inplace",
]

ACCEPTED = 0
REJECTED = 1
NOT_POSITIVE_DEFINITE = 2

# Covariance entries smaller than this are set to zero: they would decay into subnormal floats
# (below 2.2e-308) when a state is never observed, and arithmetic on subnormals is 2-17x slower.
SUBNORMAL_FLUSH = 1e-280

#: Largest variance kept for roll, pitch and yaw (rad^2): a standard deviation of pi already
#: means "no idea" (and, in the UKF, beyond it sigma points would wrap around the circle).
ANGLE_VARIANCE_CAP = math.pi * math.pi

_TWO_PI = 2.0 * math.pi
_N = 15


@njit(cache=True, error_model="numpy")
def _wrap(angle: float) -> float:  # pragma: no cover - compiled
    while angle > math.pi:
        angle -= _TWO_PI
    while angle < -math.pi:
        angle += _TWO_PI
    return angle


@njit(cache=True, error_model="numpy")
def _symmetrize_and_flush(P: np.ndarray) -> None:  # pragma: no cover - compiled
    n = P.shape[0]
    for i in range(n):
        for j in range(i, n):
            v = 0.5 * (P[i, j] + P[j, i])
            if abs(v) < SUBNORMAL_FLUSH:
                v = 0.0
            P[i, j] = v
            P[j, i] = v


@njit(cache=True, error_model="numpy", inline="always")
def cap_angle_variances(P: np.ndarray, n: int) -> int:  # pragma: no cover - compiled
    """Scale the row and column of roll, pitch and yaw down to :data:`ANGLE_VARIANCE_CAP`.

    ``P`` (at least n x n) is changed by a congruence ``D P D`` with ``D`` diagonal, so it stays
    positive semidefinite and keeps its correlations.  Returns how many variances were capped.
    Without it an angle no sensor observes gains variance without bound, and so (through the
    motion model) does every position it moves.
    """
    count = 0
    for a in range(3, 6):
        v = P[a, a]
        if v > ANGLE_VARIANCE_CAP:
            f = math.sqrt(ANGLE_VARIANCE_CAP / v)
            for j in range(n):
                P[a, j] *= f
                P[j, a] *= f
            P[a, a] = ANGLE_VARIANCE_CAP
            count += 1
    return count


@njit(cache=True, error_model="numpy", inline="always")
def cap_angle_variances_at(P: np.ndarray, angles: np.ndarray) -> int:  # pragma: no cover
    """:func:`cap_angle_variances` for the angles at the state indices ``angles``."""
    n = P.shape[0]
    count = 0
    for a in angles:
        v = P[a, a]
        if v > ANGLE_VARIANCE_CAP:
            f = math.sqrt(ANGLE_VARIANCE_CAP / v)
            for j in range(n):
                P[a, j] *= f
                P[j, a] *= f
            P[a, a] = ANGLE_VARIANCE_CAP
            count += 1
    return count


@njit(cache=True, error_model="numpy")
def _trig(s: np.ndarray, t: np.ndarray) -> None:  # pragma: no cover - compiled
    """cos and sin of roll, pitch, yaw of ``s``, then tan(pitch) and 1/cos(pitch), into ``t``."""
    t[0] = math.cos(s[3])
    t[1] = math.sin(s[3])
    t[2] = math.cos(s[4])
    t[3] = math.sin(s[4])
    t[4] = math.cos(s[5])
    t[5] = math.sin(s[5])
    t[6] = t[3] / t[2]
    t[7] = 1.0 / t[2]


@njit(cache=True, error_model="numpy")
def _increment_trig(
    s: np.ndarray, t: np.ndarray, dt: float, out: np.ndarray
) -> None:  # pragma: no cover - compiled
    """:func:`increment` with the trigonometry of ``s``'s angles given in ``t`` (see _trig)."""
    cr = t[0]
    sr = t[1]
    cp = t[2]
    sp = t[3]
    cy = t[4]
    sy = t[5]
    tp = t[6]
    cpi = t[7]
    half_dt2 = 0.5 * dt * dt
    dx = s[6] * dt + s[12] * half_dt2
    dy = s[7] * dt + s[13] * half_dt2
    dz = s[8] * dt + s[14] * half_dt2
    wr = s[9]
    wp = s[10]
    wy = s[11]
    out[0] = cy * cp * dx + (cy * sp * sr - sy * cr) * dy + (cy * sp * cr + sy * sr) * dz
    out[1] = sy * cp * dx + (sy * sp * sr + cy * cr) * dy + (sy * sp * cr - cy * sr) * dz
    out[2] = -sp * dx + cp * sr * dy + cp * cr * dz
    out[3] = (wr + sr * tp * wp + cr * tp * wy) * dt
    out[4] = (cr * wp - sr * wy) * dt
    out[5] = (sr * cpi * wp + cr * cpi * wy) * dt
    out[6] = s[12] * dt
    out[7] = s[13] * dt
    out[8] = s[14] * dt
    for i in range(9, _N):
        out[i] = 0.0


@njit(cache=True, error_model="numpy")
def increment(s: np.ndarray, dt: float, out: np.ndarray) -> None:  # pragma: no cover - compiled
    """``out = g(s)``: the motion model's change of state ``s`` over ``dt``, angles unwrapped.

    The motion model is ``transition(s, dt) = wrap(s + g(s))`` (:mod:`roboloc.core.motion`); the
    tests check this kernel against that reference and against the EKF's kernel.
    """
    t = np.empty(8)
    _trig(s, t)
    _increment_trig(s, t, dt, out)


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


# Columns that can be non-zero in each row of the transition Jacobian (padded with -1).
_J_PATTERN = np.array(
    [
        [0, 3, 4, 5, 6, 7, 8, 12, 13, 14],
        [1, 3, 4, 5, 6, 7, 8, 12, 13, 14],
        [2, 3, 4, 5, 6, 7, 8, 12, 13, 14],
        [3, 4, 9, 10, 11, -1, -1, -1, -1, -1],
        [3, 4, 10, 11, -1, -1, -1, -1, -1, -1],
        [3, 4, 5, 10, 11, -1, -1, -1, -1, -1],
        [6, 12, -1, -1, -1, -1, -1, -1, -1, -1],
        [7, 13, -1, -1, -1, -1, -1, -1, -1, -1],
        [8, 14, -1, -1, -1, -1, -1, -1, -1, -1],
        [9, -1, -1, -1, -1, -1, -1, -1, -1, -1],
        [10, -1, -1, -1, -1, -1, -1, -1, -1, -1],
        [11, -1, -1, -1, -1, -1, -1, -1, -1, -1],
        [12, -1, -1, -1, -1, -1, -1, -1, -1, -1],
        [13, -1, -1, -1, -1, -1, -1, -1, -1, -1],
        [14, -1, -1, -1, -1, -1, -1, -1, -1, -1],
    ],
    dtype=np.int64,
)


@njit(cache=True, error_model="numpy")
def _sparse_rows_times(J: np.ndarray, M: np.ndarray, out: np.ndarray) -> None:  # pragma: no cover
    """``out = J @ M`` for J with the sparsity of :data:`_J_PATTERN`."""
    for i in range(_N):
        for j in range(_N):
            out[i, j] = 0.0
        for c in range(_J_PATTERN.shape[1]):
            k = _J_PATTERN[i, c]
            if k < 0:
                break
            jik = J[i, k]
            for j in range(_N):
                out[i, j] += jik * M[k, j]


@njit(cache=True, error_model="numpy", inline="always")
def predict_motion_inplace(
    x: np.ndarray,
    P: np.ndarray,
    dt: float,
    Q: np.ndarray,
    dynamic_noise: bool,
    J: np.ndarray,
    work: np.ndarray,
) -> None:  # pragma: no cover - compiled
    """:func:`predict_inplace` without the angle-variance cap, for a caller that extends ``P``
    (bias states) and caps the whole matrix afterwards."""
    roll = x[3]
    pitch = x[4]
    yaw = x[5]
    cr = math.cos(roll)
    sr = math.sin(roll)
    cp = math.cos(pitch)
    sp = math.sin(pitch)
    cy = math.cos(yaw)
    sy = math.sin(yaw)
    tp = sp / cp
    cpi = 1.0 / cp
    half_dt2 = 0.5 * dt * dt

    # rotation body -> world
    r00 = cy * cp
    r01 = cy * sp * sr - sy * cr
    r02 = cy * sp * cr + sy * sr
    r10 = sy * cp
    r11 = sy * sp * sr + cy * cr
    r12 = sy * sp * cr - cy * sr
    r20 = -sp
    r21 = cp * sr
    r22 = cp * cr

    vx = x[6]
    vy = x[7]
    vz = x[8]
    wr = x[9]
    wp = x[10]
    wy = x[11]
    ax = x[12]
    ay = x[13]
    az = x[14]
    dx = vx * dt + ax * half_dt2
    dy = vy * dt + ay * half_dt2
    dz = vz * dt + az * half_dt2

    # Jacobian: only the entries of _J_PATTERN are written; the caller's J is zero elsewhere
    for i in range(_N):
        J[i, i] = 1.0
    J[0, 6] = r00 * dt
    J[0, 7] = r01 * dt
    J[0, 8] = r02 * dt
    J[1, 6] = r10 * dt
    J[1, 7] = r11 * dt
    J[1, 8] = r12 * dt
    J[2, 6] = r20 * dt
    J[2, 7] = r21 * dt
    J[2, 8] = r22 * dt
    J[0, 12] = r00 * half_dt2
    J[0, 13] = r01 * half_dt2
    J[0, 14] = r02 * half_dt2
    J[1, 12] = r10 * half_dt2
    J[1, 13] = r11 * half_dt2
    J[1, 14] = r12 * half_dt2
    J[2, 12] = r20 * half_dt2
    J[2, 13] = r21 * half_dt2
    J[2, 14] = r22 * half_dt2
    J[3, 9] = dt
    J[3, 10] = sr * tp * dt
    J[3, 11] = cr * tp * dt
    J[4, 10] = cr * dt
    J[4, 11] = -sr * dt
    J[5, 10] = sr * cpi * dt
    J[5, 11] = cr * cpi * dt
    J[6, 12] = dt
    J[7, 13] = dt
    J[8, 14] = dt
    # d position / d (roll, pitch, yaw)
    J[0, 3] = (cy * sp * cr + sy * sr) * dy + (-cy * sp * sr + sy * cr) * dz
    J[1, 3] = (sy * sp * cr - cy * sr) * dy + (-sy * sp * sr - cy * cr) * dz
    J[2, 3] = cp * cr * dy - cp * sr * dz
    J[0, 4] = -cy * sp * dx + cy * cp * sr * dy + cy * cp * cr * dz
    J[1, 4] = -sy * sp * dx + sy * cp * sr * dy + sy * cp * cr * dz
    J[2, 4] = -cp * dx - sp * sr * dy - sp * cr * dz
    J[0, 5] = -sy * cp * dx + (-sy * sp * sr - cy * cr) * dy + (-sy * sp * cr + cy * sr) * dz
    J[1, 5] = r00 * dx + r01 * dy + r02 * dz
    # d orientation / d (roll, pitch)
    sec2 = cpi * cpi
    J[3, 3] = 1.0 + (cr * tp * wp - sr * tp * wy) * dt
    J[3, 4] = (sr * wp + cr * wy) * sec2 * dt
    J[4, 3] = (-sr * wp - cr * wy) * dt
    J[5, 3] = (cr * wp - sr * wy) * cpi * dt
    J[5, 4] = (sr * wp + cr * wy) * sp * sec2 * dt

    # state: x += g(x), the one motion model the UKF uses too; work rows 0 and 1 as scratch
    inc = work[0]
    trig = work[1]
    trig[0] = cr
    trig[1] = sr
    trig[2] = cp
    trig[3] = sp
    trig[4] = cy
    trig[5] = sy
    trig[6] = tp
    trig[7] = cpi
    _increment_trig(x, trig, dt, inc)
    for i in range(9):
        x[i] += inc[i]
    x[3] = _wrap(x[3])
    x[4] = _wrap(x[4])
    x[5] = _wrap(x[5])

    # P = J P J' + dt Q, using the fixed sparsity of J, row operations over contiguous memory:
    # work = J P;  P = J work'  (P and the result are symmetric)
    _sparse_rows_times(J, P, work)
    for i in range(_N):
        for j in range(i + 1, _N):
            t = work[i, j]
            work[i, j] = work[j, i]
            work[j, i] = t
    _sparse_rows_times(J, work, P)
    noise_scale = 1.0
    if dynamic_noise:
        noise_scale = vx * vx + vy * vy + vz * vz + wr * wr + wp * wp + wy * wy
    for i in range(_N):
        for j in range(_N):
            q = Q[i, j] * dt
            if dynamic_noise and i < 6 and j < 6:
                q *= noise_scale
            P[i, j] += q
    _symmetrize_and_flush(P)


@njit(cache=True, error_model="numpy")
def predict_inplace(
    x: np.ndarray,
    P: np.ndarray,
    dt: float,
    Q: np.ndarray,
    dynamic_noise: bool,
    J: np.ndarray,
    work: np.ndarray,
) -> None:  # pragma: no cover - compiled
    """Advance ``x`` and ``P`` by ``dt`` seconds: ``x = f(x)``, ``P = J P J' + dt Q``.

    ``J`` and ``work`` are 15x15 workspaces; ``J`` must be zero outside :data:`_J_PATTERN`
    (allocate it with zeros and let only this kernel write it).  With ``dynamic_noise`` the pose
    block of ``Q`` is scaled by the squared norm of the twist, as robot_localization does.

    Roll, pitch and yaw variances are then capped (:func:`cap_angle_variances`).
    """
    predict_motion_inplace(x, P, dt, Q, dynamic_noise, J, work)
    cap_angle_variances(P, _N)


@njit(cache=True, error_model="numpy", inline="always")
def _is_angle(i: int, angles: np.ndarray) -> bool:  # pragma: no cover - compiled
    for a in angles:  # noqa: SIM110 - a plain loop compiles to the fastest code
        if a == i:
            return True
    return False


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


_PEER_ANGLES = np.array([3, 4, 5], dtype=np.int64)


@njit(cache=True, error_model="numpy")
def unpack_innovation(
    packed: np.ndarray, x: np.ndarray, idx: np.ndarray, R: np.ndarray, y: np.ndarray
) -> int:  # pragma: no cover - compiled
    """:func:`unpack_innovation_at` for the peer's state (roll, pitch, yaw at 3, 4, 5)."""
    return unpack_innovation_at(packed, x, idx, R, y, _PEER_ANGLES)


@njit(cache=True, error_model="numpy", inline="always")
def _correct(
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
    n: int,
    angles: np.ndarray,
) -> int:  # pragma: no cover - compiled
    """:func:`correct_inplace` for a state of ``n`` variables with ``angles`` wrapped."""
    m = unpack_innovation_at(packed, x, idx, R, y, angles)
    # rows = P[idx, :]
    for k in range(m):
        for j in range(n):
            rows[k, j] = P[idx[k], j]
    # S = P[idx][:, idx] + R, factored in place: S = L L'
    for a in range(m):
        for b in range(m):
            L[a, b] = 0.5 * (rows[a, idx[b]] + rows[b, idx[a]]) + 0.5 * (R[a, b] + R[b, a])
    if not cholesky(L, m, L):
        out_nis[0] = math.nan
        return NOT_POSITIVE_DEFINITE
    # NIS = |L^-1 y|^2
    nis = 0.0
    for i in range(m):
        s = y[i]
        for k in range(i):
            s -= L[i, k] * A[0, k]
        s /= L[i, i]
        A[0, i] = s  # scratch
        nis += s * s
    out_nis[0] = nis
    if nis >= threshold * threshold:
        return REJECTED
    # K' = S^-1 rows (m x 15), by forward and back substitution on whole rows
    Kt = K  # K is used as its transpose: Kt[k, :] is column k of the gain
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
    # state
    for k in range(m):
        yk = y[k]
        for i in range(n):
            x[i] += Kt[k, i] * yk
    for a in angles:
        x[a] = _wrap(x[a])
    # A = P - K rows
    for i in range(n):
        for j in range(n):
            A[i, j] = P[i, j]
        for k in range(m):
            kik = Kt[k, i]
            for j in range(n):
                A[i, j] -= kik * rows[k, j]
    # C = A[:, idx] - K R, stored transposed in rows: rows[k, i] = C[i, k]
    for k in range(m):
        for i in range(n):
            rows[k, i] = A[i, idx[k]]
        for b in range(m):
            rbk = R[b, k]
            for i in range(n):
                rows[k, i] -= Kt[b, i] * rbk
    # P = A - C K', symmetric: the upper triangle is computed and mirrored
    for i in range(n):
        for j in range(i, n):
            P[i, j] = A[i, j]
        for k in range(m):
            cik = rows[k, i]
            for j in range(i, n):
                P[i, j] -= cik * Kt[k, j]
    for i in range(n):
        for j in range(i, n):
            v = P[i, j]
            if abs(v) < SUBNORMAL_FLUSH:
                v = 0.0
            P[i, j] = v
            P[j, i] = v
    return ACCEPTED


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
    """Fuse one packed measurement ``[m, indices, z, R]`` (see ``pack_measurement``).

    Workspaces: ``idx`` (15,) int64, ``R``, ``L``, ``rows``, ``K``, ``A`` (15, 15), ``y`` (15,).
    The squared Mahalanobis distance (NIS) is written to ``out_nis[0]``.  Returns ACCEPTED,
    REJECTED (NIS >= threshold^2; state untouched) or NOT_POSITIVE_DEFINITE (state untouched).
    """
    return _correct(x, P, packed, threshold, idx, R, L, rows, K, A, y, out_nis, _N, _PEER_ANGLES)


@njit(cache=True, error_model="numpy")
def correct_layout_inplace(
    x: np.ndarray,
    P: np.ndarray,
    packed: np.ndarray,
    threshold: float,
    angles: np.ndarray,
    idx: np.ndarray,
    R: np.ndarray,
    L: np.ndarray,
    rows: np.ndarray,
    K: np.ndarray,
    A: np.ndarray,
    y: np.ndarray,
    out_nis: np.ndarray,
) -> int:  # pragma: no cover - compiled
    """:func:`correct_inplace` for a state of any layout: ``x`` (n,), ``P`` (n, n), the state
    indices of its angles in ``angles``; the workspaces are (n,) and (n, n)."""
    n = x.shape[0]
    return _correct(x, P, packed, threshold, idx, R, L, rows, K, A, y, out_nis, n, angles)


@njit(cache=True, error_model="numpy")
def _lower_solve(L: np.ndarray, m: int, b: np.ndarray) -> None:  # pragma: no cover - compiled
    """``b <- L^-1 b`` for the leading ``m x m`` lower-triangular block of ``L``."""
    for a in range(m):
        t = b[a]
        for c in range(a):
            t -= L[a, c] * b[c]
        b[a] = t / L[a, a]


@njit(cache=True, error_model="numpy")
def _matmul(A: np.ndarray, B: np.ndarray) -> np.ndarray:  # pragma: no cover - compiled
    """``A @ B`` by plain loops (any layout, so ``X.T`` views work; small matrices)."""
    p, q = A.shape
    r = B.shape[1]
    out = np.empty((p, r))
    for i in range(p):
        for j in range(r):
            acc = 0.0
            for k in range(q):
                acc += A[i, k] * B[k, j]
            out[i, j] = acc
    return out


@njit(cache=True, error_model="numpy")
def _innovation_factor(
    H: np.ndarray, PHt: np.ndarray, R: np.ndarray, scale: float, L: np.ndarray
) -> bool:  # pragma: no cover - compiled
    """``L``: the Cholesky factor of ``S = H P H' + scale R`` (symmetrised), from ``PHt = P H'``."""
    m = H.shape[0]
    S = _matmul(H, PHt)
    for a in range(m):
        for b in range(a, m):
            v = 0.5 * (S[a, b] + S[b, a]) + 0.5 * scale * (R[a, b] + R[b, a])
            S[a, b] = v
            S[b, a] = v
    return cholesky(S, m, L)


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
    """Dense EKF update of ``x`` (n,), ``P`` (n, n) by ``H`` (m, n), innovation ``y``, noise ``R``.

    Gated (NIS ``>= threshold^2``: REJECTED), robust (NIS above ``robust_threshold^2``: ``R``
    scaled by ``sqrt(NIS) / robust_threshold``, the Huber step of
    :func:`roboloc.core.models.huber_noise_scale`), Joseph form
    ``P = (I - K H) P (I - K H)' + K R K'``, the ``angles`` (state indices) wrapped, ``P``
    symmetrised and flushed.  ``nis_out[0]`` gets the NIS (NaN when ``S`` cannot be
    factored).  Returns ACCEPTED, REJECTED, or NOT_POSITIVE_DEFINITE (``S`` not positive
    definite, or a result that is not finite); ``x`` and ``P`` change only on ACCEPTED.
    """
    m, n = H.shape
    nis_out[0] = math.nan
    PHt = _matmul(P, H.T)
    L = np.empty((m, m))
    if not _innovation_factor(H, PHt, R, 1.0, L):
        return NOT_POSITIVE_DEFINITE
    v = y.copy()
    _lower_solve(L, m, v)
    nis = 0.0
    for a in range(m):
        nis += v[a] * v[a]
    nis_out[0] = nis
    if not math.isfinite(nis):
        return NOT_POSITIVE_DEFINITE
    if nis >= threshold * threshold:
        return REJECTED
    scale = 1.0
    if nis > robust_threshold * robust_threshold:  # the robust update: inflate R
        scale = math.sqrt(nis) / robust_threshold
        if not _innovation_factor(H, PHt, R, scale, L):
            return NOT_POSITIVE_DEFINITE
    # K = P H' S^-1, row by row: K[i] = L'^-1 L^-1 PHt[i]
    K = np.empty((n, m))
    row = np.empty(m)
    for i in range(n):
        for a in range(m):
            row[a] = PHt[i, a]
        _lower_solve(L, m, row)
        for a in range(m - 1, -1, -1):  # back substitution with L'
            t = row[a]
            for c in range(a + 1, m):
                t -= L[c, a] * row[c]
            row[a] = t / L[a, a]
        for a in range(m):
            K[i, a] = row[a]
    xn = x + _matmul(K, y.reshape((m, 1)))[:, 0]
    for a in angles:
        xn[a] = _wrap(xn[a])
    A = -_matmul(K, H)  # I - K H
    for i in range(n):
        A[i, i] += 1.0
    Pn = _matmul(_matmul(A, P), A.T) + scale * _matmul(_matmul(K, R), K.T)
    if not (np.all(np.isfinite(xn)) and np.all(np.isfinite(Pn))):
        return NOT_POSITIVE_DEFINITE
    _symmetrize_and_flush(Pn)
    x[:] = xn
    P[:, :] = Pn
    return ACCEPTED
