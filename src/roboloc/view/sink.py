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
from types import SimpleNamespace
from typing import TYPE_CHECKING, Any

import numpy as np

from roboloc.core.fusion import AnyMeasurement
from roboloc.core.layout import StateLayout
from roboloc.core.measurement import Measurement, Outcome
from roboloc.core.state import Gaussian
from roboloc.frames import Transform, quaternion_from_rpy
from roboloc.sensing.messages import NavSatFixMsg, TransformMsg
from roboloc.view import _wire
from roboloc.view._sdk import require_foxglove
from roboloc.view.tracks import PATH_PERIOD_S, Outbox, Track, ns_of, protobuf_channel, timestamp_of

if TYPE_CHECKING:
    import foxglove

__all__ = [
    "ELLIPSE_SIGMA",
    "TOPICS",
    "EstimateBatch",
    "FoxgloveView",
    "OutcomeRecord",
    "ViewFrames",
    "channel_key",
    "outcome_record",
    "xy_block_of",
    "xy_covariance",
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
_POSE_BYTES = 67
_ELLIPSE_BYTES = 29 * _ELLIPSE_POINTS
_ELLIPSE_ID = b"position_covariance"
_ORANGE = (1.0, 0.6, 0.0, 1.0)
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


#: What the view shows of one measurement's outcome: topic, source, status, NIS (NaN: none),
#: stamp (s), gate (sigmas, inf: none) and the bytes of the head of the measurement's packed
#: array (:func:`~roboloc.core.measurement.pack_measurement`: its size, state indices and
#: values, not its noise; empty for a measurement that is not of state variables: an IMU
#: sample or a model's pseudo-measurement).
OutcomeRecord = tuple[str, str, str, float, float, float, bytes]


def outcome_record(measurement: AnyMeasurement, outcome: Outcome) -> OutcomeRecord:
    """The fields of a measurement's outcome that :meth:`FoxgloveView.measured` shows (cheap
    to make and to pickle: a run makes one per measurement)."""
    if isinstance(measurement, Measurement):
        whole = measurement.packed
        threshold, packed = measurement.threshold, whole[: 1 + 2 * int(whole[0])].tobytes()
    else:
        threshold, packed = math.inf, b""
    return (
        measurement.topic,
        measurement.source,
        outcome.status,
        float(outcome.nis),
        measurement.stamp,
        threshold,
        packed,
    )


@dataclass(frozen=True)
class ViewFrames:
    """The frames a view draws in: the estimate's ``world_frame`` and ``base_link_frame``,
    and the names of the state's variables (a measurement's indices point into them)."""

    world_frame: str
    base_link_frame: str
    state_names: tuple[str, ...]


#: The state variables a pose is read from (a layout's missing ones read as 0).
_POSE_NAMES = ("x", "y", "z", "roll", "pitch", "yaw")


@functools.lru_cache(maxsize=64)
def _pose_plan(layout: StateLayout) -> tuple[list[int], list[int], int, int]:
    """Where a layout holds the variables of a pose (:data:`_POSE_NAMES`): the positions in
    the pose of those it has, their state indices, and the indices of x and y (-1: none)."""
    at = [layout.find(name) for name in _POSE_NAMES]
    have = [k for k, index in enumerate(at) if index >= 0]
    return have, [at[k] for k in have], at[0], at[1]


def xy_covariance(P: np.ndarray, layout: StateLayout) -> np.ndarray:
    """The x-y block (2 x 2) of a covariance of ``layout`` (every layout holds x and y): what
    the covariance ellipse is drawn from, and all of the covariance a view process is given."""
    return xy_block_of(layout)(P)


def xy_block_of(layout: StateLayout) -> Callable[[np.ndarray], np.ndarray]:
    """:func:`xy_covariance` for covariances of one layout (what a run calls per estimate)."""
    _, _, ix, iy = _pose_plan(layout)
    if iy == ix + 1:
        end = ix + 2
        return lambda P: P[ix:end, ix:end]
    index = np.ix_([ix, iy], [ix, iy])
    return lambda P: P[index]


class EstimateBatch:
    """The poses and covariance ellipses of consecutive estimates of one state layout,
    computed together (numpy over the batch, encoded as protobuf at once).

    Args:
        stamps: the estimates' times (s), N.
        states: their means (N, n).
        covariances: the x-y blocks of their covariances (N, 2, 2: :func:`xy_covariance`).
        layout: the state layout of all of them.

    What :func:`~roboloc.frames.estimate_pose` reads of an estimate, for N at once: the
    position and the roll, pitch, yaw as a quaternion (a variable the layout lacks is 0), and
    the x-y block of the covariance for the ellipse.
    """

    def __init__(
        self,
        stamps: Sequence[float],
        states: np.ndarray,
        covariances: np.ndarray,
        layout: StateLayout,
    ) -> None:
        self.stamps = [float(s) for s in stamps]
        self.log_times = [ns_of(s) for s in self.stamps]
        have, source, _, _ = _pose_plan(layout)
        if len(have) == len(_POSE_NAMES):
            pose = states[:, source]
        else:
            pose = np.zeros((len(self.stamps), len(_POSE_NAMES)))
            pose[:, have] = states[:, source]
        self._positions = pose[:, :3]
        self._poses = _wire.pose_rows(self._positions, _quaternions(pose[:, 3:]))
        self._covariances = covariances
        self._ellipses: bytes | None = None

    @classmethod
    def of(cls, estimates: Sequence[Gaussian]) -> EstimateBatch:
        """A batch of estimates (of one layout) as they are."""
        return cls(
            [e.stamp for e in estimates],
            np.array([e.x for e in estimates], dtype=np.float64),
            np.array([xy_covariance(e.P, e.layout) for e in estimates], dtype=np.float64),
            estimates[0].layout,
        )

    def __len__(self) -> int:
        return len(self.stamps)

    def pose(self, i: int) -> bytes:
        """The pose of estimate ``i``, encoded (:func:`~roboloc.view._wire.pose`)."""
        size = _POSE_BYTES
        return self._poses[size * i : size * (i + 1)]

    def ellipse(self, i: int) -> bytes:
        """The points of the covariance ellipse of estimate ``i``, encoded (the ellipses of
        the whole batch are computed on the first call)."""
        if self._ellipses is None:
            P, positions = self._covariances, self._positions
            xs, ys = _ellipses(
                P[:, 0, 0], P[:, 0, 1], P[:, 1, 1], ELLIPSE_SIGMA, positions[:, 0], positions[:, 1]
            )
            self._ellipses = _wire.point_rows(xs, ys, positions[:, 2])
        size = _ELLIPSE_BYTES
        return self._ellipses[size * i : size * (i + 1)]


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
        self.frames = frames
        self._world = frames.world_frame.encode()
        self._base = frames.base_link_frame.encode()
        self.context: foxglove.Context = context if context is not None else fg.Context()
        ctx = self.context
        #: messages are sent in bursts (see :class:`~roboloc.view.tracks.Outbox`)
        self.outbox = Outbox()
        #: the estimate's pose and path
        self.track = Track(
            TOPICS["pose"], TOPICS["path"], frames.world_frame, context=ctx, outbox=self.outbox
        )
        self._covariance = protobuf_channel(TOPICS["covariance"], "SceneUpdate", ctx)
        self._tf = protobuf_channel(TOPICS["tf"], "FrameTransforms", ctx)
        self._log = protobuf_channel(TOPICS["log"], "Log", ctx)
        self._counts_channel = fg.Channel(TOPICS["counts"], schema=_COUNTS_SCHEMA, context=ctx)
        self._measurements: dict[str, foxglove.Channel] = {}
        self._pairs: dict[str, tuple[foxglove.Channel, foxglove.Channel]] = {}
        #: per topic: its measurement and NIS channels' has_sinks and log (the hot path)
        self._hot: dict[str, tuple[Callable[[], bool], Any, Callable[[], bool], Any]] = {}
        self._nis: dict[str, foxglove.Channel] = {}
        self._fixes: dict[str, foxglove.Channel] = {}
        for topic in topics:
            self._topic_channels(topic)
        for topic in fix_topics:
            self._fix_channel(topic)
        self._tally: dict[tuple[str, str], int] = {}
        self._keys = tuple(json.dumps(n) + ":" for n in frames.state_names)
        self._measurement_forms: dict[tuple[Any, ...], tuple[str, str, str]] = {}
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

    def wants_outcomes(self) -> bool:
        """Whether a measurement or NIS channel has a listener (a client subscribed to it, or
        an MCAP file): if not, :meth:`measured` builds nothing and :meth:`tally` will do."""
        return any(m.has_sinks() or n.has_sinks() for m, n in self._pairs.values())

    def tally(self, counts: dict[tuple[str, str], int]) -> None:
        """Count measurements not shown (``(topic, status)``: how many), for the counts: what
        :meth:`measured` counts of each, its channels advertised."""
        tally = self._tally
        for (topic, status), n in counts.items():
            if topic not in self._pairs:
                self._topic_channels(topic)
            tally[(topic, status)] = tally.get((topic, status), 0) + n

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
            self._hot[topic] = (
                measurements.base.has_sinks,
                measurements.base.log,
                nis.base.has_sinks,
                nis.base.log,
            )
        return pair

    def _fix_channel(self, topic: str) -> foxglove.Channel:
        channel = self._fixes.get(topic)
        if channel is None:
            channel = self._fixes[topic] = protobuf_channel(
                _FIX + channel_key(topic), "LocationFix", self.context
            )
        return channel

    # -- inputs -----------------------------------------------------------------------------
    def estimate(self, estimate: Gaussian) -> None:
        """One estimate: pose, covariance ellipse, world->base transform, the path when due."""
        self.estimate_of(EstimateBatch.of((estimate,)), 0)

    def estimate_of(self, batch: EstimateBatch, i: int) -> None:
        """:meth:`estimate` of the estimate ``i`` of ``batch`` (the estimates a view in
        another process is given at once: their poses and ellipses computed together)."""
        stamp = batch.stamps[i]
        self.last_stamp = stamp
        self.estimates += 1
        track, tf_channel = self.track, self._tf
        wants_tf, wants_ellipse = tf_channel.has_sinks(), self._covariance.has_sinks()
        if track.wanted or wants_tf or wants_ellipse:
            pose = batch.pose(i)
            log_time = batch.log_times[i]
            track.add(stamp, pose, log_time)
            if wants_tf:
                message = _wire.pose_transform(log_time, self._world, self._base, pose)
                self.outbox.send(tf_channel, message, log_time)
            if wants_ellipse:
                message = _wire.line_loop_update(
                    log_time,
                    self._world,
                    _ELLIPSE_ID,
                    batch.ellipse(i),
                    thickness=2.0,
                    rgba=_ORANGE,
                )
                self.outbox.send(self._covariance, message, log_time)
        else:
            self.track.poses += 1
        self._counts_when_due(stamp)
        self.outbox.tick()

    def outcome(self, measurement: AnyMeasurement, outcome: Outcome) -> None:
        """What the filter did with one measurement: a message on the measurement channel of
        its topic (fused and rejected ones distinguished by ``status``), and its NIS."""
        self.measured(outcome_record(measurement, outcome))

    def measured(self, record: OutcomeRecord) -> None:
        """:meth:`outcome` from the fields of :func:`outcome_record` (what a view in another
        process is given).

        Called once per measurement, so the JSON is written by hand (the values are finite:
        the sensor pipeline drops the others; a NaN NIS or an infinite gate is null)."""
        topic, source, status, nis, stamp, threshold, packed = record
        key = (topic, status)
        tally = self._tally
        tally[key] = tally.get(key, 0) + 1
        hot = self._hot.get(topic)
        if hot is None:
            self._topic_channels(topic)
            hot = self._hot[topic]
        wants_measurement = hot[0]()
        finite = nis == nis  # not NaN (a NIS is never infinite)
        wants_nis = finite and hot[2]()
        if not (wants_measurement or wants_nis):
            return
        parts = np.frombuffer(packed, dtype=np.float64).tolist() if packed else [0.0]
        size = int(parts[0])
        form_key = (topic, source, status, threshold, *parts[1 : 1 + size])
        forms = self._measurement_forms.get(form_key)
        if forms is None:
            indices = [int(i) for i in parts[1 : 1 + size]]
            forms = self._measurement_forms[form_key] = (
                self._measurement_form(topic, source, status, threshold, indices),
                f'"source":{_json(source)},"status":"{status}",',
                f',"dof":{size}}}',
            )
        log_time = round(stamp * 1e9) if stamp > 0.0 else 0  # ns_of
        sec, nsec = divmod(log_time, 1_000_000_000)
        nis_text = repr(nis) if finite else "null"
        send = self.outbox.send_via
        if wants_measurement:
            text = forms[0] % (sec, nsec, nis_text, *parts[1 + size : 1 + 2 * size])
            send(hot[1], text.encode(), log_time)
        if wants_nis:
            text = (
                f'{{"timestamp":{{"sec":{sec},"nsec":{nsec}}},{forms[1]}"nis":{nis_text}{forms[2]}'
            )
            send(hot[3], text.encode(), log_time)

    def _measurement_form(
        self, topic: str, source: str, status: str, threshold: float, indices: Sequence[int]
    ) -> str:
        """The JSON of a measurement message as a %-format of (sec, nsec, nis and the
        values): what stays the same for a source's measurements of one status and gate."""
        keys = self._keys
        size = len(keys)
        values = ",".join(_escaped(keys[i] if i < size else f'"x{i}":') + "%r" for i in indices)
        fused = "true" if status in _FUSED else "false"
        rejected = "true" if status == "rejected" else "false"
        fixed = (
            f'"source":{_json(source)},"status":"{status}","topic":{_json(topic)},'
            f'"fused":{fused},"rejected":{rejected},'
        )
        return (
            '{"timestamp":{"sec":%d,"nsec":%d},'
            + _escaped(fixed)
            + '"nis":%s,"threshold":'
            + (repr(threshold) if math.isfinite(threshold) else "null")
            + ',"values":{'
            + values
            + "}}"
        )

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
            ).encode(),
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
            ).encode(),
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
        counts = {
            "timestamp": _timestamp(stamp),
            "fused": {keys[t]: fused[t] for t in topics},
            "rejected": {keys[t]: rejected[t] for t in topics},
            "rejected_percent": percent,
        }
        self.outbox.send(self._counts_channel, json.dumps(counts).encode(), ns_of(stamp))


