"""Sensor models: from a :class:`~roboloc.sim.trajectory.Truth` to stamped message records.

Each model is a frozen record of its error parameters with a ``simulate(truth, rng, start_ns)``
method returning ``(topic, receive_time_ns, record)`` items.  A message's header stamp is the
time it measures (a truth sample); it is received ``latency_s`` later, which is its log time.
Noise is drawn from the ``np.random.Generator`` passed in, nothing else is random.

* :class:`WheelOdometry` -- nav_msgs/Odometry: body twist in ``base_link`` with white noise, a
  scale error and wheel slip windows (the wheels turn faster than the ground moves); the pose
  in ``odom`` is the twist integrated, as a wheel controller does.
* :class:`Imu` -- sensor_msgs/Imu in ``imu_link``, mounted with a lever arm and a rotation:
  gyro and accelerometer white noise plus bias random walks, gravity in the specific force,
  and the orientation of an AHRS whose heading drifts as a random walk.
* :class:`PositionFix` -- a GPS-like absolute position as geometry_msgs/PoseWithCovarianceStamped
  in ``map``: white noise, outages and occasional multipath jumps.
* :class:`GroundTruth` -- nav_msgs/Odometry of the true pose and twist, for evaluation.
* :class:`VelocityCommands` -- the commanded body velocity of a scripted truth on ``/cmd_vel``
  (geometry_msgs/Twist, or TwistStamped), the peer's control input; noise free.

Covariances in the messages are what the sensor *claims* (``reported_*``, by default the true
white-noise variances); biases, drift, scale errors, slip and multipath are not in them, as on a
real robot.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from roboloc.errors import ConfigError
from roboloc.frames import matrix_from_rpy, quaternion_from_matrix, quaternion_from_rpy
from roboloc.sensing.messages import (
    ImuMsg,
    OdometryMsg,
    PoseMsg,
    PoseWithCovariance,
    TransformMsg,
    TwistWithCovariance,
    VelocityCommandMsg,
)
from roboloc.sim.trajectory import Truth

__all__ = [
    "GroundTruth",
    "Imu",
    "ImuBiasTruth",
    "Item",
    "PositionFix",
    "SlipWindow",
    "VelocityCommands",
    "WheelOdometry",
    "Window",
    "stamp_ns",
]

FloatArray = npt.NDArray[np.float64]
Item = tuple[str, int, object]
"""One message of a log: ``(topic, receive_time_ns, record)``."""
Window = tuple[float, float]
"""A time interval ``(start_s, end_s)`` in seconds from the start of the run."""

#: Variance written for message parts a sensor does not measure.
UNMEASURED_VARIANCE = 1e3
_NS_PER_S = 1_000_000_000


def stamp_ns(start_ns: int, t_s: float) -> int:
    """``start_ns`` plus ``t_s`` seconds, to the nearest nanosecond."""
    return start_ns + round(t_s * _NS_PER_S)


def _readonly(a: FloatArray) -> FloatArray:
    a.setflags(write=False)
    return a


def _stride(truth: Truth, rate_hz: float, what: str) -> int:
    """Truth samples between two messages of a sensor at ``rate_hz``."""
    if not (math.isfinite(rate_hz) and rate_hz > 0.0):
        raise ConfigError(f"The rate of the {what} must be a number > 0 Hz. Got {rate_hz!r}.")
    ratio = 1.0 / (rate_hz * truth.dt_s)
    stride = round(ratio)
    if stride < 1 or abs(ratio - stride) > 1e-6:
        raise ConfigError(
            f"The {what} rate {rate_hz} Hz must divide the truth rate {1.0 / truth.dt_s:g} Hz."
        )
    return stride


def _check_nonnegative(what: str, **values: float) -> None:
    for name, value in values.items():
        if not (math.isfinite(value) and value >= 0.0):
            raise ConfigError(f"The {what} {name!r} must be a finite number >= 0. Got {value!r}.")


def _in_windows(t: FloatArray, windows: tuple[Window, ...]) -> npt.NDArray[np.bool_]:
    inside = np.zeros(t.shape, dtype=np.bool_)
    for start, end in windows:
        inside |= (t >= start) & (t < end)
    return inside


@dataclass(frozen=True, kw_only=True)
class SlipWindow:
    """Between ``start_s`` and ``end_s`` the wheels slip by ``ratio`` (0 <= ratio < 1).

    The measured forward speed is then ``true / (1 - ratio)``: at 0.5 the wheels report twice
    the ground speed.
    """

    start_s: float
    end_s: float
    ratio: float


@dataclass(frozen=True, kw_only=True)
class WheelOdometry:
    """Wheel odometry of a differential or omnidirectional base."""

    topic: str = "/wheel/odom"
    rate_hz: float = 50.0
    latency_s: float = 0.01
    frame_id: str = "odom"
    child_frame_id: str = "base_link"
    sigma_vx_mps: float = 0.02
    sigma_vy_mps: float = 0.01
    sigma_wz_radps: float = 0.01
    scale_vx: float = 1.0
    scale_vy: float = 1.0
    scale_wz: float = 1.0
    slip: tuple[SlipWindow, ...] = ()
    reported_sigma_vx_mps: float | None = None
    reported_sigma_vy_mps: float | None = None
    reported_sigma_wz_radps: float | None = None
    pose_variance: float = 0.01
    #: report exactly zero while the robot stands still (encoders that do not tick); the
    #: noise is drawn all the same, so the other messages do not change
    exact_when_still: bool = False

    def twist_covariance(self) -> FloatArray:
        """The twist covariance written in every message (6 x 6)."""
        vx = self.sigma_vx_mps if self.reported_sigma_vx_mps is None else self.reported_sigma_vx_mps
        vy = self.sigma_vy_mps if self.reported_sigma_vy_mps is None else self.reported_sigma_vy_mps
        wz = (
            self.sigma_wz_radps
            if self.reported_sigma_wz_radps is None
            else self.reported_sigma_wz_radps
        )
        variances = [vx**2, vy**2, UNMEASURED_VARIANCE, UNMEASURED_VARIANCE, UNMEASURED_VARIANCE]
        return np.diag([*variances, wz**2])

    def simulate(self, truth: Truth, rng: np.random.Generator, start_ns: int) -> list[Item]:
        _check_nonnegative(
            "wheel odometry",
            latency_s=self.latency_s,
            sigma_vx_mps=self.sigma_vx_mps,
            sigma_vy_mps=self.sigma_vy_mps,
            sigma_wz_radps=self.sigma_wz_radps,
        )
        stride = _stride(truth, self.rate_hz, "wheel odometry")
        index = np.arange(0, len(truth), stride)
        t = truth.t[index]
        slip_factor = np.ones(t.shape)
        for window in self.slip:
            if not 0.0 <= window.ratio < 1.0:
                raise ConfigError(f"A slip ratio must be in [0, 1). Got {window.ratio}.")
            inside = (t >= window.start_s) & (t < window.end_s)
            slip_factor[inside] = 1.0 / (1.0 - window.ratio)
        noise = rng.standard_normal((t.shape[0], 3))
        vx = self.scale_vx * truth.vx[index] * slip_factor + self.sigma_vx_mps * noise[:, 0]
        vy = self.scale_vy * truth.vy[index] + self.sigma_vy_mps * noise[:, 1]
        wz = self.scale_wz * truth.wz[index] + self.sigma_wz_radps * noise[:, 2]
        if self.exact_when_still:
            still = (truth.vx[index] == 0.0) & (truth.vy[index] == 0.0) & (truth.wz[index] == 0.0)
            vx[still] = vy[still] = wz[still] = 0.0
        # dead reckoning of the measured twist, as the wheel controller integrates it
        dt = stride * truth.dt_s
        x = np.zeros(t.shape)
        y = np.zeros(t.shape)
        yaw = np.zeros(t.shape)
        for k in range(1, t.shape[0]):
            mid = yaw[k - 1] + 0.5 * wz[k - 1] * dt
            c, s = math.cos(mid), math.sin(mid)
            x[k] = x[k - 1] + (c * vx[k - 1] - s * vy[k - 1]) * dt
            y[k] = y[k - 1] + (s * vx[k - 1] + c * vy[k - 1]) * dt
            yaw[k] = yaw[k - 1] + wz[k - 1] * dt
        pose_cov = _readonly(np.eye(6) * self.pose_variance)
        twist_cov = _readonly(self.twist_covariance())
        items: list[Item] = []
        latency_ns = round(self.latency_s * _NS_PER_S)
        for k in range(t.shape[0]):
            stamp = stamp_ns(start_ns, float(t[k]))
            msg = OdometryMsg(
                stamp_ns=stamp,
                frame_id=self.frame_id,
                child_frame_id=self.child_frame_id,
                pose=PoseWithCovariance(
                    position=np.array([x[k], y[k], 0.0]),
                    q_xyzw=quaternion_from_rpy(0.0, 0.0, float(yaw[k])),
                    covariance=pose_cov,
                ),
                twist=TwistWithCovariance(
                    linear=np.array([vx[k], vy[k], 0.0]),
                    angular=np.array([0.0, 0.0, wz[k]]),
                    covariance=twist_cov,
                ),
            )
            items.append((self.topic, stamp + latency_ns, msg))
        return items


@dataclass(frozen=True)
class ImuBiasTruth:
    """The biases an :class:`Imu` drew, at its samples: ``t_s`` (n,) seconds from the start,
    ``gyro_radps`` and ``accel_mps2`` (n, 3) along the IMU's own axes."""

    t_s: FloatArray
    gyro_radps: FloatArray
    accel_mps2: FloatArray


