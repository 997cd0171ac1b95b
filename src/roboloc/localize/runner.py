"""The offline runner: a configuration and a recorded log in, estimates and a summary out.

The clock is the data: it advances with the newest message stamp seen, and the fusion loop ticks
at ``frequency`` Hz of that clock, exactly as the peer's timer does under ``use_sim_time`` when a
bag is played.  Only a stamp that is near its log time moves it (:mod:`roboloc.sensing.stamps`
drops the others), and one message makes the timer tick at most :data:`MAX_TICKS_PER_MESSAGE`
times.  With ``use_control`` the commands on ``cmd_vel`` set the filter's control input
as they come (the peer's ``controlCallback``); a plain geometry_msgs/Twist is timed by its log
(receive) time, a TwistStamped (``stamped_control``) by its header.

The same :class:`~roboloc.core.fusion.FusionLoop`, filter classes and
:class:`~roboloc.sensing.sensors.SensorPipeline` serve the live node.
"""

from __future__ import annotations

import dataclasses
import math
import os
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import cast

import numpy as np
import numpy.typing as npt

from roboloc.config import FilterConfig, SensorConfig
from roboloc.core.constraints import NonholonomicMeasurement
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
from roboloc.core.imu_ekf import ImuEkf
from roboloc.core.measurement import Outcome
from roboloc.core.models import ModelMeasurement
from roboloc.core.smoother import StepRecorder
from roboloc.core.state import Gaussian
from roboloc.core.ukf import Ukf
from roboloc.diagnostics import Diagnostics, TopicStats
from roboloc.errors import ConfigError, DataError, FrameError
from roboloc.frames import Transform, TransformTree, normalize_frame_id
from roboloc.io import LogReader, open_log
from roboloc.localize._fastpath import FastRun, fast_path_problem, run_ticks
from roboloc.sensing.imu_input import ImuInput
from roboloc.sensing.kinds import DIRECT_RECORD_TYPES, MODEL_RECORD_TYPES
from roboloc.sensing.messages import (
    NANOSEC_OUT_OF_RANGE,
    ImuMsg,
    SensorMsg,
    TransformMsg,
    VelocityCommandMsg,
    add_transforms_to_tree,
)
from roboloc.sensing.nonholonomic import NonholonomicConstraint
from roboloc.sensing.record_shapes import MALFORMED, record_problem
from roboloc.sensing.sensors import SensorPipeline
from roboloc.sensing.stamps import NANOSEC_REASON, NANOSEC_TEXT, StampSanity

__all__ = [
    "CONTROL_TOPIC",
    "MAX_TICKS_PER_MESSAGE",
    "Localizer",
    "LogPass",
    "RunResult",
    "StaticTf",
    "bounded_ticks",
    "build_filter",
    "replay_log",
    "run_log",
    "settings_from",
]

StaticTf = tuple[str, str, Transform]
FloatArray = npt.NDArray[np.float64]
#: The peer's control topic (``cmd_vel`` in the node's namespace; ``/cmd_vel`` in a log).
CONTROL_TOPIC = "/cmd_vel"
#: The most timer ticks one message may cause offline.  A clock that leaps further (a sensor
#: re-anchored after its clock jumped, a log with a long pause in every topic) skips the ticks
#: before the last ones, which would only have predicted: at 30 Hz this is 5.6 minutes of
#: ticks, at the largest frequency allowed (1 kHz) 10 s.  Without it one stamp 1e6 s ahead
#: made the timer tick (and store an estimate) 3e7 times.
MAX_TICKS_PER_MESSAGE = 10_000


