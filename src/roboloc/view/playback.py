"""A recorded log, and trajectories beside it, played onto a view (``roboloc view LOG``).

The log's odometry and pose messages become tracks (``/log/<topic>/pose`` and ``.../path`` in
their own frames), its GPS fixes the map channels of :class:`~roboloc.view.sink.FoxgloveView`,
its ``/tf`` and ``/tf_static`` the ``/tf`` channel; each trajectory given (an estimate, a
reference) is a track of its own (``/<name>/pose``, ``/<name>/path``).  Everything is merged
in time order, so two runs and their log play together.
"""

from __future__ import annotations

import heapq
import os
from collections import Counter
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from roboloc.io import open_log
from roboloc.sensing.messages import NavSatFixMsg, OdometryMsg, PoseMsg, TransformMsg
from roboloc.view.session import Pacer, ViewSession
from roboloc.view.sink import channel_key
from roboloc.view.tracks import Track, pose_of

__all__ = ["PlaybackCounts", "TrackArrays", "play_log"]


@dataclass(frozen=True)
class TrackArrays:
    """A trajectory to show: stamps (n,) in seconds, positions (n, 3), quaternions (n, 4) x, y,
    z, w, in ``frame_id``."""

    stamps: npt.NDArray[np.float64]
    positions: npt.NDArray[np.float64]
    q_xyzw: npt.NDArray[np.float64]
    frame_id: str


@dataclass(frozen=True)
class PlaybackCounts:
    """What was played: messages per log topic shown, those of other types skipped, and the
    poses of each trajectory."""

    shown: Mapping[str, int]
    skipped: Mapping[str, int]
    poses: Mapping[str, int]


def play_log(
    session: ViewSession,
    log_path: str | os.PathLike[str],
    *,
    tracks: Mapping[str, TrackArrays] | None = None,
    rate: float | None = None,
) -> PlaybackCounts:
    """Play ``log_path`` and ``tracks`` (by name) onto ``session``'s view, in time order;
    paced at ``rate`` times real time (None: as fast as possible)."""
    view = session.view
    context = session.context
    outbox = view.outbox
    pacer = Pacer(rate) if rate is not None else None
    log_tracks: dict[str, Track] = {}
    named = {
        name: Track(
            f"/{name}/pose", f"/{name}/path", arrays.frame_id, context=context, outbox=outbox
        )
        for name, arrays in (tracks or {}).items()
    }
    shown: Counter[str] = Counter()
    skipped: Counter[str] = Counter()
    with open_log(log_path, salvage=True) as log:
        streams = [_log_items(log.messages(list(log.topics)))]
        streams += [_track_items(name, arrays) for name, arrays in (tracks or {}).items()]
        for stamp, topic, item in heapq.merge(*streams, key=lambda t: t[0]):
            if pacer is not None:
                pacer(stamp)
            view.last_stamp = stamp
            outbox.tick()
            if isinstance(item, tuple):  # a pose of a named trajectory
                named[topic].add(stamp, pose_of(*item))
                continue
            if isinstance(item, list):
                view.transforms([tf for tf in item if isinstance(tf, TransformMsg)])
            elif isinstance(item, NavSatFixMsg):
                view.fix(topic, item)
            elif isinstance(item, OdometryMsg | PoseMsg):
                track = log_tracks.get(topic)
                if track is None:
                    key = channel_key(topic)
                    frame = item.frame_id.lstrip("/") or "odom"
                    track = log_tracks[topic] = Track(
                        f"/log/{key}/pose",
                        f"/log/{key}/path",
                        frame,
                        context=context,
                        outbox=outbox,
                    )
                stamped = item.stamp_ns * 1e-9 if item.stamp_ns > 0 else stamp
                track.add(stamped, pose_of(item.pose.position, item.pose.q_xyzw))
            else:
                skipped[topic] += 1
                continue
            shown[topic] += 1
    for track in (*log_tracks.values(), *named.values()):
        track.publish_path()
    view.flush()
    return PlaybackCounts(
        shown=dict(shown),
        skipped=dict(skipped),
        poses={name: track.poses for name, track in named.items()},
    )


def _log_items(messages: Iterator[tuple[str, int, object]]) -> Iterator[tuple[float, str, Any]]:
    """The log's messages in log-time order (a header stamp may run behind or ahead)."""
    for topic, log_ns, record in messages:
        yield log_ns * 1e-9, topic, record


def _track_items(name: str, arrays: TrackArrays) -> Iterator[tuple[float, str, Any]]:
    for i in range(arrays.stamps.shape[0]):
        yield float(arrays.stamps[i]), name, (arrays.positions[i], arrays.q_xyzw[i])
