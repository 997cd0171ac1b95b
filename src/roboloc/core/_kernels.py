"""Compiled (numba, cached) predict kernels of the EKF, in place, allocation-free.

Every kernel writes into arrays its caller owns: the filter keeps the workspaces, so the
per-measurement path allocates nothing.  The prediction exploits the fixed sparsity of the
peer's transition Jacobian.  The update (:func:`correct_inplace`, :func:`correct_layout_inplace`,
:func:`dense_correct_inplace`) is the one linear update of :mod:`roboloc.core._update_kernels`,
re-exported here.

Each function is also callable uncompiled through ``.py_func``; the tests check that the two
agree and that both match a textbook dense implementation.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from roboloc.core._update_kernels import (
    _PEER_ANGLES,
    ACCEPTED,
    NON_FINITE,
    NOT_POSITIVE_DEFINITE,
    OUTSIDE_STATE,
    REJECTED,
    ROLLED_BACK,
    SUBNORMAL_FLUSH,
    _wrap,
    cholesky,
    correct_inplace,
    correct_layout_inplace,
    dense_correct_inplace,
)

__all__ = [
    "ACCEPTED",
    "ANGLE_VARIANCE_CAP",
    "NON_FINITE",
    "NOT_POSITIVE_DEFINITE",
    "OUTSIDE_STATE",
    "REJECTED",
    "ROLLED_BACK",
    "SUBNORMAL_FLUSH",
    "cap_angle_variances",
    "cap_angle_variances_at",
    "cholesky",
    "correct_inplace",
    "correct_layout_inplace",
    "dense_correct_inplace",
    "predict_inplace",
    "predict_motion_inplace",
]

#: Largest variance kept for roll, pitch and yaw (rad^2): a standard deviation of pi already
#: means "no idea" (and, in the UKF, beyond it sigma points would wrap around the circle).
ANGLE_VARIANCE_CAP = math.pi * math.pi

_N = 15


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
def _cap_angles(P: np.ndarray, n: int, angles: np.ndarray) -> int:  # pragma: no cover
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


@njit(cache=True, error_model="numpy", inline="always")
def cap_angle_variances(P: np.ndarray, n: int) -> int:  # pragma: no cover - compiled
    """Scale the row and column of roll, pitch and yaw down to :data:`ANGLE_VARIANCE_CAP`.

    ``P`` (at least n x n) is changed by a congruence ``D P D`` with ``D`` diagonal, so it stays
    positive semidefinite and keeps its correlations.  Returns how many variances were capped.
    Without it an angle no sensor observes gains variance without bound, and so (through the
    motion model) does every position it moves.
    """
    return _cap_angles(P, n, _PEER_ANGLES)


@njit(cache=True, error_model="numpy", inline="always")
def cap_angle_variances_at(P: np.ndarray, angles: np.ndarray) -> int:  # pragma: no cover
    """:func:`cap_angle_variances` for the angles at the state indices ``angles``."""
    return _cap_angles(P, P.shape[0], angles)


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
