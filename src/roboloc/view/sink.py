"""The view sink: a run's estimates, measurements, fixes and warnings as Foxglove messages.

:class:`FoxgloveView` is what the offline runner (``run_log``'s ``sink`` and ``on_outcome``),
the smoother and the live nodes feed as a run goes.  It writes the Foxglove schemas
(protobuf, from foxglove-sdk) and plottable JSON onto the channels of one foxglove ``Context``;
whatever is attached to that context receives them: the WebSocket server of
:mod:`roboloc.view.server`, an MCAP writer, or both.  A channel nobody listens to costs a
method call: nothing is built or encoded for it.

The channels (:data:`TOPICS` and the per-sensor ones; docs/view.md):

========================================  ===============================  =====================
topic                                     schema                           one message per
========================================  ===============================  =====================
``/roboloc/pose``                         foxglove.PoseInFrame             estimate
``/roboloc/path``                         foxglove.PosesInFrame            second of data
``/roboloc/covariance``                   foxglove.SceneUpdate (ellipse)   estimate
``/tf``                                   foxglove.FrameTransforms         estimate (and statics)
``/roboloc/measurements/<topic>``         JSON (status, values, NIS)       measurement
``/roboloc/nis/<topic>``                  JSON (NIS, degrees of freedom)   measurement with a NIS
``/roboloc/counts``                       JSON (fused / rejected per topic) second of data
``/roboloc/fix/<topic>``                  foxglove.LocationFix             GPS fix
``/roboloc/log``                          foxglove.Log                     warning
========================================  ===============================  =====================
"""

from __future__ import annotations

import functools
import json
import math
from collections import Counter
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from roboloc.core.fusion import AnyMeasurement
from roboloc.core.measurement import Measurement, Outcome
from roboloc.core.state import Gaussian
from roboloc.frames import Transform, estimate_pose
from roboloc.sensing.messages import NavSatFixMsg, TransformMsg
from roboloc.view._sdk import require_foxglove
from roboloc.view.tracks import PATH_PERIOD_S, Outbox, Track, ns_of, pose_parts, timestamp_of

if TYPE_CHECKING:
    import foxglove

__all__ = [
    "ELLIPSE_SIGMA",
    "TOPICS",
    "FoxgloveView",
    "ViewFrames",
    "channel_key",
]

#: The covariance ellipse is drawn at this many standard deviations: the 95 % region of a 2D
#: Gaussian (the square root of the chi-square 0.95 quantile with 2 degrees of freedom).
ELLIPSE_SIGMA = math.sqrt(-2.0 * math.log(0.05))
#: The fixed channels, by role.
TOPICS = {
    "pose": "/roboloc/pose",
    "path": "/roboloc/path",
    "covariance": "/roboloc/covariance",
    "tf": "/tf",
    "counts": "/roboloc/counts",
    "log": "/roboloc/log",
}
_MEASUREMENTS = "/roboloc/measurements/"
_NIS = "/roboloc/nis/"
_FIX = "/roboloc/fix/"
_ELLIPSE_POINTS = 36
_FUSED = ("fused", "initialized")

_MEASUREMENT_SCHEMA: dict[str, Any] = {
    "type": "object",
    "title": "roboloc.Measurement",
    "properties": {
        "timestamp": {"type": "object", "properties": {"sec": {}, "nsec": {}}},
        "topic": {"type": "string"},
        "source": {"type": "string"},
        "status": {
            "type": "string",
            "enum": ["fused", "initialized", "rejected", "failed", "rolled back", "lagged"],
        },
        "fused": {"type": "boolean"},
        "rejected": {"type": "boolean"},
        "nis": {"type": ["number", "null"]},
        "threshold": {"type": ["number", "null"]},
        "values": {"type": "object", "additionalProperties": {"type": "number"}},
    },
}
_NIS_SCHEMA: dict[str, Any] = {
    "type": "object",
    "title": "roboloc.Nis",
    "properties": {
        "timestamp": {"type": "object", "properties": {"sec": {}, "nsec": {}}},
        "source": {"type": "string"},
        "status": {"type": "string"},
        "nis": {"type": "number"},
        "dof": {"type": "integer"},
    },
}
_COUNTS_SCHEMA: dict[str, Any] = {
    "type": "object",
    "title": "roboloc.Counts",
    "properties": {
        "timestamp": {"type": "object", "properties": {"sec": {}, "nsec": {}}},
        "fused": {"type": "object", "additionalProperties": {"type": "integer"}},
        "rejected": {"type": "object", "additionalProperties": {"type": "integer"}},
        "rejected_percent": {"type": "object", "additionalProperties": {"type": "number"}},
    },
}


