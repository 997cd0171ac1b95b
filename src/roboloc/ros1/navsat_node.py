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
import sys
import threading
from collections.abc import Iterable, Sequence
from typing import Any

import rospy
import tf2_ros
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import Point
from nav_msgs.msg import Odometry
from sensor_msgs.msg import Imu, NavSatFix

from roboloc.config import NavSatConfig, load_navsat_file
from roboloc.errors import DataError, RobolocError
from roboloc.io.outgoing import fill_gps_odometry, fill_navsat_fix, topic_warnings
from roboloc.localize.live_navsat import LiveNavSat
from roboloc.localize.runner import StaticTf
from roboloc.sensing.messages import NavSatFixMsg, OdometryMsg
from roboloc.sensing.navsat import estimate_from_odometry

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


def odometry_record_message(record: OdometryMsg) -> Any:
    """nav_msgs/Odometry of an :class:`~roboloc.sensing.messages.OdometryMsg` (the GPS
    measurement)."""
    return fill_gps_odometry(Odometry(), record, stamp=_ros_time(record.stamp_ns))


def navsat_fix_message(record: NavSatFixMsg) -> Any:
    """sensor_msgs/NavSatFix of a :class:`~roboloc.sensing.messages.NavSatFixMsg`
    (``gps/filtered``)."""
    return fill_navsat_fix(NavSatFix(), record, stamp=_ros_time(record.stamp_ns))


def _ros_time(stamp_ns: int) -> Any:
    return rospy.Time(stamp_ns // 1_000_000_000, stamp_ns % 1_000_000_000)


class NavSatNode:
    """One navsat transform as a ROS 1 node (call after ``rospy.init_node``), over
    :class:`~roboloc.localize.live_navsat.LiveNavSat`.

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
        self.live = LiveNavSat(config, static_transforms=static_transforms, tree=self.frames)
        self.navsat = self.live.navsat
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
        if self.live.waits_for_datum:
            rospy.loginfo(
                "%s waits for a datum: call %s (robot_localization/SetDatum).",
                self.name,
                rospy.resolve_name("datum"),
            )
        else:
            self._broadcast()

    @property
    def published_odometry(self) -> int:
        return self.live.published_odometry

    @property
    def published_filtered(self) -> int:
        return self.live.published_filtered

    # -- inputs ---------------------------------------------------------------------------------
    def on_odometry(self, msg: Any) -> None:
        """The GPS-fed filter's estimate."""
        with self._lock:
            record = self.live.read(msg, "nav_msgs/Odometry", _ODOMETRY_TOPIC)
            had_transform = self.navsat.transform is not None
            released = self.live.handle_odometry(record, topic=_ODOMETRY_TOPIC)
            self._transform_made(had_transform)
        self._publish(released)

    def on_imu(self, msg: Any) -> None:
        with self._lock:
            self.live.handle_imu(self.live.read(msg, "sensor_msgs/Imu", self.config.imu_topic))

    def on_fix(self, msg: Any) -> None:
        """A fix: its measurement (or a held one's) goes out on ``odometry/gps``."""
        with self._lock:
            record = self.live.read(msg, "sensor_msgs/NavSatFix", self.config.gps_topic)
            had_transform = self.navsat.transform is not None
            measurements = self.live.handle_fix(record)
            self._transform_made(had_transform)
        self._publish(measurements)

    def _transform_made(self, had_transform: bool) -> None:
        """Log and broadcast a transform just made (call with the lock)."""
        if not had_transform and self.navsat.transform is not None:
            self._log_transform()
            self._broadcast()

    def _publish(self, measurements: list[OdometryMsg]) -> None:
        for measurement in measurements:
            self.odometry_pub.publish(odometry_record_message(measurement))

    def _on_timer(self, event: Any) -> None:
        if self.filtered_pub is None:
            return
        try:
            with self._lock:
                fix = self.live.filtered_gps()
            if fix is not None:
                self.filtered_pub.publish(navsat_fix_message(fix))
        except Exception:  # a rospy.Timer thread ends at the first exception: log and go on
            _LOG.exception("%s: publishing the filtered fix failed", self.name)

    # -- the transform --------------------------------------------------------------------------
    def _log_transform(self) -> None:
        text = self.live.transform_text()
        if text is not None:
            rospy.loginfo("%s: %s", self.name, text)

    def _broadcast(self) -> None:
        """world -> utm (or local_enu) on /tf_static, once per transform (call with the lock)."""
        out = self.live.broadcast()
        if self.static_broadcaster is None or out is None:
            return
        self.static_broadcaster.sendTransform(
            transform_message(
                out.parent_from_child, parent=out.parent, child=out.child, stamp=out.stamp
            )
        )

    # -- services -------------------------------------------------------------------------------
    def set_datum(self, lat_deg: float, lon_deg: float, altitude_m: float, q_xyzw: Any) -> None:
        """The datum service: the robot is at the world origin with the given ENU orientation.

        Raises:
            DataError: the position is not finite or out of range, or the quaternion is invalid.
        """
        with self._lock:
            self.live.set_datum(lat_deg, lon_deg, altitude_m, q_xyzw)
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
                lat, lon, alt = self.live.to_ll((p.x, p.y, p.z))
        except DataError as err:
            raise rospy.ServiceException(str(err)) from err
        point = geo_point_class()(latitude=lat, longitude=lon, altitude=alt)
        return to_ll_service_class()._response_class(ll_point=point)

    def _on_from_ll(self, request: Any) -> Any:
        ll = request.ll_point
        try:
            with self._lock:
                xyz = self.live.from_ll(ll.latitude, ll.longitude, ll.altitude)
        except (DataError, RobolocError) as err:
            raise rospy.ServiceException(str(err)) from err
        point = Point(x=float(xyz[0]), y=float(xyz[1]), z=float(xyz[2]))
        return from_ll_service_class()._response_class(map_point=point)

    # -- diagnostics ----------------------------------------------------------------------------
    def _on_diag(self, event: Any) -> None:
        with self._lock:
            topics = dict(self.navsat.diagnostics.topics)
            message = diagnostics_message(
                node_name=self.name,
                stamp=rospy.Time.now().to_sec(),
                topics=topics,
                state=self.live.diagnostics_state(),
                warnings=topic_warnings(topics, self._reported),
            )
        self.diagnostics_pub.publish(message)

    def summary(self) -> str:
        """What became of the inputs, per topic, and of the fixes."""
        with self._lock:
            return self.live.summary(self.name)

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
