"""The navsat transform as a live ROS 2 node: rclpy glue around ``NavSatTransform``.

A drop-in for robot_localization's ROS 2 ``navsat_transform_node``, over the class the offline
chain and ``roboloc ros1 navsat`` use (:class:`roboloc.sensing.navsat.NavSatTransform`); this
module only moves data:

* ``odometry/filtered`` (nav_msgs/Odometry, the GPS-fed filter's estimate) -> ``add_odometry``
  (its header and child frame ids are the world and base_link frames, as the peer takes them);
  ``imu/data`` (sensor_msgs/Imu) -> ``add_imu``; ``gps/fix`` (sensor_msgs/NavSatFix) ->
  ``add_fix``, whose measurement goes out at once on ``odometry/gps`` (nav_msgs/Odometry);
* a timer at ``frequency`` Hz of the node's clock publishes ``filtered_gps()`` on
  ``gps/filtered`` (sensor_msgs/NavSatFix) with ``publish_filtered_gps``;
* ``/tf`` and ``/tf_static`` go into the transform tree (sensor mounts); with
  ``broadcast_cartesian_transform`` the world -> ``utm`` (or ``local_enu``) transform goes on
  ``/tf_static`` once known;
* services ``datum`` (robot_localization/srv/SetDatum), ``toLL`` (ToLL), ``fromLL`` (FromLL,
  which Nav2's GPS waypoint follower calls) and ``setUTMZone`` (SetUTMZone);
* ``/diagnostics`` once per ``diagnostic_period`` seconds of the wall clock.

rclpy's default executor runs one callback at a time, so no lock is needed.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np
import rclpy
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import TransformStamped
from nav_msgs.msg import Odometry
from rclpy.clock import Clock, ClockType
from rclpy.executors import ExternalShutdownException
from sensor_msgs.msg import Imu, NavSatFix

from roboloc.config import NavSatConfig, load_navsat_file, parse_live_navsat_params
from roboloc.errors import DataError, RobolocError
from roboloc.io.outgoing import (
    fill_diagnostics,
    fill_gps_odometry,
    fill_navsat_fix,
    fill_transform,
    topic_warnings,
)
from roboloc.localize.live_navsat import LiveNavSat
from roboloc.localize.runner import StaticTf
from roboloc.sensing.messages import OdometryMsg

from ._args import read_ros_args
from .node import _DIAGNOSTICS, _TF_QOS, _TF_STATIC_QOS, TF_CACHE_S, _override_values, ros_time

__all__ = ["DEFAULT_NAVSAT_NODE_NAME", "NavSatNode", "run_navsat_node"]

DEFAULT_NAVSAT_NODE_NAME = "navsat_transform_node"
_ODOMETRY_TOPIC = "odometry/filtered"

try:  # no wheels: built by roboloc.ros2.build_interfaces; a ROS 2 distribution has them
    from robot_localization.srv import FromLL, SetDatum, SetUTMZone, ToLL
    from tf2_msgs.msg import TFMessage
except ImportError:  # pragma: no cover - depends on the installation
    FromLL = SetDatum = SetUTMZone = ToLL = TFMessage = None


def _stamp_ns(stamp_ns: int) -> Any:
    """builtin_interfaces/Time of a stamp in nanoseconds, exactly (through float seconds it
    would be off by up to ~120 ns: an output's stamp must be its fix's own)."""
    sec, nanosec = divmod(stamp_ns, 1_000_000_000)
    return Time(sec=sec, nanosec=nanosec)


class NavSatNode:
    """One navsat transform on an rclpy node (:class:`~roboloc.localize.live_navsat.LiveNavSat`).

    Args:
        node: the rclpy node.
        config: the validated navsat parameters.
        static_transforms: fixed transforms (``base_link -> gps``, ``base_link -> imu``), next to
            what ``/tf`` and ``/tf_static`` bring.
    """

    def __init__(
        self, node: Any, config: NavSatConfig, *, static_transforms: Iterable[StaticTf] = ()
    ) -> None:
        self.node = node
        self.config = config
        self.name = str(node.get_fully_qualified_name())
        self.live = LiveNavSat(config, static_transforms=static_transforms)
        self._reported: dict[str, tuple[int, int]] = {}
        logger = node.get_logger()

        self.odometry_pub = node.create_publisher(Odometry, config.gps_odometry_topic, 10)
        self.filtered_pub = (
            node.create_publisher(NavSatFix, config.filtered_gps_topic, 10)
            if config.publish_filtered_gps
            else None
        )
        self.diagnostics_pub = node.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self.static_pub = None
        self._odometry_sub = node.create_subscription(
            Odometry, _ODOMETRY_TOPIC, self.on_odometry, 10
        )
        node.create_subscription(Imu, config.imu_topic, self.on_imu, 10)
        node.create_subscription(NavSatFix, config.gps_topic, self.on_fix, 10)
        if TFMessage is None:
            logger.warning(
                "tf2_msgs and robot_localization are not installed: no /tf, no services."
            )
        else:
            if config.broadcast_cartesian_transform:
                self.static_pub = node.create_publisher(TFMessage, "/tf_static", _TF_STATIC_QOS)
            for tf_topic, qos in (("/tf", _TF_QOS), ("/tf_static", _TF_STATIC_QOS)):
                node.create_subscription(
                    TFMessage, tf_topic, lambda msg, t=tf_topic: self._on_tf(t, msg), qos
                )
            node.create_service(SetDatum, "datum", self._on_datum)
            node.create_service(ToLL, "toLL", self._on_to_ll)
            node.create_service(FromLL, "fromLL", self._on_from_ll)
            node.create_service(SetUTMZone, "setUTMZone", self._on_set_utm_zone)
        period_value = config.live_only.get("diagnostic_period", 1.0)
        period = float(period_value) if isinstance(period_value, int | float) else 1.0
        node.create_timer(1.0 / config.frequency, self._on_timer)
        node.create_timer(
            period if period > 0 else 1.0,
            self._on_diagnostics,
            clock=Clock(clock_type=ClockType.STEADY_TIME),
        )
        if self.live.waits_for_datum:
            logger.info(f"{self.name} waits for a datum: call datum (robot_localization/SetDatum).")
        else:
            self._broadcast()

    # -- inputs ---------------------------------------------------------------------------------
    def _on_tf(self, topic: str, msg: Any) -> None:
        self.live.add_transforms(self.live.read(msg, "tf2_msgs/msg/TFMessage", topic))

    def on_odometry(self, msg: Any) -> None:
        """The GPS-fed filter's estimate."""
        record = self.live.read(msg, "nav_msgs/msg/Odometry", _ODOMETRY_TOPIC)
        had_transform = self.live.navsat.transform is not None
        released = self.live.handle_odometry(record, topic=_ODOMETRY_TOPIC)
        self._after(had_transform, released)

    def on_imu(self, msg: Any) -> None:
        self.live.handle_imu(self.live.read(msg, "sensor_msgs/msg/Imu", self.config.imu_topic))

    def on_fix(self, msg: Any) -> None:
        """A fix: its measurement (or a held one's) goes out on ``odometry/gps``."""
        record = self.live.read(msg, "sensor_msgs/msg/NavSatFix", self.config.gps_topic)
        had_transform = self.live.navsat.transform is not None
        self._after(had_transform, self.live.handle_fix(record))

    def _after(self, had_transform: bool, measurements: list[OdometryMsg]) -> None:
        """Log and broadcast a transform just made; publish the measurements."""
        if not had_transform and self.live.navsat.transform is not None:
            self._log_transform()
            self._broadcast()
        for measurement in measurements:
            stamp = _stamp_ns(measurement.stamp_ns)
            self.odometry_pub.publish(fill_gps_odometry(Odometry(), measurement, stamp=stamp))

    def _on_timer(self) -> None:
        now = self.node.get_clock().now().nanoseconds * 1e-9
        self.live.navsat.tree.forget_before(now - TF_CACHE_S)
        if self.filtered_pub is None:
            return
        fix = self.live.filtered_gps()
        if fix is not None:
            stamp = _stamp_ns(fix.stamp_ns)
            self.filtered_pub.publish(fill_navsat_fix(NavSatFix(), fix, stamp=stamp))

    # -- the transform --------------------------------------------------------------------------
    def _log_transform(self) -> None:
        text = self.live.transform_text()
        if text is not None:
            self.node.get_logger().info(f"{self.name}: {text}")

    def _broadcast(self) -> None:
        """world -> utm (or local_enu) on /tf_static, once per transform."""
        out = self.live.broadcast()
        if self.static_pub is None or out is None:
            return
        message = fill_transform(
            TransformStamped(),
            out.parent_from_child,
            parent=out.parent,
            child=out.child,
            stamp=ros_time(out.stamp),
        )
        self.static_pub.publish(TFMessage(transforms=[message]))

    # -- services -------------------------------------------------------------------------------
    def _on_datum(self, request: Any, response: Any) -> Any:
        p, o = request.geo_pose.position, request.geo_pose.orientation
        try:
            self.live.set_datum(p.latitude, p.longitude, p.altitude, (o.x, o.y, o.z, o.w))
        except DataError as err:
            self.node.get_logger().error(f"datum refused: {err}")
            return response
        self._log_transform()
        self._broadcast()
        return response

    def _on_to_ll(self, request: Any, response: Any) -> Any:
        p = request.map_point
        try:
            lat, lon, alt = self.live.to_ll((p.x, p.y, p.z))
        except RobolocError as err:
            self.node.get_logger().error(f"toLL refused: {err}")
            lat = lon = alt = math.nan
        ll = response.ll_point
        ll.latitude, ll.longitude, ll.altitude = float(lat), float(lon), float(alt)
        return response

    def _on_from_ll(self, request: Any, response: Any) -> Any:
        ll = request.ll_point
        try:
            xyz = self.live.from_ll(ll.latitude, ll.longitude, ll.altitude)
        except RobolocError as err:
            self.node.get_logger().error(f"fromLL refused: {err}")
            xyz = np.full(3, math.nan)
        m = response.map_point
        m.x, m.y, m.z = (float(v) for v in xyz)
        return response

    def _on_set_utm_zone(self, request: Any, response: Any) -> Any:
        logger = self.node.get_logger()
        try:
            now = self.live.set_utm_zone(str(request.utm_zone), node_name=self.name)
        except RobolocError as err:
            logger.error(f"setUTMZone refused: {err}")
            return response
        when = "" if now else " from the next transform (a datum) on; the current one stays"
        logger.info(f"UTM zone set to {request.utm_zone}{when}.")
        return response

    # -- diagnostics ----------------------------------------------------------------------------
    def _connections(self) -> dict[str, object]:
        """How many publishers of the filter's estimate this node sees (0: its odometry cannot
        arrive yet, e.g. while discovery is still going on)."""
        topic = self._odometry_sub.topic_name
        return {f"{topic} publishers": self.node.count_publishers(topic)}

    def _on_diagnostics(self) -> None:
        topics = dict(self.live.navsat.diagnostics.topics)
        message = fill_diagnostics(
            DiagnosticArray(),
            classes=_DIAGNOSTICS,
            node_name=self.name,
            stamp=ros_time(self.node.get_clock().now().nanoseconds * 1e-9),
            topics=topics,
            state={**self.live.diagnostics_state(), **self._connections()},
            warnings=topic_warnings(topics, self._reported),
        )
        self.diagnostics_pub.publish(message)

    def summary(self) -> str:
        """What became of the inputs, per topic, and of the fixes."""
        return self.live.summary(self.name)


