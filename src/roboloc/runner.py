"""The offline runner: a configuration and a recorded log in, estimates and a summary out.

The clock is the data: it advances with the newest message stamp seen, and the fusion loop ticks
at ``frequency`` Hz of that clock, exactly as the peer's timer does under ``use_sim_time`` when a
bag is played.  With ``use_control`` the commands on ``cmd_vel`` set the filter's control input
as they come (the peer's ``controlCallback``); a plain geometry_msgs/Twist is timed by its log
(receive) time, a TwistStamped (``stamped_control``) by its header.

The same :class:`~roboloc.core.fusion.FusionLoop`, filter classes and
:class:`~roboloc.sensors.SensorPipeline` serve the live node.
"""

from __future__ import annotations

import dataclasses
import math
import os
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field

import numpy as np

from roboloc.config import FilterConfig
from roboloc.core.control import ControlInput
from roboloc.core.ekf import Ekf
from roboloc.core.filter_base import KalmanFilter
from roboloc.core.fusion import (
    AnyMeasurement,
    FusionLoop,
    FusionSettings,
    FusionStats,
    OutcomeCallback,
)
from roboloc.core.measurement import Outcome
from roboloc.core.state import STATE_NAMES, Gaussian
from roboloc.core.ukf import Ukf
from roboloc.diagnostics import Diagnostics, TopicStats
from roboloc.errors import ConfigError, DataError
from roboloc.frames import Transform, TransformTree, normalize_frame_id
from roboloc.io import LogReader, open_log
from roboloc.messages import (
    MODEL_SENSOR_TYPES,
    ImuMsg,
    OdometryMsg,
    PoseMsg,
    TransformMsg,
    TwistMsg,
    VelocityCommandMsg,
)
from roboloc.sensors import SensorPipeline

__all__ = [
    "CONTROL_TOPIC",
    "Localizer",
    "LogPass",
    "RunResult",
    "build_filter",
    "replay_log",
    "run_log",
]

StaticTf = tuple[str, str, Transform]
_SENSOR_TYPES = (OdometryMsg, ImuMsg, PoseMsg, TwistMsg)
#: The peer's control topic (``cmd_vel`` in the node's namespace; ``/cmd_vel`` in a log).
CONTROL_TOPIC = "/cmd_vel"
_STATE_INDEX = {name: index for index, name in enumerate(STATE_NAMES)}


def build_filter(config: FilterConfig) -> KalmanFilter:
    """The filter a configuration asks for: the EKF, or the UKF with its alpha, kappa, beta.

    Either carries the configuration's bias states after the 15.
    """
    biases = config.bias_states
    if config.filter_type == "ukf":
        return Ukf(
            process_noise=config.process_noise_covariance,
            initial_covariance=config.initial_estimate_covariance,
            initial_state=config.initial_state,
            dynamic_process_noise=config.dynamic_process_noise_covariance,
            alpha=config.alpha,
            kappa=config.kappa,
            beta=config.beta,
            biases=biases,
        )
    if config.filter_type != "ekf":
        raise ConfigError(
            f"filter_type {config.filter_type!r} ({config.source}) is not available; "
            "roboloc provides 'ekf' and 'ukf'."
        )
    return Ekf(
        process_noise=config.process_noise_covariance,
        initial_covariance=config.initial_estimate_covariance,
        initial_state=config.initial_state,
        dynamic_process_noise=config.dynamic_process_noise_covariance,
        biases=biases,
    )


def settings_from(config: FilterConfig) -> FusionSettings:
    return FusionSettings(
        frequency=config.frequency,
        sensor_timeout=config.sensor_timeout,
        smooth_lagged_data=config.smooth_lagged_data,
        history_length=config.history_length,
        predict_to_current_time=config.predict_to_current_time,
    )


