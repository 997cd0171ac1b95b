"""The strapdown mechanisation of an IMU-driven filter, written once in readable numpy.

The IMU-driven process model (``process_model: imu``, :class:`roboloc.core.imu_ekf.ImuEkf`)
keeps the attitude as a rotation matrix ``R`` (``world_from_body``, the *nominal* attitude) and
estimates a 3-variable rotation error ``dtheta`` in the body frame, ``R_true = R Exp(dtheta)``:
an error-state (multiplicative) EKF, with nothing singular at pitch +-90 degrees.

The state vector keeps its layout's meaning (:mod:`roboloc.core.layout`): ``x y z`` the position
(world), ``roll pitch yaw`` the Euler angles *of the nominal rotation* (only read out of ``R``,
never integrated), ``vx vy vz`` the body velocity, ``vroll vpitch vyaw`` the bias-corrected
gyro, ``ax ay az`` the body acceleration (specific force minus gravity, in body axes), and, with
the angular-acceleration layout, ``aroll apitch ayaw``.  The covariance is over the same
variables except that its orientation rows and columns are those of ``dtheta``.

One step of ``dt`` seconds (:func:`transition`), with ``w_eff = w + alpha dt / 2``:

* ``p' = p + R (v dt + a dt^2 / 2 + c_p)``
* ``R' = R Exp(phi)``, ``phi = w_eff dt``
* ``v' = Exp(phi)^T (v + a dt + c_v)`` (the body velocity of a body that turned)
* ``w' = w + alpha dt``; ``a``, ``alpha`` and the bias states are held,

where ``c_v = dt/2 phi x f`` and ``c_p = dt^2/6 phi x f`` carry, to first order, the specific
force ``f = a - R^T g`` turning with the body during the step while gravity stays in the world
frame (without them a body pitching at 0.5 rad/s under a 100 Hz IMU makes a velocity error of
about 0.03 m/s^2, beyond a MEMS accelerometer's noise).

:func:`error_jacobian` is its exact first-order error transition (a test compares it with finite
differences on the manifold), and :func:`input_rows` the rows an IMU sample writes:
``w = R_base_imu (gyro - b_g)`` and ``a = R_base_imu (accel - b_a) + R^T g_world``.

:class:`ImuSample` is the record a driving IMU's message becomes; it travels through the fusion
loop like a measurement, so it is time-ordered, replayed and counted like one.  Pure numpy, no
I/O; the compiled twin of these steps is :mod:`roboloc.core._strapdown_kernels`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np
import numpy.typing as npt

from roboloc.core.layout import StateLayout
from roboloc.core.measurement import Fuser, Outcome
from roboloc.core.motion import _rotation as _euler_rotation
from roboloc.errors import ConfigError, DataError

__all__ = [
    "MAX_GYRO_RATE",
    "ImuFuser",
    "ImuSample",
    "StrapdownIndex",
    "error_jacobian",
    "exp_so3",
    "hat",
    "input_rows",
    "log_so3",
    "matrix_from_rpy",
    "right_jacobian",
    "rpy_from_error",
    "rpy_from_matrix",
    "transition",
]

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

#: The largest believable gyro reading (rad/s): above any MEMS gyro's range (2000 deg/s).
MAX_GYRO_RATE = 35.0
_SMALL_ANGLE = 1e-8
_EYE3 = np.eye(3)


# -- SO(3) --------------------------------------------------------------------------------------
def hat(v: npt.ArrayLike) -> FloatArray:
    """The skew-symmetric matrix ``[v]x`` with ``[v]x u = v x u``."""
    a = np.asarray(v, dtype=np.float64)
    return np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])


def exp_so3(phi: npt.ArrayLike) -> FloatArray:
    """The rotation matrix of the rotation vector ``phi`` (Rodrigues)."""
    p = np.asarray(phi, dtype=np.float64)
    angle = float(np.linalg.norm(p))
    K = hat(p)
    if angle < _SMALL_ANGLE:
        return np.eye(3) + K + 0.5 * K @ K
    return (
        np.eye(3) + math.sin(angle) / angle * K + (1.0 - math.cos(angle)) / (angle * angle) * K @ K
    )


def log_so3(R: npt.ArrayLike) -> FloatArray:
    """The rotation vector of the rotation matrix ``R`` (angle in [0, pi])."""
    M = np.asarray(R, dtype=np.float64)
    cos_angle = min(1.0, max(-1.0, 0.5 * (float(np.trace(M)) - 1.0)))
    angle = math.acos(cos_angle)
    axis = np.array([M[2, 1] - M[1, 2], M[0, 2] - M[2, 0], M[1, 0] - M[0, 1]])
    if angle < 1e-6:
        return 0.5 * axis
    if math.pi - angle < 1e-6:  # near a half turn: the axis from the symmetric part
        B = 0.5 * (M + np.eye(3))
        k = int(np.argmax(np.diag(B)))
        v = B[:, k] / math.sqrt(max(B[k, k], 1e-300))
        if float(v @ axis) < 0.0:
            v = -v
        return angle * v
    return angle / (2.0 * math.sin(angle)) * axis


def right_jacobian(phi: npt.ArrayLike) -> FloatArray:
    """SO(3)'s right Jacobian: ``Exp(phi + d) ~ Exp(phi) Exp(J_r(phi) d)``."""
    p = np.asarray(phi, dtype=np.float64)
    angle = float(np.linalg.norm(p))
    K = hat(p)
    if angle < 1e-5:
        return np.eye(3) - 0.5 * K + K @ K / 6.0
    a2 = angle * angle
    return (
        np.eye(3)
        - (1.0 - math.cos(angle)) / a2 * K
        + (angle - math.sin(angle)) / (a2 * angle) * K @ K
    )


