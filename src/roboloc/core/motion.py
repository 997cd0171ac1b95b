"""The omnidirectional 3D kinematic model of robot_localization, with angular acceleration.

The pose (x, y, z, roll, pitch, yaw) lives in the world frame; the twist and the linear and
angular accelerations live in the body frame.  Over a step ``dt``:

* position moves by ``R(roll, pitch, yaw) @ (v dt + a dt^2 / 2)``;
* roll, pitch and yaw move by the Euler-angle rates of ``w dt + alpha dt^2 / 2`` (``w`` the body
  angular velocity, ``alpha`` the body angular acceleration), ``E(roll, pitch) @ (...)``;
* linear velocity moves by ``a dt``, angular velocity by ``alpha dt``; both accelerations stay.

The model is written once, over all 18 motion variables of
:data:`~roboloc.core.layout.MOTION_VARIABLES`; a layout with fewer variables holds the missing
ones at zero (robot_localization's 15 have no angular acceleration; a planar layout no z, roll
or pitch).  These are readable numpy reference functions; the fast paths are compiled kernels
(:mod:`roboloc.core._kernels` for the peer's 15 variables, :mod:`roboloc.core._motion_kernels`
for any layout), and tests check that they agree and that the Jacobian matches finite
differences.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from roboloc.core.layout import MOTION_VARIABLES, OMNI_3D, StateLayout
from roboloc.core.state import wrap_angle

__all__ = [
    "dynamic_process_noise",
    "omni_increment",
    "omni_jacobian",
    "transition",
    "transition_jacobian",
]

FloatArray = npt.NDArray[np.float64]

_N = len(MOTION_VARIABLES)
_POS = slice(0, 3)
_ORI = slice(3, 6)
_LIN_V = slice(6, 9)
_ANG_V = slice(9, 12)
_LIN_A = slice(12, 15)
_ANG_A = slice(15, 18)
_ROLL, _PITCH, _YAW = 3, 4, 5


def _rotation(roll: float, pitch: float, yaw: float) -> FloatArray:
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


def _euler_rates(roll: float, pitch: float) -> FloatArray:
    """Matrix E mapping body angular velocity to roll, pitch, yaw rates."""
    cr, sr = math.cos(roll), math.sin(roll)
    cp, tp = math.cos(pitch), math.tan(pitch)
    return np.array(
        [
            [1.0, sr * tp, cr * tp],
            [0.0, cr, -sr],
            [0.0, sr / cp, cr / cp],
        ]
    )


def omni_increment(s: FloatArray, dt: float) -> FloatArray:
    """``g(s)``: the change of the 18 motion variables ``s`` over ``dt`` (angles unwrapped)."""
    roll, pitch, yaw = (float(v) for v in s[_ORI])
    g = np.zeros(_N)
    v, w, a, alpha = s[_LIN_V], s[_ANG_V], s[_LIN_A], s[_ANG_A]
    g[_POS] = _rotation(roll, pitch, yaw) @ (v * dt + 0.5 * a * dt * dt)
    g[_ORI] = _euler_rates(roll, pitch) @ (w * dt + 0.5 * alpha * dt * dt)
    g[_LIN_V] = a * dt
    g[_ANG_V] = alpha * dt
    return g


def omni_jacobian(s: FloatArray, dt: float) -> FloatArray:
    """Analytic Jacobian (18, 18) of ``s + g(s)`` with respect to the 18 motion variables."""
    roll, pitch, yaw = (float(v) for v in s[_ORI])
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    tp = sp / cp
    R = _rotation(roll, pitch, yaw)
    E = _euler_rates(roll, pitch)
    half_dt2 = 0.5 * dt * dt
    J = np.eye(_N)
    J[_POS, _LIN_V] = R * dt
    J[_POS, _LIN_A] = R * half_dt2
    J[_ORI, _ANG_V] = E * dt
    J[_ORI, _ANG_A] = E * half_dt2
    J[_LIN_V, _LIN_A] = np.eye(3) * dt
    J[_ANG_V, _ANG_A] = np.eye(3) * dt

    d = s[_LIN_V] * dt + s[_LIN_A] * half_dt2
    # derivatives of R with respect to roll, pitch and yaw
    dR_droll = np.array(
        [
            [0.0, cy * sp * cr + sy * sr, -cy * sp * sr + sy * cr],
            [0.0, sy * sp * cr - cy * sr, -sy * sp * sr - cy * cr],
            [0.0, cp * cr, -cp * sr],
        ]
    )
    dR_dpitch = np.array(
        [
            [-cy * sp, cy * cp * sr, cy * cp * cr],
            [-sy * sp, sy * cp * sr, sy * cp * cr],
            [-cp, -sp * sr, -sp * cr],
        ]
    )
    dR_dyaw = np.array(
        [
            [-sy * cp, -sy * sp * sr - cy * cr, -sy * sp * cr + cy * sr],
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [0.0, 0.0, 0.0],
        ]
    )
    J[_POS, _ROLL] = dR_droll @ d
    J[_POS, _PITCH] = dR_dpitch @ d
    J[_POS, _YAW] = dR_dyaw @ d

    # the Euler rates act on w dt + alpha dt^2 / 2 = (w + alpha dt / 2) dt
    _, wp, wy = (float(v) for v in s[_ANG_V] + 0.5 * dt * s[_ANG_A])
    sec2 = 1.0 / (cp * cp)
    J[_ROLL, _ROLL] += (cr * tp * wp - sr * tp * wy) * dt
    J[_ROLL, _PITCH] = (sr * wp + cr * wy) * sec2 * dt
    J[_PITCH, _ROLL] = (-sr * wp - cr * wy) * dt
    J[_YAW, _ROLL] = (cr * wp - sr * wy) / cp * dt
    J[_YAW, _PITCH] = (sr * wp + cr * wy) * sp * sec2 * dt
    return J


def _embed(x: FloatArray, layout: StateLayout) -> tuple[FloatArray, npt.NDArray[np.int64]]:
    """The 18 motion variables of a state of ``layout`` (missing ones 0) and where each of the
    layout's motion variables sits among the 18."""
    at = np.array([MOTION_VARIABLES.index(n) for n in layout.motion], dtype=np.int64)
    s = np.zeros(_N)
    s[at] = np.asarray(x, dtype=np.float64)[: layout.motion_size]
    return s, at