def channel_key(topic: str) -> str:
    """A log topic as the tail of a view channel's name (``/odom`` -> ``odom``)."""
    return topic.strip("/") or "root"


@dataclass(frozen=True)
class ViewFrames:
    """The frames a view draws in: the estimate's ``world_frame`` and ``base_link_frame``,
    and the names of the state's variables (a measurement's indices point into them)."""

    world_frame: str
    base_link_frame: str
    state_names: tuple[str, ...]


class FoxgloveView:
    """Foxglove messages on the channels of ``context`` from a run's outputs.

    Args:
        frames: the frames and state variables of the run.
        context: the foxglove ``Context`` whose sinks (server, MCAP writer) receive the
            messages; default: a new one.
        topics: the input topics to advertise measurement and NIS channels for at once (a
            client can subscribe before the run starts); others are advertised when their
            first measurement comes.
        fix_topics: the GPS topics whose fixes :meth:`fix` is given.

    Feed it with :meth:`estimate` (``run_log``'s ``sink``), :meth:`outcome` (its
    ``on_outcome``), :meth:`fix`, :meth:`transforms` and :meth:`log`; :meth:`finish` publishes
    the last path and counts.  Nothing is kept but the (thinned) path and the counts.
    """

    def __init__(
        self,
        frames: ViewFrames,
        *,
        context: foxglove.Context | None = None,
        topics: Iterable[str] = (),
        fix_topics: Iterable[str] = (),
    ) -> None:
        fg = require_foxglove()
        from foxglove import channels
        from foxglove import messages as fm

        self._fm = fm
        self._orange = fm.Color(r=1.0, g=0.6, b=0.0, a=1.0)
        self.frames = frames
        self.context: foxglove.Context = context if context is not None else fg.Context()
        ctx = self.context
        #: messages are sent in bursts (see :class:`~roboloc.view.tracks.Outbox`)
        self.outbox = Outbox()
        #: the estimate's pose and path
        self.track = Track(
            TOPICS["pose"], TOPICS["path"], frames.world_frame, context=ctx, outbox=self.outbox
        )
        self._covariance = channels.SceneUpdateChannel(TOPICS["covariance"], context=ctx)
        self._tf = channels.FrameTransformsChannel(TOPICS["tf"], context=ctx)
        self._log = channels.LogChannel(TOPICS["log"], context=ctx)
        self._counts_channel = fg.Channel(TOPICS["counts"], schema=_COUNTS_SCHEMA, context=ctx)
        self._measurements: dict[str, foxglove.Channel] = {}
        self._pairs: dict[str, tuple[foxglove.Channel, foxglove.Channel]] = {}
        self._nis: dict[str, foxglove.Channel] = {}
        self._fixes: dict[str, Any] = {}
        for topic in topics:
            self._topic_channels(topic)
        for topic in fix_topics:
            self._fix_channel(topic)
        self._tally: dict[tuple[str, str], int] = {}
        self._names = tuple(json.dumps(n)[1:-1] for n in frames.state_names)
        self.last_stamp = 0.0
        self.estimates = 0
        self._counts_due = -math.inf

    # -- channels ---------------------------------------------------------------------------
    @property
    def topics(self) -> list[str]:
        """Every channel advertised so far."""
        names = [*TOPICS.values()]
        names += [_MEASUREMENTS + channel_key(t) for t in self._measurements]
        names += [_NIS + channel_key(t) for t in self._nis]
        names += [_FIX + channel_key(t) for t in self._fixes]
        return names

    def _topic_channels(self, topic: str) -> tuple[foxglove.Channel, foxglove.Channel]:
        pair = self._pairs.get(topic)
        if pair is None:
            fg = require_foxglove()
            key = channel_key(topic)
            measurements = self._measurements[topic] = fg.Channel(
                _MEASUREMENTS + key, schema=_MEASUREMENT_SCHEMA, context=self.context
            )
            nis = self._nis[topic] = fg.Channel(
                _NIS + key, schema=_NIS_SCHEMA, context=self.context
            )
            pair = self._pairs[topic] = (measurements, nis)
        return pair

    def _fix_channel(self, topic: str) -> Any:
        channel = self._fixes.get(topic)
        if channel is None:
            from foxglove.channels import LocationFixChannel

            channel = self._fixes[topic] = LocationFixChannel(
                _FIX + channel_key(topic), context=self.context
            )
        return channel

    # -- inputs -----------------------------------------------------------------------------
    def estimate(self, estimate: Gaussian) -> None:
        """One estimate: pose, covariance ellipse, world->base transform, the path when due."""
        stamp = estimate.stamp
        self.last_stamp = stamp
        self.estimates += 1
        track, tf_channel = self.track, self._tf
        wants_tf, wants_ellipse = tf_channel.has_sinks(), self._covariance.has_sinks()
        if track.wanted or wants_tf or wants_ellipse:
            fm = self._fm
            pose = estimate_pose(estimate)
            translation, rotation = pose_parts(pose.position, pose.q_xyzw)
            track.add(stamp, fm.Pose(position=translation, orientation=rotation))
            log_time = ns_of(stamp)
            if wants_tf:
                world_from_base = fm.FrameTransform(
                    timestamp=timestamp_of(log_time),
                    parent_frame_id=self.frames.world_frame,
                    child_frame_id=self.frames.base_link_frame,
                    translation=translation,
                    rotation=rotation,
                )
                self.outbox.send(
                    tf_channel, fm.FrameTransforms(transforms=[world_from_base]), log_time
                )
            if wants_ellipse:
                self._ellipse(pose.position, pose.pose_covariance[:2, :2], log_time)
        else:
            self.track.poses += 1
        self._counts_when_due(stamp)
        self.outbox.tick()

    def _ellipse(self, position: np.ndarray, covariance: np.ndarray, log_time: int) -> None:
        fm = self._fm
        px, py, pz = (float(v) for v in position)
        xs, ys = _ellipse_xy(covariance, ELLIPSE_SIGMA)
        point = fm.Point3
        line = fm.LinePrimitive(
            type=fm.LinePrimitiveLineType.LineLoop,
            thickness=2.0,
            scale_invariant=True,
            points=[point(x=px + x, y=py + y, z=pz) for x, y in zip(xs, ys, strict=True)],
            color=self._orange,
        )
        entity = fm.SceneEntity(
            timestamp=timestamp_of(log_time),
            frame_id=self.frames.world_frame,
            id="position_covariance",
            lines=[line],
        )
        self.outbox.send(self._covariance, fm.SceneUpdate(entities=[entity]), log_time)

    def outcome(self, measurement: AnyMeasurement, outcome: Outcome) -> None:
        """What the filter did with one measurement: a message on the measurement channel of
        its topic (fused and rejected ones distinguished by ``status``), and its NIS.

        Called once per measurement, so the JSON is written by hand (the values are finite:
        the sensor pipeline drops the others; a NaN NIS or an infinite gate is null)."""
        topic = measurement.topic
        status = outcome.status
        key = (topic, status)
        tally = self._tally
        tally[key] = tally.get(key, 0) + 1
        channels = self._pairs.get(topic)
        if channels is None:
            channels = self._topic_channels(topic)
        measurements, nis_channel = channels
        wants_measurement = measurements.has_sinks()
        nis = outcome.nis
        finite = nis == nis  # not NaN (a NIS is never infinite)
        wants_nis = finite and nis_channel.has_sinks()
        if not (wants_measurement or wants_nis):
            return
        log_time = ns_of(measurement.stamp)
        head = (
            f'{{"timestamp":{{"sec":{log_time // 1_000_000_000},'
            f'"nsec":{log_time % 1_000_000_000}}},"source":{_json(measurement.source)},'
            f'"status":"{status}",'
        )
        nis_text = repr(float(nis)) if finite else "null"
        if wants_measurement:
            fused = "true" if status in _FUSED else "false"
            rejected = "true" if status == "rejected" else "false"
            values = ""
            threshold = "null"
            if isinstance(measurement, Measurement):
                names = self._names
                size = len(names)
                values = ",".join(
                    f'"{names[i] if i < size else "x" + str(i)}":{v!r}'
                    for i, v in zip(
                        measurement.indices.tolist(), measurement.z.tolist(), strict=True
                    )
                )
                if math.isfinite(measurement.threshold):
                    threshold = repr(float(measurement.threshold))
            self.outbox.send(
                measurements,
                f'{head}"topic":{_json(topic)},"fused":{fused},"rejected":{rejected},'
                f'"nis":{nis_text},"threshold":{threshold},"values":{{{values}}}}}',
                log_time,
            )
        if wants_nis:
            dof = measurement.size if isinstance(measurement, Measurement) else 0
            self.outbox.send(nis_channel, f'{head}"nis":{nis_text},"dof":{dof}}}', log_time)

    @property
    def fused(self) -> Counter[str]:
        """Fused (and initialising) measurements per topic so far."""
        return self._count(lambda status: status in _FUSED)

    @property
    def rejected(self) -> Counter[str]:
        """Measurements rejected by the gate per topic so far."""
        return self._count(lambda status: status == "rejected")

    @property
    def other(self) -> Counter[str]:
        """Failed, rolled back and lagged measurements per topic so far."""
        return self._count(lambda status: status not in _FUSED and status != "rejected")

    def _count(self, wanted: Callable[[str], bool]) -> Counter[str]:
        out: Counter[str] = Counter()
        for (topic, status), n in self._tally.items():
            if wanted(status):
                out[topic] += n
        return out

    def fix(self, topic: str, fix: NavSatFixMsg) -> None:
        """A GPS fix of ``topic`` on its map channel (a fix without a position is skipped)."""
        channel = self._fix_channel(topic)
        if fix.status < 0 or not channel.has_sinks():
            return
        if not (math.isfinite(fix.latitude_deg) and math.isfinite(fix.longitude_deg)):
            return
        from foxglove.messages import LocationFix, LocationFixPositionCovarianceType

        log_time = fix.stamp_ns if fix.stamp_ns > 0 else ns_of(self.last_stamp)
        covariance = [float(v) for v in np.asarray(fix.position_covariance).reshape(-1)]
        kinds = (
            LocationFixPositionCovarianceType.Unknown,
            LocationFixPositionCovarianceType.Approximated,
            LocationFixPositionCovarianceType.DiagonalKnown,
            LocationFixPositionCovarianceType.Known,
        )
        kind = kinds[fix.covariance_type] if 0 <= fix.covariance_type < len(kinds) else kinds[0]
        self.outbox.send(
            channel,
            LocationFix(
                timestamp=timestamp_of(log_time),
                frame_id=fix.frame_id,
                latitude=fix.latitude_deg,
                longitude=fix.longitude_deg,
                altitude=fix.altitude_m if math.isfinite(fix.altitude_m) else 0.0,
                position_covariance=covariance if len(covariance) == 9 else None,
                position_covariance_type=kind,
            ),
            log_time,
        )

    def transforms(self, transforms: Sequence[TransformMsg]) -> None:
        """TF records of a log onto ``/tf`` (static ones too: Foxglove keeps them)."""
        if not transforms or not self._tf.has_sinks():
            return
        message, log_time = _frame_transforms(transforms)
        self.outbox.send(self._tf, message, log_time)

    def static_transforms(self, transforms: Iterable[tuple[str, str, Transform]]) -> None:
        """Fixed ``(parent, child, parent_from_child)`` transforms (the configuration's) onto
        ``/tf``, stamped at the current time of the view."""
        records = [
            TransformMsg(
                stamp_ns=ns_of(self.last_stamp),
                parent_frame=parent,
                child_frame=child,
                translation=np.asarray(t.translation, dtype=np.float64),
                q_xyzw=t.q_xyzw,
                static=True,
            )
            for parent, child, t in transforms
        ]
        self.transforms(records)

    def log(self, level: str, text: str, *, name: str = "roboloc") -> None:
        """A warning (or any log line) on ``/roboloc/log``, at the view's current data time."""
        if not self._log.has_sinks():
            return
        from foxglove.messages import Log, LogLevel

        levels = {
            "DEBUG": LogLevel.Debug,
            "INFO": LogLevel.Info,
            "WARNING": LogLevel.Warning,
            "ERROR": LogLevel.Error,
            "CRITICAL": LogLevel.Fatal,
        }
        log_time = ns_of(self.last_stamp)
        self.outbox.send(
            self._log,
            Log(
                timestamp=timestamp_of(log_time),
                level=levels.get(level, LogLevel.Unknown),
                message=text,
                name=name,
            ),
            log_time,
        )

    def flush(self) -> None:
        """Send every message held back (:class:`~roboloc.view.tracks.Outbox`)."""
        self.outbox.flush()

    def finish(self) -> None:
        """Publish the whole path and the counts once more (the end of a run), and send all."""
        self.track.publish_path()
        self._publish_counts(self.last_stamp)
        self.outbox.flush()

    # -- periodic ---------------------------------------------------------------------------
    def _counts_when_due(self, stamp: float) -> None:
        if stamp >= self._counts_due:
            self._counts_due = stamp + PATH_PERIOD_S
            self._publish_counts(stamp)

    def _publish_counts(self, stamp: float) -> None:
        if not self._counts_channel.has_sinks():
            return
        fused, rejected, other = self.fused, self.rejected, self.other
        topics = sorted(set(fused) | set(rejected) | set(other))
        keys = {t: channel_key(t) for t in topics}
        percent = {}
        for t in topics:
            total = fused[t] + rejected[t] + other[t]
            percent[keys[t]] = 100.0 * rejected[t] / total if total else 0.0
        self.outbox.send(
            self._counts_channel,
            {
                "timestamp": _timestamp(stamp),
                "fused": {keys[t]: fused[t] for t in topics},
                "rejected": {keys[t]: rejected[t] for t in topics},
                "rejected_percent": percent,
            },
            ns_of(stamp),
        )


