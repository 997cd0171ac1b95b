"""Compiled kernels of measurement preparation: checks, frame rotation, compaction.

A message part is prepared into full-size buffers ``z`` (15,), ``Rm`` (15, 15) and ``mask``
(15,) that the caller owns; :func:`compact` then extracts the fused variables.  Each check returns
a code (``OK`` or one of the ``BAD_*`` codes) instead of raising, so the kernels stay compiled;
:mod:`roboloc.sensing.sensors` maps codes to drop reasons.

The update-mask rotation is the peer's: a variable is fused after rotation when its row of
``R @ diag(mask)`` has a non-zero length.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = [
    "BAD_ASYMMETRIC",
    "BAD_COVARIANCE",
    "BAD_NEGATIVE",
    "BAD_VALUE",
    "OK",
    "accel_part",
    "check_block",
    "compact",
    "first_beyond",
    "orientation_part",
    "rotate_block",
    "twist_part",
]

OK = 0
BAD_VALUE = 1
BAD_COVARIANCE = 2
BAD_NEGATIVE = 3
BAD_ASYMMETRIC = 4

_SYMMETRY_TOL = 1e-6
_MASK_EPS = 1e-6


@njit(cache=True, error_model="numpy")
def check_block(
    values: np.ndarray, cov: np.ndarray, used: np.ndarray
) -> int:  # pragma: no cover - compiled
    """Check the used values and the covariance block of the used variables."""
    n = used.shape[0]
    scale = 1.0
    for i in range(n):
        if not used[i]:
            continue
        if not math.isfinite(values[i]):
            return BAD_VALUE
        for j in range(n):
            if used[j]:
                c = cov[i, j]
                if not math.isfinite(c):
                    return BAD_COVARIANCE
                if abs(c) > scale:
                    scale = abs(c)
        if cov[i, i] < 0.0:
            return BAD_NEGATIVE
    for i in range(n):
        if used[i]:
            for j in range(i + 1, n):
                if used[j] and abs(cov[i, j] - cov[j, i]) > _SYMMETRY_TOL * scale:
                    return BAD_ASYMMETRIC
    return OK


@njit(cache=True, error_model="numpy")
def _finite_or_zero(values: np.ndarray, used: np.ndarray) -> np.ndarray:  # pragma: no cover
    """A copy of ``values`` with non-finite entries of *unused* variables set to 0.

    A NaN in a variable the sensor does not fuse must not leak into the fused ones through a
    rotation (``0 * NaN`` is NaN); the used entries are checked by :func:`check_block`.
    """
    for i in range(values.shape[0]):
        if not used[i] and not math.isfinite(values[i]):
            break
    else:
        return values  # the common case: nothing to clean, no copy
    out = values.copy()
    for i in range(out.shape[0]):
        if not used[i] and not math.isfinite(out[i]):
            out[i] = 0.0
    return out


@njit(cache=True, error_model="numpy")
def _finite_or_zero_cov(cov: np.ndarray, used: np.ndarray) -> np.ndarray:  # pragma: no cover
    """A copy of ``cov`` with non-finite entries in rows or columns of unused variables zeroed."""
    n = cov.shape[0]
    clean = True
    for i in range(n):
        for j in range(n):
            if not math.isfinite(cov[i, j]):
                clean = False
    if clean:
        return cov  # the common case: nothing to clean, no copy
    out = cov.copy()
    for i in range(n):
        for j in range(n):
            if not (used[i] and used[j]) and not math.isfinite(out[i, j]):
                out[i, j] = 0.0
    return out


@njit(cache=True, error_model="numpy")
def rotate_block(
    R: np.ndarray,
    cov: np.ndarray,
    used: np.ndarray,
    offset: int,
    Rm: np.ndarray,
    mask: np.ndarray,
) -> None:  # pragma: no cover - compiled
    """Rotate a covariance of 3 or 6 variables (block-diagonal rotation) and its mask.

    Writes ``Rm[offset:offset+n, offset:offset+n] = B cov B'`` with ``B = blockdiag(R, ...)``
    and the rotated mask into ``mask[offset:offset+n]``.
    """
    cov = _finite_or_zero_cov(cov, used)
    n = cov.shape[0]
    tmp = np.zeros((n, n))
    for i in range(n):
        bi = (i // 3) * 3
        for j in range(n):
            s = 0.0
            for k in range(3):
                s += R[i - bi, k] * cov[bi + k, j]
            tmp[i, j] = s
    for i in range(n):
        for j in range(n):
            bj = (j // 3) * 3
            s = 0.0
            for k in range(3):
                s += tmp[i, bj + k] * R[j - bj, k]
            Rm[offset + i, offset + j] = s
    for b in range(0, n, 3):
        for i in range(3):
            length2 = 0.0
            for k in range(3):
                if used[b + k]:
                    length2 += R[i, k] * R[i, k]
            mask[offset + b + i] = math.sqrt(length2) >= _MASK_EPS


@njit(cache=True, error_model="numpy")
def twist_part(
    R: np.ndarray,
    r: np.ndarray,
    x: np.ndarray,
    linear: np.ndarray,
    angular: np.ndarray,
    cov: np.ndarray,
    used: np.ndarray,
    z: np.ndarray,
    Rm: np.ndarray,
    mask: np.ndarray,
) -> int:  # pragma: no cover - compiled
    """A twist (linear, angular) measured in a frame at ``base_from_sensor = (R, r)``.

    The body velocity is ``R v + r x omega`` (omega: the angular velocity of the filter state
    ``x``, base frame).
    """
    values = np.empty(6)
    values[:3] = linear
    values[3:] = angular
    code = check_block(values, cov, used)
    if code != OK:
        return code
    values = _finite_or_zero(values, used)
    omega = x[9:12]
    lever = np.array(
        [
            r[1] * omega[2] - r[2] * omega[1],
            r[2] * omega[0] - r[0] * omega[2],
            r[0] * omega[1] - r[1] * omega[0],
        ]
    )
    for i in range(3):
        lin = 0.0
        ang = 0.0
        for k in range(3):
            lin += R[i, k] * values[k]
            ang += R[i, k] * values[3 + k]
        z[6 + i] = lin + lever[i]
        z[9 + i] = ang
    rotate_block(R, cov, used, 6, Rm, mask)
    return OK


@njit(cache=True, error_model="numpy")
def accel_part(
    R: np.ndarray,
    r: np.ndarray,
    x: np.ndarray,
    values: np.ndarray,
    cov: np.ndarray,
    used: np.ndarray,
    gravity_base: np.ndarray,
    z: np.ndarray,
    Rm: np.ndarray,
    mask: np.ndarray,
) -> int:  # pragma: no cover - compiled
    """Linear acceleration measured at ``base_from_sensor = (R, r)``.

    Body acceleration is ``R a - g_base - omega x (omega x r)``: the reading rotated into the
    body frame, minus gravity (already expressed in the body frame; zeros to keep it) and minus
    the centripetal part of a sensor mounted away from the body origin.
    """
    code = check_block(values, cov, used)
    if code != OK:
        return code
    values = _finite_or_zero(values, used)
    omega = x[9:12]
    wr0 = omega[1] * r[2] - omega[2] * r[1]
    wr1 = omega[2] * r[0] - omega[0] * r[2]
    wr2 = omega[0] * r[1] - omega[1] * r[0]
    centripetal = np.array(
        [
            omega[1] * wr2 - omega[2] * wr1,
            omega[2] * wr0 - omega[0] * wr2,
            omega[0] * wr1 - omega[1] * wr0,
        ]
    )
    for i in range(3):
        s = 0.0
        for k in range(3):
            s += R[i, k] * values[k]
        z[12 + i] = s - gravity_base[i] - centripetal[i]
    rotate_block(R, cov, used, 12, Rm, mask)
    return OK


@njit(cache=True, error_model="numpy")
def orientation_part(
    base_from_imu: np.ndarray,
    world_from_imu: np.ndarray,
    cov: np.ndarray,
    used: np.ndarray,
    z: np.ndarray,
    Rm: np.ndarray,
    mask: np.ndarray,
) -> int:  # pragma: no cover - compiled
    """An IMU's orientation as the body's: ``world_from_base = world_from_imu base_from_imu'``."""
    zeros = np.zeros(3)
    code = check_block(zeros, cov, used)
    if code != OK:
        return code
    W = world_from_imu @ base_from_imu.T
    sin_pitch = -W[2, 0]
    if sin_pitch >= 1.0 - 1e-12 or sin_pitch <= -1.0 + 1e-12:
        z[4] = math.copysign(math.pi / 2.0, sin_pitch)
        z[3] = math.atan2(-W[1, 2], W[1, 1])
        z[5] = 0.0
    else:
        z[4] = math.asin(sin_pitch)
        z[3] = math.atan2(W[2, 1], W[2, 2])
        z[5] = math.atan2(W[1, 0], W[0, 0])
    rotate_block(base_from_imu, cov, used, 3, Rm, mask)
    return OK