def build_filter(config: FilterConfig) -> KalmanFilter:
    """The filter a configuration asks for: the EKF, or the UKF with its alpha, kappa, beta.

    Either estimates the configuration's state layout: its motion variables (``state_variables``,
    the peer's 15 by default), then its bias states.  With ``process_model: imu`` it is the
    IMU-driven error-state EKF (:class:`~roboloc.core.imu_ekf.ImuEkf`).
    """
    biases = config.bias_states
    layout = config.layout.motion_layout
    if config.process_model == "imu":
        if config.filter_type != "ekf":
            raise ConfigError(
                f"process_model 'imu' ({config.source}) is available for the EKF only. Got "
                f"filter_type {config.filter_type!r}."
            )
        return ImuEkf(
            process_noise=config.motion_process_noise,
            initial_covariance=config.motion_initial_covariance,
            initial_state=config.motion_initial_state,
            biases=biases,
            layout=layout,
            imu=config.process_model_imu,
            gravity=config.gravitational_acceleration,
            imu_timeout=config.process_model_imu_timeout,
            level=not config.two_d_mode,
            interval_samples=config.process_model_imu_sample == "interval",
        )
    if config.filter_type == "ukf":
        return Ukf(
            process_noise=config.motion_process_noise,
            initial_covariance=config.motion_initial_covariance,
            initial_state=config.motion_initial_state,
            dynamic_process_noise=config.dynamic_process_noise_covariance,
            alpha=config.alpha,
            kappa=config.kappa,
            beta=config.beta,
            biases=biases,
            layout=layout,
        )
    if config.filter_type != "ekf":
        raise ConfigError(
            f"filter_type {config.filter_type!r} ({config.source}) is not available; "
            "roboloc provides 'ekf' and 'ukf'."
        )
    return Ekf(
        process_noise=config.motion_process_noise,
        initial_covariance=config.motion_initial_covariance,
        initial_state=config.motion_initial_state,
        dynamic_process_noise=config.dynamic_process_noise_covariance,
        biases=biases,
        layout=layout,
    )


def settings_from(config: FilterConfig) -> FusionSettings:
    """The fusion loop's settings a configuration asks for (the offline runner's)."""
    return FusionSettings(
        frequency=config.frequency,
        sensor_timeout=config.sensor_timeout,
        smooth_lagged_data=config.smooth_lagged_data,
        history_length=config.history_length,
        predict_to_current_time=config.predict_to_current_time,
        # the peer's way with a late measurement when it does not smooth; one older than the
        # history of smooth_lagged_data stays dropped
        late_without_prediction=not (config.smooth_lagged_data or config.drop_late_measurements),
        gate_recovery_count=config.gate_recovery_count,
        max_step_speed=config.plausibility_limits["linear_speed"],
        adaptive_noise=tuple(
            (s.name, s.adaptive_noise) for s in config.sensors if s.adaptive_noise is not None
        ),
        adaptive_process_noise=config.adaptive_process_noise,
        divergence=config.divergence,
        pinned_states=tuple(config.pinned_state_indices),
    )


