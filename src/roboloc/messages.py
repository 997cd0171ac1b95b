"""Plain records of the ROS messages roboloc consumes, independent of any ROS library.

The log reader (``roboloc.io``) and the live node translate their message objects into these
records; the sensor pipeline (``roboloc.sensors``) turns them into filter measurements.  Arrays are
float64: vectors of shape (3,), quaternions (4,) in ROS order x, y, z, w, covariances as square
matrices (6, 6) or (3, 3) in the message's row-major layout.  Stamps are integer nanoseconds.
Frame ids are stored as received; the pipeline normalises them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

__all__ = [
    "ImuMsg",
    "OdometryMsg",
    "PoseMsg",
    "PoseWithCovariance",
    "SensorMsg",
    "TransformMsg",
    "TwistMsg",
    "TwistWithCovariance",
]

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True, slots=True)
class PoseWithCovariance:
    """geometry_msgs/PoseWithCovariance: position (3,), q_xyzw (4,), covariance (6, 6)."""

    position: FloatArray
    q_xyzw: FloatArray
    covariance: FloatArray


@dataclass(frozen=True, slots=True)
class TwistWithCovariance:
    """geometry_msgs/TwistWithCovariance: linear (3,), angular (3,), covariance (6, 6)."""

    linear: FloatArray
    angular: FloatArray
    covariance: FloatArray


@dataclass(frozen=True, slots=True)
class OdometryMsg:
    """nav_msgs/Odometry: pose in ``frame_id``, twist in ``child_frame_id``."""

    stamp_ns: int
    frame_id: str
    child_frame_id: str
    pose: PoseWithCovariance
    twist: TwistWithCovariance


@dataclass(frozen=True, slots=True)
class ImuMsg:
    """sensor_msgs/Imu.  A covariance whose first element is -1 means "not provided"."""

    stamp_ns: int
    frame_id: str
    q_xyzw: FloatArray
    orientation_covariance: FloatArray
    angular_velocity: FloatArray
    angular_velocity_covariance: FloatArray
    linear_acceleration: FloatArray
    linear_acceleration_covariance: FloatArray


@dataclass(frozen=True, slots=True)
class PoseMsg:
    """geometry_msgs/PoseWithCovarianceStamped."""

    stamp_ns: int
    frame_id: str
    pose: PoseWithCovariance


@dataclass(frozen=True, slots=True)
class TwistMsg:
    """geometry_msgs/TwistWithCovarianceStamped."""

    stamp_ns: int
    frame_id: str
    twist: TwistWithCovariance


@dataclass(frozen=True, slots=True)
class TransformMsg:
    """One geometry_msgs/TransformStamped: the pose of ``child_frame`` in ``parent_frame``."""

    stamp_ns: int
    parent_frame: str
    child_frame: str
    translation: FloatArray
    q_xyzw: FloatArray
    static: bool


SensorMsg = OdometryMsg | ImuMsg | PoseMsg | TwistMsg
