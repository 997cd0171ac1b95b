"""The records of the fixed-layout messages from their float64 runs, for the direct decoders.

After their header (and Odometry's child frame id), sensor_msgs/Imu, nav_msgs/Odometry and the
stamped pose and twist with covariance are a fixed run of float64 in the same order in ROS 1
and in CDR: these build the records of :mod:`roboloc.sensing.messages` from that run, as views
of one array the decoder owns.
"""

from __future__ import annotations

import numpy as np

from roboloc.sensing.messages import (
    ImuMsg,
    OdometryMsg,
    PoseMsg,
    PoseWithCovariance,
    TwistMsg,
    TwistWithCovariance,
)

__all__ = [
    "IMU_DOUBLES",
    "ODOMETRY_DOUBLES",
    "POSE_DOUBLES",
    "TWIST_DOUBLES",
    "imu_record",
    "odometry_record",
    "pose_record",
    "twist_record",
]

IMU_DOUBLES = 4 + 9 + 3 + 9 + 3 + 9
POSE_DOUBLES = 3 + 4 + 36
TWIST_DOUBLES = 3 + 3 + 36
ODOMETRY_DOUBLES = POSE_DOUBLES + TWIST_DOUBLES


def _pose(d: np.ndarray) -> PoseWithCovariance:
    return PoseWithCovariance(position=d[0:3], q_xyzw=d[3:7], covariance=d[7:43].reshape(6, 6))


def _twist(d: np.ndarray) -> TwistWithCovariance:
    return TwistWithCovariance(linear=d[0:3], angular=d[3:6], covariance=d[6:42].reshape(6, 6))


def imu_record(stamp_ns: int, frame_id: str, d: np.ndarray) -> ImuMsg:
    """An Imu: orientation, angular velocity, linear acceleration, each with its covariance."""
    return ImuMsg(
        stamp_ns=stamp_ns,
        frame_id=frame_id,
        q_xyzw=d[0:4],
        orientation_covariance=d[4:13].reshape(3, 3),
        angular_velocity=d[13:16],
        angular_velocity_covariance=d[16:25].reshape(3, 3),
        linear_acceleration=d[25:28],
        linear_acceleration_covariance=d[28:37].reshape(3, 3),
    )


def odometry_record(
    stamp_ns: int, frame_id: str, child_frame_id: str, d: np.ndarray
) -> OdometryMsg:
    """An Odometry: the pose with its covariance, then the twist with its covariance."""
    return OdometryMsg(
        stamp_ns=stamp_ns,
        frame_id=frame_id,
        child_frame_id=child_frame_id,
        pose=_pose(d[:POSE_DOUBLES]),
        twist=_twist(d[POSE_DOUBLES:]),
    )


def pose_record(stamp_ns: int, frame_id: str, d: np.ndarray) -> PoseMsg:
    """A PoseWithCovarianceStamped."""
    return PoseMsg(stamp_ns=stamp_ns, frame_id=frame_id, pose=_pose(d))


def twist_record(stamp_ns: int, frame_id: str, d: np.ndarray) -> TwistMsg:
    """A TwistWithCovarianceStamped."""
    return TwistMsg(stamp_ns=stamp_ns, frame_id=frame_id, twist=_twist(d))