class Localizer:
    """One filter with its sensor pipeline, fusion loop and transform tree.

    The glue the offline runner, the chain and the live node all drive: feed it messages with
    :meth:`handle`, transforms with :meth:`add_transforms` and time with :meth:`tick`.

    Args:
        config: the validated filter configuration.
        tree: where frames are looked up (a live node passes one backed by tf2).  The
            configuration's static transforms, then ``static_transforms``, are added to it.
            Default: a new :class:`~roboloc.frames.TransformTree`.
        static_transforms: more fixed transforms ``(parent, child, parent_from_child)``.
        diagnostics: where counts and warnings go.
        settings: the fusion loop's timer and history settings; default: the configuration's
            (:func:`settings_from`).
        on_outcome: ``on_outcome(measurement, outcome)`` is called once per measurement after
            it is counted (fused, rejected, failed or dropped as lagged), with the outcome's
            NIS: what an evaluation needs for NIS per sensor.
        on_estimate: ``on_estimate(estimate)`` is called with every estimate :meth:`tick` or
            :meth:`finish` produces that is newer than the last one passed to it: the run's
            estimate track.
        control_topic: where the commanded velocities arrive (``use_control``); commands on
            it set the filter's :class:`~roboloc.core.control.ControlInput` (counted as
            "fused" when they do).
        observer: records the filter's forward pass for smoothing
            (:class:`~roboloc.core.smoother.StepRecorder`).
    """

    def __init__(
        self,
        config: FilterConfig,
        *,
        tree: TransformTree | None = None,
        static_transforms: Iterable[StaticTf] = (),
        diagnostics: Diagnostics | None = None,
        settings: FusionSettings | None = None,
        on_outcome: OutcomeCallback | None = None,
        on_estimate: Callable[[Gaussian], None] | None = None,
        control_topic: str = CONTROL_TOPIC,
        observer: StepRecorder | None = None,
    ) -> None:
        self.config = config
        self._on_outcome = on_outcome
        self._on_estimate = on_estimate
        self._last_estimate_stamp = -math.inf
        self.estimate_count = 0
        self.diagnostics = diagnostics if diagnostics is not None else Diagnostics()
        self.tree = tree if tree is not None else TransformTree()
        for spec in config.static_transforms:
            self.tree.add_static(spec.parent, spec.child, spec.transform)
        for parent, child, transform in static_transforms:
            self.tree.add_static(parent, child, transform)
        self.filter = build_filter(config)
        self.filter.observer = observer
        if config.control is not None:
            layout = self.filter.layout
            self.filter.control = ControlInput(
                config.control, {name: i for i, name in enumerate(layout.names)}
            )
        self.control_topic = control_topic
        self._base_link = normalize_frame_id(config.base_link_frame)
        self.pipeline = SensorPipeline(config, self.tree, self.diagnostics, lambda: self.filter.x)
        #: the driving IMU's messages -> prediction inputs (``process_model: imu``)
        self.imu_input: ImuInput | None = None
        if isinstance(self.filter, ImuEkf):
            (driving,) = (s for s in config.sensors if s.name == config.process_model_imu)
            self.imu_input = ImuInput(config, driving, self.tree, self.diagnostics)
        #: the non-holonomic constraints (``nonholonomic: true``), or None
        self.nonholonomic: NonholonomicConstraint | None = None
        if config.nonholonomic is not None:
            if isinstance(self.filter, ImuEkf):
                raise ConfigError(
                    f"The 'nonholonomic' parameter ({config.source}) is available with "
                    "process_model 'omni' only. Got process_model 'imu'."
                )
            self.nonholonomic = NonholonomicConstraint(
                config, config.nonholonomic, self.filter.layout
            )
        self._fallbacks_warned = 0
        self.settings = settings if settings is not None else settings_from(config)
        self.loop = FusionLoop(self.filter, self.settings, self._count, self._event)
        #: the time sanity of every input topic's stamps (against the log time offline)
        self.stamps = StampSanity.from_config(config, warn=self.diagnostics.warn)
        #: timer ticks skipped because one message moved the clock too far
        self.ticks_skipped = 0
        self._earlier_stats = FusionStats()
        self._bad_transforms: set[tuple[bool, int, str, str]] = set()

    def _count(self, measurement: AnyMeasurement, outcome: Outcome) -> None:
        status = outcome.status
        self._count_outcome(
            measurement.topic,
            measurement.source,
            status,
            nis=outcome.nis,
            threshold=measurement.threshold,
            stamp=measurement.stamp,
        )
        if status == "fused" and isinstance(measurement, NonholonomicMeasurement):
            self._check_heading(measurement)
        if self._on_outcome is not None:
            self._on_outcome(measurement, outcome)

    def _count_outcome(
        self, topic: str, source: str, status: str, *, nis: float, threshold: float, stamp: float
    ) -> None:
        """Count what the filter did with a measurement of ``source`` on ``topic`` (and warn
        about a rejection, a failure, a roll back or a lagged drop); the fast path's counts
        come here too (:mod:`roboloc.localize._fastpath`)."""
        stats = self.diagnostics.stats(topic)
        if status == "fused" or status == "initialized":
            stats.fused += 1
        elif status == "rejected":
            stats.rejected += 1
            self.diagnostics.warn(
                topic,
                "rejected",
                f"{source} rejected by the Mahalanobis gate "
                f"(squared distance {nis:.3g} >= {threshold:.3g}^2)",
            )
        elif status == "failed":
            stats.failed += 1
            self.diagnostics.warn(
                topic, "failed", f"{source}: innovation covariance not positive definite; skipped"
            )
        elif status == "rolled back":
            stats.failed += 1
            self._event_on(
                topic,
                "rolled back",
                f"{source}: the update gave a state or covariance that failed the integrity "
                "check (not finite, a negative variance or an impossible correlation); rolled "
                "back",
            )
        else:
            reason = (
                f"older than the {self.config.history_length:g} s history"
                if self.config.smooth_lagged_data
                else "lagged (smooth_lagged_data off)"
            )
            stats.dropped[reason] += 1
            self.diagnostics.warn(
                topic,
                "lagged",
                f"dropped: {source} at {stamp:.3f} s is older than the last fused measurement"
                + ("" if self.config.smooth_lagged_data else " (smooth_lagged_data is off)"),
            )

    def _check_heading(self, measurement: NonholonomicMeasurement) -> None:
        """The sign test of the forward speed; a reversal is applied, counted and warned
        about (see :mod:`roboloc.core.constraints`)."""
        constraint = self.nonholonomic
        filt = self.filter
        if constraint is None:
            return
        observer = filt.observer
        before = (filt.x.copy(), filt.P.copy()) if observer is not None else None
        if not constraint.check(filt.x, filt.P, measurement):
            return
        if observer is not None and before is not None:  # the jump starts a new segment
            observer.finish(measurement.stamp, before[0], before[1])
            observer.restarted()
            observer.started(measurement.stamp, filt.x, filt.P)
        self._event(
            measurement,
            "heading reversed",
            f"the forward speed of the odometry ({measurement.forward_speed:.3g} m/s at "
            f"{measurement.stamp:.3f} s) disagrees in sign with the filter's: heading turned "
            "by 180 degrees, body velocities negated",
        )

    def _event(self, measurement: AnyMeasurement, kind: str, message: str) -> None:
        """A protection acted on ``measurement``: counted per topic and warned about."""
        self._event_on(measurement.topic, kind, message)

    def _event_on(self, topic: str, kind: str, message: str) -> None:
        self.diagnostics.stats(topic).events[kind] += 1
        self.diagnostics.warn(topic, kind, message)

    def _emit(self, estimate: Gaussian | None) -> None:
        if estimate is not None and estimate.stamp > self._last_estimate_stamp:
            self._last_estimate_stamp = estimate.stamp
            self.estimate_count += 1
            if self._on_estimate is not None:
                self._on_estimate(estimate)

    # -- read-only views ---------------------------------------------------------------------
    @property
    def topics(self) -> list[str]:
        """The input topics: the sensors' in configuration order, then the control topic with
        ``use_control``."""
        topics = self.pipeline.topics
        if self.filter.control is not None and self.control_topic not in topics:
            topics.append(self.control_topic)
        return topics

    @property
    def sensors_by_topic(self) -> Mapping[str, Sequence[SensorConfig]]:
        """The configured sensors of each input topic, in configuration order."""
        return MappingProxyType(self.pipeline.by_topic)

    @property
    def topic_stats(self) -> Mapping[str, TopicStats]:
        """Per-topic counts: read, fused, rejected, dropped (and why)."""
        return MappingProxyType(self.diagnostics.topics)

    @property
    def fusion_stats(self) -> FusionStats:
        """The fusion loop's counts since construction (across :meth:`restart`), a snapshot."""
        current = self.loop.stats
        return FusionStats(
            **{
                f.name: getattr(self._earlier_stats, f.name) + getattr(current, f.name)
                for f in dataclasses.fields(FusionStats)
            }
        )

    @property
    def noise_scales(self) -> Mapping[str, tuple[str, float]]:
        """The adaptive measurement-noise scale of each source seen so far, with its topic
        (``{"odom0_twist": ("/odom", 9.1)}``; empty without ``*_adaptive_noise``)."""
        adaptation = self.loop.adaptation
        if adaptation is None:
            return MappingProxyType({})
        topics = {s.name: s.topic for s in self.config.sensors}
        out = {}
        for source, scale in adaptation.scales.items():
            sensor = next((n for n in topics if source == n or source.startswith(n + "_")), "")
            out[source] = (topics.get(sensor, ""), scale.value)
        return MappingProxyType(out)

    @property
    def process_noise_scale(self) -> float | None:
        """The scale on the process noise in force (None without ``adaptive_process_noise``)."""
        adaptation = self.loop.adaptation
        if adaptation is None or adaptation.process is None:
            return None
        return adaptation.process_scale

    def adaptation_report(self) -> dict[str, str]:
        """The noise scales and the divergence count as text, for a live node's diagnostics
        (empty when nothing adapts)."""
        out = {
            f"noise scale {source} ({topic})": f"{value:.4g}"
            for source, (topic, value) in sorted(self.noise_scales.items())
        }
        process = self.process_noise_scale
        if process is not None:
            out["process noise scale"] = f"{process:.4g}"
        if self.config.divergence is not None:
            out["divergences recovered"] = str(self.fusion_stats.divergences)
        return out

    @property
    def initialized(self) -> bool:
        """Whether the filter has a state (its first measurement, or a set state)."""
        return self.filter.initialized

    @property
    def last_measurement_time(self) -> float:
        """The time (seconds) of the filter's state."""
        return self.filter.last_measurement_time

    # -- inputs ------------------------------------------------------------------------------
    def add_transforms(self, transforms: Sequence[TransformMsg]) -> None:
        """TF records into the transform tree: static ones as static, others at their stamp.

        A bad transform (a non-finite translation, a quaternion that is not a rotation, an
        empty frame id, a frame linked to itself) is dropped and counted as "bad transform" on
        ``/tf`` or ``/tf_static``, one count per transform; the others of the message are used.
        The same bad transform given again (:func:`replay_log` hands ``/tf`` over in its
        ``/tf_static`` pass too) is not counted twice.
        """
        for tf in transforms:
            problem = _transform_problem(tf)
            if problem is None:
                try:
                    add_transforms_to_tree(self.tree, (tf,))
                    continue
                except FrameError as err:
                    problem = str(err)
            key = (tf.static, tf.stamp_ns, tf.parent_frame, tf.child_frame)
            if key in self._bad_transforms:
                continue
            self._bad_transforms.add(key)
            self.diagnostics.drop(
                "/tf_static" if tf.static else "/tf",
                "bad transform",
                f"the transform {tf.parent_frame!r} -> {tf.child_frame!r}: {problem}",
            )

    def count_dropped(self, topic: str, reason: str, message: str) -> None:
        """Count a message of ``topic`` as read and dropped for ``reason`` (with a warning)."""
        self.diagnostics.stats(topic).read += 1
        self.diagnostics.drop(topic, reason, message)

    def admit(self, topic: str, record: object, arrival_ns: int) -> object | None:
        """``record`` if its stamp is near ``arrival_ns`` (its log time offline, its receive
        time live), a copy re-stamped onto that clock if its topic's clock jumped, or None:
        dropped, and counted as a read message with its reason ("stamp far from log time",
        "nanosec out of range").  See :class:`~roboloc.sensing.stamps.StampSanity`."""
        return self.stamps.admit(topic, record, arrival_ns, self.count_dropped)

    def handle(self, topic: str, record: object) -> int:
        """Convert a message into measurements and queue them; returns how many were queued.

        A record whose arrays have the wrong shapes is dropped as "malformed message"."""
        problem = record_problem(record)
        if problem is not None:
            self.count_dropped(topic, MALFORMED, f"{type(record).__name__}: {problem}")
            return 0
        if topic == self.control_topic and self.filter.control is not None:
            self._command(topic, record)
            return 0
        stats = self.diagnostics.stats(topic)
        stats.read += 1
        measurements: Sequence[AnyMeasurement]
        #: model measurements of a direct record (an IMU's gravity direction): after its sample
        models: list[ModelMeasurement] = []
        if isinstance(record, MODEL_RECORD_TYPES):
            measurements = self.pipeline.convert_model(topic, record)
        elif not isinstance(record, DIRECT_RECORD_TYPES):
            self.diagnostics.drop(topic, "unsupported type", f"{type(record).__name__} messages")
            return 0
        else:  # a record of a kind the pipeline measures directly (sensing.kinds)
            measurements = self.pipeline.convert(topic, cast(SensorMsg, record), models)
        add = self.loop.add
        count = len(measurements)
        if self.nonholonomic is not None:  # queued first: the sign test reads the prior
            pseudo = self.nonholonomic.pseudo(topic, record, measurements)
            if pseudo is not None:
                add(pseudo)
                self.diagnostics.stats(pseudo.topic).measurements += 1
                count += 1
        for m in measurements:
            add(m)
            if m.topic != topic:  # a zero-velocity update: counted on its own pseudo-topic
                self.diagnostics.stats(m.topic).measurements += 1
            else:
                stats.measurements += 1
        imu_input = self.imu_input
        if imu_input is not None and topic == imu_input.topic and isinstance(record, ImuMsg):
            sample = imu_input.convert(record)
            if sample is not None:
                add(sample)
                count += 1
                stats.measurements += 1
        for model in models:
            add(model)
        stats.measurements += len(models)
        return count + len(models)

    def _warn_fallback(self) -> None:
        """Warn once per fall back of the IMU-driven prediction to the motion model."""
        filt = self.filter
        if not isinstance(filt, ImuEkf) or self.imu_input is None:
            return
        if filt.stats.fallbacks > self._fallbacks_warned:
            self._fallbacks_warned = filt.stats.fallbacks
            self.diagnostics.warn(
                self.imu_input.topic,
                "imu fallback",
                f"no good sample of {self.imu_input.sensor.name} for "
                f"{filt.imu_timeout:g} s: the prediction falls back to the motion model "
                f"(fallback {filt.stats.fallbacks})",
            )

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
        if record.stamp_ns == NANOSEC_OUT_OF_RANGE:
            drop(topic, NANOSEC_REASON, f"the command: {NANOSEC_TEXT}")
            return
        if record.stamp_ns <= 0:
            drop(topic, "zero timestamp", "the command has no (or a negative) time")
            return
        control.set_command(velocities, record.stamp_ns * 1e-9)
        stats.measurements += 1
        stats.fused += 1

    # -- time --------------------------------------------------------------------------------
    def skip_ticks(self, skipped: int, clock: float) -> None:
        """Count ``skipped`` timer ticks that one message's clock leap to ``clock`` skipped."""
        self.ticks_skipped += skipped
        self.diagnostics.warn(
            "timer",
            "ticks skipped",
            f"the data clock leapt to {clock:.3f} s: {skipped} timer ticks skipped (at most "
            f"{MAX_TICKS_PER_MESSAGE} run per message)",
        )

    def tick(self, now: float) -> Gaussian | None:
        """One timer tick at ``now``: fuse what is due; the estimate (None if uninitialised)."""
        estimate = self.loop.update(now)
        self._warn_fallback()
        self._emit(estimate)
        return estimate

    def hold(self, now: float) -> Gaussian | None:
        """Keep the state but move its time to ``now`` (the peer's filter while toggled off, so
        that switching back on does not predict across the pause); the held estimate."""
        if not self.filter.initialized:
            return None
        self.filter.hold_until(now)
        return self.filter.estimate()

    def finish(self) -> Gaussian | None:
        """Fuse everything still queued (end of a log); the final estimate.

        Raises:
            DataError: the filter state became non-finite (a bug).
        """
        final = self.loop.drain()
        self._warn_fallback()
        self._emit(final)
        if final is not None and not self.filter.is_finite():
            name = f"{self.config.node_name} " if self.config.node_name else ""
            raise DataError(
                f"The state of the filter {name}became non-finite; this is a bug, please report it."
            )
        return final

    # -- services ------------------------------------------------------------------------------
    def restart(self) -> None:
        """A fresh fusion loop (empty queue and history) from the filter's current state; the
        counts carry on in :attr:`fusion_stats`."""
        self._earlier_stats = self.fusion_stats
        self.loop = FusionLoop(self.filter, self.settings, self._count, self._event)

    def reset(self) -> None:
        """Forget everything: queue, history, sensor references, filter (uninitialised)."""
        self.pipeline.reset()
        if self.imu_input is not None:
            self.imu_input.reset()
        if self.nonholonomic is not None:
            self.nonholonomic.reset()
        self.filter.reset()
        self.restart()

    def set_state(self, x: FloatArray, P: FloatArray, stamp: float) -> Gaussian:
        """Put the filter at state ``x`` with covariance ``P`` at ``stamp`` seconds, forgetting
        queue, history and sensor references; the new estimate."""
        self.pipeline.reset()
        if self.nonholonomic is not None:
            self.nonholonomic.reset()
        self.filter.set_state(x, P, stamp)
        self.restart()
        return self.filter.estimate()

    # -- results -------------------------------------------------------------------------------
    def run_result(
        self,
        estimates: list[Gaussian],
        final: Gaussian | None,
        *,
        log_pass: LogPass,
        wall_s: float,
    ) -> RunResult:
        """What an offline run of this localizer produced and counted (``extra`` holds the
        stamp re-anchorings as "stamp_reanchors" and the skipped timer ticks as
        "ticks_skipped" when there were any, the adaptive noise scales as "noise_scales"
        (:attr:`noise_scales`) and "process_noise_scale" when they are configured)."""
        result = RunResult(
            estimates=estimates,
            final=final,
            topics=self.diagnostics.topics,
            fusion=self.fusion_stats,
            log_duration_s=log_pass.log_duration_s,
            data_duration_s=log_pass.data_duration_s,
            wall_s=wall_s,
            messages=log_pass.messages,
            estimate_count=self.estimate_count,
        )
        if self.stamps.reanchors:
            result.extra["stamp_reanchors"] = list(self.stamps.reanchors)
        if self.ticks_skipped:
            result.extra["ticks_skipped"] = self.ticks_skipped
        if self.noise_scales:
            result.extra["noise_scales"] = dict(self.noise_scales)
        if self.process_noise_scale is not None:
            result.extra["process_noise_scale"] = self.process_noise_scale
        return result


