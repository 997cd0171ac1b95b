"""The omnidirectional 3D constant-acceleration motion model of robot_localization.

The pose (x, y, z, roll, pitch, yaw) lives in the world frame; the twist and the linear
acceleration live in the body frame.  Over a step ``dt``:

* position moves by ``R(roll, pitch, yaw) @ (v dt + a dt^2 / 2)``;
* roll, pitch and yaw move by the Euler-angle rates of the body angular velocity, ``E @ w dt``;
* linear velocity moves by ``a dt``; angular velocity and acceleration stay constant.

These are readable numpy reference functions (``transition``, ``transition_jacobian``); the fast
path used by the filters is the compiled kernel in :mod:`roboloc.core._kernels`, and a test checks
that both agree and that the Jacobian matches finite differences.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from roboloc.core.state import (
    ACCELERATION,
    ANGLES,
    ANGULAR_VELOCITY,
    LINEAR_VELOCITY,
    ORIENTATION,
    POSE,
    POSITION,
    STATE_SIZE,
    TWIST,
    StateIndex,
    wrap_angle,
)

__all__ = ["dynamic_process_noise", "transition", "transition_jacobian"]

FloatArray = npt.NDArray[np.float64]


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


def transition(x: FloatArray, dt: float) -> FloatArray:
    """Predicted state after ``dt`` seconds (angles wrapped into [-pi, pi))."""
    roll, pitch, yaw = (float(v) for v in x[ORIENTATION])
    out = np.array(x, dtype=np.float64, copy=True)
    v, w, a = x[LINEAR_VELOCITY], x[ANGULAR_VELOCITY], x[ACCELERATION]
    out[POSITION] += _rotation(roll, pitch, yaw) @ (v * dt + 0.5 * a * dt * dt)
    out[ORIENTATION] += _euler_rates(roll, pitch) @ w * dt
    out[LINEAR_VELOCITY] += a * dt
    for i in ANGLES:
        out[i] = wrap_angle(float(out[i]))
    return out


def transition_jacobian(x: FloatArray, dt: float) -> FloatArray:
    """Analytic Jacobian of :func:`transition` with respect to the state."""
    roll, pitch, yaw = (float(v) for v in x[ORIENTATION])
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    tp = sp / cp
    R = _rotation(roll, pitch, yaw)
    J = np.eye(STATE_SIZE)
    J[POSITION, LINEAR_VELOCITY] = R * dt
    J[POSITION, ACCELERATION] = R * (0.5 * dt * dt)
    J[ORIENTATION, ANGULAR_VELOCITY] = _euler_rates(roll, pitch) * dt
    J[LINEAR_VELOCITY, ACCELERATION] = np.eye(3) * dt

    d = x[LINEAR_VELOCITY] * dt + 0.5 * x[ACCELERATION] * dt * dt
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
    J[POSITION, StateIndex.ROLL] = dR_droll @ d
    J[POSITION, StateIndex.PITCH] = dR_dpitch @ d
    J[POSITION, StateIndex.YAW] = dR_dyaw @ d

    _, wp, wy = (float(v) for v in x[ANGULAR_VELOCITY])
    sec2 = 1.0 / (cp * cp)
    J[StateIndex.ROLL, StateIndex.ROLL] += (cr * tp * wp - sr * tp * wy) * dt
    J[StateIndex.ROLL, StateIndex.PITCH] = (sr * wp + cr * wy) * sec2 * dt
    J[StateIndex.PITCH, StateIndex.ROLL] = (-sr * wp - cr * wy) * dt
    J[StateIndex.YAW, StateIndex.ROLL] = (cr * wp - sr * wy) / cp * dt
    J[StateIndex.YAW, StateIndex.PITCH] = (sr * wp + cr * wy) * sp * sec2 * dt
    return J


def dynamic_process_noise(Q: FloatArray, x: FloatArray) -> FloatArray:
    """The peer's velocity-scaled process noise: the pose block of ``Q`` times ``|twist|^2``.

    robot_localization scales the 6x6 pose block by the squared norm of the 6-vector twist, so a
    robot at rest accumulates no pose uncertainty; the other blocks are unchanged.
    """
    scale = float(np.dot(x[TWIST], x[TWIST]))
    out = np.array(Q, dtype=np.float64, copy=True)
    out[POSE, POSE] = Q[POSE, POSE] * scale
    return out