@dataclass(frozen=True, kw_only=True)
class Imu:
    """An IMU with an AHRS orientation, mounted at ``mount_xyz_m`` rotated by ``mount_rpy_rad``.

    The mount is ``base_link -> imu_link`` (the pose of the IMU in base_link), published on
    ``/tf_static``.  Noise parameters: white noise standard deviations per sample (``sigma_*``),
    bias random walks in units per sqrt(second) (``*_bias_walk``), and the AHRS heading drift as
    a random walk of ``heading_drift_walk_rad`` rad per sqrt(second).
    """

    topic: str = "/imu/data"
    rate_hz: float = 50.0
    latency_s: float = 0.005
    frame_id: str = "imu_link"
    base_frame_id: str = "base_link"
    mount_xyz_m: tuple[float, float, float] = (0.15, -0.05, 0.25)
    mount_rpy_rad: tuple[float, float, float] = (0.0, 0.0, math.pi / 2.0)
    gravity_mps2: float = 9.80665
    sigma_gyro_radps: float = 0.005
    gyro_bias_radps: tuple[float, float, float] = (0.0, 0.0, 0.002)
    gyro_bias_walk: float = 1e-4
    sigma_accel_mps2: float = 0.05
    accel_bias_mps2: tuple[float, float, float] = (0.02, -0.01, 0.03)
    accel_bias_walk: float = 1e-3
    sigma_tilt_rad: float = 0.005
    sigma_heading_rad: float = 0.01
    heading_drift_walk_rad: float = 0.002
    reported_sigma_heading_rad: float | None = None

    def base_from_imu(self) -> tuple[FloatArray, FloatArray]:
        """Rotation (3, 3) and translation (3,) of the mount."""
        return matrix_from_rpy(*self.mount_rpy_rad), np.array(self.mount_xyz_m, dtype=np.float64)

    def static_transform(self, stamp: int) -> TransformMsg:
        rotation, translation = self.base_from_imu()
        return TransformMsg(
            stamp_ns=stamp,
            parent_frame=self.base_frame_id,
            child_frame=self.frame_id,
            translation=translation,
            q_xyzw=quaternion_from_matrix(rotation),
            static=True,
        )

    def simulate(self, truth: Truth, rng: np.random.Generator, start_ns: int) -> list[Item]:
        """The IMU's messages (:meth:`simulate_with_biases` without the biases)."""
        return self.simulate_with_biases(truth, rng, start_ns)[0]

    def simulate_with_biases(
        self, truth: Truth, rng: np.random.Generator, start_ns: int
    ) -> tuple[list[Item], ImuBiasTruth]:
        """The IMU's messages and the biases it drew (the same draws as :meth:`simulate`)."""
        _check_nonnegative(
            "IMU",
            latency_s=self.latency_s,
            sigma_gyro_radps=self.sigma_gyro_radps,
            gyro_bias_walk=self.gyro_bias_walk,
            sigma_accel_mps2=self.sigma_accel_mps2,
            accel_bias_walk=self.accel_bias_walk,
            sigma_tilt_rad=self.sigma_tilt_rad,
            sigma_heading_rad=self.sigma_heading_rad,
            heading_drift_walk_rad=self.heading_drift_walk_rad,
        )
        stride = _stride(truth, self.rate_hz, "IMU")
        index = np.arange(0, len(truth), stride)
        n = index.shape[0]
        dt = stride * truth.dt_s
        R_bi, r = self.base_from_imu()
        wz, dwz = truth.wz[index], truth.dwz[index]
        zeros = np.zeros(n)
        omega_b = np.stack([zeros, zeros, wz], axis=1)
        # acceleration of the IMU point: body acceleration + alpha x r + w x (w x r)
        accel_b = np.stack(
            [
                truth.ax[index] - dwz * r[1] - wz * wz * r[0],
                truth.ay[index] + dwz * r[0] - wz * wz * r[1],
                zeros,
            ],
            axis=1,
        )
        specific_force_b = accel_b + np.array([0.0, 0.0, self.gravity_mps2])

        def walk(start: tuple[float, float, float], density: float) -> FloatArray:
            steps = rng.standard_normal((n, 3)) * density * math.sqrt(dt)
            steps[0] = 0.0
            return np.array(start, dtype=np.float64) + np.cumsum(steps, axis=0)

        gyro_bias = walk(self.gyro_bias_radps, self.gyro_bias_walk)
        gyro = omega_b @ R_bi + gyro_bias + self.sigma_gyro_radps * rng.standard_normal((n, 3))
        accel_bias = walk(self.accel_bias_mps2, self.accel_bias_walk)
        accel = (
            specific_force_b @ R_bi
            + accel_bias
            + self.sigma_accel_mps2 * rng.standard_normal((n, 3))
        )
        drift_steps = rng.standard_normal(n) * self.heading_drift_walk_rad * math.sqrt(dt)
        drift_steps[0] = 0.0
        drift = np.cumsum(drift_steps)
        tilt_noise = self.sigma_tilt_rad * rng.standard_normal((n, 2))
        heading_noise = self.sigma_heading_rad * rng.standard_normal(n)
        heading_sigma = (
            self.sigma_heading_rad
            if self.reported_sigma_heading_rad is None
            else self.reported_sigma_heading_rad
        )
        orientation_cov = _readonly(
            np.diag([self.sigma_tilt_rad**2, self.sigma_tilt_rad**2, heading_sigma**2])
        )
        gyro_cov = _readonly(np.eye(3) * self.sigma_gyro_radps**2)
        accel_cov = _readonly(np.eye(3) * self.sigma_accel_mps2**2)
        latency_ns = round(self.latency_s * _NS_PER_S)
        items: list[Item] = []
        yaw = truth.yaw[index]
        for k in range(n):
            world_from_base = matrix_from_rpy(
                float(tilt_noise[k, 0]),
                float(tilt_noise[k, 1]),
                float(yaw[k] + drift[k] + heading_noise[k]),
            )
            stamp = stamp_ns(start_ns, float(truth.t[index[k]]))
            msg = ImuMsg(
                stamp_ns=stamp,
                frame_id=self.frame_id,
                q_xyzw=quaternion_from_matrix(world_from_base @ R_bi),
                orientation_covariance=orientation_cov,
                angular_velocity=gyro[k].copy(),
                angular_velocity_covariance=gyro_cov,
                linear_acceleration=accel[k].copy(),
                linear_acceleration_covariance=accel_cov,
            )
            items.append((self.topic, stamp + latency_ns, msg))
        return items, ImuBiasTruth(truth.t[index].copy(), gyro_bias, accel_bias)


