"""The live ROS 1 node: rospy glue around :class:`~roboloc.localize.live.LiveLocalizer`.

Everything the filter does happens in the library; this module only moves data:

* sensor callbacks: rospy message -> :func:`roboloc.io.to_record` -> ``LiveLocalizer.handle``;
* with ``use_control``, ``cmd_vel`` (geometry_msgs/Twist, timed on receipt by the ROS clock, or
  TwistStamped with ``stamped_control``) -> the filter's control input;
* a ``rospy.Timer`` at ``frequency`` Hz of the ROS clock (``/clock`` under ``use_sim_time``):
  ``LiveLocalizer.tick(now)`` -> ``odometry/filtered`` (nav_msgs/Odometry), optionally
  ``accel/filtered``, and the REP-105 transform on ``/tf``;
* frames come from one ``tf2_ros.Buffer`` (see :mod:`roboloc.ros1._frames`);
* services and topics: ``set_pose`` (topic geometry_msgs/PoseWithCovarianceStamped, and the
  service robot_localization/SetPose), ``~toggle`` (robot_localization/ToggleFilterProcessing;
  both types are built at run time, see :mod:`roboloc.ros1._srv`), ``~enable`` and ``~reset``
  (std_srvs/Empty);
* ``/diagnostics`` once per ``diagnostic_period`` seconds (default 1).

The callbacks run on rospy's threads; one lock serialises every access to the localizer.
"""

from __future__ import annotations

import logging
import math
import sys
import threading
from collections.abc import Callable, Iterable, Sequence
from typing import Any

import rospy
import tf2_ros
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import (
    AccelWithCovarianceStamped,
    PoseWithCovarianceStamped,
    Twist,
    TwistStamped,
)
from nav_msgs.msg import Odometry
from std_srvs.srv import Empty, EmptyResponse

from roboloc.config import FilterConfig, load_filter_config
from roboloc.core.state import Gaussian
from roboloc.errors import DataError, FrameError, RobolocError
from roboloc.frames import estimate_pose, map_from_odom, world_from_base
from roboloc.io import to_record
from roboloc.io.outgoing import diagnostics_state, live_summary, topic_warnings
from roboloc.localize.live import DEFAULT_REORDER_WINDOW, LiveLocalizer, LiveView, warm_up
from roboloc.localize.runner import StaticTf
from roboloc.sensing.messages import PoseMsg

from ._frames import Tf2Frames
from ._messages import (
    accel_message,
    diagnostics_message,
    message_class,
    odometry_message,
    transform_message,
)
from ._params import config_from_params
from ._srv import set_pose_service_class, toggle_service_class

__all__ = ["DEFAULT_NODE_NAME", "LocalizationNode", "run_node"]

DEFAULT_NODE_NAME = "ekf_localization_node"
_LOG = logging.getLogger("roboloc")
_TF_CACHE_S = 10.0