def _escaped(text: str) -> str:
    """``text`` as a literal part of a %-format."""
    return text.replace("%", "%%")


@functools.lru_cache(maxsize=4096)
def _json(text: str) -> str:
    """A string as JSON (the few topic and source names, cached)."""
    return json.dumps(text)


def _timestamp(stamp: float) -> dict[str, int]:
    ns = ns_of(stamp)
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


_ANGLES = np.linspace(0.0, 2.0 * math.pi, _ELLIPSE_POINTS, endpoint=False)
#: The unit circle's points (rows: cos, sin): an affine map of them is the ellipse.
_CIRCLE = np.stack([np.cos(_ANGLES), np.sin(_ANGLES)])


def _ellipse_points(
    covariance: np.ndarray, sigma: float, cx: float = 0.0, cy: float = 0.0
) -> np.ndarray:
    """The x (row 0) and y (row 1) of :data:`_ELLIPSE_POINTS` points on the ``sigma`` ellipse
    of the x-y block of a covariance, centred at (cx, cy) (an empty or non-finite covariance:
    all at the centre)."""
    xs, ys = _ellipses(
        np.array([covariance[0, 0]]),
        np.array([covariance[0, 1]]),
        np.array([covariance[1, 1]]),
        sigma,
        np.array([cx]),
        np.array([cy]),
    )
    return np.stack([xs[0], ys[0]])


