"""The ``nose_up`` simulation: a body that pitches through +-90 degrees and back, in 3D.

The planar truth of :mod:`roboloc.sim.trajectory` cannot pitch, so this scenario has its own:
the attitude integrates a body rate whose pitch component swings the nose up past the vertical
(``pitch_amplitude_rad``, 100 degrees by default) and down past it the other way, with a small
roll and yaw rate on top, while the body moves along a smooth 3D curve.  It is what an
Euler-rate model cannot follow (``1 / cos(pitch)`` in its kinematics) and what the IMU-driven
model (``process_model: imu``, docs/imu.md) must.

The sensors: an IMU in ``base_link`` (sensor_msgs/Imu on ``/imu/data``: gyro and specific force
with white noise and constant biases, no orientation), a pose sensor (geometry_msgs/
PoseWithCovarianceStamped on ``/pose``: position and full orientation with white noise, the
orientation noise a body-frame rotation) and the ground truth (nav_msgs/Odometry on
``/ground_truth/odom``).  Everything is drawn from one ``np.random.Generator``.
``examples/imu/nose_up.yaml`` fuses it.  Units: metres, radians, seconds.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from roboloc.core.strapdown import exp_so3
from roboloc.errors import ConfigError
from roboloc.frames import quaternion_from_matrix
from roboloc.io import write_records
from roboloc.sensing.messages import (
    ImuMsg,
    OdometryMsg,
    PoseMsg,
    PoseWithCovariance,
    TwistWithCovariance,
)
from roboloc.sim.sensors import Item, stamp_ns

__all__ = ["NoseUp", "NoseUpRun", "NoseUpTruth", "write_nose_up_log"]

FloatArray = npt.NDArray[np.float64]
_G = 9.80665


@dataclass(frozen=True, eq=False)
class NoseUpTruth:
    """The true motion every ``dt_s``: ``t`` (N,), ``position`` (N, 3) and ``accel_world``
    (N, 3) in the world, ``rotation`` (N, 3, 3) ``world_from_body``, ``velocity_body`` and
    ``rate_body`` (N, 3)."""

    dt_s: float
    t: FloatArray
    position: FloatArray
    rotation: FloatArray
    velocity_body: FloatArray
    rate_body: FloatArray
    accel_world: FloatArray


@dataclass(frozen=True, eq=False)
class NoseUpRun:
    """A simulated ``nose_up`` log: its messages by receive time, the truth, the start time."""

    truth: NoseUpTruth
    items: tuple[Item, ...]
    start_ns: int


@dataclass(frozen=True, kw_only=True)
class NoseUp:
    """The scenario's parameters (see the module docstring)."""

    duration_s: float = 40.0
    truth_dt_s: float = 0.001
    pitch_amplitude_rad: float = math.radians(120.0)
    pitch_period_s: float = 20.0
    imu_rate_hz: float = 100.0
    sigma_gyro_radps: float = 0.002
    sigma_accel_mps2: float = 0.02
    gyro_bias_radps: tuple[float, float, float] = (0.003, -0.002, 0.004)
    accel_bias_mps2: tuple[float, float, float] = (0.03, -0.02, 0.04)
    pose_rate_hz: float = 10.0
    sigma_position_m: float = 0.05
    sigma_orientation_rad: float = 0.01
    truth_rate_hz: float = 50.0

    def __post_init__(self) -> None:
        for name in ("duration_s", "truth_dt_s", "pitch_period_s", "imu_rate_hz"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ConfigError(f"The '{name}' of nose_up must be positive. Got {value!r}.")
        for name in ("pose_rate_hz", "truth_rate_hz"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ConfigError(f"The '{name}' of nose_up must be positive. Got {value!r}.")

    def rate(self, t: float) -> FloatArray:
        """The body rate (3,) at ``t``: the pitch swing plus a small roll and yaw rate."""
        w = 2.0 * math.pi / self.pitch_period_s
        return np.array(
            [
                0.05 * math.sin(0.7 * t),
                self.pitch_amplitude_rad * w * math.cos(w * t),
                0.04 * math.cos(0.5 * t),
            ]
        )

    def truth(self) -> NoseUpTruth:
        """The truth, integrated at ``truth_dt_s`` (midpoint rates on SO(3))."""
        dt = self.truth_dt_s
        n = round(self.duration_s / dt) + 1
        t = np.arange(n, dtype=np.float64) * dt
        position = np.stack([2.0 * np.sin(0.2 * t), 1.5 * (1 - np.cos(0.3 * t)),
                             0.5 * np.sin(0.4 * t)], axis=1)  # fmt: skip
        velocity = np.stack([0.4 * np.cos(0.2 * t), 0.45 * np.sin(0.3 * t),
                             0.2 * np.cos(0.4 * t)], axis=1)  # fmt: skip
        accel = np.stack([-0.08 * np.sin(0.2 * t), 0.135 * np.cos(0.3 * t),
                          -0.08 * np.sin(0.4 * t)], axis=1)  # fmt: skip
        rotation = np.empty((n, 3, 3))
        rate = np.empty((n, 3))
        R = np.eye(3)
        for k in range(n):
            rotation[k] = R
            rate[k] = self.rate(float(t[k]))
            R = R @ exp_so3(self.rate(float(t[k]) + 0.5 * dt) * dt)
        velocity_body = np.einsum("nji,nj->ni", rotation, velocity)
        return NoseUpTruth(dt, t, position, rotation, velocity_body, rate, accel)

    def simulate(self, rng: np.random.Generator, *, start_ns: int = 1_000_000_000_000) -> NoseUpRun:
        """The truth and every sensor's messages, drawing from ``rng`` only."""
        truth = self.truth()
        items: list[Item] = []
        imu_stride = max(1, round(1.0 / (self.imu_rate_hz * truth.dt_s)))
        gyro_cov = np.eye(3).ravel() * self.sigma_gyro_radps**2
        accel_cov = np.eye(3).ravel() * self.sigma_accel_mps2**2
        no_orientation = np.array([-1.0] + [0.0] * 8)
        gravity = np.array([0.0, 0.0, _G])
        for k in range(0, len(truth.t), imu_stride):
            R = truth.rotation[k]
            gyro = truth.rate_body[k] + self.gyro_bias_radps
            gyro = gyro + self.sigma_gyro_radps * rng.standard_normal(3)
            force = R.T @ (truth.accel_world[k] + gravity) + self.accel_bias_mps2
            force = force + self.sigma_accel_mps2 * rng.standard_normal(3)
            stamp = stamp_ns(start_ns, float(truth.t[k]))
            msg = ImuMsg(
                stamp_ns=stamp, frame_id="base_link", q_xyzw=np.array([0.0, 0.0, 0.0, 1.0]),
                orientation_covariance=no_orientation, angular_velocity=gyro,
                angular_velocity_covariance=gyro_cov, linear_acceleration=force,
                linear_acceleration_covariance=accel_cov,
            )  # fmt: skip
            items.append(("/imu/data", stamp, msg))
        pose_stride = max(1, round(1.0 / (self.pose_rate_hz * truth.dt_s)))
        cov = np.diag([self.sigma_position_m**2] * 3 + [self.sigma_orientation_rad**2] * 3)
        for k in range(0, len(truth.t), pose_stride):
            noisy = truth.rotation[k] @ exp_so3(self.sigma_orientation_rad * rng.standard_normal(3))
            stamp = stamp_ns(start_ns, float(truth.t[k]))
            pose = PoseWithCovariance(
                position=truth.position[k] + self.sigma_position_m * rng.standard_normal(3),
                q_xyzw=quaternion_from_matrix(noisy),
                covariance=cov,
            )
            items.append(("/pose", stamp, PoseMsg(stamp_ns=stamp, frame_id="map", pose=pose)))
        truth_stride = max(1, round(1.0 / (self.truth_rate_hz * truth.dt_s)))
        zero6 = np.zeros((6, 6))
        for k in range(0, len(truth.t), truth_stride):
            stamp = stamp_ns(start_ns, float(truth.t[k]))
            odom = OdometryMsg(
                stamp_ns=stamp, frame_id="map", child_frame_id="base_link",
                pose=PoseWithCovariance(position=truth.position[k].copy(),
                                        q_xyzw=quaternion_from_matrix(truth.rotation[k]),
                                        covariance=zero6),
                twist=TwistWithCovariance(linear=truth.velocity_body[k].copy(),
                                          angular=truth.rate_body[k].copy(), covariance=zero6),
            )  # fmt: skip
            items.append(("/ground_truth/odom", stamp, odom))
        items.sort(key=lambda item: item[1])
        return NoseUpRun(truth, tuple(items), start_ns)


def write_nose_up_log(path: str | os.PathLike[str], run: NoseUpRun) -> None:
    """Write a simulated ``nose_up`` run as a ROS log (the extension picks the format)."""
    write_records(path, list(run.items))
