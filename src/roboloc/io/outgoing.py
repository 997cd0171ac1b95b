"""Estimates into ROS message objects: the live nodes' outputs, for rospy and rclpy alike.

:func:`roboloc.io.to_record` reads any object with a ROS message's attribute names; these
functions are its other direction.  They fill message objects the caller made (rospy's or
rclpy's classes have the same field names) and take the header stamp as an object of the
caller's client library (``rospy.Time``, ``builtin_interfaces.msg.Time``), so one piece of code
serves the ROS 1 and the ROS 2 nodes and neither needs the other's library.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any, TypeVar

import numpy as np

from roboloc.core.state import Gaussian
from roboloc.diagnostics import TopicStats
from roboloc.frames import EstimatedPose, Transform, estimate_pose
from roboloc.sensing.messages import NavSatFixMsg, OdometryMsg

__all__ = [
    "DiagnosticsClasses",
    "diagnostics_state",
    "fill_accel",
    "fill_diagnostics",
    "fill_gps_odometry",
    "fill_navsat_fix",
    "fill_odometry",
    "fill_transform",
    "live_summary",
    "topic_warnings",
]

M = TypeVar("M")


def fill_odometry(
    msg: M,
    estimate: Gaussian,
    *,
    world_frame: str,
    child_frame: str,
    stamp: Any,
    pose: EstimatedPose | None = None,
) -> M:
    """nav_msgs/Odometry of an estimate: pose in ``world_frame``, twist in ``child_frame``.

    The pose and twist covariances are the filter's 6x6 blocks, row-major, as the peer fills
    them.  ``pose`` is ``estimate_pose(estimate)`` when the caller has it already (a node
    filling several messages of one estimate reads it once).  Returns ``msg``, filled.
    """
    pose = estimate_pose(estimate) if pose is None else pose
    m: Any = msg
    m.header.stamp = stamp
    m.header.frame_id = world_frame
    m.child_frame_id = child_frame
    position = m.pose.pose.position
    position.x, position.y, position.z = (float(v) for v in pose.position)
    orientation = m.pose.pose.orientation
    orientation.x, orientation.y, orientation.z, orientation.w = (float(v) for v in pose.q_xyzw)
    m.pose.covariance = [float(v) for v in pose.pose_covariance.ravel()]
    linear, angular = m.twist.twist.linear, m.twist.twist.angular
    linear.x, linear.y, linear.z = (float(v) for v in pose.linear_velocity)
    angular.x, angular.y, angular.z = (float(v) for v in pose.angular_velocity)
    m.twist.covariance = [float(v) for v in pose.twist_covariance.ravel()]
    return msg


def fill_accel(
    msg: M, estimate: Gaussian, *, frame: str, stamp: Any, pose: EstimatedPose | None = None
) -> M:
    """geometry_msgs/AccelWithCovarianceStamped: the linear acceleration (body frame).

    The angular acceleration is not estimated: its values are 0 and its covariance block is 0,
    as the peer publishes it.  ``pose``: as for :func:`fill_odometry`.
    """
    pose = estimate_pose(estimate) if pose is None else pose
    m: Any = msg
    m.header.stamp = stamp
    m.header.frame_id = frame
    linear = m.accel.accel.linear
    linear.x, linear.y, linear.z = (float(v) for v in pose.linear_acceleration)
    covariance = np.zeros((6, 6))
    covariance[:3, :3] = pose.acceleration_covariance
    m.accel.covariance = [float(v) for v in covariance.ravel()]
    return msg


def fill_transform(
    msg: M, parent_from_child: Transform, *, parent: str, child: str, stamp: Any
) -> M:
    """geometry_msgs/TransformStamped of ``parent_from_child``."""
    m: Any = msg
    m.header.stamp = stamp
    m.header.frame_id = parent
    m.child_frame_id = child
    t = m.transform.translation
    t.x, t.y, t.z = (float(v) for v in parent_from_child.translation)
    r = m.transform.rotation
    r.x, r.y, r.z, r.w = (float(v) for v in parent_from_child.q_xyzw)
    return msg


def fill_gps_odometry(msg: M, record: OdometryMsg, *, stamp: Any) -> M:
    """nav_msgs/Odometry of a measurement record (the navsat node's ``odometry/gps``)."""
    m: Any = msg
    m.header.stamp = stamp
    m.header.frame_id = record.frame_id
    m.child_frame_id = record.child_frame_id
    p, q = m.pose.pose.position, m.pose.pose.orientation
    p.x, p.y, p.z = (float(v) for v in record.pose.position)
    q.x, q.y, q.z, q.w = (float(v) for v in record.pose.q_xyzw)
    m.pose.covariance = [float(v) for v in np.asarray(record.pose.covariance).ravel()]
    m.twist.covariance = [float(v) for v in np.asarray(record.twist.covariance).ravel()]
    return msg


def fill_navsat_fix(msg: M, record: NavSatFixMsg, *, stamp: Any) -> M:
    """sensor_msgs/NavSatFix of a fix record (the navsat node's ``gps/filtered``)."""
    m: Any = msg
    m.header.stamp = stamp
    m.header.frame_id = record.frame_id
    m.status.status = record.status
    m.status.service = record.service
    m.latitude = float(record.latitude_deg)
    m.longitude = float(record.longitude_deg)
    m.altitude = float(record.altitude_m)
    m.position_covariance = [float(v) for v in np.asarray(record.position_covariance).ravel()]
    m.position_covariance_type = record.covariance_type
    return msg


class DiagnosticsClasses:
    """The diagnostic_msgs classes of one client library (its DiagnosticStatus and KeyValue)."""

    def __init__(self, *, status: Callable[[], Any], key_value: Callable[..., Any]) -> None:
        self.status = status
        self.key_value = key_value


def topic_warnings(
    topics: Mapping[str, TopicStats], reported: dict[str, tuple[int, int]]
) -> list[str]:
    """One line per topic whose rejected or dropped count grew since the last report.

    ``reported`` holds each topic's counts at the last report and is brought up to date.
    """
    warnings = []
    for topic, stats in topics.items():
        now = (stats.rejected + stats.failed, stats.dropped_total)
        before = reported.get(topic, (0, 0))
        if now != before:
            warnings.append(
                f"{topic}: {now[0] - before[0]} rejected, {now[1] - before[1]} dropped "
                "since the last report"
            )
        reported[topic] = now
    return warnings


def diagnostics_state(localizer: Any, *, published: int) -> dict[str, object]:
    """The filter's status values of a live node's ``/diagnostics`` (a LiveLocalizer's views)."""
    fusion = localizer.fusion_stats
    return {
        "enabled": localizer.enabled,
        "processing": localizer.processing,
        "initialized": localizer.initialized,
        "last measurement time": f"{localizer.last_measurement_time:.3f}",
        "measurements processed": fusion.processed,
        "lagged dropped": fusion.lagged_dropped,
        "replays": fusion.replays,
        "late measurements fused without prediction": localizer.late_corrected,
        "estimates published": published,
        **localizer.adaptation_report(),
    }


def fill_diagnostics(
    array: M,
    *,
    classes: DiagnosticsClasses,
    node_name: str,
    stamp: Any,
    topics: Mapping[str, TopicStats],
    state: Mapping[str, object],
    warnings: list[str],
) -> M:
    """diagnostic_msgs/DiagnosticArray: one status for the filter, one per input topic.

    A topic's level is WARN when ``warnings`` names it (something was rejected or dropped since
    the last report), else OK.
    """
    ok, warn = b"\x00", b"\x01"  # DiagnosticStatus.OK and WARN (a byte in both libraries)
    a: Any = array
    a.header.stamp = stamp
    statuses = []
    filter_status = classes.status()
    filter_status.name = f"{node_name.lstrip('/')}: filter"
    filter_status.hardware_id = "roboloc"
    filter_status.level = _level(filter_status, warn if warnings else ok)
    filter_status.message = "; ".join(warnings) if warnings else "OK"
    filter_status.values = [classes.key_value(key=k, value=str(v)) for k, v in state.items()]
    statuses.append(filter_status)
    for topic, stats in sorted(topics.items()):
        status = classes.status()
        status.name = f"{node_name.lstrip('/')}: {topic}"
        status.hardware_id = "roboloc"
        warned = any(w.startswith(topic + ":") for w in warnings)
        status.level = _level(status, warn if warned else ok)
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
        status.values = [classes.key_value(key=k, value=str(v)) for k, v in values.items()]
        statuses.append(status)
    a.status = statuses
    return array


def _level(status: Any, level: bytes) -> Any:
    """``level`` in the type the library's DiagnosticStatus.OK has (rospy: int, rclpy: bytes)."""
    if isinstance(type(status).OK, int):
        return level[0]
    return level


def live_summary(name: str, localizer: Any, *, published: int) -> str:
    """A live node's closing report: per topic read / fused / rejected / dropped (with the
    reasons), then the fusion counts (a LiveLocalizer's views)."""
    lines = [f"{name}: per-topic counts"]
    for topic, st in sorted(localizer.topic_stats.items()):
        why = ", ".join(f"{reason}: {n}" for reason, n in st.dropped.most_common())
        lines.append(
            f"  {topic}: read {st.read}, fused {st.fused}, rejected {st.rejected}, "
            f"dropped {st.dropped_total}" + (f" ({why})" if why else "")
        )
    f = localizer.fusion_stats
    lines.append(
        f"  {f.processed} measurements processed, {f.lagged_dropped} lagged dropped, "
        f"{f.replays} replays, {localizer.late_corrected} late measurements fused "
        f"without prediction, {f.timeout_predictions} timeout predictions, "
        f"{published} estimates published"
    )
    return "\n".join(lines)
