"""The navsat transform as a live ROS 1 node: rospy glue around ``NavSatTransform``.

A drop-in for robot_localization's ``navsat_transform_node``; the offline chain's class does all
the math, this module only moves data:

* ``odometry/filtered`` (nav_msgs/Odometry, the GPS-fed filter's estimate) ->
  ``NavSatTransform.add_odometry``; its header and child frame ids are the world and base_link
  frames, as the peer takes them;
* ``imu/data`` (sensor_msgs/Imu) -> ``add_imu``; ``gps/fix`` (sensor_msgs/NavSatFix) -> ``add_fix``,
  whose measurement is published at once on ``odometry/gps`` (nav_msgs/Odometry);
* a ``rospy.Timer`` at ``frequency`` Hz of the ROS clock publishes ``filtered_gps()`` on
  ``gps/filtered`` (sensor_msgs/NavSatFix) when ``publish_filtered_gps`` is set;
* with ``broadcast_cartesian_transform`` (ROS 1: ``broadcast_utm_transform``) the world -> ``utm``
  (or ``local_enu``) transform goes on ``/tf_static`` once it is known (reversed with
  ``..._as_parent_frame``);
* services ``datum`` (robot_localization/SetDatum), ``toLL`` and ``fromLL`` (built at run time,
  :mod:`roboloc.ros1._srv`), in the node's namespace as the peer's;
* ``/diagnostics`` once per ``diagnostic_period`` seconds (default 1).

Topic names are relative, so ROS remapping (``gps/fix:=/fix``) works as with the peer; roboloc's
``gps_topic`` / ``imu_topic`` / ``gps_odometry_topic`` / ``filtered_gps_topic`` parameters name
them too.  The callbacks run on rospy's threads; one lock serialises access to the transform.
"""

from __future__ import annotations

import logging
import math
import sys
import threading
from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np
import rospy
import tf2_ros
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import Point
from nav_msgs.msg import Odometry
from sensor_msgs.msg import Imu, NavSatFix

from roboloc.config import Datum, NavSatConfig, load_navsat_file
from roboloc.core.state import Gaussian
from roboloc.errors import DataError, FrameError, RobolocError
from roboloc.frames import Transform
from roboloc.io import to_record
from roboloc.localize.runner import StaticTf
from roboloc.peer import (
    PEER_ANGULAR_VELOCITY,
    PEER_LINEAR_VELOCITY,
    PEER_ORIENTATION,
    PEER_POSE,
    PEER_POSITION,
    PEER_SIZE,
    PEER_TWIST,
)
from roboloc.sensing.messages import ImuMsg, NavSatFixMsg, OdometryMsg
from roboloc.sensing.navsat import NavSatTransform

from ._frames import Tf2Frames
from ._messages import diagnostics_message, transform_message
from ._navsat_params import navsat_config_from_params
from ._srv import (
    from_ll_service_class,
    geo_point_class,
    set_datum_service_class,
    to_ll_service_class,
)

__all__ = [
    "DEFAULT_NAVSAT_NODE_NAME",
    "NavSatNode",
    "estimate_from_odometry",
    "navsat_fix_message",
    "odometry_record_message",
    "run_navsat_node",
]

DEFAULT_NAVSAT_NODE_NAME = "navsat_transform_node"
_LOG = logging.getLogger("roboloc")
_TF_CACHE_S = 10.0
_ODOMETRY_TOPIC = "odometry/filtered"