def matrix_from_rpy(roll: float, pitch: float, yaw: float) -> FloatArray:
    """``world_from_body`` of intrinsic Z-Y-X Euler angles (``Rz(yaw) Ry(pitch) Rx(roll)``)."""
    return _euler_rotation(roll, pitch, yaw)


def rpy_from_matrix(R: npt.ArrayLike) -> FloatArray:
    """The Z-Y-X Euler angles of ``R``; at pitch +-90 degrees (where only roll -+ yaw is
    defined) roll is 0 and yaw carries the rotation about the vertical."""
    M = np.asarray(R, dtype=np.float64)
    cp = math.hypot(M[0, 0], M[1, 0])
    pitch = math.atan2(-M[2, 0], cp)
    if cp < 1e-12:
        return np.array([0.0, pitch, math.atan2(-M[0, 1], M[1, 1])])
    return np.array([math.atan2(M[2, 1], M[2, 2]), pitch, math.atan2(M[1, 0], M[0, 0])])


def rpy_from_error(roll: float, pitch: float) -> FloatArray:
    """``d(roll, pitch, yaw) / d(dtheta)`` at the nominal: how a small body-frame rotation error
    moves the Euler angles (the inverse of the Euler-rate matrix; singular at pitch +-90)."""
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    return np.array([[1.0, sr * sp / cp, cr * sp / cp], [0.0, cr, -sr], [0.0, sr / cp, cr / cp]])