@njit(cache=True, error_model="numpy")
def compact(
    z: np.ndarray,
    Rm: np.ndarray,
    mask: np.ndarray,
    forced: np.ndarray,
    forced_variance: float,
    min_variance: float,
    state_at: np.ndarray,
) -> np.ndarray:  # pragma: no cover - compiled
    """The fused variables as a packed measurement ``[m, indices, z, R]`` of a state layout.

    The buffers hold the message's 15 quantities (the peer's variables); ``state_at[i]`` is the
    state index of quantity ``i`` in the filter's layout, -1 when the layout does not hold it
    (the quantity is then left out; the layout's order follows the peer's, so the indices stay
    ascending).  ``forced`` lists quantities measured as 0 with ``forced_variance``
    (two_d_mode); variances below ``min_variance`` are raised to it; the noise block is
    symmetrised.  The buffers are zeroed afterwards, ready for the next part.
    """
    q = z.shape[0]
    for k in range(forced.shape[0]):
        i = forced[k]
        z[i] = 0.0
        for j in range(q):
            Rm[i, j] = 0.0
            Rm[j, i] = 0.0
        Rm[i, i] = forced_variance
        mask[i] = True
    m = 0
    for i in range(q):
        if mask[i] and state_at[i] >= 0:
            m += 1
    packed = np.empty(1 + 2 * m + m * m)
    packed[0] = m
    which = np.empty(m, dtype=np.int64)
    k = 0
    for i in range(q):
        if mask[i] and state_at[i] >= 0:
            packed[1 + k] = state_at[i]
            which[k] = i
            k += 1
    z_at = 1 + m
    r_at = 1 + 2 * m
    for a in range(m):
        ia = which[a]
        packed[z_at + a] = z[ia]
        for b in range(m):
            ib = which[b]
            v = 0.5 * (Rm[ia, ib] + Rm[ib, ia])
            if a == b and v < min_variance:
                v = min_variance
            packed[r_at + a * m + b] = v
    z[:] = 0.0
    Rm[:, :] = 0.0
    mask[:] = False
    return packed


