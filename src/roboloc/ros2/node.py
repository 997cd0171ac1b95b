"""The live ROS 2 node: rclpy glue around :class:`~roboloc.localize.live.LiveLocalizer`.

Everything the filter does happens in the library; this module only moves data, as the ROS 1
node (:mod:`roboloc.ros1.node`) does:

* parameters: the node's own (``--ros-args --params-file FILE``, ``-p name:=value``, or a
  CONFIG file handed to rclpy as a parameter file), checked by
  :func:`roboloc.config.parse_filter_params`, so a misspelled key stops the node with the
  offline loader's message (naming the closest valid key);
* sensor subscriptions (one per topic, the peer's queue sizes, best-effort reliability so that
  they match reliable and best-effort publishers alike): rclpy message ->
  :func:`roboloc.io.to_record` -> ``LiveLocalizer.handle``;
* with ``use_control``, ``cmd_vel`` (Twist, timed on receipt, or TwistStamped) -> control input;
* a timer at ``frequency`` Hz of the node's clock (``/clock`` under ``use_sim_time``):
  ``LiveLocalizer.tick(now)`` -> ``odometry/filtered``, optionally ``accel/filtered``;
* the ``set_pose`` topic (geometry_msgs/PoseWithCovarianceStamped), the services ``enable`` and
  ``reset`` (std_srvs/Empty), and ``/diagnostics`` once per ``diagnostic_period`` seconds of
  the wall clock (so that it reports while a simulated clock stands still).

rclpy's default executor runs one callback at a time, so the localizer needs no lock.
"""

from __future__ import annotations

import sys
from collections.abc import Callable, Iterable, Mapping, Sequence
from typing import Any

import rclpy
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import (
    AccelWithCovarianceStamped,
    PoseWithCovarianceStamped,
    TransformStamped,
    Twist,
    TwistStamped,
    TwistWithCovarianceStamped,
)
from nav_msgs.msg import Odometry
from rclpy.clock import Clock, ClockType
from rclpy.executors import ExternalShutdownException
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Imu, MagneticField
from std_srvs.srv import Empty

from roboloc.config import FilterConfig, load_filter_config, parse_filter_params
from roboloc.config.sensor_kinds import SENSOR_TABLE
from roboloc.core.state import Gaussian
from roboloc.errors import ConfigError, DataError, FrameError
from roboloc.frames import EstimatedPose, Transform, estimate_pose, map_from_odom
from roboloc.io import to_record
from roboloc.io.outgoing import (
    DiagnosticsClasses,
    diagnostics_state,
    fill_accel,
    fill_diagnostics,
    fill_odometry,
    fill_transform,
    live_summary,
    topic_warnings,
)
from roboloc.localize.live import DEFAULT_REORDER_WINDOW, LiveLocalizer, LiveView, warm_up
from roboloc.localize.runner import StaticTf
from roboloc.sensing.messages import PoseMsg

from ._args import read_ros_args

try:  # no wheels: built by roboloc.ros2.build_interfaces; a ROS 2 distribution has them
    from tf2_msgs.msg import TFMessage
except ImportError:  # pragma: no cover - depends on the installation
    TFMessage = None
try:
    from robot_localization.srv import SetPose, ToggleFilterProcessing
except ImportError:  # pragma: no cover - depends on the installation
    SetPose = ToggleFilterProcessing = None

__all__ = ["DEFAULT_NODE_NAME", "SENSOR_CLASSES", "FilterNode", "ros_time", "run_node"]

#: The peer's ROS 2 node name (ekf_node and ukf_node are both started as ekf_filter_node).
DEFAULT_NODE_NAME = "ekf_filter_node"

#: The rclpy class of each sensor message type the node can subscribe to.
SENSOR_CLASSES: Mapping[str, Any] = {
    "nav_msgs/msg/Odometry": Odometry,
    "sensor_msgs/msg/Imu": Imu,
    "sensor_msgs/msg/MagneticField": MagneticField,
    "geometry_msgs/msg/PoseWithCovarianceStamped": PoseWithCovarianceStamped,
    "geometry_msgs/msg/TwistWithCovarianceStamped": TwistWithCovarianceStamped,
}

_DIAGNOSTICS = DiagnosticsClasses(status=DiagnosticStatus, key_value=KeyValue)
#: seconds of /tf history kept (tf2's default cache time)
TF_CACHE_S = 10.0
#: tf2's listener and broadcaster QoS: /tf reliable, depth 100; /tf_static latched
_TF_QOS = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
_TF_STATIC_QOS = QoSProfile(
    depth=1,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)