class LocalizationNode:
    """One filter as a ROS 1 node (call after ``rospy.init_node``).

    Args:
        config: the validated configuration.
        static_transforms: extra fixed transforms (``--static-tf``).
        reorder_window: see :class:`~roboloc.localize.live.LiveLocalizer`.
        start_timer: run the filter from a rospy.Timer (False lets a caller drive
            :meth:`step` itself, e.g. a benchmark).
    """

    def __init__(
        self,
        config: FilterConfig,
        *,
        static_transforms: Iterable[StaticTf] = (),
        reorder_window: float = DEFAULT_REORDER_WINDOW,
        start_timer: bool = True,
        view: LiveView | None = None,
    ) -> None:
        self.config = config
        self.name = str(rospy.get_name())
        self._lock = threading.Lock()
        self.buffer = tf2_ros.Buffer(cache_time=rospy.Duration.from_sec(_TF_CACHE_S))
        self.listener = tf2_ros.TransformListener(self.buffer)
        self.frames = Tf2Frames(self.buffer, timeout=config.transform_timeout, warn=_warn_throttled)
        self.localizer = LiveLocalizer(
            config,
            tree=self.frames,
            static_transforms=static_transforms,
            reorder_window=reorder_window,
            # the localizer runs under the lock, so the view is fed from one thread at a time
            on_outcome=None if view is None else view.outcome,
            on_estimate=None if view is None else view.estimate,
        )
        self.broadcaster = tf2_ros.TransformBroadcaster()
        self._last_tf_stamp = -math.inf
        self._reported: dict[str, tuple[int, int]] = {}
        self.published = 0

        self.odometry_pub = rospy.Publisher("odometry/filtered", Odometry, queue_size=20)
        self.accel_pub = (
            rospy.Publisher("accel/filtered", AccelWithCovarianceStamped, queue_size=20)
            if config.publish_acceleration
            else None
        )
        self.diagnostics_pub = rospy.Publisher("/diagnostics", DiagnosticArray, queue_size=10)
        warm_up(config)
        self.subscribers = []
        for topic, sensors in self.localizer.sensors_by_topic.items():
            subscribed = message_class(sensors[0], topic)
            self.subscribers.append(
                rospy.Subscriber(
                    topic,
                    subscribed,
                    self.on_message,
                    callback_args=(topic, subscribed._type),
                    queue_size=max(s.queue_size for s in sensors),
                    tcp_nodelay=any(s.nodelay for s in sensors),
                )
            )
        if config.control is not None:
            command_class = TwistStamped if config.control.stamped else Twist
            self.subscribers.append(
                rospy.Subscriber(
                    "cmd_vel",
                    command_class,
                    self.on_command,
                    callback_args=command_class._type,
                    queue_size=1,
                )
            )
        self.set_pose_sub = rospy.Subscriber(
            "set_pose", PoseWithCovarianceStamped, self._on_set_pose_topic, queue_size=1
        )
        service = set_pose_service_class()
        self.services = [
            rospy.Service("set_pose", service, self._on_set_pose_service),
            rospy.Service("~enable", Empty, self._on_enable),
            rospy.Service("~toggle", toggle_service_class(), self._on_toggle),
            rospy.Service("~reset", Empty, self._on_reset),
        ]
        period_value = config.live_only.get("diagnostic_period", 1.0)
        period = float(period_value) if isinstance(period_value, int | float) else 1.0
        period = period if period > 0.0 else 1.0
        self.timers = []
        if start_timer:
            self.timers.append(
                rospy.Timer(rospy.Duration.from_sec(1.0 / config.frequency), self._on_timer)
            )
        self.timers.append(rospy.Timer(rospy.Duration.from_sec(period), self._on_diagnostics))
        if config.disabled_at_startup:
            rospy.loginfo(
                "%s is disabled (disabled_at_startup); call %s to start it.",
                self.name,
                rospy.resolve_name("~enable"),
            )

    # -- inputs ---------------------------------------------------------------------------------
    def on_message(self, msg: Any, args: tuple[str, str]) -> None:
        """A sensor message: convert it and queue its measurements."""
        topic, msgtype = args
        self._handle(topic, msg, msgtype)

    def on_command(self, msg: Any, msgtype: str) -> None:
        """A commanded velocity: it becomes the filter's control input (a Twist is timed now)."""
        self._handle(self.localizer.control_topic, msg, msgtype)

    def _handle(self, topic: str, msg: Any, msgtype: str) -> None:
        received_ns = int(rospy.Time.now().to_nsec())
        with self._lock:
            self.localizer.handle_message(topic, msg, msgtype, received_ns=received_ns)

    def _on_timer(self, event: Any) -> None:
        try:
            self.step(rospy.Time.now().to_sec())
        except Exception:  # a rospy.Timer thread ends at the first exception: log and go on
            _LOG.exception("%s: the filter tick failed", self.name)

    def step(self, now: float) -> Gaussian | None:
        """One filter tick at ROS time ``now``; publishes and returns the estimate."""
        if now <= 0.0:
            return None  # no clock yet (use_sim_time before the first /clock)
        with self._lock:
            last = self.localizer.last_tick
            if last is not None and now < last:
                self._time_jump(last, now)
            estimate = self.localizer.tick(now)
            if estimate is None:
                return None
            outputs = self._outputs(estimate)
        for publish, message in outputs:
            publish(message)
        self.published += 1
        return estimate

    def _time_jump(self, last: float, now: float) -> None:
        if self.config.reset_on_time_jump:
            rospy.logwarn("Time went back from %.3f s to %.3f s; resetting the filter.", last, now)
            self.localizer.reset()
            self.buffer.clear()
            self._last_tf_stamp = -math.inf
        else:
            _warn_throttled(
                f"Time went back from {last:.3f} s to {now:.3f} s; set reset_on_time_jump to "
                "reset the filter when that happens."
            )

    def _outputs(self, estimate: Gaussian) -> list[tuple[Any, Any]]:
        c = self.config
        out: list[tuple[Any, Any]] = [
            (
                self.odometry_pub.publish,
                odometry_message(
                    estimate, world_frame=c.world_frame, child_frame=c.base_link_frame_output
                ),
            )
        ]
        if self.accel_pub is not None:
            out.append(
                (self.accel_pub.publish, accel_message(estimate, frame=c.base_link_frame_output))
            )
        if c.publish_tf and estimate.stamp > self._last_tf_stamp:
            transform = self._world_transform(estimate)
            if transform is not None:
                self._last_tf_stamp = estimate.stamp
                out.append((self.broadcaster.sendTransform, transform))
        return out

    def _world_transform(self, estimate: Gaussian) -> Any:
        """REP-105: odom->base_link, or map->odom from the estimate and odom->base_link."""
        c = self.config
        stamp = estimate.stamp + c.transform_time_offset
        if c.world_frame == c.odom_frame:
            return transform_message(
                world_from_base(estimate),
                parent=c.odom_frame,
                child=c.base_link_frame_output,
                stamp=stamp,
            )
        try:
            odom_from_base = self.frames.lookup(
                c.odom_frame, c.base_link_frame_output, estimate.stamp
            )
        except FrameError as err:
            _warn_throttled(f"Cannot publish {c.map_frame}->{c.odom_frame}: {err}")
            return None
        return transform_message(
            map_from_odom(estimate, odom_from_base),
            parent=c.map_frame,
            child=c.odom_frame,
            stamp=stamp,
        )

    # -- services -------------------------------------------------------------------------------
    def set_pose(self, msg: Any) -> Gaussian | None:
        """Set the pose from a geometry_msgs/PoseWithCovarianceStamped; None if refused."""
        try:
            record = to_record(msg, "geometry_msgs/PoseWithCovarianceStamped", topic="set_pose")
            if not isinstance(record, PoseMsg):  # pragma: no cover - to_record's contract
                raise DataError("set_pose needs a geometry_msgs/PoseWithCovarianceStamped")
            with self._lock:
                estimate = self.localizer.set_pose(record, now=rospy.Time.now().to_sec())
                self._last_tf_stamp = -math.inf
        except (DataError, FrameError) as err:
            rospy.logerr("set_pose refused: %s", err)
            return None
        pose = estimate_pose(estimate)
        rospy.loginfo(
            "Pose set to x=%.3f y=%.3f z=%.3f roll=%.3f pitch=%.3f yaw=%.3f at t=%.3f s",
            *(float(v) for v in pose.position),
            *pose.rpy,
            estimate.stamp,
        )
        return estimate

    def _on_set_pose_topic(self, msg: Any) -> None:
        self.set_pose(msg)

    def _on_set_pose_service(self, request: Any) -> Any:
        self.set_pose(request.pose)
        return set_pose_service_class()._response_class()

    def _on_enable(self, request: Any) -> Any:
        with self._lock:
            changed = self.localizer.enable()
        if changed:
            rospy.loginfo("%s enabled.", self.name)
        else:
            rospy.logwarn("%s was asked to enable but already is.", self.name)
        return EmptyResponse()

    def _on_toggle(self, request: Any) -> Any:
        on = bool(request.on)
        with self._lock:
            changed = self.localizer.toggle(on)
        state = "on" if on else "off"
        if changed:
            rospy.loginfo("Measurement processing toggled %s.", state)
        else:
            rospy.logwarn("Measurement processing was asked to toggle %s but already is.", state)
        return toggle_service_class()._response_class(status=changed)

    def _on_reset(self, request: Any) -> Any:
        with self._lock:
            self.localizer.reset()
            self._last_tf_stamp = -math.inf
        self.buffer.clear()
        rospy.loginfo("%s reset.", self.name)
        return EmptyResponse()

    # -- diagnostics ----------------------------------------------------------------------------
    def _on_diagnostics(self, event: Any) -> None:
        with self._lock:
            topics = dict(self.localizer.topic_stats)
            warnings = topic_warnings(topics, self._reported)
            state = diagnostics_state(self.localizer, published=self.published)
            message = diagnostics_message(
                node_name=self.name,
                stamp=rospy.Time.now().to_sec(),
                topics=topics,
                state=state,
                warnings=warnings,
            )
        self.diagnostics_pub.publish(message)

    def summary(self) -> str:
        """Per topic read / fused / rejected / dropped (with reasons), and the fusion counts."""
        with self._lock:
            return live_summary(self.name, self.localizer, published=self.published)

    def shutdown(self) -> None:
        for timer in self.timers:
            timer.shutdown()
        for sub in [*self.subscribers, self.set_pose_sub]:
            sub.unregister()
        for service in self.services:
            service.shutdown()
        self.listener.unregister()