@dataclass(frozen=True, kw_only=True)
class PositionFix:
    """A GPS-like absolute position in ``map``, sent as PoseWithCovarianceStamped.

    Multipath: jumps start as a Poisson process of ``multipath_rate_hz``; each shifts the fixes
    by ``multipath_offset_m`` in a random direction for ``multipath_duration_s``.  No fix is sent
    inside an ``outages`` window.  The orientation is not measured (identity quaternion, huge
    variance).
    """

    topic: str = "/gps/pose"
    rate_hz: float = 5.0
    latency_s: float = 0.1
    frame_id: str = "map"
    sigma_xy_m: float = 0.5
    sigma_z_m: float = 1.0
    reported_sigma_xy_m: float | None = None
    outages: tuple[Window, ...] = ()
    multipath_rate_hz: float = 0.0
    multipath_offset_m: float = 8.0
    multipath_duration_s: float = 2.0
    multipath: tuple[Window, ...] = field(default=())

    def covariance(self) -> FloatArray:
        sigma = self.sigma_xy_m if self.reported_sigma_xy_m is None else self.reported_sigma_xy_m
        rot = UNMEASURED_VARIANCE * 1e3
        return np.diag([sigma**2, sigma**2, self.sigma_z_m**2, rot, rot, rot])

    def multipath_windows(self, truth: Truth, rng: np.random.Generator) -> tuple[Window, ...]:
        """The scripted ``multipath`` windows plus random ones drawn at ``multipath_rate_hz``."""
        windows = list(self.multipath)
        if self.multipath_rate_hz > 0.0:
            count = int(rng.poisson(self.multipath_rate_hz * truth.duration_s))
            starts = np.sort(rng.uniform(0.0, truth.duration_s, count))
            windows.extend((float(s), float(s) + self.multipath_duration_s) for s in starts)
        return tuple(sorted(windows))

    def draw_errors(
        self, truth: Truth, rng: np.random.Generator
    ) -> tuple[npt.NDArray[np.int64], FloatArray, npt.NDArray[np.bool_]]:
        """The truth samples measured, the error of each fix (white noise plus multipath;
        (N, 3) metres) and whether it is sent (outside every outage)."""
        _check_nonnegative(
            "position fix",
            latency_s=self.latency_s,
            sigma_xy_m=self.sigma_xy_m,
            sigma_z_m=self.sigma_z_m,
            multipath_rate_hz=self.multipath_rate_hz,
            multipath_offset_m=self.multipath_offset_m,
        )
        stride = _stride(truth, self.rate_hz, "position fix")
        index = np.arange(0, len(truth), stride)
        t = truth.t[index]
        noise = rng.standard_normal((t.shape[0], 3)) * np.array(
            [self.sigma_xy_m, self.sigma_xy_m, self.sigma_z_m]
        )
        offset = np.zeros((t.shape[0], 3))
        for start, end in self.multipath_windows(truth, rng):
            angle = rng.uniform(-math.pi, math.pi)
            inside = (t >= start) & (t < end)
            offset[inside, 0] += self.multipath_offset_m * math.cos(angle)
            offset[inside, 1] += self.multipath_offset_m * math.sin(angle)
        sent = ~_in_windows(t, self.outages)
        return index, noise + offset, sent

    def simulate(self, truth: Truth, rng: np.random.Generator, start_ns: int) -> list[Item]:
        index, error, sent = self.draw_errors(truth, rng)
        t = truth.t[index]
        position = np.stack([truth.x[index], truth.y[index], np.zeros(t.shape[0])], axis=1)
        position = position + error
        covariance = _readonly(self.covariance())
        identity = _readonly(np.array([0.0, 0.0, 0.0, 1.0]))
        latency_ns = round(self.latency_s * _NS_PER_S)
        items: list[Item] = []
        for k in np.flatnonzero(sent):
            stamp = stamp_ns(start_ns, float(t[k]))
            msg = PoseMsg(
                stamp_ns=stamp,
                frame_id=self.frame_id,
                pose=PoseWithCovariance(
                    position=position[k].copy(), q_xyzw=identity, covariance=covariance
                ),
            )
            items.append((self.topic, stamp + latency_ns, msg))
        return items