def estimate_from_odometry(record: OdometryMsg) -> Gaussian:
    """The filter's estimate carried by an ``odometry/filtered`` message, as a Gaussian.

    Pose and twist with their 6x6 covariance blocks; the acceleration is not in the message (its
    entries are 0).  Raises :class:`~roboloc.errors.DataError` for non-finite values or an
    invalid quaternion.
    """
    pose, twist = record.pose, record.twist
    parts = (pose.position, pose.q_xyzw, pose.covariance, twist.linear, twist.angular)
    if not all(np.all(np.isfinite(np.asarray(p))) for p in parts):
        raise DataError("the odometry has a NaN or infinite pose or covariance")
    try:
        world_from_base = Transform.from_xyz_quaternion(pose.position, pose.q_xyzw)
    except FrameError as err:
        raise DataError(f"the odometry has an invalid orientation: {err}") from err
    x = np.zeros(PEER_SIZE)
    x[PEER_POSITION] = pose.position
    x[PEER_ORIENTATION] = world_from_base.rpy
    x[PEER_LINEAR_VELOCITY] = twist.linear
    x[PEER_ANGULAR_VELOCITY] = twist.angular
    P = np.zeros((PEER_SIZE, PEER_SIZE))
    P[PEER_POSE, PEER_POSE] = pose.covariance
    P[PEER_TWIST, PEER_TWIST] = np.nan_to_num(twist.covariance)
    return Gaussian(record.stamp_ns * 1e-9, x, P)