# -- where the strapdown's variables are ----------------------------------------------------------
@dataclass(frozen=True)
class StrapdownIndex:
    """The start index of each 3-variable block of a layout the strapdown reads (-1: absent).

    The position, orientation, body velocity, angular velocity and linear acceleration are
    required; the angular acceleration and the driving IMU's gyro and accelerometer biases
    (``imuN_gyro_bias_x/_y/_z``, ``imuN_accel_bias_x/_y/_z``, in that order) are optional.
    """

    position: int
    orientation: int
    velocity: int
    rate: int
    acceleration: int
    angular_acceleration: int = -1
    gyro_bias: int = -1
    accel_bias: int = -1
    packed: IntArray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        packed = np.array(
            [
                self.position,
                self.orientation,
                self.velocity,
                self.rate,
                self.acceleration,
                self.angular_acceleration,
                self.gyro_bias,
                self.accel_bias,
            ],
            dtype=np.int64,
        )
        object.__setattr__(self, "packed", packed)

    @staticmethod
    def of(layout: StateLayout, imu: str = "") -> StrapdownIndex:
        """The blocks of ``layout`` (biases of the IMU sensor ``imu``, e.g. ``"imu0"``).

        Raises:
            ConfigError: naming the variables the IMU-driven model needs and the layout lacks,
                or a bias block of which only some axes are states.
        """
        needed = (
            "position",
            "orientation",
            "linear_velocity",
            "angular_velocity",
            "linear_acceleration",
        )
        starts = []
        for block in needed:
            at = layout.block(block)
            if at.shape[0] != 3:
                raise ConfigError(
                    "The IMU-driven process model needs the 3D pose, the body velocity, the "
                    "angular velocity and the linear acceleration (x y z roll pitch yaw vx vy vz "
                    f"vroll vpitch vyaw ax ay az). Got the state {layout.describe()}."
                )
            starts.append(int(at[0]))
        alpha = layout.block("angular_acceleration")
        if alpha.shape[0] not in (0, 3):
            raise ConfigError(
                "The IMU-driven process model needs all of aroll apitch ayaw or none. "
                f"Got the state {layout.describe()}."
            )

        def bias(kind: str) -> int:
            names = [f"{imu}_{kind}_bias_{axis}" for axis in "xyz"]
            found = [layout.find(name) for name in names]
            if all(i < 0 for i in found):
                return -1
            if any(i < 0 for i in found) or found != list(range(found[0], found[0] + 3)):
                raise ConfigError(
                    f"The bias states {', '.join(names)} must all be in the state, in this "
                    f"order. Got the state {layout.describe()}."
                )
            return found[0]

        return StrapdownIndex(
            position=starts[0],
            orientation=starts[1],
            velocity=starts[2],
            rate=starts[3],
            acceleration=starts[4],
            angular_acceleration=int(alpha[0]) if alpha.shape[0] else -1,
            gyro_bias=bias("gyro") if imu else -1,
            accel_bias=bias("accel") if imu else -1,
        )

    def block(self, start: int) -> IntArray:
        return np.arange(start, start + 3, dtype=np.int64)


# -- the step and its error Jacobian --------------------------------------------------------------
def _read(x: FloatArray, at: StrapdownIndex) -> tuple[FloatArray, ...]:
    def get(start: int) -> FloatArray:
        return x[start : start + 3].copy() if start >= 0 else np.zeros(3)

    return (
        get(at.position),
        get(at.velocity),
        get(at.rate),
        get(at.acceleration),
        get(at.angular_acceleration),
    )


def _held(
    x: FloatArray, at: StrapdownIndex, dt: float, hold: FloatArray | None
) -> tuple[FloatArray, ...]:
    """``_read``, with the rate and the acceleration the input has at the middle of the step:
    the held sample extrapolated by its slopes, ``hold = [since, rate slope (3), specific
    force slope (3)]`` (the input's first-order hold; ``None``: held as it is)."""
    p, v, w, a, alpha = _read(x, at)
    if hold is not None:
        mid = float(hold[0]) + 0.5 * dt
        w = w + hold[1:4] * mid
        a = a + hold[4:7] * mid
    return p, v, w, a, alpha


def _increments(
    x: FloatArray,
    R: FloatArray,
    dt: float,
    at: StrapdownIndex,
    gravity: float,
    hold: FloatArray | None,
) -> tuple[FloatArray, ...]:
    """The pieces of a step: the rotation vector ``phi``, the specific force ``f = a - R^T g``
    and the velocity and position corrections ``c_v = dt/2 phi x f``, ``c_p = dt^2/6 phi x f``
    (the specific force turns with the body during the step)."""
    _, _, w, a, alpha = _held(x, at, dt, hold)
    phi = (w + 0.5 * dt * alpha) * dt
    g_body = R.T @ np.array([0.0, 0.0, -gravity])
    f = a - g_body
    turn = np.cross(phi, f)
    return phi, f, g_body, 0.5 * dt * turn, dt * dt / 6.0 * turn