BAD_QUATERNION = 5


@njit(cache=True, error_model="numpy")
def first_beyond(packed: np.ndarray, limits: np.ndarray) -> int:  # pragma: no cover - compiled
    """The first row ``k`` of a packed measurement ``[m, indices, z, R]`` whose value exceeds
    ``limits[index]`` in magnitude (a limit per state variable; inf: none), or -1."""
    m = int(packed[0])
    for k in range(m):
        if abs(packed[1 + m + k]) > limits[int(packed[1 + k])]:
            return k
    return -1


@njit(cache=True, error_model="numpy")
def rotation_from_quaternion(q: np.ndarray, out: np.ndarray) -> int:  # pragma: no cover
    """Rotation matrix of a quaternion (x, y, z, w) into ``out``; BAD_QUATERNION if unusable."""
    n2 = q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]
    if not (n2 > 1e-12) or not math.isfinite(n2):
        return BAD_QUATERNION
    inv = 1.0 / math.sqrt(n2)
    x = q[0] * inv
    y = q[1] * inv
    z = q[2] * inv
    w = q[3] * inv
    out[0, 0] = 1.0 - 2.0 * (y * y + z * z)
    out[0, 1] = 2.0 * (x * y - z * w)
    out[0, 2] = 2.0 * (x * z + y * w)
    out[1, 0] = 2.0 * (x * y + z * w)
    out[1, 1] = 1.0 - 2.0 * (x * x + z * z)
    out[1, 2] = 2.0 * (y * z - x * w)
    out[2, 0] = 2.0 * (x * z - y * w)
    out[2, 1] = 2.0 * (y * z + x * w)
    out[2, 2] = 1.0 - 2.0 * (x * x + y * y)
    return OK


