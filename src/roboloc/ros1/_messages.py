"""roboloc records and estimates to and from rospy message objects.

Incoming messages go through :func:`roboloc.io.to_record` (it reads rospy's ``secs``/``nsecs``
stamps and ``_type`` names); this module holds the other direction: the filtered odometry,
acceleration, transforms and diagnostics the node publishes, and the message class of each
sensor kind (the kind's ROS message type in :data:`~roboloc.config.sensor_kinds.SENSOR_TABLE`,
matched to the rospy classes here).  Importing it needs Debian's rospy message packages.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
import rospy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import (
    AccelWithCovarianceStamped,
    PoseWithCovarianceStamped,
    TransformStamped,
    TwistWithCovarianceStamped,
)
from nav_msgs.msg import Odometry
from sensor_msgs.msg import Imu, MagneticField

from roboloc.config import SensorConfig
from roboloc.config.sensor_kinds import SENSOR_TABLE
from roboloc.core.state import Gaussian
from roboloc.diagnostics import TopicStats
from roboloc.errors import ConfigError
from roboloc.frames import Transform, estimate_pose

__all__ = [
    "MESSAGE_CLASSES",
    "ROS1_SENSOR_CLASSES",
    "accel_message",
    "diagnostics_message",
    "message_class",
    "odometry_message",
    "ros_time",
    "transform_message",
]


def _ros2_name(message_class: Any) -> str:
    """rospy's ``_type`` (``nav_msgs/Odometry``) in the table's spelling (``nav_msgs/msg/...``)."""
    package, _, name = str(message_class._type).partition("/")
    return f"{package}/msg/{name}"


#: The rospy classes of the sensor messages the live node can subscribe to, by ROS 2 type name.
#: roboloc's own types (``roboloc_msgs``) are not built for ROS 1 and are not among them.
ROS1_SENSOR_CLASSES: Mapping[str, Any] = {
    _ros2_name(c): c
    for c in (Odometry, Imu, MagneticField, PoseWithCovarianceStamped, TwistWithCovarianceStamped)
}

#: The message class a sensor of each kind subscribes with (the kinds that have one).
MESSAGE_CLASSES: Mapping[str, Any] = {
    spec.kind: ROS1_SENSOR_CLASSES[spec.message_type]
    for spec in SENSOR_TABLE.values()
    if spec.message_type in ROS1_SENSOR_CLASSES
}


def message_class(sensor: SensorConfig, topic: str) -> Any:
    """The rospy class ``sensor`` subscribes to ``topic`` with.

    Raises:
        ConfigError: for a kind whose message type has no ROS 1 class.
    """
    found = MESSAGE_CLASSES.get(sensor.kind)
    if found is None:
        supported = ", ".join(f"{kind}N" for kind in MESSAGE_CLASSES)
        raise ConfigError(
            f"The live ROS 1 node cannot subscribe to sensor '{sensor.name}' ({topic}): "
            f"{sensor.kind} sensors have no ROS 1 message type yet "
            f"({SENSOR_TABLE[sensor.kind].message_type}). Supported: {supported}."
        )
    return found


def ros_time(seconds: float) -> Any:
    """A rospy.Time of ``seconds`` (rounded to the nanosecond)."""
    return rospy.Time.from_sec(seconds)


def odometry_message(estimate: Gaussian, *, world_frame: str, child_frame: str) -> Any:
    """nav_msgs/Odometry of an estimate: pose in ``world_frame``, twist in ``child_frame``.

    The pose and twist covariances are the filter's 6x6 blocks, row-major, as the peer fills them.
    """
    pose = estimate_pose(estimate)
    msg = Odometry()
    msg.header.stamp = ros_time(estimate.stamp)
    msg.header.frame_id = world_frame
    msg.child_frame_id = child_frame
    position = msg.pose.pose.position
    position.x, position.y, position.z = (float(v) for v in pose.position)
    orientation = msg.pose.pose.orientation
    orientation.x, orientation.y, orientation.z, orientation.w = (float(v) for v in pose.q_xyzw)
    msg.pose.covariance = [float(v) for v in pose.pose_covariance.ravel()]
    linear, angular = msg.twist.twist.linear, msg.twist.twist.angular
    linear.x, linear.y, linear.z = (float(v) for v in pose.linear_velocity)
    angular.x, angular.y, angular.z = (float(v) for v in pose.angular_velocity)
    msg.twist.covariance = [float(v) for v in pose.twist_covariance.ravel()]
    return msg


def accel_message(estimate: Gaussian, *, frame: str) -> Any:
    """geometry_msgs/AccelWithCovarianceStamped: the linear acceleration (body frame).

    The angular acceleration is not estimated: its values are 0 and its covariance block is 0,
    as the peer publishes it.
    """
    pose = estimate_pose(estimate)
    msg = AccelWithCovarianceStamped()
    msg.header.stamp = ros_time(estimate.stamp)
    msg.header.frame_id = frame
    linear = msg.accel.accel.linear
    linear.x, linear.y, linear.z = (float(v) for v in pose.linear_acceleration)
    covariance = np.zeros((6, 6))
    covariance[:3, :3] = pose.acceleration_covariance
    msg.accel.covariance = [float(v) for v in covariance.ravel()]
    return msg


def transform_message(
    parent_from_child: Transform, *, parent: str, child: str, stamp: float
) -> Any:
    """geometry_msgs/TransformStamped of ``parent_from_child``."""
    msg = TransformStamped()
    msg.header.stamp = ros_time(stamp)
    msg.header.frame_id = parent
    msg.child_frame_id = child
    t = msg.transform.translation
    t.x, t.y, t.z = (float(v) for v in parent_from_child.translation)
    r = msg.transform.rotation
    r.x, r.y, r.z, r.w = (float(v) for v in parent_from_child.q_xyzw)
    return msg


def diagnostics_message(
    *,
    node_name: str,
    stamp: float,
    topics: Mapping[str, TopicStats],
    state: Mapping[str, object],
    warnings: list[str],
) -> Any:
    """diagnostic_msgs/DiagnosticArray: one status for the filter, one per input topic.

    A topic's level is WARN when ``warnings`` names it (something was rejected or dropped since
    the last report), else OK.
    """
    array = DiagnosticArray()
    array.header.stamp = ros_time(stamp)
    filter_status = DiagnosticStatus()
    filter_status.name = f"{node_name.lstrip('/')}: filter"
    filter_status.hardware_id = "roboloc"
    filter_status.level = DiagnosticStatus.WARN if warnings else DiagnosticStatus.OK
    filter_status.message = "; ".join(warnings) if warnings else "OK"
    filter_status.values = [KeyValue(key=k, value=str(v)) for k, v in state.items()]
    array.status.append(filter_status)
    for topic, stats in sorted(topics.items()):
        status = DiagnosticStatus()
        status.name = f"{node_name.lstrip('/')}: {topic}"
        status.hardware_id = "roboloc"
        warned = any(w.startswith(topic + ":") for w in warnings)
        status.level = DiagnosticStatus.WARN if warned else DiagnosticStatus.OK
        status.message = "rejected or dropped input" if warned else "OK"
        values = {
            "read": stats.read,
            "measurements": stats.measurements,
            "fused": stats.fused,
            "rejected": stats.rejected,
            "failed": stats.failed,
            "dropped": stats.dropped_total,
        }
        values.update({f"dropped: {reason}": n for reason, n in stats.dropped.items()})
        status.values = [KeyValue(key=k, value=str(v)) for k, v in values.items()]
        array.status.append(status)
    return array