class Localizer:
    """One filter with its sensor pipeline, fusion loop and transform tree.

    The glue both the offline runner and the live node drive: feed it messages with
    :meth:`handle` and time with :meth:`tick`.  ``on_outcome(measurement, outcome)``, if given,
    is called once per measurement after it is counted (fused, rejected, failed or dropped as
    lagged), with the outcome's NIS: what an evaluation needs for NIS per sensor.

    With ``config.control`` the filter carries a :class:`~roboloc.core.control.ControlInput`,
    and commands on ``control_topic`` (counted as "fused" when they become the control input)
    set it.
    """

    def __init__(
        self,
        config: FilterConfig,
        *,
        static_transforms: Iterable[StaticTf] = (),
        diagnostics: Diagnostics | None = None,
        on_outcome: OutcomeCallback | None = None,
        control_topic: str = CONTROL_TOPIC,
    ) -> None:
        self.config = config
        self.on_outcome = on_outcome
        self.diagnostics = diagnostics if diagnostics is not None else Diagnostics()
        self.tree = TransformTree()
        for spec in config.static_transforms:
            self.tree.add_static(spec.parent, spec.child, spec.transform)
        for parent, child, transform in static_transforms:
            self.tree.add_static(parent, child, transform)
        self.filter = build_filter(config)
        if config.control is not None:
            self.filter.control = ControlInput(config.control, _STATE_INDEX)
        self.control_topic = control_topic
        self._base_link = normalize_frame_id(config.base_link_frame)
        self.pipeline = SensorPipeline(config, self.tree, self.diagnostics, lambda: self.filter.x)
        self.loop = FusionLoop(self.filter, settings_from(config), self._count)

    def _count(self, measurement: AnyMeasurement, outcome: Outcome) -> None:
        stats = self.diagnostics.stats(measurement.topic)
        status = outcome.status
        if status == "fused" or status == "initialized":
            stats.fused += 1
        elif status == "rejected":
            stats.rejected += 1
            self.diagnostics.warn(
                measurement.topic,
                "rejected",
                f"{measurement.source} rejected by the Mahalanobis gate "
                f"(squared distance {outcome.nis:.3g} >= {measurement.threshold:.3g}^2)",
            )
        elif status == "failed":
            stats.failed += 1
            self.diagnostics.warn(
                measurement.topic,
                "failed",
                f"{measurement.source}: innovation covariance not positive definite; skipped",
            )
        else:
            reason = (
                f"older than the {self.config.history_length:g} s history"
                if self.config.smooth_lagged_data
                else "lagged (smooth_lagged_data off)"
            )
            stats.dropped[reason] += 1
            self.diagnostics.warn(
                measurement.topic,
                "lagged",
                f"dropped: {measurement.source} at {measurement.stamp:.3f} s is older than the "
                "last fused measurement"
                + ("" if self.config.smooth_lagged_data else " (smooth_lagged_data is off)"),
            )
        if self.on_outcome is not None:
            self.on_outcome(measurement, outcome)

    @property
    def topics(self) -> list[str]:
        """The topics to read: the sensors', and the control topic with ``use_control``."""
        topics = self.pipeline.topics
        if self.filter.control is not None and self.control_topic not in topics:
            topics.append(self.control_topic)
        return topics

    def add_transforms(self, transforms: Sequence[TransformMsg]) -> None:
        for tf in transforms:
            t = Transform.from_xyz_quaternion(tf.translation, tf.q_xyzw)
            if tf.static:
                self.tree.add_static(tf.parent_frame, tf.child_frame, t)
            else:
                self.tree.add_dynamic(tf.parent_frame, tf.child_frame, tf.stamp_ns * 1e-9, t)

    def handle(self, topic: str, record: object) -> int:
        """Convert a message into measurements and queue them; returns how many were queued."""
        if topic == self.control_topic and self.filter.control is not None:
            self._command(topic, record)
            return 0
        stats = self.diagnostics.stats(topic)
        stats.read += 1
        measurements: Sequence[AnyMeasurement]
        if isinstance(record, MODEL_SENSOR_TYPES):
            measurements = self.pipeline.convert_model(topic, record)
        elif not isinstance(record, _SENSOR_TYPES):
            self.diagnostics.drop(topic, "unsupported type", f"{type(record).__name__} messages")
            return 0
        else:
            measurements = self.pipeline.convert(topic, record)
        add = self.loop.add
        for m in measurements:
            add(m)
        stats.measurements += len(measurements)
        return len(measurements)

    def _command(self, topic: str, record: object) -> None:
        """A commanded velocity becomes the control input, or is dropped with its reason."""
        control = self.filter.control
        stats = self.diagnostics.stats(topic)
        stats.read += 1
        if control is None:
            return
        drop = self.diagnostics.drop
        if not isinstance(record, VelocityCommandMsg):
            drop(topic, "unsupported type", f"{type(record).__name__} messages")
            return
        if record.stamped != control.settings.stamped:
            given, wanted = (
                ("TwistStamped", "Twist") if record.stamped else ("Twist", "TwistStamped")
            )
            drop(
                topic,
                "wrong message type",
                f"a {given} command, but stamped_control is "
                f"{str(control.settings.stamped).lower()} (expects {wanted})",
            )
            return
        frame = normalize_frame_id(record.frame_id)
        if frame not in ("", self._base_link):
            drop(
                topic,
                "not in the body frame",
                f"a command in frame {record.frame_id!r}; commands must be in the body frame "
                f"{self._base_link!r}",
            )
            return
        velocities = np.concatenate((record.linear, record.angular))
        if not np.all(np.isfinite(velocities)):
            drop(topic, "non-finite value", "the command has a NaN or infinite velocity")
            return
        if record.stamp_ns <= 0:
            drop(topic, "zero timestamp", "the command has no (or a negative) time")
            return
        control.set_command(velocities, record.stamp_ns * 1e-9)
        stats.measurements += 1
        stats.fused += 1

    def tick(self, now: float) -> Gaussian | None:
        return self.loop.update(now)

    def finish(self) -> Gaussian | None:
        return self.loop.drain()