def odometry_record_message(record: OdometryMsg) -> Any:
    """nav_msgs/Odometry of an :class:`~roboloc.sensing.messages.OdometryMsg` (the GPS
    measurement)."""
    msg = Odometry()
    msg.header.stamp = rospy.Time(record.stamp_ns // 1_000_000_000, record.stamp_ns % 1_000_000_000)
    msg.header.frame_id = record.frame_id
    msg.child_frame_id = record.child_frame_id
    p, q = msg.pose.pose.position, msg.pose.pose.orientation
    p.x, p.y, p.z = (float(v) for v in record.pose.position)
    q.x, q.y, q.z, q.w = (float(v) for v in record.pose.q_xyzw)
    msg.pose.covariance = [float(v) for v in np.asarray(record.pose.covariance).ravel()]
    msg.twist.covariance = [float(v) for v in np.asarray(record.twist.covariance).ravel()]
    return msg


def navsat_fix_message(record: NavSatFixMsg) -> Any:
    """sensor_msgs/NavSatFix of a :class:`~roboloc.sensing.messages.NavSatFixMsg`
    (``gps/filtered``)."""
    msg = NavSatFix()
    msg.header.stamp = rospy.Time(record.stamp_ns // 1_000_000_000, record.stamp_ns % 1_000_000_000)
    msg.header.frame_id = record.frame_id
    msg.status.status = record.status
    msg.status.service = record.service
    msg.latitude = float(record.latitude_deg)
    msg.longitude = float(record.longitude_deg)
    msg.altitude = float(record.altitude_m)
    msg.position_covariance = [float(v) for v in np.asarray(record.position_covariance).ravel()]
    msg.position_covariance_type = record.covariance_type
    return msg


class NavSatNode:
    """One navsat transform as a ROS 1 node (call after ``rospy.init_node``).

    Args:
        config: the validated navsat parameters.
        static_transforms: fixed transforms (``base_link -> gps``, ``base_link -> imu``) written
            into the node's tf2 buffer, next to what ``/tf`` and ``/tf_static`` bring.
    """

    def __init__(self, config: NavSatConfig, *, static_transforms: Iterable[StaticTf] = ()) -> None:
        self.config = config
        self.name = str(rospy.get_name())
        self._lock = threading.Lock()
        self.buffer = tf2_ros.Buffer(cache_time=rospy.Duration.from_sec(_TF_CACHE_S))
        self.listener = tf2_ros.TransformListener(self.buffer)
        self.frames = Tf2Frames(self.buffer, timeout=config.transform_timeout, warn=_warn_throttled)
        for parent, child, transform in static_transforms:
            self.frames.add_static(parent, child, transform)
        # the world and base_link frames are the odometry's, as the peer takes them; until the
        # first odometry message arrives these are the peer's defaults
        self.navsat = NavSatTransform(
            config, world_frame="odom", base_link_frame="base_link", tree=self.frames
        )
        self.cartesian_frame = "local_enu" if config.use_local_cartesian else "utm"
        self._broadcast_for: object = None
        self.published_odometry = 0
        self.published_filtered = 0
        self._reported: dict[str, tuple[int, int]] = {}

        self.odometry_pub = rospy.Publisher(config.gps_odometry_topic, Odometry, queue_size=10)
        self.filtered_pub = (
            rospy.Publisher(config.filtered_gps_topic, NavSatFix, queue_size=10)
            if config.publish_filtered_gps
            else None
        )
        self.diagnostics_pub = rospy.Publisher("/diagnostics", DiagnosticArray, queue_size=10)
        self.static_broadcaster = (
            tf2_ros.StaticTransformBroadcaster() if config.broadcast_cartesian_transform else None
        )
        self.subscribers = [
            rospy.Subscriber(_ODOMETRY_TOPIC, Odometry, self.on_odometry, queue_size=10),
            rospy.Subscriber(config.imu_topic, Imu, self.on_imu, queue_size=10),
            rospy.Subscriber(config.gps_topic, NavSatFix, self.on_fix, queue_size=10),
        ]
        self.services = [
            rospy.Service("datum", set_datum_service_class(), self._on_datum),
            rospy.Service("toLL", to_ll_service_class(), self._on_to_ll),
            rospy.Service("fromLL", from_ll_service_class(), self._on_from_ll),
        ]
        period_value = config.live_only.get("diagnostic_period", 1.0)
        period = float(period_value) if isinstance(period_value, int | float) else 1.0
        self.timers = [
            rospy.Timer(rospy.Duration.from_sec(1.0 / config.frequency), self._on_timer),
            rospy.Timer(rospy.Duration.from_sec(period if period > 0 else 1.0), self._on_diag),
        ]
        if config.heading_source == "datum" and self.navsat.transform is None:
            rospy.loginfo(
                "%s waits for a datum: call %s (robot_localization/SetDatum).",
                self.name,
                rospy.resolve_name("datum"),
            )
        else:
            self._broadcast()

    # -- inputs ---------------------------------------------------------------------------------
    def _record(self, msg: Any, msgtype: str, topic: str) -> object | None:
        try:
            return to_record(msg, msgtype, topic=topic)
        except DataError as err:
            with self._lock:
                self.navsat.count_read(topic)
                self.navsat.count_dropped(topic, "unreadable message", str(err))
            return None

    def on_odometry(self, msg: Any) -> None:
        """The GPS-fed filter's estimate."""
        topic = _ODOMETRY_TOPIC
        record = self._record(msg, "nav_msgs/Odometry", topic)
        if not isinstance(record, OdometryMsg):
            return
        with self._lock:
            self.navsat.count_read(topic)
            try:
                estimate = estimate_from_odometry(record)
            except DataError as err:
                self.navsat.count_dropped(topic, "non-finite value", f"navsat: {err}")
                return
            if record.stamp_ns <= 0:
                self.navsat.count_dropped(topic, "zero timestamp", "navsat: odometry stamp 0")
                return
            self.navsat.add_odometry(
                estimate,
                world_frame=record.frame_id,
                base_link_frame=record.child_frame_id,
                topic=topic,
            )

    def on_imu(self, msg: Any) -> None:
        record = self._record(msg, "sensor_msgs/Imu", self.config.imu_topic)
        if isinstance(record, ImuMsg):
            with self._lock:
                self.navsat.count_read(self.navsat.imu_topic)
                self.navsat.add_imu(record)

    def on_fix(self, msg: Any) -> None:
        """A fix: converted at once; its measurement goes out on ``odometry/gps``."""
        record = self._record(msg, "sensor_msgs/NavSatFix", self.config.gps_topic)
        if not isinstance(record, NavSatFixMsg):
            return
        with self._lock:
            self.navsat.count_read(self.navsat.gps_topic)
            had_transform = self.navsat.transform is not None
            measurement = self.navsat.add_fix(record)
            if not had_transform and self.navsat.transform is not None:
                self._log_transform()
                self._broadcast()
        if measurement is not None:
            self.odometry_pub.publish(odometry_record_message(measurement))
            self.published_odometry += 1

    def _on_timer(self, event: Any) -> None:
        if self.filtered_pub is None:
            return
        try:
            with self._lock:
                fix = self.navsat.filtered_gps()
            if fix is not None:
                self.filtered_pub.publish(navsat_fix_message(fix))
                self.published_filtered += 1
        except Exception:  # a rospy.Timer thread ends at the first exception: log and go on
            _LOG.exception("%s: publishing the filtered fix failed", self.name)

    # -- the transform --------------------------------------------------------------------------
    def _log_transform(self) -> None:
        t = self.navsat.transform
        if t is None:
            return
        rospy.loginfo(
            "%s: transform from %s at t=%.3f s, %s, datum (%.7f, %.7f), grid->%s yaw %.4f rad",
            self.name,
            t.source,
            t.stamp,
            t.grid,
            t.datum_lat_deg,
            t.datum_lon_deg,
            self.navsat.world_frame,
            t.yaw_rad,
        )

    def _broadcast(self) -> None:
        """world -> utm (or local_enu) on /tf_static, once per transform (call with the lock)."""
        t = self.navsat.transform
        if self.static_broadcaster is None or t is None or t is self._broadcast_for:
            return
        self._broadcast_for = t
        world_from_cartesian = t.world_from_cartesian
        world = self.navsat.world_frame
        if self.config.broadcast_cartesian_transform_as_parent_frame:
            message = transform_message(
                world_from_cartesian.inverse(),
                parent=self.cartesian_frame,
                child=world,
                stamp=t.stamp,
            )
        else:
            message = transform_message(
                world_from_cartesian, parent=world, child=self.cartesian_frame, stamp=t.stamp
            )
        self.static_broadcaster.sendTransform(message)

    # -- services -------------------------------------------------------------------------------
    def set_datum(self, lat_deg: float, lon_deg: float, altitude_m: float, q_xyzw: Any) -> None:
        """The datum service: the robot is at the world origin with the given ENU orientation.

        Raises:
            DataError: the position is not finite or out of range, or the quaternion is invalid.
        """
        try:
            yaw = Transform.from_xyz_quaternion(np.zeros(3), q_xyzw).rpy[2]
        except FrameError as err:
            raise DataError(f"the datum's orientation is invalid: {err}") from err
        altitude = 0.0 if not math.isfinite(altitude_m) else altitude_m  # GeoPoint: NaN = unknown
        with self._lock:
            self.navsat.set_datum(Datum(lat_deg, lon_deg, float(yaw)), altitude_m=altitude)
            self._log_transform()
            self._broadcast()

    def _on_datum(self, request: Any) -> Any:
        p, o = request.geo_pose.position, request.geo_pose.orientation
        try:
            self.set_datum(p.latitude, p.longitude, p.altitude, (o.x, o.y, o.z, o.w))
        except DataError as err:
            raise rospy.ServiceException(f"datum refused: {err}") from err
        return set_datum_service_class()._response_class()

    def _on_to_ll(self, request: Any) -> Any:
        p = request.map_point
        try:
            with self._lock:
                lat, lon, alt = self.navsat.to_ll((p.x, p.y, p.z))
        except DataError as err:
            raise rospy.ServiceException(str(err)) from err
        point = geo_point_class()(latitude=lat, longitude=lon, altitude=alt)
        return to_ll_service_class()._response_class(ll_point=point)

    def _on_from_ll(self, request: Any) -> Any:
        ll = request.ll_point
        altitude = ll.altitude if math.isfinite(ll.altitude) else 0.0
        try:
            values = (ll.latitude, ll.longitude)
            if not all(math.isfinite(v) for v in values):
                raise DataError(f"fromLL: latitude/longitude {values} is not finite.")
            with self._lock:
                xyz = self.navsat.from_ll(ll.latitude, ll.longitude, altitude)
        except (DataError, RobolocError) as err:
            raise rospy.ServiceException(str(err)) from err
        point = Point(x=float(xyz[0]), y=float(xyz[1]), z=float(xyz[2]))
        return from_ll_service_class()._response_class(map_point=point)

    # -- diagnostics ----------------------------------------------------------------------------
    def _on_diag(self, event: Any) -> None:
        with self._lock:
            topics = dict(self.navsat.diagnostics.topics)
            warnings = []
            for topic, st in topics.items():
                now = (st.rejected + st.failed, st.dropped_total)
                before = self._reported.get(topic, (0, 0))
                if now != before:
                    warnings.append(
                        f"{topic}: {now[0] - before[0]} rejected, {now[1] - before[1]} dropped "
                        "since the last report"
                    )
                self._reported[topic] = now
            t = self.navsat.transform
            s = self.navsat.stats
            state: dict[str, object] = {
                "transform": "not known yet" if t is None else f"from {t.source}, {t.grid}",
                "fixes": s.fixes,
                "converted": s.converted,
                "rejected as jumps": s.jumps_rejected,
                "odometry/gps published": self.published_odometry,
                "gps/filtered published": self.published_filtered,
            }
            message = diagnostics_message(
                node_name=self.name,
                stamp=rospy.Time.now().to_sec(),
                topics=topics,
                state=state,
                warnings=warnings,
            )
        self.diagnostics_pub.publish(message)

    def summary(self) -> str:
        """What became of the inputs, per topic, and of the fixes."""
        with self._lock:
            lines = [f"{self.name}: per-topic counts"]
            for topic, st in sorted(self.navsat.diagnostics.topics.items()):
                why = ", ".join(f"{reason}: {n}" for reason, n in st.dropped.most_common())
                lines.append(
                    f"  {topic}: read {st.read}, rejected {st.rejected}, dropped "
                    f"{st.dropped_total}" + (f" ({why})" if why else "")
                )
            s = self.navsat.stats
            t = self.navsat.transform
            lines.append(
                f"  {s.fixes} fixes, {s.converted} converted, {s.jumps_rejected} rejected as "
                f"jumps; {self.published_odometry} odometry/gps and {self.published_filtered} "
                "gps/filtered published; transform "
                + ("not known" if t is None else f"from {t.source} ({t.grid})")
            )
        return "\n".join(lines)

    def shutdown(self) -> None:
        for timer in self.timers:
            timer.shutdown()
        for sub in self.subscribers:
            sub.unregister()
        for service in self.services:
            service.shutdown()
        self.listener.unregister()


def _warn_throttled(message: str) -> None:
    rospy.logwarn_throttle(10.0, message)


def run_navsat_node(
    *,
    config_path: str | None = None,
    node: str | None = None,
    static_transforms: Sequence[StaticTf] = (),
    ros_args: Sequence[str] = (),
) -> int:
    """Run the navsat node until ROS shuts it down; returns the exit code.

    Without ``config_path`` the parameters are the node's private ones on the parameter server;
    with it, the navsat node of that file (and the static transforms given next to it).

    Raises:
        ConfigError: a parameter is unknown or invalid (the node is shut down first).
    """
    statics: list[StaticTf] = []
    config: NavSatConfig | None = None
    if config_path:
        config, specs = load_navsat_file(config_path, node=node)
        statics.extend((s.parent, s.child, s.transform) for s in specs)
    statics.extend(static_transforms)
    name = DEFAULT_NAVSAT_NODE_NAME
    if config is not None and config.node_name:
        name = config.node_name.rsplit("/", 1)[-1]
    rospy.init_node(name, argv=[sys.argv[0], *ros_args])
    try:
        if config is None:
            params = rospy.get_param("~", {})
            config = navsat_config_from_params(params, node_name=str(rospy.get_name()))
        navsat = NavSatNode(config, static_transforms=statics)
    except RobolocError as err:
        rospy.signal_shutdown(f"configuration error: {err}")
        raise
    rospy.loginfo(
        "%s: navsat transform, heading from %s, %g Hz%s",
        navsat.name,
        config.heading_source,
        config.frequency,
        ", publishing gps/filtered" if config.publish_filtered_gps else "",
    )
    rospy.spin()
    navsat.shutdown()
    print(navsat.summary(), flush=True)
    return 0