@njit(cache=True, error_model="numpy")
def imu_parts(
    R: np.ndarray,
    r: np.ndarray,
    x: np.ndarray,
    q: np.ndarray,
    orientation_cov: np.ndarray,
    angular_velocity: np.ndarray,
    angular_velocity_cov: np.ndarray,
    acceleration: np.ndarray,
    acceleration_cov: np.ndarray,
    uv: np.ndarray,
    wanted: np.ndarray,
    gravity_mode: int,
    gravity: float,
    forced: np.ndarray,
    forced_variance: float,
    min_variance: float,
    state_at: np.ndarray,
    codes: np.ndarray,
    z: np.ndarray,
    Rm: np.ndarray,
    mask: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:  # pragma: no cover - compiled
    """The three parts of one sensor_msgs/Imu in one call: orientation, angular velocity,
    linear acceleration (``wanted[k]`` says which to prepare; ``codes[k]`` says how it went).

    ``(R, r)`` is ``base_from_imu``.  ``gravity_mode``: 0 keep gravity, 1 remove it using the
    message's orientation, 2 remove it using the filter state's orientation.
    """
    world_from_imu = np.empty((3, 3))
    q_code = rotation_from_quaternion(q, world_from_imu)
    empty = np.zeros(1)
    out0 = empty
    out1 = empty
    out2 = empty
    for k in range(3):
        codes[k] = -1
    if wanted[0]:
        codes[0] = q_code
        if q_code == OK:
            codes[0] = orientation_part(R, world_from_imu, orientation_cov, uv[3:6], z, Rm, mask)
        if codes[0] == OK:
            out0 = compact(z, Rm, mask, forced, forced_variance, min_variance, state_at)
        else:
            z[:] = 0.0
            Rm[:, :] = 0.0
            mask[:] = False
    if wanted[1]:
        cov6 = np.zeros((6, 6))
        cov6[3:, 3:] = angular_velocity_cov
        used = np.zeros(6, dtype=np.bool_)
        used[3:] = uv[9:12]
        codes[1] = twist_part(R, r, x, np.zeros(3), angular_velocity, cov6, used, z, Rm, mask)
        if codes[1] == OK:
            out1 = compact(z, Rm, mask, forced, forced_variance, min_variance, state_at)
        else:
            z[:] = 0.0
            Rm[:, :] = 0.0
            mask[:] = False
    if wanted[2]:
        g_base = np.zeros(3)
        code = OK
        if gravity_mode == 1:
            code = q_code
            if code == OK:
                # gravity in the IMU frame, rotated into the body frame
                for i in range(3):
                    s = 0.0
                    for k in range(3):
                        s += R[i, k] * world_from_imu[2, k]
                    g_base[i] = s * gravity
        elif gravity_mode == 2:
            cr = math.cos(x[3])
            sr = math.sin(x[3])
            cp = math.cos(x[4])
            sp = math.sin(x[4])
            g_base[0] = -sp * gravity
            g_base[1] = cp * sr * gravity
            g_base[2] = cp * cr * gravity
        if code == OK:
            code = accel_part(R, r, x, acceleration, acceleration_cov, uv[12:15], g_base, z, Rm,
                              mask)  # fmt: skip
        codes[2] = code
        if code == OK:
            out2 = compact(z, Rm, mask, forced, forced_variance, min_variance, state_at)
        else:
            z[:] = 0.0
            Rm[:, :] = 0.0
            mask[:] = False
    return out0, out1, out2