@dataclass(frozen=True, kw_only=True)
class GroundTruth:
    """The true pose (in ``map``) and body twist as nav_msgs/Odometry, without noise."""

    topic: str = "/ground_truth/odom"
    rate_hz: float = 50.0
    frame_id: str = "map"
    child_frame_id: str = "base_link"

    def simulate(self, truth: Truth, rng: np.random.Generator, start_ns: int) -> list[Item]:
        stride = _stride(truth, self.rate_hz, "ground truth")
        zero6 = _readonly(np.zeros((6, 6)))
        items: list[Item] = []
        for k in range(0, len(truth), stride):
            stamp = stamp_ns(start_ns, float(truth.t[k]))
            msg = OdometryMsg(
                stamp_ns=stamp,
                frame_id=self.frame_id,
                child_frame_id=self.child_frame_id,
                pose=PoseWithCovariance(
                    position=np.array([truth.x[k], truth.y[k], 0.0]),
                    q_xyzw=quaternion_from_rpy(0.0, 0.0, float(truth.yaw[k])),
                    covariance=zero6,
                ),
                twist=TwistWithCovariance(
                    linear=np.array([truth.vx[k], truth.vy[k], 0.0]),
                    angular=np.array([0.0, 0.0, truth.wz[k]]),
                    covariance=zero6,
                ),
            )
            items.append((self.topic, stamp, msg))
        return items


