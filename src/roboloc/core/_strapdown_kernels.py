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

from roboloc.core._kernels import _symmetrize_and_flush

__all__ = ["inject", "predict", "rpy_into", "take_input"]

_SMALL = 1e-8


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


@njit(cache=True, error_model="numpy")
def predict(
    x: np.ndarray,
    P: np.ndarray,
    R: np.ndarray,
    dt: float,
    at: np.ndarray,
    q: np.ndarray,
    rows: np.ndarray,
    cols: np.ndarray,
    ws: np.ndarray,
) -> None:  # pragma: no cover - compiled
    """Advance ``x`` (n,), its rotation ``R`` (3, 3) and the error covariance ``P`` (n, n) by
    ``dt``, adding ``dt * q`` (n,) to the diagonal.

    ``rows`` are the indices of the rows of ``F`` that differ from the identity (the position,
    orientation, velocity and angular-velocity blocks), ``cols`` the columns those rows can
    reach (the blocks of the position to the angular acceleration).  ``ws`` (3, n, n) is
    scratch: ``ws[0]`` holds ``F`` (only ``rows`` x ``cols`` is written), ``ws[1]`` ``F P``,
    ``ws[2, 0:3]`` a few 3x3 matrices.
    """
    n = x.shape[0]
    p0, o0, v0, w0, a0, l0 = at[0], at[1], at[2], at[3], at[4], at[5]
    F = ws[0]
    FP = ws[1]
    small = ws[2]
    E = small[0:3, 0:3]
    Jr = small[0:3, 3:6]
    M = small[0:3, 6:9]
    T = small[3:6, 0:3]
    h = 0.5 * dt * dt
    wx = x[w0]
    wy = x[w0 + 1]
    wz = x[w0 + 2]
    if l0 >= 0:
        wx += 0.5 * dt * x[l0]
        wy += 0.5 * dt * x[l0 + 1]
        wz += 0.5 * dt * x[l0 + 2]
    _exp_jr(wx * dt, wy * dt, wz * dt, E, Jr)
    v = (x[v0], x[v0 + 1], x[v0 + 2])
    a = (x[a0], x[a0 + 1], x[a0 + 2])
    u0 = v[0] * dt + a[0] * h
    u1 = v[1] * dt + a[1] * h
    u2 = v[2] * dt + a[2] * h
    s0 = v[0] + a[0] * dt
    s1 = v[1] + a[1] * dt
    s2 = v[2] + a[2] * dt
    for i in range(rows.shape[0]):
        for j in range(cols.shape[0]):
            F[rows[i], cols[j]] = 0.0
    for i in range(3):
        # position rows: -R [u]x, R dt, R dt^2/2
        ri0, ri1, ri2 = R[i, 0], R[i, 1], R[i, 2]
        F[p0 + i, p0 + i] = 1.0
        F[p0 + i, o0] = -(ri1 * u2 - ri2 * u1)
        F[p0 + i, o0 + 1] = -(ri2 * u0 - ri0 * u2)
        F[p0 + i, o0 + 2] = -(ri0 * u1 - ri1 * u0)
        for k in range(3):
            F[p0 + i, v0 + k] = R[i, k] * dt
            F[p0 + i, a0 + k] = R[i, k] * h
    # M = E' [s]x Jr'
    for i in range(3):
        c0 = E[1, i] * s2 - E[2, i] * s1  # (E' [s]x)[i, 0] = E[:, i] . [s]x[:, 0]
        c1 = E[2, i] * s0 - E[0, i] * s2
        c2 = E[0, i] * s1 - E[1, i] * s0
        for j in range(3):
            M[i, j] = c0 * Jr[j, 0] + c1 * Jr[j, 1] + c2 * Jr[j, 2]
    for i in range(3):
        for k in range(3):
            F[o0 + i, o0 + k] = E[k, i]
            F[o0 + i, w0 + k] = Jr[i, k] * dt
            F[v0 + i, v0 + k] = E[k, i]
            F[v0 + i, a0 + k] = E[k, i] * dt
            F[v0 + i, w0 + k] = M[i, k] * dt
            if l0 >= 0:
                F[o0 + i, l0 + k] = Jr[i, k] * h
                F[v0 + i, l0 + k] = M[i, k] * h
                F[w0 + i, l0 + k] = dt if i == k else 0.0
        F[w0 + i, w0 + i] = 1.0
    # FP = F P (rows outside ``rows`` are P's)
    for i in range(n):
        for j in range(n):
            FP[i, j] = P[i, j]
    for r in range(rows.shape[0]):
        i = rows[r]
        for j in range(n):
            s = 0.0
            for c in range(cols.shape[0]):
                k = cols[c]
                s += F[i, k] * P[k, j]
            FP[i, j] = s
    # P = FP F'
    for i in range(n):
        for j in range(n):
            P[i, j] = FP[i, j]
    for r in range(rows.shape[0]):
        j = rows[r]
        for i in range(n):
            s = 0.0
            for c in range(cols.shape[0]):
                k = cols[c]
                s += FP[i, k] * F[j, k]
            P[i, j] = s
    for i in range(n):
        P[i, i] += dt * q[i]
    _symmetrize_and_flush(P)
    # the nominal state
    for i in range(3):
        x[p0 + i] += R[i, 0] * u0 + R[i, 1] * u1 + R[i, 2] * u2
        x[v0 + i] = E[0, i] * s0 + E[1, i] * s1 + E[2, i] * s2
    if l0 >= 0:
        for i in range(3):
            x[w0 + i] += dt * x[l0 + i]
    for i in range(3):
        r0, r1, r2 = R[i, 0], R[i, 1], R[i, 2]
        for j in range(3):
            R[i, j] = r0 * E[0, j] + r1 * E[1, j] + r2 * E[2, j]
    _renormalize(R, T)
    rpy_into(R, x, o0)