def transition(
    x: FloatArray,
    R: FloatArray,
    dt: float,
    at: StrapdownIndex,
    gravity: float,
    *,
    hold: FloatArray | None = None,
) -> tuple[FloatArray, FloatArray]:
    """The nominal state and rotation ``(x', R')`` after ``dt`` seconds (new arrays; the
    orientation entries of ``x'`` are the Euler angles of ``R'``).

    ``p' = p + R (v dt + a dt^2/2 + c_p)``, ``R' = R Exp(phi)``, ``v' = Exp(phi)^T (v + a dt +
    c_v)`` with ``phi = (w + alpha dt/2) dt`` and the corrections of the specific force turning
    with the body during the step (first order in ``phi``; gravity stays in the world frame).
    ``w`` and ``a`` are those of the middle of the step: the held sample's extrapolated by
    the slopes in ``hold`` (see ``_held``); the state keeps the sample's.
    """
    p, v, w, a, alpha = _held(x, at, dt, hold)
    w = x[at.rate : at.rate + 3]
    phi, _, _, c_v, c_p = _increments(x, R, dt, at, gravity, hold)
    E = exp_so3(phi)
    out = np.array(x, dtype=np.float64)
    R2 = R @ E
    out[at.position : at.position + 3] = p + R @ (v * dt + 0.5 * dt * dt * a + c_p)
    out[at.orientation : at.orientation + 3] = rpy_from_matrix(R2)
    out[at.velocity : at.velocity + 3] = E.T @ (v + a * dt + c_v)
    if at.angular_acceleration >= 0:
        out[at.rate : at.rate + 3] = w + alpha * dt
    return out, R2


def error_jacobian(x: FloatArray, R: FloatArray, dt: float, at: StrapdownIndex, gravity: float,
                   *, hold: FloatArray | None = None) -> FloatArray:  # fmt: skip
    """The Jacobian (n, n) of the error state after a step of ``dt`` with respect to the error
    state before it (the orientation rows and columns are ``dtheta``'s); ``hold`` as in
    :func:`transition` (the slopes are inputs: they move the point of linearisation only)."""
    n = x.shape[0]
    _, v, _, a, _ = _held(x, at, dt, hold)
    phi, f, g_body, c_v, c_p = _increments(x, R, dt, at, gravity, hold)
    E = exp_so3(phi)
    Jr = right_jacobian(phi)
    Phi, Fx, Gb = hat(phi), hat(f), hat(g_body)
    y = v * dt + 0.5 * dt * dt * a + c_p
    F = np.eye(n)
    P_, T, V, W, A = (at.block(s) for s in (at.position, at.orientation, at.velocity, at.rate,
                                              at.acceleration))  # fmt: skip
    k_v, k_p = 0.5 * dt, dt * dt / 6.0
    F[np.ix_(P_, T)] = -R @ hat(y) - k_p * R @ Phi @ Gb
    F[np.ix_(P_, V)] = R * dt
    F[np.ix_(P_, A)] = R @ (0.5 * dt * dt * np.eye(3) + k_p * Phi)
    F[np.ix_(P_, W)] = -k_p * dt * R @ Fx
    F[np.ix_(T, T)] = E.T
    F[np.ix_(T, W)] = Jr * dt
    F[np.ix_(V, V)] = E.T
    F[np.ix_(V, T)] = -k_v * E.T @ Phi @ Gb
    F[np.ix_(V, A)] = E.T @ (dt * np.eye(3) + k_v * Phi)
    dv_dphi = E.T @ hat(v + a * dt + c_v) @ Jr.T - k_v * E.T @ Fx
    F[np.ix_(V, W)] = dv_dphi * dt
    if at.angular_acceleration >= 0:
        L = at.block(at.angular_acceleration)
        h = 0.5 * dt * dt
        F[np.ix_(P_, L)] = -k_p * h * R @ Fx
        F[np.ix_(T, L)] = Jr * h
        F[np.ix_(V, L)] = dv_dphi * h
        F[np.ix_(W, L)] = np.eye(3) * dt
    return F