@functools.lru_cache(maxsize=4096)
def _json(text: str) -> str:
    """A string as JSON (the few topic and source names, cached)."""
    return json.dumps(text)


def _timestamp(stamp: float) -> dict[str, int]:
    ns = ns_of(stamp)
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


_ANGLES = np.linspace(0.0, 2.0 * math.pi, _ELLIPSE_POINTS, endpoint=False)
_COS, _SIN = np.cos(_ANGLES), np.sin(_ANGLES)


def _ellipse_xy(covariance: np.ndarray, sigma: float) -> tuple[list[float], list[float]]:
    """The x and y offsets of :data:`_ELLIPSE_POINTS` points on the ``sigma`` ellipse of a 2x2
    covariance (an empty or non-finite one: all at the centre)."""
    a, b, c = float(covariance[0, 0]), float(covariance[0, 1]), float(covariance[1, 1])
    if not all(math.isfinite(v) for v in (a, b, c)):
        zeros = [0.0] * _ELLIPSE_POINTS
        return zeros, list(zeros)
    half_trace, det = (a + c) / 2.0, a * c - b * b
    spread = math.sqrt(max(half_trace * half_trace - det, 0.0))
    major, minor = max(half_trace + spread, 0.0), max(half_trace - spread, 0.0)
    angle = 0.5 * math.atan2(2.0 * b, a - c)
    u, v = sigma * math.sqrt(major) * _COS, sigma * math.sqrt(minor) * _SIN
    ca, sa = math.cos(angle), math.sin(angle)
    xs: list[float] = (ca * u - sa * v).tolist()
    ys: list[float] = (sa * u + ca * v).tolist()
    return xs, ys


def _ellipse(covariance: np.ndarray, sigma: float) -> list[tuple[float, float]]:
    """The points of :func:`_ellipse_xy` as pairs."""
    xs, ys = _ellipse_xy(covariance, sigma)
    return list(zip(xs, ys, strict=True))


def _frame_transforms(transforms: Sequence[TransformMsg]) -> tuple[Any, int]:
    """TF records as one foxglove FrameTransforms message and its log time (the newest)."""
    from foxglove.messages import FrameTransform, FrameTransforms, Quaternion, Vector3

    items = []
    newest = 0
    for tf in transforms:
        ns = max(tf.stamp_ns, 0)
        newest = max(newest, ns)
        tx, ty, tz = (float(v) for v in tf.translation)
        qx, qy, qz, qw = (float(v) for v in tf.q_xyzw)
        items.append(
            FrameTransform(
                timestamp=timestamp_of(ns),
                parent_frame_id=tf.parent_frame.lstrip("/"),
                child_frame_id=tf.child_frame.lstrip("/"),
                translation=Vector3(x=tx, y=ty, z=tz),
                rotation=Quaternion(x=qx, y=qy, z=qz, w=qw),
            )
        )
    return FrameTransforms(transforms=items), newest