def _transform_problem(tf: TransformMsg) -> str | None:
    """What makes a TF record unusable before the tree sees it (None: nothing)."""
    shapes = record_problem(tf)
    if shapes is not None:
        return shapes
    if not np.all(np.isfinite(tf.translation)):
        return "its translation is not finite"
    if not normalize_frame_id(tf.parent_frame) or not normalize_frame_id(tf.child_frame):
        return "a frame id is empty"
    if tf.stamp_ns == NANOSEC_OUT_OF_RANGE and not tf.static:
        return NANOSEC_TEXT
    return None


@dataclass
class RunResult:
    """What a run produced and counted.

    ``estimates`` holds the estimates kept in memory: every one of the run, or none when they
    went to a ``sink`` as they were made (:func:`run_log`); ``estimate_count`` is how many were
    made either way (given as -1, the length of ``estimates``).
    """

    estimates: list[Gaussian]
    final: Gaussian | None
    topics: dict[str, TopicStats]
    fusion: FusionStats
    log_duration_s: float
    data_duration_s: float
    wall_s: float
    messages: int
    extra: dict[str, object] = field(default_factory=dict)
    estimate_count: int = -1

    def __post_init__(self) -> None:
        if self.estimate_count < 0:
            self.estimate_count = len(self.estimates)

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
    dropped: Callable[[str, str, str], None] | None = None,
    admit: Callable[[str, object, int], object | None] | None = None,
) -> LogPass:
    """Play ``topics`` of an open log in data time: the one reading loop of every offline run.

    ``/tf_static`` goes to ``transforms`` first, then every message in log order: a ``/tf``
    message goes to ``transforms`` (and no further unless ``/tf`` is one of ``topics``); any
    other message first moves the data clock to its header stamp when that is later, calling
    ``advance(clock, first)`` (``first`` for the first stamp: start the timers there) so the
    caller runs the timer ticks that are due, and then goes to ``handle(topic, record)``.  A
    commanded velocity without a header (geometry_msgs/Twist) gets its log time as its stamp
    first, so that it moves the clock like any other message (the peer times it on receipt).
    ``progress(done, total)`` is called every 500 messages and at the end.  With
    ``dropped(topic, reason, message)`` a message that cannot be decoded is skipped and counted
    there as "undecodable"; without it, it is an error.  With ``admit(topic, record, log_ns)``
    every message goes through it first (:meth:`Localizer.admit`): what it returns goes on in
    its place, and a message it refuses (None: a stamp far from its log time, counted there)
    goes no further, moving neither the clock nor the timer.
    """
    wanted = list(topics)
    total = sum(log.topics[t].count for t in wanted if t in log.topics)
    # the first pass reads /tf too (TF_TOPICS are always read) and counts only /tf_static's
    # undecodable messages, the second pass the others
    first_pass = None if dropped is None else _undecodable_counter(dropped, static=True)
    undecodable = None if dropped is None else _undecodable_counter(dropped, static=False)
    if "/tf_static" in log.topics:
        for _, _, record in log.messages(["/tf_static"], on_undecodable=first_pass):
            if isinstance(record, list):
                transforms(record)
    first: float | None = None
    clock = -math.inf
    count = 0
    for topic, log_ns, record in log.messages(wanted, on_undecodable=undecodable):
        if isinstance(record, VelocityCommandMsg) and not record.stamped:
            record = dataclasses.replace(record, stamp_ns=log_ns)
        if topic in ("/tf", "/tf_static"):
            if isinstance(record, list) and topic == "/tf":
                transforms(record)
            if topic not in wanted:
                continue
        count += 1
        if admit is not None:
            admitted = admit(topic, record, log_ns)
            if admitted is None:
                continue
            record = admitted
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


