"""A track: a pose channel and a path channel of one trajectory (the estimate, a reference, a
log's odometry), published as the poses come."""

from __future__ import annotations

import functools
import math
import time
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

from roboloc.view import _wire
from roboloc.view._sdk import require_foxglove

if TYPE_CHECKING:
    import foxglove

__all__ = [
    "PATH_PERIOD_S",
    "Outbox",
    "Track",
    "ns_of",
    "pose_of",
    "pose_parts",
    "protobuf_channel",
    "timestamp_of",
]

#: The path is published once per this many seconds of data (and at the end).
PATH_PERIOD_S = 1.0
#: The path keeps a pose every this many seconds of data, at first.
_PATH_SPACING_S = 0.1
#: A longer path is thinned (every second pose dropped, the spacing doubled), so its message
#: stays small however long the run.
_PATH_MAX_POSES = 10_000


def ns_of(stamp: float) -> int:
    """Seconds as whole nanoseconds (a negative time as 0)."""
    return max(round(stamp * 1e9), 0)


def timestamp_of(log_time: int) -> Any:
    """Nanoseconds as a foxglove ``Timestamp``."""
    return _messages().Timestamp(log_time // 1_000_000_000, log_time % 1_000_000_000)


@functools.cache
def _messages() -> Any:
    """foxglove.messages, imported on first use (once: this is called for every message)."""
    from foxglove import messages

    return messages


def protobuf_channel(topic: str, schema: str, context: foxglove.Context) -> foxglove.Channel:
    """A channel of the foxglove schema ``schema`` (``"PoseInFrame"``) that is given its
    messages as protobuf bytes (:mod:`roboloc.view._wire`, or an SDK message's ``encode()``);
    clients and MCAP readers see it as the SDK's own channel of that schema."""
    fg = require_foxglove()
    described = getattr(_messages(), schema).get_schema()
    channel: foxglove.Channel = fg.Channel(
        topic, schema=described, message_encoding="protobuf", context=context
    )
    return channel


class Outbox:
    """Messages held back and handed to their channels in bursts.

    foxglove-sdk's server wakes its threads for every message logged; a run that logs one
    message every few hundred microseconds keeps them waking (measured on test1.bag: most of
    the view's cost).  Held until ``size`` messages or ``period_s`` of wall time have gathered
    (:meth:`tick`), they go out together; :meth:`flush` sends the rest (the end of a run).
    """

    def __init__(self, *, size: int = 512, period_s: float = 0.05) -> None:
        self.size = size
        self.period_s = period_s
        self._held: list[tuple[Callable[[bytes, int], None], bytes, int]] = []
        self._last = time.monotonic()

    def send(self, channel: foxglove.Channel, message: bytes, log_time: int) -> None:
        """``message`` (encoded: protobuf or JSON bytes) for ``channel`` at ``log_time``."""
        self.send_via(channel.base.log, message, log_time)

    def send_via(self, log: Callable[[bytes, int], None], message: bytes, log_time: int) -> None:
        """:meth:`send` to a channel's ``base.log`` (looked up once by a caller)."""
        held = self._held
        held.append((log, message, log_time))
        if len(held) >= self.size:
            self.flush()

    def tick(self) -> None:
        """Send what is held if ``period_s`` has passed since the last burst."""
        if self._held and time.monotonic() - self._last >= self.period_s:
            self.flush()

    def flush(self) -> None:
        held, self._held = self._held, []
        self._last = time.monotonic()
        for log, message, log_time in held:
            log(message, log_time)


class Track:
    """``<prefix>/pose`` (foxglove.PoseInFrame, every pose) and ``<prefix>/path``
    (foxglove.PosesInFrame, once per :data:`PATH_PERIOD_S` of data) in ``frame_id``."""

    def __init__(
        self,
        pose_topic: str,
        path_topic: str,
        frame_id: str,
        *,
        context: foxglove.Context,
        outbox: Outbox,
    ) -> None:
        self.frame_id = frame_id
        self._frame = frame_id.encode()
        self.outbox = outbox
        self.pose_channel = protobuf_channel(pose_topic, "PoseInFrame", context)
        self.path_channel = protobuf_channel(path_topic, "PosesInFrame", context)
        self.poses = 0
        self._path: list[bytes] = []
        self._next_kept = -math.inf
        self._next_published = -math.inf
        self._spacing = _PATH_SPACING_S
        self._last_stamp = 0.0

    @property
    def wanted(self) -> bool:
        """Whether a pose given now would be used (by a listener, or kept for the path)."""
        return (
            self.pose_channel.has_sinks()
            or self.path_channel.has_sinks()
            or self._last_stamp >= self._next_kept
        )

    def add(self, stamp: float, pose: bytes, log_time: int | None = None) -> None:
        """One pose (a foxglove ``Pose`` encoded: :func:`pose_of`) at ``stamp`` seconds (its
        log time: ``log_time`` nanoseconds, default from ``stamp``)."""
        self.poses += 1
        self._last_stamp = stamp
        if self.pose_channel.has_sinks():
            if log_time is None:
                log_time = ns_of(stamp)
            self.outbox.send(
                self.pose_channel, _wire.pose_in_frame(log_time, self._frame, pose), log_time
            )
        if stamp >= self._next_kept:
            self._next_kept = stamp + self._spacing
            self._path.append(_wire.path_pose(pose))
            if len(self._path) > _PATH_MAX_POSES:
                self._path = self._path[::2]
                self._spacing *= 2.0
        if stamp >= self._next_published:
            self.publish_path(stamp)

    def publish_path(self, stamp: float | None = None) -> None:
        """The path so far, now (at ``stamp``, default: the last pose's)."""
        stamp = self._last_stamp if stamp is None else stamp
        self._next_published = stamp + PATH_PERIOD_S
        if not self._path or not self.path_channel.has_sinks():
            return
        log_time = ns_of(stamp)
        self.outbox.send(
            self.path_channel, _wire.poses_in_frame(log_time, self._frame, self._path), log_time
        )


def pose_parts(position: Any, q_xyzw: Any) -> tuple[Any, Any]:
    """A foxglove ``Vector3`` and ``Quaternion`` from a position (3,) and a quaternion (x, y,
    z, w) (foxglove's messages have no getters: the parts are kept to be used again)."""
    fm = _messages()
    px, py, pz = (float(v) for v in position)
    qx, qy, qz, qw = (float(v) for v in q_xyzw)
    return fm.Vector3(x=px, y=py, z=pz), fm.Quaternion(x=qx, y=qy, z=qz, w=qw)


def pose_of(position: Any, q_xyzw: Any) -> bytes:
    """A foxglove ``Pose``, encoded, from a position (3,) and a quaternion (x, y, z, w)."""
    px, py, pz = (float(v) for v in position)
    qx, qy, qz, qw = (float(v) for v in q_xyzw)
    return _wire.pose((px, py, pz), (qx, qy, qz, qw))