def transition(x: FloatArray, dt: float, layout: StateLayout = OMNI_3D) -> FloatArray:
    """Predicted state of ``layout`` after ``dt`` seconds (angles wrapped into [-pi, pi)).

    Bias states after the motion variables keep their values.
    """
    s, at = _embed(x, layout)
    out = np.array(x, dtype=np.float64, copy=True)
    out[: at.shape[0]] += omni_increment(s, dt)[at]
    for i in layout.angles:
        out[i] = wrap_angle(float(out[i]))
    return out


def transition_jacobian(x: FloatArray, dt: float, layout: StateLayout = OMNI_3D) -> FloatArray:
    """Analytic Jacobian of :func:`transition` with respect to the state of ``layout``."""
    s, at = _embed(x, layout)
    J = np.eye(np.asarray(x).shape[0])
    m = at.shape[0]
    J[:m, :m] = omni_jacobian(s, dt)[np.ix_(at, at)]
    return J


def dynamic_process_noise(
    Q: FloatArray, x: FloatArray, layout: StateLayout = OMNI_3D
) -> FloatArray:
    """The peer's velocity-scaled process noise: the pose block of ``Q`` times ``|twist|^2``.

    robot_localization scales the pose block (x .. yaw) by the squared norm of the twist
    (vx .. vyaw), so a robot at rest accumulates no pose uncertainty; the other blocks are
    unchanged.  Over a layout: its pose and twist variables.
    """
    pose = np.concatenate((layout.block("position"), layout.block("orientation")))
    twist = np.concatenate((layout.block("linear_velocity"), layout.block("angular_velocity")))
    xs = np.asarray(x, dtype=np.float64)
    scale = float(np.dot(xs[twist], xs[twist]))
    out = np.array(Q, dtype=np.float64, copy=True)
    out[np.ix_(pose, pose)] = out[np.ix_(pose, pose)] * scale
    return out