def _undecodable_counter(
    dropped: Callable[[str, str, str], None], *, static: bool
) -> Callable[[str, int, str], None]:
    """An ``on_undecodable`` for :meth:`LogReader.messages` that counts into ``dropped`` the
    messages of ``/tf_static`` (``static``) or those of every other topic."""

    def count(topic: str, index: int, reason: str) -> None:
        if (topic == "/tf_static") == static:
            dropped(topic, "undecodable", f"message {index} {reason}")

    return count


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
    observer: StepRecorder | None = None,
    sink: Callable[[Gaussian], None] | None = None,
) -> RunResult:
    """Fuse the configured sensor topics of a log; return every tick's estimate and the last.

    Without a ``sink`` every estimate is kept in the result (``estimates``: what an evaluation
    or a plot needs, about 240 MB per hour of data at 30 Hz).  With one, ``sink(estimate)`` is
    called with each estimate as it is made and none is kept, so memory stays flat however long
    the log: ``roboloc run`` passes an :class:`~roboloc.io.EstimateWriter`'s ``add``, which
    writes the output file as the run goes.  ``estimate_count`` of the result counts them.

    ``on_outcome(measurement, outcome)`` is called once per measurement with what the filter did
    with it (see :class:`Localizer`); :class:`roboloc.eval.nis.OutcomeCollector` collects them.
    ``observer`` records the forward pass (for :func:`roboloc.localize.smooth.smooth_log`).

    A damaged log is salvaged (read up to its last whole message; ``extra["salvage"]`` of the
    result holds the :class:`~roboloc.io.SalvageReport`, ``extra["read_error"]`` why reading
    stopped early), messages that cannot be decoded are counted as "undecodable" and bad
    transforms as "bad transform" in the per-topic drops.

    Raises:
        DataError: the log cannot be read even in part, or a configured topic is not in it.
        ConfigError: the configuration cannot be run (e.g. an unavailable filter type).
    """
    started = time.perf_counter()
    estimates: list[Gaussian] = []  # kept only without a sink
    period = 1.0 / config.frequency
    # a damaged log (cut short, bad bytes) is read up to its last whole message
    with open_log(log_path, salvage=True) as log:
        localizer = Localizer(
            config,
            static_transforms=static_transforms,
            on_outcome=on_outcome,
            on_estimate=estimates.append if sink is None else sink,
            control_topic=CONTROL_TOPIC if config.control is None else _control_topic(config, log),
            observer=observer,
        )

        # the compiled fusion loop when the run allows it (localize._fastpath), else one
        # Python call per message and tick
        fast = None
        if fast_path_problem(localizer, plain=on_outcome is None and observer is None) is None:
            fast = FastRun(localizer)
        advance = run_ticks(period, localizer, localizer.tick if fast is None else fast.tick)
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
            handle=localizer.handle if fast is None else fast.handle,
            progress=progress,
            dropped=localizer.count_dropped,
            admit=localizer.admit,
        )
    if fast is not None:
        fast.finish()
    final = localizer.finish()
    result = localizer.run_result(
        estimates, final, log_pass=done, wall_s=time.perf_counter() - started
    )
    if log.salvage is not None:
        result.extra["salvage"] = log.salvage
    if log.read_error:
        result.extra["read_error"] = log.read_error
    return result


def bounded_ticks(next_tick: float, clock: float, period: float) -> tuple[float, int]:
    """The first timer tick to run when the clock has moved to ``clock``, so that at most
    :data:`MAX_TICKS_PER_MESSAGE` are run, and how many ticks are skipped before it."""
    due = math.floor((clock - next_tick) / period) + 1
    if due <= MAX_TICKS_PER_MESSAGE:
        return next_tick, 0
    skipped = due - MAX_TICKS_PER_MESSAGE
    return next_tick + skipped * period, skipped