@dataclass
class RunResult:
    """What a run produced and counted."""

    estimates: list[Gaussian]
    final: Gaussian | None
    topics: dict[str, TopicStats]
    fusion: FusionStats
    log_duration_s: float
    data_duration_s: float
    wall_s: float
    messages: int
    extra: dict[str, object] = field(default_factory=dict)

    @property
    def realtime_factor(self) -> float:
        return self.data_duration_s / self.wall_s if self.wall_s > 0 else math.inf


@dataclass(frozen=True)
class LogPass:
    """What :func:`replay_log` read: messages handled, the span of data time, the log's length."""

    messages: int
    data_duration_s: float
    log_duration_s: float


def replay_log(
    log: LogReader,
    topics: Sequence[str],
    *,
    transforms: Callable[[list[TransformMsg]], None],
    advance: Callable[[float, bool], None],
    handle: Callable[[str, object], object],
    progress: Callable[[int, int], None] | None = None,
) -> LogPass:
    """Play ``topics`` of an open log in data time: the one reading loop of every offline run.

    ``/tf_static`` goes to ``transforms`` first, then every message in log order: a ``/tf``
    message goes to ``transforms`` (and no further unless ``/tf`` is one of ``topics``); any
    other message first moves the data clock to its header stamp when that is later, calling
    ``advance(clock, first)`` (``first`` for the first stamp: start the timers there) so the
    caller runs the timer ticks that are due, and then goes to ``handle(topic, record)``.  A
    commanded velocity without a header (geometry_msgs/Twist) gets its log time as its stamp
    first, so that it moves the clock like any other message (the peer times it on receipt).
    ``progress(done, total)`` is called every 500 messages and at the end.
    """
    wanted = list(topics)
    total = sum(log.topics[t].count for t in wanted if t in log.topics)
    if "/tf_static" in log.topics:
        for _, _, record in log.messages(["/tf_static"]):
            if isinstance(record, list):
                transforms(record)
    first: float | None = None
    clock = -math.inf
    count = 0
    for topic, log_ns, record in log.messages(wanted):
        if isinstance(record, VelocityCommandMsg) and not record.stamped:
            record = dataclasses.replace(record, stamp_ns=log_ns)
        if topic in ("/tf", "/tf_static"):
            if isinstance(record, list) and topic == "/tf":
                transforms(record)
            if topic not in wanted:
                continue
        count += 1
        stamp_ns = getattr(record, "stamp_ns", 0)
        stamp = stamp_ns * 1e-9
        if stamp_ns > 0 and stamp > clock:
            clock = stamp
            advance(clock, first is None)
            if first is None:
                first = stamp
        handle(topic, record)
        if progress is not None and count % 500 == 0:
            progress(count, total)
    if progress is not None:
        progress(count, total)
    duration = 0.0 if first is None else clock - first
    return LogPass(count, duration, log.duration_s)