_MISSING_INTERFACES = (
    "is not installed (python -m roboloc.ros2.build_interfaces builds it for the wheels; a "
    "ROS 2 distribution has it)"
)


def ros_time(seconds: float) -> Any:
    """builtin_interfaces/Time of ``seconds`` (rounded to the nanosecond)."""
    sec, nanosec = divmod(round(seconds * 1e9), 1_000_000_000)
    return Time(sec=int(sec), nanosec=int(nanosec))


def _message_type(config: FilterConfig, topic: str) -> str:
    sensors = [s for s in config.sensors if s.topic == topic]
    message_type = SENSOR_TABLE[sensors[0].kind].message_type
    if message_type not in SENSOR_CLASSES:
        raise ConfigError(
            f"The live ROS 2 node cannot subscribe to sensor '{sensors[0].name}' ({topic}): "
            f"its message type {message_type} has no rclpy class here. Supported: "
            f"{', '.join(SENSOR_CLASSES)}."
        )
    return message_type


class FilterNode:
    """One filter on an rclpy node.

    Args:
        node: the rclpy node (made by :func:`run_node` or a caller).
        config: the validated configuration.
        static_transforms: extra fixed transforms (``--static-tf``).
        reorder_window: see :class:`~roboloc.localize.live.LiveLocalizer`.
        start_timer: run the filter from a timer (False lets a caller drive :meth:`step`).
        view: where the estimates and measurement outcomes are shown too (``--foxglove``).
    """

    def __init__(
        self,
        node: Any,
        config: FilterConfig,
        *,
        static_transforms: Iterable[StaticTf] = (),
        reorder_window: float = DEFAULT_REORDER_WINDOW,
        start_timer: bool = True,
        view: LiveView | None = None,
    ) -> None:
        self.node = node
        self.config = config
        self.name = str(node.get_fully_qualified_name())
        self.localizer = LiveLocalizer(
            config,
            static_transforms=static_transforms,
            reorder_window=reorder_window,
            on_outcome=None if view is None else view.outcome,
            on_estimate=None if view is None else view.estimate,
        )
        self._reported: dict[str, tuple[int, int]] = {}
        self.published = 0
        self.odometry_pub = node.create_publisher(Odometry, "odometry/filtered", 20)
        self.accel_pub = (
            node.create_publisher(AccelWithCovarianceStamped, "accel/filtered", 20)
            if config.publish_acceleration
            else None
        )
        self.diagnostics_pub = node.create_publisher(DiagnosticArray, "/diagnostics", 10)
        logger = node.get_logger()
        self._last_tf_stamp = float("-inf")
        self.tf_pub = None
        if TFMessage is None:
            logger.warning(f"tf2_msgs {_MISSING_INTERFACES}: no /tf in or out.")
        elif config.publish_tf:
            self.tf_pub = node.create_publisher(TFMessage, "/tf", _TF_QOS)
        warm_up(config)
        self.subscriptions = []
        for topic, sensors in self.localizer.sensors_by_topic.items():
            message_type = _message_type(config, topic)
            qos = QoSProfile(
                depth=max(s.queue_size for s in sensors),
                reliability=ReliabilityPolicy.BEST_EFFORT,
            )
            self.subscriptions.append(
                node.create_subscription(
                    SENSOR_CLASSES[message_type],
                    topic,
                    lambda msg, t=topic, m=message_type: self._handle(t, msg, m),
                    qos,
                )
            )
        if config.control is not None:
            command_class = TwistStamped if config.control.stamped else Twist
            command_type = f"geometry_msgs/msg/{command_class.__name__}"
            self.subscriptions.append(
                node.create_subscription(
                    command_class,
                    "cmd_vel",
                    lambda msg: self._handle(self.localizer.control_topic, msg, command_type),
                    1,
                )
            )
        self.subscriptions.append(
            node.create_subscription(PoseWithCovarianceStamped, "set_pose", self.set_pose, 1)
        )
        if TFMessage is not None:
            for tf_topic, qos in (("/tf", _TF_QOS), ("/tf_static", _TF_STATIC_QOS)):
                self.subscriptions.append(
                    node.create_subscription(
                        TFMessage, tf_topic, lambda msg, t=tf_topic: self._on_tf(t, msg), qos
                    )
                )
        self.services = [
            node.create_service(Empty, "~/enable", self._on_enable),
            node.create_service(Empty, "~/reset", self._on_reset),
        ]
        if SetPose is None:
            logger.warning(f"robot_localization's services {_MISSING_INTERFACES}.")
        else:
            self.services += [
                node.create_service(SetPose, "set_pose", self._on_set_pose_service),
                node.create_service(ToggleFilterProcessing, "toggle", self._on_toggle),
            ]
        period_value = config.live_only.get(
            "diagnostic_updater.period", config.live_only.get("diagnostic_period", 1.0)
        )
        period = float(period_value) if isinstance(period_value, int | float) else 1.0
        # the diagnostics go out by the wall clock: they report while a simulated clock stands
        self.timers = [
            node.create_timer(
                period if period > 0.0 else 1.0,
                self._on_diagnostics,
                clock=Clock(clock_type=ClockType.STEADY_TIME),
            )
        ]
        self.filter_timer: Any = None
        if start_timer:
            self.start()
        if config.disabled_at_startup:
            node.get_logger().info(f"{self.name} is disabled (disabled_at_startup); call enable.")

    def start(self) -> None:
        """Start the filter timer (and measurement processing, if :meth:`stop` stopped it)."""
        if self.filter_timer is None:
            self.filter_timer = self.node.create_timer(1.0 / self.config.frequency, self._on_timer)
        self.localizer.toggle(True)

    def stop(self) -> None:
        """Stop the filter timer; incoming messages are dropped ("processing toggled off")."""
        if self.filter_timer is not None:
            self.node.destroy_timer(self.filter_timer)
            self.filter_timer = None
        self.localizer.toggle(False)

    def destroy(self) -> None:
        """Remove every subscription, publisher, service and timer of this filter."""
        self.stop()
        for subscription in self.subscriptions:
            self.node.destroy_subscription(subscription)
        for service in self.services:
            self.node.destroy_service(service)
        for timer in self.timers:
            self.node.destroy_timer(timer)
        publishers = [self.odometry_pub, self.accel_pub, self.diagnostics_pub, self.tf_pub]
        for publisher in publishers:
            if publisher is not None:
                self.node.destroy_publisher(publisher)

    def now(self) -> float:
        """The node's ROS time in seconds (0 before the first /clock under use_sim_time)."""
        return float(self.node.get_clock().now().nanoseconds) * 1e-9

    # -- inputs ---------------------------------------------------------------------------------
    def _handle(self, topic: str, msg: Any, msgtype: str) -> None:
        received_ns = int(self.node.get_clock().now().nanoseconds)
        self.localizer.handle_message(topic, msg, msgtype, received_ns=received_ns)

    def _on_tf(self, topic: str, msg: Any) -> None:
        try:
            records = to_record(
                msg, "tf2_msgs/msg/TFMessage", topic=topic, static_tf=topic == "/tf_static"
            )
        except DataError as err:
            self.localizer.diagnostics.drop(topic, "unreadable", str(err))
            return
        if isinstance(records, list):  # to_record's contract for a TFMessage
            self.localizer.add_transforms(records)

    def _on_timer(self) -> None:
        self.step(self.now())

    def step(self, now: float) -> Gaussian | None:
        """One filter tick at ROS time ``now``; publishes and returns the estimate."""
        if now <= 0.0:
            return None  # no clock yet (use_sim_time before the first /clock)
        last = self.localizer.last_tick
        if last is not None and now < last:
            self._time_jump(last, now)
        estimate = self.localizer.tick(now)
        if estimate is None:
            return None
        c = self.config
        stamp = ros_time(estimate.stamp)
        pose = estimate_pose(estimate)  # once for every message of this estimate
        self.odometry_pub.publish(
            fill_odometry(
                Odometry(),
                estimate,
                world_frame=c.world_frame,
                child_frame=c.base_link_frame_output,
                stamp=stamp,
                pose=pose,
            )
        )
        if self.accel_pub is not None:
            self.accel_pub.publish(
                fill_accel(
                    AccelWithCovarianceStamped(),
                    estimate,
                    frame=c.base_link_frame_output,
                    stamp=stamp,
                    pose=pose,
                )
            )
        if self.tf_pub is not None and estimate.stamp > self._last_tf_stamp:
            self._publish_tf(estimate, pose)
        self.published += 1
        return estimate

    def _publish_tf(self, estimate: Gaussian, pose: EstimatedPose) -> None:
        """REP-105: odom->base_link, or map->odom from the estimate and odom->base_link."""
        c = self.config
        tree = self.localizer.tree
        tree.forget_before(estimate.stamp - TF_CACHE_S)
        parent_from_child: Transform
        if c.world_frame == c.odom_frame:
            parent_from_child = pose.world_from_base
            parent, child = c.odom_frame, c.base_link_frame_output
        else:
            try:
                odom_from_base = tree.lookup(c.odom_frame, c.base_link_frame_output, estimate.stamp)
            except FrameError as err:
                self.node.get_logger().warning(
                    f"Cannot publish {c.map_frame}->{c.odom_frame}: {err}",
                    throttle_duration_sec=10.0,
                )
                return
            parent_from_child = map_from_odom(estimate, odom_from_base)
            parent, child = c.map_frame, c.odom_frame
        transform = fill_transform(
            TransformStamped(),
            parent_from_child,
            parent=parent,
            child=child,
            stamp=ros_time(estimate.stamp + c.transform_time_offset),
        )
        self._last_tf_stamp = estimate.stamp
        if self.tf_pub is not None:
            self.tf_pub.publish(TFMessage(transforms=[transform]))

    def _time_jump(self, last: float, now: float) -> None:
        logger = self.node.get_logger()
        if self.config.reset_on_time_jump:
            logger.warning(f"Time went back from {last:.3f} s to {now:.3f} s; resetting.")
            self.localizer.reset()
        else:
            logger.warning(
                f"Time went back from {last:.3f} s to {now:.3f} s; set reset_on_time_jump to "
                "reset the filter when that happens.",
                throttle_duration_sec=10.0,
            )

    # -- services -------------------------------------------------------------------------------
    def set_pose(self, msg: Any) -> Gaussian | None:
        """Set the pose from a geometry_msgs/PoseWithCovarianceStamped; None if refused."""
        logger = self.node.get_logger()
        try:
            record = to_record(msg, "geometry_msgs/msg/PoseWithCovarianceStamped", topic="set_pose")
            if not isinstance(record, PoseMsg):  # pragma: no cover - to_record's contract
                raise DataError("set_pose needs a geometry_msgs/PoseWithCovarianceStamped")
            estimate = self.localizer.set_pose(record, now=self.now())
        except (DataError, FrameError) as err:
            logger.error(f"set_pose refused: {err}")
            return None
        self._last_tf_stamp = float("-inf")
        pose = estimate_pose(estimate)
        x, y, z = (float(v) for v in pose.position)
        logger.info(f"Pose set to x={x:.3f} y={y:.3f} z={z:.3f} at t={estimate.stamp:.3f} s")
        return estimate

    def _on_set_pose_service(self, request: Any, response: Any) -> Any:
        self.set_pose(request.pose)
        return response

    def _on_toggle(self, request: Any, response: Any) -> Any:
        on = bool(request.on)
        changed = self.localizer.toggle(on)
        state = "on" if on else "off"
        if changed:
            self.node.get_logger().info(f"Measurement processing toggled {state}.")
        else:
            self.node.get_logger().warning(
                f"Measurement processing was asked to toggle {state} but already is."
            )
        response.status = changed
        return response

    def _on_enable(self, request: Any, response: Any) -> Any:
        if self.localizer.enable():
            self.node.get_logger().info(f"{self.name} enabled.")
        else:
            self.node.get_logger().warning(f"{self.name} was asked to enable but already is.")
        return response

    def _on_reset(self, request: Any, response: Any) -> Any:
        self.localizer.reset()
        self.node.get_logger().info(f"{self.name} reset.")
        return response

    # -- diagnostics ----------------------------------------------------------------------------
    def _on_diagnostics(self) -> None:
        topics = dict(self.localizer.topic_stats)
        message = fill_diagnostics(
            DiagnosticArray(),
            classes=_DIAGNOSTICS,
            node_name=self.name,
            stamp=ros_time(self.now()),
            topics=topics,
            state=diagnostics_state(self.localizer, published=self.published),
            warnings=topic_warnings(topics, self._reported),
        )
        self.diagnostics_pub.publish(message)

    def summary(self) -> str:
        """Per topic read / fused / rejected / dropped (with reasons), and the fusion counts."""
        return live_summary(self.name, self.localizer, published=self.published)


