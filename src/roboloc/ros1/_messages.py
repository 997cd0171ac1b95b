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
from roboloc.frames import Transform
from roboloc.io.outgoing import (
    DiagnosticsClasses,
    fill_accel,
    fill_diagnostics,
    fill_odometry,
    fill_transform,
)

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
    """nav_msgs/Odometry of an estimate (see :func:`roboloc.io.outgoing.fill_odometry`)."""
    return fill_odometry(
        Odometry(),
        estimate,
        world_frame=world_frame,
        child_frame=child_frame,
        stamp=ros_time(estimate.stamp),
    )


def accel_message(estimate: Gaussian, *, frame: str) -> Any:
    """geometry_msgs/AccelWithCovarianceStamped (see :func:`roboloc.io.outgoing.fill_accel`)."""
    return fill_accel(
        AccelWithCovarianceStamped(), estimate, frame=frame, stamp=ros_time(estimate.stamp)
    )


def transform_message(
    parent_from_child: Transform, *, parent: str, child: str, stamp: float
) -> Any:
    """geometry_msgs/TransformStamped of ``parent_from_child``."""
    return fill_transform(
        TransformStamped(), parent_from_child, parent=parent, child=child, stamp=ros_time(stamp)
    )


_DIAGNOSTICS = DiagnosticsClasses(status=DiagnosticStatus, key_value=KeyValue)


def diagnostics_message(
    *,
    node_name: str,
    stamp: float,
    topics: Mapping[str, TopicStats],
    state: Mapping[str, object],
    warnings: list[str],
) -> Any:
    """diagnostic_msgs/DiagnosticArray (see :func:`roboloc.io.outgoing.fill_diagnostics`)."""
    return fill_diagnostics(
        DiagnosticArray(),
        classes=_DIAGNOSTICS,
        node_name=node_name,
        stamp=ros_time(stamp),
        topics=topics,
        state=state,
        warnings=warnings,
    )