def run_navsat_node(
    *,
    config_path: str | None = None,
    node: str | None = None,
    static_transforms: Sequence[StaticTf] = (),
    ros_args: Sequence[str] = (),
) -> int:
    """Run the navsat node until it is shut down (SIGINT, SIGTERM); returns the exit code.

    ``config_path`` (a navsat parameter file, or a multi-node one such as the peer's
    ``dual_ekf_navsat_example.yaml``) is handed to rclpy as a parameter file after those of
    ``ros_args``; its ``static_transforms`` pseudo-node is read too.  Without a ``__node``
    remapping the node is named after the navsat node of the first parameter file.

    Raises:
        ConfigError: a parameter is unknown or invalid (rclpy is shut down first).
    """
    read = read_ros_args(ros_args)
    files = [*read.params_files, *([config_path] if config_path else [])]
    statics: list[StaticTf] = []
    name = read.node_name
    if files:
        found, specs = load_navsat_file(files[0], node=node)
        statics.extend((s.parent, s.child, s.transform) for s in specs)
        if name is None and found.node_name:
            name = found.node_name.rsplit("/", 1)[-1]
    statics.extend(static_transforms)
    name = name or DEFAULT_NAVSAT_NODE_NAME
    args = [sys.argv[0], "--ros-args", *ros_args, "-r", f"__node:={name}"]
    if config_path:
        args += ["--params-file", config_path]
    rclpy.init(args=args)
    ros_node = rclpy.create_node(name)
    try:
        qualified = str(ros_node.get_fully_qualified_name())
        config = parse_live_navsat_params(
            _override_values(ros_node),
            source=", ".join(files) if files else "the node's parameters",
            node_name=qualified,
        )
        navsat = NavSatNode(ros_node, config, static_transforms=statics)
    except Exception:
        ros_node.destroy_node()
        rclpy.try_shutdown()
        raise
    ros_node.get_logger().info(
        f"{qualified}: navsat transform, heading from {config.heading_source}, "
        f"{config.frequency:g} Hz"
        + (", publishing gps/filtered" if config.publish_filtered_gps else "")
    )
    try:
        rclpy.spin(ros_node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        print(navsat.summary(), flush=True)
        ros_node.destroy_node()
        rclpy.try_shutdown()
    return 0