def _warn_throttled(message: str) -> None:
    rospy.logwarn_throttle(10.0, message)


def run_node(
    *,
    config_path: str | None = None,
    node: str | None = None,
    static_transforms: Sequence[StaticTf] = (),
    ros_args: Sequence[str] = (),
    reorder_window: float = DEFAULT_REORDER_WINDOW,
    open_view: Callable[[FilterConfig], LiveView] | None = None,
) -> int:
    """Run the node until ROS shuts it down; returns the exit code.

    ``open_view(config)``, when given, opens a view (``--foxglove``) once the parameters are
    known; the filter's estimates and measurement outcomes go to it, and it is finished and
    closed when the node stops.

    Without ``config_path`` the parameters are the node's private ones on the parameter server
    (the peer's way); with it, they come from that file.  ``ros_args`` are ROS remapping
    arguments (``__name:=ekf``, ``odometry/filtered:=odom``, ``_param:=value``).

    Raises:
        ConfigError: a parameter is unknown or invalid (the node is shut down first).
    """
    config = load_filter_config(config_path, node=node) if config_path else None
    name = DEFAULT_NODE_NAME
    if config is not None and config.node_name:
        name = config.node_name.rsplit("/", 1)[-1]
    rospy.init_node(name, argv=[sys.argv[0], *ros_args])
    view: LiveView | None = None
    try:
        if config is None:
            params = rospy.get_param("~", {})
            config = config_from_params(params, node_name=str(rospy.get_name()))
        view = None if open_view is None else open_view(config)
        localization = LocalizationNode(
            config, static_transforms=static_transforms, reorder_window=reorder_window, view=view
        )
    except RobolocError as err:
        if view is not None:
            view.close()
        rospy.signal_shutdown(f"configuration error: {err}")
        raise
    rospy.loginfo(
        "%s: %s filter, world frame %s, %d sensors, %g Hz",
        localization.name,
        config.filter_type,
        config.world_frame,
        len(config.sensors),
        config.frequency,
    )
    rospy.spin()
    localization.shutdown()
    print(localization.summary(), flush=True)
    if view is not None:
        view.finish()
        view.close()
    return 0