def _control_topic(config: FilterConfig, log: LogReader) -> str:
    """The log's name of the control topic: ``/cmd_vel`` (ROS 1 and 2 logs) or ``cmd_vel``.

    Raises:
        DataError: when the log has neither.
    """
    for name in (CONTROL_TOPIC, CONTROL_TOPIC.lstrip("/")):
        if name in log.topics:
            return name
    have = ", ".join(sorted(log.topics)) or "no topics"
    raise DataError(
        f"use_control is true in {config.source} but {log.path} has no {CONTROL_TOPIC} topic "
        f"(the commanded velocities); it has: {have}."
    )


def run_log(
    config: FilterConfig,
    log_path: str | os.PathLike[str],
    *,
    static_transforms: Iterable[StaticTf] = (),
    progress: Callable[[int, int], None] | None = None,
    on_outcome: OutcomeCallback | None = None,
) -> RunResult:
    """Fuse the configured sensor topics of a log; return every tick's estimate and the last.

    ``on_outcome(measurement, outcome)`` is called once per measurement with what the filter did
    with it (see :class:`Localizer`); :class:`roboloc.eval.nis.OutcomeCollector` collects them.

    Raises:
        DataError: the log cannot be read, or a configured topic is not in it.
        ConfigError: the configuration cannot be run (e.g. an unavailable filter type).
    """
    started = time.perf_counter()
    localizer = Localizer(config, static_transforms=static_transforms, on_outcome=on_outcome)
    period = 1.0 / config.frequency
    estimates: list[Gaussian] = []
    next_tick = math.inf

    def emit(estimate: Gaussian | None) -> None:
        if estimate is not None and (not estimates or estimate.stamp > estimates[-1].stamp):
            estimates.append(estimate)

    def advance(clock: float, first: bool) -> None:
        nonlocal next_tick
        if first:
            next_tick = clock
        while next_tick <= clock:
            emit(localizer.tick(next_tick))
            next_tick += period

    with open_log(log_path) as log:
        if localizer.filter.control is not None:
            localizer.control_topic = _control_topic(config, log)
        missing = [t for t in localizer.topics if t not in log.topics]
        if missing:
            have = ", ".join(sorted(log.topics)) or "no topics"
            raise DataError(
                f"Topic {missing[0]!r} of {config.source} is not in {log.path}; it has: {have}."
            )
        done = replay_log(
            log,
            localizer.topics,
            transforms=localizer.add_transforms,
            advance=advance,
            handle=localizer.handle,
            progress=progress,
        )
    final = localizer.finish()
    emit(final)
    wall = time.perf_counter() - started
    if final is not None and not localizer.filter.is_finite():
        raise DataError("The filter state became non-finite; this is a bug, please report it.")
    return RunResult(
        estimates=estimates,
        final=final,
        topics=localizer.diagnostics.topics,
        fusion=localizer.loop.stats,
        log_duration_s=done.log_duration_s,
        data_duration_s=done.data_duration_s,
        wall_s=wall,
        messages=done.messages,
    )