@dataclass(frozen=True, kw_only=True)
class VelocityCommands:
    """The commands a controller sends: the scripted target velocity, on ``topic``.

    A command is received when it is issued (its log time is the truth sample's time).  A plain
    geometry_msgs/Twist (``stamped`` false) has no header, so that log time is its time; a
    TwistStamped (``stamped`` true) carries the same time in its header, in ``frame_id``.
    """

    topic: str = "/cmd_vel"
    rate_hz: float = 20.0
    stamped: bool = False
    frame_id: str = "base_link"

    def simulate(self, truth: Truth, rng: np.random.Generator, start_ns: int) -> list[Item]:
        """The command items; ``rng`` is not drawn from (commands are exact).

        Raises:
            ConfigError: for a truth without commands (a random walk) or a bad rate.
        """
        commands = truth.commands
        if commands is None:
            raise ConfigError(
                "Velocity commands need a scripted truth (its segment targets); a random walk "
                "has no commands."
            )
        stride = _stride(truth, self.rate_hz, "velocity commands")
        items: list[Item] = []
        for k in range(0, len(truth), stride):
            stamp = stamp_ns(start_ns, float(truth.t[k]))
            vx, vy, wz = (float(v) for v in commands[k])
            msg = VelocityCommandMsg(
                stamp_ns=stamp,
                frame_id=self.frame_id if self.stamped else "",
                linear=np.array([vx, vy, 0.0]),
                angular=np.array([0.0, 0.0, wz]),
                stamped=self.stamped,
            )
            items.append((self.topic, stamp, msg))
        return items
