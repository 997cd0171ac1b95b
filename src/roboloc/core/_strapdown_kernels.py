"""Compiled (numba, cached) steps of the IMU-driven error-state EKF, in place, allocation-free.

The same steps as :mod:`roboloc.core.strapdown` (a test checks that both agree):

* :func:`predict` -- the nominal step of the state and its rotation ``R`` and ``P = F P F' +
  dt diag(q)``, with ``F`` the error transition, exploiting that ``F`` differs from the identity
  only in the rows of the position, orientation, velocity and angular velocity;
* :func:`take_input` -- an IMU sample overwrites the angular velocity (unless the gyro is fused
  as a measurement) and the linear acceleration, with their rows of ``P``;
* :func:`inject` -- after a correction, the rotation error the update left in the orientation
  entries moves into ``R`` and is reset to zero (with the reset's first-order Jacobian).

``at`` (8,) holds the start index of the position, orientation, velocity, angular velocity,
linear acceleration, angular acceleration, gyro bias and accelerometer bias blocks (-1:
absent), as :attr:`roboloc.core.strapdown.StrapdownIndex.packed`.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from roboloc.core._kernels import (
    ACCEPTED,
    NON_FINITE,
    NOT_POSITIVE_DEFINITE,
    OUTSIDE_STATE,
    SUBNORMAL_FLUSH,
    correct_layout_inplace,
)
from roboloc.core._update_kernels import direct_innovation, linear_update

__all__ = [
    "ANGLE_ROWS",
    "correct_rows",
    "inject",
    "predict",
    "predict_plan",
    "rpy_into",
    "take_input",
]

#: :func:`correct_rows` did nothing: the measurement has orientation rows
ANGLE_ROWS = 5

_SMALL = 1e-8
_NO_ANGLES = np.zeros(0, dtype=np.int64)
#: the state size of the issue's layout (the peer's 15 variables and the driving IMU's 6
#: biases): the update's body is compiled for it with the size a constant (its loops unroll,
#: as the peer's 15-variable kernel's), any other size takes the general body
_BIASED_SIZE = 21


@njit(cache=True, error_model="numpy", inline="always")
def _exp_jr(p0: float, p1: float, p2: float, E: np.ndarray, J: np.ndarray) -> None:
    """``E = Exp(phi)`` and ``J = J_r(phi)`` (3, 3) of the rotation vector ``phi``."""
    a2 = p0 * p0 + p1 * p1 + p2 * p2
    angle = math.sqrt(a2)
    if angle < 1e-5:
        s = 1.0 - a2 / 6.0
        c = 0.5 - a2 / 24.0
        d = 1.0 / 6.0 - a2 / 120.0
    else:
        s = math.sin(angle) / angle
        c = (1.0 - math.cos(angle)) / a2
        d = (angle - math.sin(angle)) / (a2 * angle)
    K00, K01, K02 = 0.0, -p2, p1
    K10, K11, K12 = p2, 0.0, -p0
    K20, K21, K22 = -p1, p0, 0.0
    # K @ K
    Q00 = -(p1 * p1 + p2 * p2)
    Q11 = -(p0 * p0 + p2 * p2)
    Q22 = -(p0 * p0 + p1 * p1)
    Q01 = p0 * p1
    Q02 = p0 * p2
    Q12 = p1 * p2
    E[0, 0] = 1.0 + s * K00 + c * Q00
    E[0, 1] = s * K01 + c * Q01
    E[0, 2] = s * K02 + c * Q02
    E[1, 0] = s * K10 + c * Q01
    E[1, 1] = 1.0 + s * K11 + c * Q11
    E[1, 2] = s * K12 + c * Q12
    E[2, 0] = s * K20 + c * Q02
    E[2, 1] = s * K21 + c * Q12
    E[2, 2] = 1.0 + s * K22 + c * Q22
    J[0, 0] = 1.0 - c * K00 + d * Q00
    J[0, 1] = -c * K01 + d * Q01
    J[0, 2] = -c * K02 + d * Q02
    J[1, 0] = -c * K10 + d * Q01
    J[1, 1] = 1.0 - c * K11 + d * Q11
    J[1, 2] = -c * K12 + d * Q12
    J[2, 0] = -c * K20 + d * Q02
    J[2, 1] = -c * K21 + d * Q12
    J[2, 2] = 1.0 - c * K22 + d * Q22


@njit(cache=True, error_model="numpy")
def rpy_into(R: np.ndarray, x: np.ndarray, at: int) -> None:  # pragma: no cover - compiled
    """The Z-Y-X Euler angles of ``R`` into ``x[at : at + 3]`` (roll 0 at pitch +-90)."""
    cp = math.hypot(R[0, 0], R[1, 0])
    x[at + 1] = math.atan2(-R[2, 0], cp)
    if cp < 1e-12:
        x[at] = 0.0
        x[at + 2] = math.atan2(-R[0, 1], R[1, 1])
    else:
        x[at] = math.atan2(R[2, 1], R[2, 2])
        x[at + 2] = math.atan2(R[1, 0], R[0, 0])


@njit(cache=True, error_model="numpy", inline="always")
def _renormalize(R: np.ndarray, T: np.ndarray) -> None:
    """``R = R (3 I - R' R) / 2``: one step back onto the rotations."""
    for i in range(3):
        for j in range(3):
            s = 0.0
            for k in range(3):
                s += R[k, i] * R[k, j]
            T[i, j] = (3.0 if i == j else 0.0) - s
    for i in range(3):
        r0, r1, r2 = R[i, 0], R[i, 1], R[i, 2]
        for j in range(3):
            R[i, j] = 0.5 * (r0 * T[0, j] + r1 * T[1, j] + r2 * T[2, j])


@njit(cache=True, error_model="numpy", inline="always")
def _mm(A: np.ndarray, B: np.ndarray, out: np.ndarray, scale: float) -> None:
    """``out = scale A B`` (3, 3)."""
    for i in range(3):
        for j in range(3):
            out[i, j] = scale * (A[i, 0] * B[0, j] + A[i, 1] * B[1, j] + A[i, 2] * B[2, j])


@njit(cache=True, error_model="numpy", inline="always")
def _mtm(A: np.ndarray, B: np.ndarray, out: np.ndarray, scale: float) -> None:
    """``out = scale A' B`` (3, 3)."""
    for i in range(3):
        for j in range(3):
            out[i, j] = scale * (A[0, i] * B[0, j] + A[1, i] * B[1, j] + A[2, i] * B[2, j])


@njit(cache=True, error_model="numpy", inline="always")
def _skew(v0: float, v1: float, v2: float, out: np.ndarray) -> None:
    out[0, 0] = 0.0
    out[0, 1] = -v2
    out[0, 2] = v1
    out[1, 0] = v2
    out[1, 1] = 0.0
    out[1, 2] = -v0
    out[2, 0] = -v1
    out[2, 1] = v0
    out[2, 2] = 0.0


@njit(cache=True, error_model="numpy", inline="always")
def _put(F: np.ndarray, r: int, c: int, B: np.ndarray) -> None:
    for i in range(3):
        for j in range(3):
            F[r + i, c + j] = B[i, j]


def predict_plan(at: np.ndarray, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
    """The ``plan`` of :func:`predict`: ``at`` (8,), the count and indices of ``rows``, the
    count and indices of ``cols`` (int64)."""
    return np.concatenate((at, [rows.shape[0]], rows, [cols.shape[0]], cols)).astype(np.int64)


@njit(cache=True, error_model="numpy")
def predict(
    x: np.ndarray,
    P: np.ndarray,
    R: np.ndarray,
    dt: float,
    gravity: float,
    plan: np.ndarray,
    q: np.ndarray,
    hold: np.ndarray,
    ws: np.ndarray,
) -> None:  # pragma: no cover - compiled
    """Advance ``x`` (n,), its rotation ``R`` (3, 3) and the error covariance ``P`` (n, n) by
    ``dt`` (:func:`roboloc.core.strapdown.transition` and ``P = F P F' + dt diag(q)``).

    ``plan`` (see :func:`predict_plan`): the blocks ``at`` (8,), then the indices of the rows
    of ``F`` that differ from the identity (the position, orientation, velocity and
    angular-velocity blocks) and of the columns those rows can reach (the blocks of the
    position to the angular acceleration), each preceded by its count.  ``hold`` (7,): the
    time since the sample the state holds, then the slopes of its rate and its specific force
    (the input's first-order hold; zeros: held as it is).  ``ws`` (3, k, k) with
    ``k >= max(n, 24)`` is scratch: ``ws[0]`` holds ``F`` (only ``rows`` x ``cols`` is
    written), ``ws[1]`` the rows ``rows`` of ``F P``, ``ws[2]`` 3x3 blocks.
    """
    if x.shape[0] == _BIASED_SIZE:
        _predict(x, P, R, dt, gravity, plan, q, hold, ws, _BIASED_SIZE)
    else:
        _predict(x, P, R, dt, gravity, plan, q, hold, ws, x.shape[0])


@njit(cache=True, error_model="numpy", inline="always")
def _predict(x: np.ndarray, P: np.ndarray, R: np.ndarray, dt: float, gravity: float,
             plan: np.ndarray, q: np.ndarray, hold: np.ndarray, ws: np.ndarray,
             n: int) -> None:  # fmt: skip  # pragma: no cover - compiled
    """The body of :func:`predict` for a state of ``n`` variables (a constant where inlined
    with one, so its loops unroll)."""
    at = plan[0:8]
    n_rows = plan[8]
    rows = plan[9 : 9 + n_rows]
    cols = plan[10 + n_rows : 10 + n_rows + plan[9 + n_rows]]
    p0, o0, v0, w0, a0, l0 = at[0], at[1], at[2], at[3], at[4], at[5]
    F = ws[0]
    FP = ws[1]
    s3 = ws[2]
    E = s3[0:3, 0:3]
    Jr = s3[0:3, 3:6]
    Phi = s3[0:3, 6:9]
    Fx = s3[0:3, 9:12]
    Gb = s3[0:3, 12:15]
    T1 = s3[0:3, 15:18]
    T2 = s3[3:6, 0:3]
    B = s3[3:6, 3:6]
    Wx = s3[3:6, 6:9]
    Tn = s3[3:6, 9:12]
    h = 0.5 * dt * dt
    k_v = 0.5 * dt
    k_p = dt * dt / 6.0
    # the input at the middle of the step, extrapolated from the held sample by its slopes
    mid = hold[0] + 0.5 * dt
    wx = x[w0] + hold[1] * mid
    wy = x[w0 + 1] + hold[2] * mid
    wz = x[w0 + 2] + hold[3] * mid
    if l0 >= 0:
        wx += 0.5 * dt * x[l0]
        wy += 0.5 * dt * x[l0 + 1]
        wz += 0.5 * dt * x[l0 + 2]
    f0, f1, f2 = wx * dt, wy * dt, wz * dt  # phi
    _exp_jr(f0, f1, f2, E, Jr)
    _skew(f0, f1, f2, Phi)
    gb0 = -gravity * R[2, 0]
    gb1 = -gravity * R[2, 1]
    gb2 = -gravity * R[2, 2]
    _skew(gb0, gb1, gb2, Gb)
    a_0 = x[a0] + hold[4] * mid
    a_1 = x[a0 + 1] + hold[5] * mid
    a_2 = x[a0 + 2] + hold[6] * mid
    s0, s1, s2 = a_0 - gb0, a_1 - gb1, a_2 - gb2  # the specific force f
    _skew(s0, s1, s2, Fx)
    t0 = f1 * s2 - f2 * s1  # phi x f
    t1 = f2 * s0 - f0 * s2
    t2 = f0 * s1 - f1 * s0
    y0 = x[v0] * dt + a_0 * h + k_p * t0  # the body-frame displacement
    y1 = x[v0 + 1] * dt + a_1 * h + k_p * t1
    y2 = x[v0 + 2] * dt + a_2 * h + k_p * t2
    u0 = x[v0] + a_0 * dt + k_v * t0  # the velocity before the turn
    u1 = x[v0 + 1] + a_1 * dt + k_v * t1
    u2 = x[v0 + 2] + a_2 * dt + k_v * t2
    for i in range(rows.shape[0]):
        for j in range(cols.shape[0]):
            F[rows[i], cols[j]] = 0.0
    for i in range(3):
        F[p0 + i, p0 + i] = 1.0
        F[w0 + i, w0 + i] = 1.0
    # position rows
    _skew(y0, y1, y2, T1)
    _mm(R, T1, B, -1.0)  # -R [y]x
    _mm(Phi, Gb, T1, 1.0)
    _mm(R, T1, T2, -k_p)  # -k_p R Phi Gb
    for i in range(3):
        for j in range(3):
            F[p0 + i, o0 + j] = B[i, j] + T2[i, j]
            F[p0 + i, v0 + j] = R[i, j] * dt
    _mm(R, Phi, T2, k_p)
    for i in range(3):
        for j in range(3):
            F[p0 + i, a0 + j] = R[i, j] * h + T2[i, j]
    _mm(R, Fx, B, -k_p * dt)
    _put(F, p0, w0, B)
    if l0 >= 0:
        _mm(R, Fx, B, -k_p * h)
        _put(F, p0, l0, B)
    # orientation rows
    for i in range(3):
        for j in range(3):
            F[o0 + i, o0 + j] = E[j, i]
            F[o0 + i, w0 + j] = Jr[i, j] * dt
            if l0 >= 0:
                F[o0 + i, l0 + j] = Jr[i, j] * h
    # velocity rows
    _mm(Phi, Gb, T1, 1.0)
    _mtm(E, T1, B, -k_v)
    _put(F, v0, o0, B)
    _mtm(E, Phi, B, k_v)
    for i in range(3):
        for j in range(3):
            F[v0 + i, v0 + j] = E[j, i]
            F[v0 + i, a0 + j] = E[j, i] * dt + B[i, j]
    _skew(u0, u1, u2, Wx)
    for i in range(3):  # T1 = [u]x Jr'
        for j in range(3):
            T1[i, j] = Wx[i, 0] * Jr[j, 0] + Wx[i, 1] * Jr[j, 1] + Wx[i, 2] * Jr[j, 2]
    _mtm(E, T1, Tn, 1.0)  # E' [u]x Jr'
    _mtm(E, Fx, T2, -k_v)
    for i in range(3):
        for j in range(3):
            d = Tn[i, j] + T2[i, j]  # d v' / d phi
            F[v0 + i, w0 + j] = d * dt
            if l0 >= 0:
                F[v0 + i, l0 + j] = d * h
                F[w0 + i, l0 + j] = dt if i == j else 0.0
    # P = F P F': F is the identity outside ``rows``, so only their rows and columns change
    ns = rows.shape[0]
    for r in range(ns):  # FP[r] = (F P)[rows[r]], row by row, skipping F's zeros
        i = rows[r]
        for j in range(n):
            FP[r, j] = 0.0
        for c in range(cols.shape[0]):
            k = cols[c]
            f = F[i, k]
            if f != 0.0:
                for j in range(n):
                    FP[r, j] += f * P[k, j]
    for r in range(ns):  # final outside the rows x rows block
        i = rows[r]
        for j in range(n):
            P[i, j] = FP[r, j]
            P[j, i] = FP[r, j]
    for r in range(ns):  # the block (F P F')[rows, rows]: its upper half, mirrored
        i = rows[r]
        for c2 in range(r, ns):
            j = rows[c2]
            acc = 0.0
            for c in range(cols.shape[0]):
                k = cols[c]
                acc += FP[r, k] * F[j, k]
            P[i, j] = acc
            P[j, i] = acc
    for i in range(n):
        P[i, i] += dt * q[i]
    for r in range(ns):  # subnormals flushed in the rows (and columns) that changed
        i = rows[r]
        for j in range(n):
            if abs(P[i, j]) < SUBNORMAL_FLUSH:
                P[i, j] = 0.0
                P[j, i] = 0.0
    # the nominal state
    for i in range(3):
        x[p0 + i] += R[i, 0] * y0 + R[i, 1] * y1 + R[i, 2] * y2
        x[v0 + i] = E[0, i] * u0 + E[1, i] * u1 + E[2, i] * u2
    if l0 >= 0:
        for i in range(3):
            x[w0 + i] += dt * x[l0 + i]
    for i in range(3):
        r0, r1, r2 = R[i, 0], R[i, 1], R[i, 2]
        for j in range(3):
            R[i, j] = r0 * E[0, j] + r1 * E[1, j] + r2 * E[2, j]
    _renormalize(R, T1)
    rpy_into(R, x, o0)


@njit(cache=True, error_model="numpy")
def take_input(
    x: np.ndarray,
    P: np.ndarray,
    R: np.ndarray,
    sample: np.ndarray,
    at: np.ndarray,
    gravity: float,
    rate: bool,
    ws: np.ndarray,
    hold: np.ndarray,
    gap: float,
) -> None:  # pragma: no cover - compiled
    """Write an IMU sample into ``x`` and ``P`` (see the module docstring), and the slopes of
    the input since the last sample into ``hold``.

    ``sample`` (7, 3) is :attr:`roboloc.core.strapdown.ImuSample.packed`: the gyro, the
    accelerometer, their variances and the rows of ``R_base_imu``.  With ``rate`` the angular
    velocity becomes ``R_bi (gyro - b_g)``; always, the linear acceleration becomes
    ``R_bi (accel - b_a) + R' g_world``.  Their rows and columns of ``P`` become
    ``H P H' + N`` (``H`` the rows of :func:`roboloc.core.strapdown.input_rows`, ``N`` the
    sample's noise turned into the body axes).  ``ws`` (12, n) is scratch (``H``, ``H P``).

    ``hold`` (13,): :func:`predict`'s ``hold`` (7,), then the last sample's raw gyro and
    accelerometer.  With ``gap > 0`` (the seconds since that sample) the slopes become
    ``R_bi (sample - last) / gap`` (the rate's zero unless ``rate``: a fused gyro is not an
    input), else zero; then this sample becomes the last.
    """
    n = x.shape[0]
    Rbi0 = sample[4:7]
    for i in range(3):
        sw = 0.0
        sa = 0.0
        if gap > 0.0:
            for k in range(3):
                sw += Rbi0[i, k] * (sample[0, k] - hold[7 + k])
                sa += Rbi0[i, k] * (sample[1, k] - hold[10 + k])
            sw /= gap
            sa /= gap
        hold[1 + i] = sw if rate else 0.0
        hold[4 + i] = sa
    for k in range(3):
        hold[7 + k] = sample[0, k]
        hold[10 + k] = sample[1, k]
    o0, w0, a0, bg0, ba0 = at[1], at[3], at[4], at[6], at[7]
    Rbi = sample[4:7]
    H = ws[0:6]
    HP = ws[6:12]
    gb0 = -gravity * R[2, 0]
    gb1 = -gravity * R[2, 1]
    gb2 = -gravity * R[2, 2]
    for i in range(6):
        for j in range(n):
            H[i, j] = 0.0
    for i in range(3):
        sw = 0.0
        sa = 0.0
        for k in range(3):
            bg = x[bg0 + k] if bg0 >= 0 else 0.0
            ba = x[ba0 + k] if ba0 >= 0 else 0.0
            sw += Rbi[i, k] * (sample[0, k] - bg)
            sa += Rbi[i, k] * (sample[1, k] - ba)
            if bg0 >= 0:
                H[i, bg0 + k] = -Rbi[i, k]
            if ba0 >= 0:
                H[3 + i, ba0 + k] = -Rbi[i, k]
        if rate:
            x[w0 + i] = sw
        x[a0 + i] = sa + (gb0 if i == 0 else (gb1 if i == 1 else gb2))
    # [g_body]x on the rotation error
    H[3, o0 + 1] = -gb2
    H[3, o0 + 2] = gb1
    H[4, o0] = gb2
    H[4, o0 + 2] = -gb0
    H[5, o0] = -gb1
    H[5, o0 + 1] = gb0
    first = 0 if rate else 3
    # H is non-zero only on the orientation and the bias columns: HP = H P over those
    for r in range(first, 6):
        for j in range(n):
            HP[r, j] = 0.0
        for start in (o0, bg0, ba0):
            if start >= 0:
                for k in range(start, start + 3):
                    h = H[r, k]
                    if h != 0.0:
                        for j in range(n):
                            HP[r, j] += h * P[k, j]
    for r in range(first, 6):
        i = w0 + r if r < 3 else a0 + r - 3
        for j in range(n):
            P[i, j] = HP[r, j]
            P[j, i] = HP[r, j]
    for r in range(first, 6):
        i = w0 + r if r < 3 else a0 + r - 3
        for c2 in range(first, 6):
            j = w0 + c2 if c2 < 3 else a0 + c2 - 3
            acc = 0.0
            for start in (o0, bg0, ba0):
                if start >= 0:
                    for k in range(start, start + 3):
                        acc += HP[r, k] * H[c2, k]
            P[i, j] = acc
    for r in range(first, 6):  # exactly symmetric
        i = w0 + r if r < 3 else a0 + r - 3
        for c2 in range(r + 1, 6):
            j = w0 + c2 if c2 < 3 else a0 + c2 - 3
            mean = 0.5 * (P[i, j] + P[j, i])
            P[i, j] = mean
            P[j, i] = mean
    for i in range(3):
        for j in range(3):
            sg = 0.0
            sa = 0.0
            for k in range(3):
                sg += Rbi[i, k] * sample[2, k] * Rbi[j, k]
                sa += Rbi[i, k] * sample[3, k] * Rbi[j, k]
            if rate:
                P[w0 + i, w0 + j] += sg
            P[a0 + i, a0 + j] += sa


@njit(cache=True, error_model="numpy")
def inject(
    x: np.ndarray, P: np.ndarray, R: np.ndarray, o0: int, before: np.ndarray, ws: np.ndarray
) -> None:  # pragma: no cover - compiled
    """Move the rotation error ``x[o0:o0+3] - before`` into ``R``, write ``R``'s Euler angles
    back, and apply the reset ``G = I - [dtheta / 2]x`` to ``P``'s orientation rows and
    columns.  ``ws`` (3, n), ``n >= 6``, is scratch."""
    n = x.shape[0]
    d0 = x[o0] - before[0]
    d1 = x[o0 + 1] - before[1]
    d2 = x[o0 + 2] - before[2]
    if d0 == 0.0 and d1 == 0.0 and d2 == 0.0:
        for i in range(3):
            x[o0 + i] = before[i]
        return
    E = ws[0:3, 0:3]  # scratch until the reset's rows overwrite it
    J = ws[0:3, 3:6]
    _exp_jr(d0, d1, d2, E, J)
    for i in range(3):
        r0, r1, r2 = R[i, 0], R[i, 1], R[i, 2]
        for j in range(3):
            R[i, j] = r0 * E[0, j] + r1 * E[1, j] + r2 * E[2, j]
    _renormalize(R, J)
    rpy_into(R, x, o0)
    # G = I - [d/2]x
    g01, g02, g12 = 0.5 * d2, -0.5 * d1, 0.5 * d0
    for j in range(n):
        a, b, c = P[o0, j], P[o0 + 1, j], P[o0 + 2, j]
        ws[0, j] = a + g01 * b + g02 * c
        ws[1, j] = -g01 * a + b + g12 * c
        ws[2, j] = -g02 * a - g12 * b + c
    for j in range(n):
        P[o0, j] = ws[0, j]
        P[o0 + 1, j] = ws[1, j]
        P[o0 + 2, j] = ws[2, j]
    for i in range(n):
        a, b, c = P[i, o0], P[i, o0 + 1], P[i, o0 + 2]
        P[i, o0] = a + g01 * b + g02 * c
        P[i, o0 + 1] = -g01 * a + b + g12 * c
        P[i, o0 + 2] = -g02 * a - g12 * b + c
    for k in range(3):  # G P G' is symmetric: make the changed rows and columns exactly so
        i = o0 + k
        for j in range(n):
            v = 0.5 * (P[i, j] + P[j, i])
            P[i, j] = v
            P[j, i] = v


@njit(cache=True, error_model="numpy")
def correct_rows(
    x: np.ndarray,
    P: np.ndarray,
    R: np.ndarray,
    packed: np.ndarray,
    threshold: float,
    o0: int,
    orientation_rows: bool,
    bias: np.ndarray,
    mats: np.ndarray,
    vecs: np.ndarray,
    idx: np.ndarray,
) -> int:  # pragma: no cover - compiled
    """A direct measurement of state rows (each plus its bias state, ``bias``): the one linear
    update (no angle wrapping: the orientation rows are the rotation error's), then
    :func:`inject`.  Returns the update's status, OUTSIDE_STATE for an index beyond the state,
    or ANGLE_ROWS (nothing done) for a measurement with orientation rows unless
    ``orientation_rows`` (its orientation values already turned into the rotation error).

    Scratch: ``mats`` (5, n, n) (the update's ``R``, ``L``, ``H P``, ``K``, ``A``), ``vecs``
    (6, n) (the innovation, the angles before the update, the reset's rows, and the NIS in
    ``vecs[5, 0]``), ``idx`` (n,) int64."""
    n = x.shape[0]
    before = vecs[1]
    nis = vecs[5]
    nis[0] = math.nan
    m = int(packed[0])
    if packed[m] >= n:
        return OUTSIDE_STATE
    if not orientation_rows:
        for r in range(m):
            i = int(packed[1 + r])
            if o0 <= i < o0 + 3:
                return ANGLE_ROWS
    for i in range(3):
        before[i] = x[o0 + i]
    if n == _BIASED_SIZE:
        m = direct_innovation(packed, x, idx, bias, mats[0], vecs[0], _NO_ANGLES)
        status = linear_update(
            x, P, m, idx, bias, mats[1], False, vecs[0], mats[0], threshold, math.inf, mats[1],
            mats[2], mats[3], mats[4], nis, _BIASED_SIZE, _NO_ANGLES,
        )  # fmt: skip
        if status == NON_FINITE:  # as the EKF reports it
            status = NOT_POSITIVE_DEFINITE
    else:
        status = correct_layout_inplace(
            x, P, packed, threshold, _NO_ANGLES, idx, bias, mats[0], mats[1], mats[2], mats[3],
            mats[4], vecs[0], nis,
        )  # fmt: skip
    if status == ACCEPTED:
        inject(x, P, R, o0, before, vecs[2:5])
    return status
