"""Conversion of ROS message objects into the plain records of :mod:`roboloc.sensing.messages`.

The converters read attributes only, so they accept any object laid out like the ROS message:
rosbags' deserialized dataclasses, rclpy messages and rospy messages alike.  Stamps may be
``sec``/``nanosec`` (ROS 2, rosbags) or ``secs``/``nsecs`` (rospy).  Arrays are copied into new
float64 numpy arrays, so a record never aliases a deserialization buffer.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from roboloc.errors import DataError
from roboloc.sensing.messages import (
    FloatArray,
    ImuMsg,
    LandmarkObservationMsg,
    MagneticFieldMsg,
    NavSatFixMsg,
    OdometryMsg,
    PoseMsg,
    PoseWithCovariance,
    RangeObservationMsg,
    TransformMsg,
    TwistMsg,
    TwistWithCovariance,
    VelocityCommandMsg,
    WheelSpeedsMsg,
    stamp_ns_from,
)

__all__ = ["CONVERTED_TYPES", "TF_TYPES", "converter_for", "to_record"]

# a converter takes (message, static_tf) and returns the record
Converter = Callable[[Any, bool], object]


def _stamp_ns(stamp: Any) -> int:
    try:
        return stamp_ns_from(int(stamp.sec), int(stamp.nanosec))
    except AttributeError:
        # rospy's Time spells its fields secs / nsecs
        return stamp_ns_from(int(stamp.secs), int(stamp.nsecs))


def _vector3(v: Any) -> FloatArray:
    return np.array((v.x, v.y, v.z), dtype=np.float64)


def _quaternion_xyzw(q: Any) -> FloatArray:
    return np.array((q.x, q.y, q.z, q.w), dtype=np.float64)


def _covariance(values: Any, n: int) -> FloatArray:
    matrix = np.array(values, dtype=np.float64)
    if matrix.size != n * n:
        raise ValueError(f"a covariance must have {n * n} values, got {matrix.size}")
    return matrix.reshape(n, n)


def _pose_with_covariance(p: Any) -> PoseWithCovariance:
    pose = p.pose
    return PoseWithCovariance(
        position=_vector3(pose.position),
        q_xyzw=_quaternion_xyzw(pose.orientation),
        covariance=_covariance(p.covariance, 6),
    )


def _twist_with_covariance(t: Any) -> TwistWithCovariance:
    twist = t.twist
    return TwistWithCovariance(
        linear=_vector3(twist.linear),
        angular=_vector3(twist.angular),
        covariance=_covariance(t.covariance, 6),
    )


def _odometry(msg: Any, static_tf: bool) -> OdometryMsg:
    header = msg.header
    return OdometryMsg(
        stamp_ns=_stamp_ns(header.stamp),
        frame_id=str(header.frame_id),
        child_frame_id=str(msg.child_frame_id),
        pose=_pose_with_covariance(msg.pose),
        twist=_twist_with_covariance(msg.twist),
    )


def _imu(msg: Any, static_tf: bool) -> ImuMsg:
    header = msg.header
    return ImuMsg(
        stamp_ns=_stamp_ns(header.stamp),
        frame_id=str(header.frame_id),
        q_xyzw=_quaternion_xyzw(msg.orientation),
        orientation_covariance=_covariance(msg.orientation_covariance, 3),
        angular_velocity=_vector3(msg.angular_velocity),
        angular_velocity_covariance=_covariance(msg.angular_velocity_covariance, 3),
        linear_acceleration=_vector3(msg.linear_acceleration),
        linear_acceleration_covariance=_covariance(msg.linear_acceleration_covariance, 3),
    )


def _magnetic_field(msg: Any, static_tf: bool) -> MagneticFieldMsg:
    header = msg.header
    return MagneticFieldMsg(
        stamp_ns=_stamp_ns(header.stamp),
        frame_id=str(header.frame_id),
        field_tesla=_vector3(msg.magnetic_field),
        covariance=_covariance(msg.magnetic_field_covariance, 3),
    )


def _pose(msg: Any, static_tf: bool) -> PoseMsg:
    header = msg.header
    return PoseMsg(
        stamp_ns=_stamp_ns(header.stamp),
        frame_id=str(header.frame_id),
        pose=_pose_with_covariance(msg.pose),
    )


def _twist(msg: Any, static_tf: bool) -> TwistMsg:
    header = msg.header
    return TwistMsg(
        stamp_ns=_stamp_ns(header.stamp),
        frame_id=str(header.frame_id),
        twist=_twist_with_covariance(msg.twist),
    )


def _velocity_command(msg: Any, static_tf: bool) -> VelocityCommandMsg:
    """geometry_msgs/Twist: no header, so no stamp (0) and no frame."""
    return VelocityCommandMsg(
        stamp_ns=0,
        frame_id="",
        linear=_vector3(msg.linear),
        angular=_vector3(msg.angular),
        stamped=False,
    )


def _velocity_command_stamped(msg: Any, static_tf: bool) -> VelocityCommandMsg:
    header = msg.header
    twist = msg.twist
    return VelocityCommandMsg(
        stamp_ns=_stamp_ns(header.stamp),
        frame_id=str(header.frame_id),
        linear=_vector3(twist.linear),
        angular=_vector3(twist.angular),
        stamped=True,
    )


def _tf(msg: Any, static_tf: bool) -> list[TransformMsg]:
    records = []
    for t in msg.transforms:
        header = t.header
        transform = t.transform
        records.append(
            TransformMsg(
                stamp_ns=_stamp_ns(header.stamp),
                parent_frame=str(header.frame_id),
                child_frame=str(t.child_frame_id),
                translation=_vector3(transform.translation),
                q_xyzw=_quaternion_xyzw(transform.rotation),
                static=static_tf,
            )
        )
    return records


def _range_observation(msg: Any, static_tf: bool) -> RangeObservationMsg:
    header = msg.header
    return RangeObservationMsg(
        stamp_ns=_stamp_ns(header.stamp),
        frame_id=str(header.frame_id),
        id=str(msg.id),
        range=float(msg.range),
        variance=float(msg.variance),
    )


def _landmark_observation(msg: Any, static_tf: bool) -> LandmarkObservationMsg:
    header = msg.header
    return LandmarkObservationMsg(
        stamp_ns=_stamp_ns(header.stamp),
        frame_id=str(header.frame_id),
        id=str(msg.id),
        range=float(msg.range),
        bearing=float(msg.bearing),
        range_variance=float(msg.range_variance),
        bearing_variance=float(msg.bearing_variance),
    )


def _wheel_speeds(msg: Any, static_tf: bool) -> WheelSpeedsMsg:
    header = msg.header
    return WheelSpeedsMsg(
        stamp_ns=_stamp_ns(header.stamp),
        frame_id=str(header.frame_id),
        left=float(msg.left),
        right=float(msg.right),
        left_variance=float(msg.left_variance),
        right_variance=float(msg.right_variance),
    )


def _navsat_fix(msg: Any, static_tf: bool) -> NavSatFixMsg:
    header = msg.header
    return NavSatFixMsg(
        stamp_ns=_stamp_ns(header.stamp),
        frame_id=str(header.frame_id),
        status=int(msg.status.status),
        service=int(msg.status.service),
        latitude_deg=float(msg.latitude),
        longitude_deg=float(msg.longitude),
        altitude_m=float(msg.altitude),
        position_covariance=_covariance(msg.position_covariance, 3),
        covariance_type=int(msg.position_covariance_type),
    )


_BY_TYPE: dict[str, Converter] = {
    "nav_msgs/msg/Odometry": _odometry,
    "sensor_msgs/msg/Imu": _imu,
    "sensor_msgs/msg/MagneticField": _magnetic_field,
    "sensor_msgs/msg/NavSatFix": _navsat_fix,
    "geometry_msgs/msg/PoseWithCovarianceStamped": _pose,
    "geometry_msgs/msg/TwistWithCovarianceStamped": _twist,
    # commanded velocities (the control input, cmd_vel)
    "geometry_msgs/msg/Twist": _velocity_command,
    "geometry_msgs/msg/TwistStamped": _velocity_command_stamped,
    "tf2_msgs/msg/TFMessage": _tf,
    # the transform message of ROS 1's deprecated tf package has the same layout
    "tf/msg/tfMessage": _tf,
    # roboloc's own observation types (roboloc.msg)
    "roboloc_msgs/msg/RangeObservation": _range_observation,
    "roboloc_msgs/msg/LandmarkObservation": _landmark_observation,
    "roboloc_msgs/msg/WheelSpeeds": _wheel_speeds,
}

#: Message types (ROS 2 spelling) that :func:`to_record` turns into records.
CONVERTED_TYPES: frozenset[str] = frozenset(_BY_TYPE)
#: Message types that carry transforms and become ``list[TransformMsg]``.
TF_TYPES: frozenset[str] = frozenset({"tf2_msgs/msg/TFMessage", "tf/msg/tfMessage"})


def _normalize_msgtype(msgtype: str) -> str:
    """``nav_msgs/Odometry`` (ROS 1, rospy's ``_type``) -> ``nav_msgs/msg/Odometry``."""
    package, sep, name = msgtype.partition("/")
    if sep and "/" not in name:
        return f"{package}/msg/{name}"
    return msgtype


def converter_for(msgtype: str) -> Converter | None:
    """The converter of a message type in either spelling, or ``None`` for other types."""
    converter = _BY_TYPE.get(msgtype)
    if converter is None:
        converter = _BY_TYPE.get(_normalize_msgtype(msgtype))
    return converter


def to_record(msg: object, msgtype: str, *, topic: str, static_tf: bool = False) -> object:
    """Convert one ROS message object into a roboloc record.

    Args:
        msg: the message, any object with the attribute names of the ROS message.
        msgtype: its type, as ``nav_msgs/msg/Odometry`` or ``nav_msgs/Odometry``.
        topic: the topic it came on (used in error messages).
        static_tf: mark the transforms of a TF message as static (``/tf_static``).

    Returns:
        An :class:`~roboloc.sensing.messages.OdometryMsg`,
        :class:`~roboloc.sensing.messages.ImuMsg`,
        :class:`~roboloc.sensing.messages.MagneticFieldMsg`,
        :class:`~roboloc.sensing.messages.PoseMsg` or
        :class:`~roboloc.sensing.messages.TwistMsg`; a
        :class:`~roboloc.sensing.messages.VelocityCommandMsg` for Twist and TwistStamped; a
        ``list[TransformMsg]`` for ``tf2_msgs/msg/TFMessage``; and ``msg`` itself, unchanged, for
        any other type.

    Raises:
        DataError: naming the topic and type when the message lacks a field or has a
            covariance of the wrong size.
    """
    converter = converter_for(msgtype)
    if converter is None:
        return msg
    try:
        return converter(msg, static_tf)
    except (AttributeError, TypeError, ValueError) as err:
        raise DataError(f"A {msgtype} message on topic '{topic}' cannot be read: {err}.") from err