def _managed_node(name: str, make: Callable[..., FilterNode]) -> Any:
    """A lifecycle (managed) node: configure makes the filter, activate starts it, deactivate
    stops it, cleanup removes it; the parameters were checked before (at start)."""
    from rclpy.lifecycle import LifecycleNode, TransitionCallbackReturn

    class ManagedFilterNode(LifecycleNode):  # type: ignore[misc]
        def __init__(self) -> None:
            super().__init__(name)
            self.filter: FilterNode | None = None

        def on_configure(self, state: Any) -> Any:
            self.filter = make(self, start=False)
            return TransitionCallbackReturn.SUCCESS

        def on_activate(self, state: Any) -> Any:
            if self.filter is not None:
                self.filter.start()
            return super().on_activate(state)

        def on_deactivate(self, state: Any) -> Any:
            if self.filter is not None:
                self.filter.stop()
            return super().on_deactivate(state)

        def on_cleanup(self, state: Any) -> Any:
            if self.filter is not None:
                self.filter.destroy()
            self.filter = None
            return TransitionCallbackReturn.SUCCESS

        def on_shutdown(self, state: Any) -> Any:
            return self.on_cleanup(state)

    return ManagedFilterNode()


def _override_values(node: Any) -> dict[str, object]:
    """The parameters given to the node (file, ``-p``), as plain values by their dotted names.

    rclpy keeps them as the node's parameter overrides; the node declares none of them, so
    nothing of rclpy's own (``start_type_description_service`` ...) is mixed in unless given.
    """
    values: dict[str, object] = {}
    for name, parameter in node._parameter_overrides.items():
        value = parameter.value
        if not isinstance(value, str | bytes | bool | int | float) and value is not None:
            value = list(value)
        values[str(name)] = value
    return values