@njit(cache=True, error_model="numpy")
def take_input(
    x: np.ndarray,
    P: np.ndarray,
    R: np.ndarray,
    gyro: np.ndarray,
    accel: np.ndarray,
    gyro_variance: np.ndarray,
    accel_variance: np.ndarray,
    Rbi: np.ndarray,
    at: np.ndarray,
    gravity: float,
    rate: bool,
    H: np.ndarray,
    HP: np.ndarray,
) -> None:  # pragma: no cover - compiled
    """Write an IMU sample into ``x`` and ``P`` (see the module docstring).

    With ``rate`` the angular velocity becomes ``R_bi (gyro - b_g)``; always, the linear
    acceleration becomes ``R_bi (accel - b_a) + R' g_world``.  Their rows and columns of ``P``
    become ``H P H' + N`` (``H`` the rows of :func:`roboloc.core.strapdown.input_rows`, ``N``
    the sample's noise turned into the body axes).  ``H`` (6, n) and ``HP`` (6, n) are scratch.
    """
    n = x.shape[0]
    o0, w0, a0, bg0, ba0 = at[1], at[3], at[4], at[6], at[7]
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
            sw += Rbi[i, k] * (gyro[k] - bg)
            sa += Rbi[i, k] * (accel[k] - ba)
            if bg0 >= 0:
                H[i, bg0 + k] = -Rbi[i, k]
            if ba0 >= 0:
                H[3 + i, ba0 + k] = -Rbi[i, k]
        if rate:
            x[w0 + i] = sw
        x[a0 + i] = sa + (gb0, gb1, gb2)[i]
    # [g_body]x on the rotation error
    H[3, o0 + 1] = -gb2
    H[3, o0 + 2] = gb1
    H[4, o0] = gb2
    H[4, o0 + 2] = -gb0
    H[5, o0] = -gb1
    H[5, o0 + 1] = gb0
    first = 0 if rate else 3
    rows = np.empty(6, dtype=np.int64)
    for i in range(3):
        rows[i] = w0 + i
        rows[3 + i] = a0 + i
    # HP = H P over the columns; the replaced rows' own entries come from H P H'
    for r in range(first, 6):
        for j in range(n):
            s = 0.0
            for k in range(n):
                h = H[r, k]
                if h != 0.0:
                    s += h * P[k, j]
            HP[r, j] = s
    for r in range(first, 6):
        i = rows[r]
        for j in range(n):
            P[i, j] = HP[r, j]
            P[j, i] = HP[r, j]
    for r in range(first, 6):
        i = rows[r]
        for c in range(first, 6):
            j = rows[c]
            s = 0.0
            for k in range(n):
                h = H[c, k]
                if h != 0.0:
                    s += HP[r, k] * h
            P[i, j] = s
    for i in range(3):
        for j in range(3):
            sg = 0.0
            sa = 0.0
            for k in range(3):
                sg += Rbi[i, k] * gyro_variance[k] * Rbi[j, k]
                sa += Rbi[i, k] * accel_variance[k] * Rbi[j, k]
            if rate:
                P[w0 + i, w0 + j] += sg
            P[a0 + i, a0 + j] += sa
    _symmetrize_and_flush(P)


@njit(cache=True, error_model="numpy")
def inject(
    x: np.ndarray, P: np.ndarray, R: np.ndarray, o0: int, before: np.ndarray, ws: np.ndarray
) -> None:  # pragma: no cover - compiled
    """Move the rotation error ``x[o0:o0+3] - before`` into ``R``, write ``R``'s Euler angles
    back, and apply the reset ``G = I - [dtheta / 2]x`` to ``P``'s orientation rows and
    columns.  ``ws`` (3, n) is scratch."""
    n = x.shape[0]
    d0 = x[o0] - before[0]
    d1 = x[o0 + 1] - before[1]
    d2 = x[o0 + 2] - before[2]
    if d0 == 0.0 and d1 == 0.0 and d2 == 0.0:
        for i in range(3):
            x[o0 + i] = before[i]
        return
    E = np.empty((3, 3))
    J = np.empty((3, 3))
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
    _symmetrize_and_flush(P)