def input_rows(
    x: FloatArray,
    R: FloatArray,
    sample: ImuSample,
    at: StrapdownIndex,
    gravity: float,
    *,
    rate: bool = True,
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """What an IMU sample writes: the body rate and body acceleration it gives (3,) each, and
    their rows (3, n) over the error state (``dw = -R_bi db_g``; ``da = -R_bi db_a +
    [R^T g_world]x dtheta``).  ``rate=False``: the rate row is not used (zeros)."""
    n = x.shape[0]
    Rbi = sample.base_from_imu
    bg = x[at.gyro_bias : at.gyro_bias + 3] if at.gyro_bias >= 0 else np.zeros(3)
    ba = x[at.accel_bias : at.accel_bias + 3] if at.accel_bias >= 0 else np.zeros(3)
    g_body = R.T @ np.array([0.0, 0.0, -gravity])
    w = Rbi @ (sample.gyro - bg)
    a = Rbi @ (sample.accel - ba) + g_body
    H_w = np.zeros((3, n))
    H_a = np.zeros((3, n))
    if rate and at.gyro_bias >= 0:
        H_w[:, at.gyro_bias : at.gyro_bias + 3] = -Rbi
    if at.accel_bias >= 0:
        H_a[:, at.accel_bias : at.accel_bias + 3] = -Rbi
    H_a[:, at.orientation : at.orientation + 3] = hat(g_body)
    return w, a, H_w, H_a


# -- the IMU sample as the fusion loop carries it --------------------------------------------------
@runtime_checkable
class ImuFuser(Fuser, Protocol):
    """A fuser that takes IMU samples as its prediction's input (an IMU-driven filter)."""

    def fuse_imu(self, sample: ImuSample) -> Outcome:
        """Make ``sample`` the input of the prediction from its stamp on."""
        ...


@dataclass(frozen=True, slots=True, kw_only=True)
class ImuSample:
    """One sample of the IMU that drives the prediction, in the IMU's own axes.

    Attributes:
        source: e.g. ``"imu0_input"``; topic: its topic; stamp: seconds.
        gyro: angular velocity (3,), rad/s; accel: specific force (3,), m/s^2 (gravity included,
            as sensor_msgs/Imu defines it).
        gyro_variance, accel_variance: the per-sample noise variance of each axis (3,).
        base_from_imu: the mount's rotation (3, 3), ``R_base_imu``.
        threshold: the gate of the gyro when it is fused as a measurement of the rates (with
            the angular-acceleration layout); ``inf`` by default.
        packed: (7, 3), for the kernels: the gyro, the accelerometer, their variances and
            the rows of ``base_from_imu`` (derived, not an argument).
    """

    source: str
    topic: str
    stamp: float
    gyro: FloatArray
    accel: FloatArray
    gyro_variance: FloatArray
    accel_variance: FloatArray
    base_from_imu: FloatArray = field(default_factory=lambda: np.eye(3))
    threshold: float = math.inf
    packed: FloatArray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        for name in ("gyro", "accel", "gyro_variance", "accel_variance"):
            value = np.asarray(getattr(self, name), dtype=np.float64)
            if value.shape != (3,) or not np.all(np.isfinite(value)):
                raise DataError(f"{self.source}: the {name} must be 3 finite numbers. Got {value}.")
            object.__setattr__(self, name, value)
        if np.any(self.gyro_variance <= 0.0) or np.any(self.accel_variance <= 0.0):
            raise DataError(f"{self.source}: the sample's noise variances must be positive.")
        Rbi = np.asarray(self.base_from_imu, dtype=np.float64)
        if Rbi.shape != (3, 3) or not float(np.abs(Rbi @ Rbi.T - _EYE3).max()) <= 1e-6:
            raise DataError(f"{self.source}: base_from_imu must be a rotation matrix.")
        object.__setattr__(self, "base_from_imu", Rbi)
        packed = np.empty((7, 3))
        packed[0], packed[1] = self.gyro, self.accel
        packed[2], packed[3] = self.gyro_variance, self.accel_variance
        packed[4:7] = Rbi
        object.__setattr__(self, "packed", packed)

    def fuse(self, fuser: Fuser) -> Outcome:
        """An IMU sample is taken by an IMU-driven filter as its input (``fuse_imu``)."""
        take = getattr(fuser, "fuse_imu", None)  # an ImuFuser (faster than isinstance)
        if take is None:
            raise DataError(
                f"{self.source}: an IMU sample drives the prediction of an IMU-driven filter "
                f"(process_model: imu); {type(fuser).__name__} does not take one."
            )
        outcome: Outcome = take(self)
        return outcome