def run_node(
    *,
    config_path: str | None = None,
    node: str | None = None,
    static_transforms: Sequence[StaticTf] = (),
    ros_args: Sequence[str] = (),
    reorder_window: float = DEFAULT_REORDER_WINDOW,
    lifecycle: bool = False,
    open_view: Callable[[FilterConfig], LiveView] | None = None,
) -> int:
    """Run the node until it is shut down (SIGINT, SIGTERM); returns the exit code.

    With ``lifecycle`` the node is a managed one: it checks its parameters at start and then
    waits, unconfigured, for the lifecycle transitions (``configure`` makes the filter's topics
    and services, ``activate`` starts the filter, ``deactivate`` stops it, ``cleanup`` removes
    it).

    ``open_view(config)``, when given, opens a view (``--foxglove``) once the parameters are
    checked; the filter's estimates and measurement outcomes go to it, and it is finished and
    closed when the node stops.

    ``config_path`` is handed to rclpy as a parameter file (after those of ``ros_args``, which
    are the arguments that followed ``--ros-args``).  Without a ``__node`` remapping the node
    is named after the filter node of the first parameter file (``node`` picks one of several),
    so that its section applies.

    Raises:
        ConfigError: a parameter is unknown or invalid (rclpy is shut down first).
    """
    read = read_ros_args(ros_args)
    files = [*read.params_files, *([config_path] if config_path else [])]
    name = read.node_name
    if name is None and files:
        found = load_filter_config(files[0], node=node).node_name
        name = found.rsplit("/", 1)[-1] if found else None
    name = name or DEFAULT_NODE_NAME
    args = [sys.argv[0], "--ros-args", *ros_args, "-r", f"__node:={name}"]
    if config_path:
        args += ["--params-file", config_path]
    rclpy.init(args=args)

    def make(node: Any, *, start: bool = True) -> FilterNode:
        made = FilterNode(
            node,
            config,
            static_transforms=static_transforms,
            reorder_window=reorder_window,
            start_timer=start,
            view=view,
        )
        if not start:
            made.stop()  # until activated: no ticks, incoming messages dropped
        return made

    ros_node = _managed_node(name, make) if lifecycle else rclpy.create_node(name)
    view: LiveView | None = None
    try:
        qualified = str(ros_node.get_fully_qualified_name())
        config = parse_filter_params(
            _override_values(ros_node),
            source=", ".join(files) if files else "the node's parameters",
            node_name=qualified,
        )
        view = None if open_view is None else open_view(config)
        localization = None if lifecycle else make(ros_node)
    except Exception:
        if view is not None:
            view.close()
        ros_node.destroy_node()
        rclpy.try_shutdown()
        raise
    ros_node.get_logger().info(
        f"{qualified}: {config.filter_type} filter, world frame {config.world_frame}, "
        f"{len(config.sensors)} sensors, {config.frequency:g} Hz"
        + (", managed: waiting for configure" if lifecycle else "")
    )
    try:
        # rclpy.experimental.EventsExecutor would cost less a callback, but on Jazzy 7.1 it
        # does not return on SIGINT; the single-threaded executor does
        rclpy.spin(ros_node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if lifecycle:
            localization = ros_node.filter
        if localization is not None:
            print(localization.summary(), flush=True)
        if view is not None:
            view.finish()
            view.close()
        ros_node.destroy_node()
        rclpy.try_shutdown()
    return 0