def _ellipses(
    a: np.ndarray,
    b: np.ndarray,
    c: np.ndarray,
    sigma: float,
    cx: np.ndarray,
    cy: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """The x and y (N, :data:`_ELLIPSE_POINTS`) of the ``sigma`` ellipses of N x-y
    covariances ``[[a, b], [b, c]]`` (each (N,); one with a non-finite entry: all at its
    centre) centred at (cx, cy): the unit circle under the map of the covariance's
    eigenvectors scaled by sigma times the square roots of its eigenvalues."""
    if len(a) == 1:  # one estimate (a view in the run's process): math on floats is quicker
        one = [float(a[0]), float(b[0]), float(c[0])]
        if not all(math.isfinite(v) for v in one):
            one = [0.0, 0.0, 0.0]
        m = _axes(one[0], one[1], one[2], sigma, _SCALAR)
        maps = np.array([[v] for v in m])
    else:
        finite = np.isfinite(a) & np.isfinite(b) & np.isfinite(c)
        a, b, c = (np.where(finite, v, 0.0) for v in (a, b, c))
        maps = np.array(_axes(a, b, c, sigma, _ARRAY))
    cos, sin = _CIRCLE[0], _CIRCLE[1]
    xs = maps[0][:, None] * cos + maps[1][:, None] * sin + cx[:, None]
    ys = maps[2][:, None] * cos + maps[3][:, None] * sin + cy[:, None]
    return xs, ys


#: The functions :func:`_axes` computes with: on floats, and on arrays.
_SCALAR = SimpleNamespace(sqrt=math.sqrt, maximum=max, atan2=math.atan2, cos=math.cos, sin=math.sin)
_ARRAY = SimpleNamespace(sqrt=np.sqrt, maximum=np.maximum, atan2=np.arctan2, cos=np.cos, sin=np.sin)


def _axes(a: Any, b: Any, c: Any, sigma: float, m: SimpleNamespace) -> tuple[Any, Any, Any, Any]:
    """The linear map (row-major 2 x 2) that takes the unit circle to the ``sigma`` ellipse of
    ``[[a, b], [b, c]]``, in the functions of ``m`` (floats or arrays)."""
    half_trace, det = (a + c) / 2.0, a * c - b * b
    spread = m.sqrt(m.maximum(half_trace * half_trace - det, 0.0))
    major = sigma * m.sqrt(m.maximum(half_trace + spread, 0.0))
    minor = sigma * m.sqrt(m.maximum(half_trace - spread, 0.0))
    angle = 0.5 * m.atan2(2.0 * b, a - c)
    ca, sa = m.cos(angle), m.sin(angle)
    return ca * major, -sa * minor, sa * major, ca * minor


def _quaternions(rpy: np.ndarray) -> np.ndarray:
    """Unit quaternions (N, 4: x, y, z, w) of N fixed-axis roll, pitch, yaw (N, 3): what
    :func:`~roboloc.frames.quaternion_from_rpy` gives one at a time."""
    if len(rpy) == 1:
        return quaternion_from_rpy(*rpy[0].tolist())[None, :]
    half = 0.5 * rpy
    cr, cp, cy = np.cos(half).T
    sr, sp, sy = np.sin(half).T
    return np.stack(
        [
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
            cr * cp * cy + sr * sp * sy,
        ],
        axis=1,
    )


def _ellipse(covariance: np.ndarray, sigma: float) -> list[tuple[float, float]]:
    """The points of :func:`_ellipse_points` as pairs."""
    xs, ys = _ellipse_points(covariance, sigma).tolist()
    return list(zip(xs, ys, strict=True))


def _frame_transforms(transforms: Sequence[TransformMsg]) -> tuple[bytes, int]:
    """TF records as one foxglove FrameTransforms message (encoded) and its log time (the
    newest)."""
    items = []
    newest = 0
    for tf in transforms:
        ns = max(tf.stamp_ns, 0)
        newest = max(newest, ns)
        tx, ty, tz = (float(v) for v in tf.translation)
        qx, qy, qz, qw = (float(v) for v in tf.q_xyzw)
        parent, child = tf.parent_frame.lstrip("/").encode(), tf.child_frame.lstrip("/").encode()
        items.append((ns, parent, child, (tx, ty, tz), (qx, qy, qz, qw)))
    return _wire.frame_transforms(items), newest
