"""Compiled (numba, cached) prediction of the omnidirectional model over any state layout.

The model (:mod:`roboloc.core.motion`) is written once over the 18 motion variables; a layout
holds some of them (and bias states after them).  A layout is described to the kernels by plain
arrays, made once by :class:`roboloc.core.process.Omnidirectional`:

* ``at`` (m,): the index among the 18 of each of the layout's m motion variables;
* ``pattern`` (n, w): the columns that can be non-zero in each row of the layout's transition
  Jacobian (padded with -1; a bias state's row has only its diagonal);
* ``angles``: the layout indices of roll, pitch and yaw it holds;
* ``spans`` (3,): the number of pose variables (they come first) and the first and one-past-last
  index of the twist variables, for the peer's dynamic process noise.

robot_localization's own 15-variable layout keeps its hand-unrolled kernel in
:mod:`roboloc.core._kernels`; a test checks that both give the same numbers.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from roboloc.core._kernels import _symmetrize_and_flush, cap_angle_variances_at
from roboloc.core._update_kernels import _wrap

__all__ = [
    "FULL_PATTERN",
    "layout_jacobian",
    "omni_increment",
    "omni_step",
    "predict_layout_inplace",
]

_F = 18

# Columns that can be non-zero in each row of the 18-variable Jacobian (padded with -1).
FULL_PATTERN = np.array(
    [
        [0, 3, 4, 5, 6, 7, 8, 12, 13, 14],
        [1, 3, 4, 5, 6, 7, 8, 12, 13, 14],
        [2, 3, 4, 5, 6, 7, 8, 12, 13, 14],
        [3, 4, 9, 10, 11, 15, 16, 17, -1, -1],
        [3, 4, 10, 11, 16, 17, -1, -1, -1, -1],
        [3, 4, 5, 10, 11, 16, 17, -1, -1, -1],
        [6, 12, -1, -1, -1, -1, -1, -1, -1, -1],
        [7, 13, -1, -1, -1, -1, -1, -1, -1, -1],
        [8, 14, -1, -1, -1, -1, -1, -1, -1, -1],
        [9, 15, -1, -1, -1, -1, -1, -1, -1, -1],
        [10, 16, -1, -1, -1, -1, -1, -1, -1, -1],
        [11, 17, -1, -1, -1, -1, -1, -1, -1, -1],
        [12, -1, -1, -1, -1, -1, -1, -1, -1, -1],
        [13, -1, -1, -1, -1, -1, -1, -1, -1, -1],
        [14, -1, -1, -1, -1, -1, -1, -1, -1, -1],
        [15, -1, -1, -1, -1, -1, -1, -1, -1, -1],
        [16, -1, -1, -1, -1, -1, -1, -1, -1, -1],
        [17, -1, -1, -1, -1, -1, -1, -1, -1, -1],
    ],
    dtype=np.int64,
)


@njit(cache=True, error_model="numpy")
def omni_increment(s: np.ndarray, dt: float, g: np.ndarray) -> None:  # pragma: no cover
    """``g = g(s)`` over the 18 motion variables (:func:`roboloc.core.motion.omni_increment`)."""
    cr = math.cos(s[3])
    sr = math.sin(s[3])
    cp = math.cos(s[4])
    sp = math.sin(s[4])
    cy = math.cos(s[5])
    sy = math.sin(s[5])
    tp = sp / cp
    cpi = 1.0 / cp
    half_dt2 = 0.5 * dt * dt
    dx = s[6] * dt + s[12] * half_dt2
    dy = s[7] * dt + s[13] * half_dt2
    dz = s[8] * dt + s[14] * half_dt2
    er = s[9] * dt + s[15] * half_dt2
    ep = s[10] * dt + s[16] * half_dt2
    ey = s[11] * dt + s[17] * half_dt2
    g[0] = cy * cp * dx + (cy * sp * sr - sy * cr) * dy + (cy * sp * cr + sy * sr) * dz
    g[1] = sy * cp * dx + (sy * sp * sr + cy * cr) * dy + (sy * sp * cr - cy * sr) * dz
    g[2] = -sp * dx + cp * sr * dy + cp * cr * dz
    g[3] = er + sr * tp * ep + cr * tp * ey
    g[4] = cr * ep - sr * ey
    g[5] = sr * cpi * ep + cr * cpi * ey
    for i in range(6, 12):
        g[i] = s[i + 6] * dt
    for i in range(12, _F):
        g[i] = 0.0


@njit(cache=True, error_model="numpy")
def omni_step(s: np.ndarray, dt: float, J: np.ndarray, g: np.ndarray) -> None:  # pragma: no cover
    """``g = g(s)`` and the Jacobian ``J`` (18, 18) of ``s + g(s)``: every entry of
    :data:`FULL_PATTERN` is written (the caller's ``J`` is zero elsewhere)."""
    cr = math.cos(s[3])
    sr = math.sin(s[3])
    cp = math.cos(s[4])
    sp = math.sin(s[4])
    cy = math.cos(s[5])
    sy = math.sin(s[5])
    tp = sp / cp
    cpi = 1.0 / cp
    half_dt2 = 0.5 * dt * dt
    r00 = cy * cp
    r01 = cy * sp * sr - sy * cr
    r02 = cy * sp * cr + sy * sr
    r10 = sy * cp
    r11 = sy * sp * sr + cy * cr
    r12 = sy * sp * cr - cy * sr
    r20 = -sp
    r21 = cp * sr
    r22 = cp * cr
    dx = s[6] * dt + s[12] * half_dt2
    dy = s[7] * dt + s[13] * half_dt2
    dz = s[8] * dt + s[14] * half_dt2
    # the Euler rates act on (w + alpha dt / 2) dt
    wp = s[10] + 0.5 * dt * s[16]
    wy = s[11] + 0.5 * dt * s[17]
    er = s[9] * dt + s[15] * half_dt2
    ep = wp * dt
    ey = wy * dt

    g[0] = r00 * dx + r01 * dy + r02 * dz
    g[1] = r10 * dx + r11 * dy + r12 * dz
    g[2] = r20 * dx + r21 * dy + r22 * dz
    g[3] = er + sr * tp * ep + cr * tp * ey
    g[4] = cr * ep - sr * ey
    g[5] = sr * cpi * ep + cr * cpi * ey
    for i in range(6, 12):
        g[i] = s[i + 6] * dt
    for i in range(12, _F):
        g[i] = 0.0

    for i in range(_F):
        J[i, i] = 1.0
    rot = ((r00, r01, r02), (r10, r11, r12), (r20, r21, r22))
    for i in range(3):
        for j in range(3):
            J[i, 6 + j] = rot[i][j] * dt
            J[i, 12 + j] = rot[i][j] * half_dt2
    euler = ((1.0, sr * tp, cr * tp), (0.0, cr, -sr), (0.0, sr * cpi, cr * cpi))
    for i in range(3):
        for j in range(3):
            if i == 0 or j > 0:
                J[3 + i, 9 + j] = euler[i][j] * dt
                J[3 + i, 15 + j] = euler[i][j] * half_dt2
    for i in range(6):
        J[6 + i, 12 + i] = dt
    # d position / d (roll, pitch, yaw)
    J[0, 3] = (cy * sp * cr + sy * sr) * dy + (-cy * sp * sr + sy * cr) * dz
    J[1, 3] = (sy * sp * cr - cy * sr) * dy + (-sy * sp * sr - cy * cr) * dz
    J[2, 3] = cp * cr * dy - cp * sr * dz
    J[0, 4] = -cy * sp * dx + cy * cp * sr * dy + cy * cp * cr * dz
    J[1, 4] = -sy * sp * dx + sy * cp * sr * dy + sy * cp * cr * dz
    J[2, 4] = -cp * dx - sp * sr * dy - sp * cr * dz
    J[0, 5] = -sy * cp * dx + (-sy * sp * sr - cy * cr) * dy + (-sy * sp * cr + cy * sr) * dz
    J[1, 5] = r00 * dx + r01 * dy + r02 * dz
    J[2, 5] = 0.0
    # d orientation / d (roll, pitch)
    sec2 = cpi * cpi
    J[3, 3] = 1.0 + (cr * tp * wp - sr * tp * wy) * dt
    J[3, 4] = (sr * wp + cr * wy) * sec2 * dt
    J[4, 3] = (-sr * wp - cr * wy) * dt
    J[4, 4] = 1.0
    J[5, 3] = (cr * wp - sr * wy) * cpi * dt
    J[5, 4] = (sr * wp + cr * wy) * sp * sec2 * dt


@njit(cache=True, error_model="numpy", inline="always")
def _pattern_rows_times(
    J: np.ndarray, M: np.ndarray, out: np.ndarray, pattern: np.ndarray, n: int
) -> None:  # pragma: no cover - compiled
    """``out = J @ M`` for ``J`` with the row sparsity ``pattern`` (n x n)."""
    for i in range(n):
        for j in range(n):
            out[i, j] = 0.0
        for c in range(pattern.shape[1]):
            k = pattern[i, c]
            if k < 0:
                break
            jik = J[i, k]
            for j in range(n):
                out[i, j] += jik * M[k, j]


@njit(cache=True, error_model="numpy")
def predict_layout_inplace(
    x: np.ndarray,
    P: np.ndarray,
    dt: float,
    Q: np.ndarray,
    dynamic_noise: bool,
    at: np.ndarray,
    pattern: np.ndarray,
    angles: np.ndarray,
    spans: np.ndarray,
    ws: np.ndarray,
) -> int:  # pragma: no cover - compiled
    """Advance ``x`` (n,) and ``P`` (n, n) of a layout by ``dt``: ``x = f(x)``,
    ``P = J P J' + dt Q``, angle variances capped; returns how many were capped.

    ``Q`` (n, n) is the noise density over all n variables (bias random walks included).  ``ws``
    (5, max(n, 18), max(n, 18)) is scratch owned by the caller: ``ws[0]`` the 18-variable
    Jacobian, ``ws[1]`` the layout's (both zero outside their patterns: let only this kernel
    write them), ``ws[2]`` a product, ``ws[3, 0]`` the 18 motion variables, ``ws[4, 0]`` their
    increment.  With ``dynamic_noise`` the pose block of ``Q`` is scaled by the squared norm of
    the twist, as robot_localization does.
    """
    n = x.shape[0]
    m = at.shape[0]
    J = ws[1]
    work = ws[2]
    g = ws[4, 0]
    layout_jacobian(x, dt, at, pattern, ws)  # J = ws[1], and the increment g = ws[4, 0]
    noise_scale = 1.0
    if dynamic_noise:
        noise_scale = 0.0
        for i in range(spans[1], spans[2]):
            noise_scale += x[i] * x[i]
    for i in range(m):
        x[i] += g[at[i]]
    for a in angles:
        x[a] = _wrap(x[a])
    _pattern_rows_times(J, P, work, pattern, n)
    for i in range(n):
        for j in range(i + 1, n):
            t = work[i, j]
            work[i, j] = work[j, i]
            work[j, i] = t
    _pattern_rows_times(J, work, P, pattern, n)
    n_pose = spans[0]
    for i in range(n):
        for j in range(n):
            q = Q[i, j] * dt
            if dynamic_noise and i < n_pose and j < n_pose:
                q *= noise_scale
            P[i, j] += q
    _symmetrize_and_flush(P)
    return cap_angle_variances_at(P, angles)


@njit(cache=True, error_model="numpy")
def layout_jacobian(
    x: np.ndarray, dt: float, at: np.ndarray, pattern: np.ndarray, ws: np.ndarray
) -> None:  # pragma: no cover - compiled
    """The transition Jacobian (n, n) of a layout's state ``x`` over ``dt`` into ``ws[1]``
    (identity on bias states) and the increment of the 18 motion variables into ``ws[4, 0]``
    (``ws`` as for :func:`predict_layout_inplace`, ``ws[1]`` zero outside the pattern)."""
    n = x.shape[0]
    m = at.shape[0]
    J18 = ws[0]
    J = ws[1]
    s = ws[3, 0]
    g = ws[4, 0]
    for i in range(_F):
        s[i] = 0.0
    for i in range(m):
        s[at[i]] = x[i]
    omni_step(s, dt, J18, g)
    for i in range(m):
        a = at[i]
        for c in range(pattern.shape[1]):
            k = pattern[i, c]
            if k < 0:
                break
            J[i, k] = J18[a, at[k]] if k < m else 0.0
    for i in range(m, n):
        J[i, i] = 1.0
