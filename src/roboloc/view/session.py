"""A view session: one :class:`~roboloc.view.sink.FoxgloveView` with its server, MCAP file,
replay pacing, GPS fixes and warnings, around one run.

:class:`ViewSession` is what the commands (``roboloc run``, ``smooth``, ``view``) and the live
nodes open: ``estimate`` and ``outcome`` are the runner's ``sink`` and ``on_outcome``;
:meth:`ViewSession.close` publishes the end of the run, finishes the MCAP file and, with a
server, keeps it up for ``linger_s`` (until Ctrl-C when None).
"""

from __future__ import annotations

import heapq
import logging
import math
import os
import time
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol

from roboloc.core.fusion import AnyMeasurement
from roboloc.core.measurement import Outcome
from roboloc.core.state import Gaussian
from roboloc.errors import ConfigError, DataError
from roboloc.frames import Transform
from roboloc.io import TF_TOPICS, LogReader, open_log
from roboloc.sensing.messages import NavSatFixMsg, TransformMsg
from roboloc.view._sdk import mark_foxglove_started, require_foxglove
from roboloc.view.server import ServerAddress, ViewServer, start_view_server
from roboloc.view.sink import EstimateBatch, FoxgloveView, ViewFrames

if TYPE_CHECKING:
    import foxglove

__all__ = [
    "FIX_TYPE",
    "FixFeed",
    "Pacer",
    "ViewOptions",
    "ViewSession",
    "fix_topics",
    "replay_into",
]

#: The message type of GPS fixes (ROS 2 spelling, as :class:`~roboloc.io.TopicInfo` gives it).
FIX_TYPE = "sensor_msgs/msg/NavSatFix"


@dataclass(frozen=True)
class ViewOptions:
    """What a session serves and writes.

    Attributes:
        address: the WebSocket server's address, or None for no server.
        mcap_path: an MCAP file to write the channels into, or None.
        rate: replay pacing, times real time (None: as fast as possible).
        wait_s: before the run, wait this long for a client to subscribe (0: do not wait).
        linger_s: after the run, keep the server up this long (None: until Ctrl-C).
    """

    address: ServerAddress | None = None
    mcap_path: Path | None = None
    rate: float | None = None
    wait_s: float = 0.0
    linger_s: float | None = None

    def __post_init__(self) -> None:
        if self.rate is not None and not (math.isfinite(self.rate) and self.rate > 0):
            raise ConfigError(f"The '--rate' parameter must be a positive number. Got {self.rate}.")
        if self.wait_s < 0 or (self.linger_s is not None and self.linger_s < 0):
            raise ConfigError(
                "The '--foxglove-wait' and '--foxglove-linger' parameters must be non-negative "
                f"seconds. Got {self.wait_s} and {self.linger_s}."
            )

    @property
    def enabled(self) -> bool:
        return self.address is not None or self.mcap_path is not None


class Pacer:
    """Sleeps so that data time advances at ``rate`` times the wall clock."""

    def __init__(self, rate: float) -> None:
        self.rate = rate
        self._origin: tuple[float, float] | None = None

    def __call__(self, stamp: float) -> None:
        now = time.monotonic()
        if self._origin is None:
            self._origin = (stamp, now)
            return
        data0, wall0 = self._origin
        ahead = wall0 + (stamp - data0) / self.rate - now
        if ahead > 0:
            time.sleep(ahead)


def fix_topics(log: LogReader) -> list[str]:
    """The GPS fix topics of an open log."""
    return sorted(t.name for t in log.topics.values() if t.msgtype == FIX_TYPE)


class FixFeed:
    """The GPS fixes and transforms of a log, read in a pass of their own, in time order.

    :meth:`until` gives the view every fix and ``/tf`` message stamped at or before a time
    (the runner's estimates move it), :meth:`rest` the others at the end, so the fixes appear
    on the map as the run goes without the runner reading a topic it does not fuse.
    ``/tf_static`` goes to the view with the first call.
    """

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self._log = open_log(path, salvage=True)
        self._log.open()
        self.topics = fix_topics(self._log)
        wanted = [*self.topics, *(t for t in TF_TOPICS if t in self._log.topics)]
        self._messages: Iterator[tuple[str, int, object]] = iter(
            self._log.messages(wanted, on_undecodable=_ignore) if wanted else ()
        )
        self._statics: list[TransformMsg] = []
        self._next: tuple[str, object, float] | None = None
        self._done = not wanted
        self._advance()

    def _advance(self) -> None:
        self._next = None
        while not self._done:
            item = next(self._messages, None)
            if item is None:
                self._done = True
                self.close()
                return
            topic, log_ns, record = item
            if topic == "/tf_static" and isinstance(record, list):
                self._statics.extend(record)
                continue
            if isinstance(record, NavSatFixMsg):
                stamp = (record.stamp_ns if record.stamp_ns > 0 else log_ns) * 1e-9
                self._next = (topic, record, stamp)
                return
            if isinstance(record, list):
                self._next = (topic, record, log_ns * 1e-9)
                return

    def until(self, stamp: float, view: FoxgloveView) -> None:
        if self._statics:
            view.transforms(self._statics)
            self._statics = []
        while self._next is not None and self._next[2] <= stamp:
            topic, record, _ = self._next
            if isinstance(record, NavSatFixMsg):
                view.fix(topic, record)
            elif isinstance(record, list):
                view.transforms([tf for tf in record if isinstance(tf, TransformMsg)])
            self._advance()

    def rest(self, view: FoxgloveView) -> None:
        self.until(math.inf, view)

    def close(self) -> None:
        if self._log.is_open:
            self._log.close()


class _Fed(Protocol):
    def estimate(self, estimate: Gaussian) -> None: ...

    def outcome(self, measurement: AnyMeasurement, outcome: Outcome) -> None: ...


def replay_into(
    view: _Fed,
    estimates: Iterable[Gaussian],
    outcomes: Iterable[tuple[AnyMeasurement, Outcome]],
) -> None:
    """Estimates and measurement outcomes of a finished run into ``view`` (a session), merged
    in time order (a measurement before an estimate of the same time)."""
    stamped: Iterator[tuple[float, int, Gaussian | None, tuple[Any, Outcome] | None]]
    stamped = ((e.stamp, 1, e, None) for e in estimates)
    measured = ((m.stamp, 0, None, (m, o)) for m, o in outcomes)
    for _, _, estimate, outcome in heapq.merge(stamped, measured, key=lambda t: t[:2]):
        if estimate is not None:
            view.estimate(estimate)
        elif outcome is not None:
            view.outcome(*outcome)


def _ignore(topic: str, index: int, reason: str) -> None:
    return None


class _ToView(logging.Handler):
    """The ``roboloc`` logger's records onto the view's ``/roboloc/log``."""

    def __init__(self, view: FoxgloveView) -> None:
        super().__init__(logging.INFO)
        self.view = view

    def emit(self, record: logging.LogRecord) -> None:
        self.view.log(record.levelname, record.getMessage(), name=record.name)


class ViewSession:
    """One run's view: open it, feed :meth:`estimate` and :meth:`outcome`, :meth:`close` it.

    Args:
        frames: the run's frames and state variables.
        options: server, MCAP file, pacing, waiting and lingering.
        topics: the input topics (their channels are advertised at once).
        fixes: the log whose GPS fixes to show, or None.
        static_transforms: fixed transforms to put on ``/tf`` at the start.

    Raises:
        ConfigError: foxglove-sdk is missing, or the server's port is in use.
        DataError: the MCAP file cannot be created.
    """

    def __init__(
        self,
        frames: ViewFrames,
        options: ViewOptions,
        *,
        topics: Iterable[str] = (),
        fixes: str | os.PathLike[str] | None = None,
        static_transforms: Iterable[tuple[str, str, Transform]] = (),
    ) -> None:
        fg = require_foxglove()
        self.options = options
        self.context: foxglove.Context = fg.Context()
        self.fixes = FixFeed(fixes) if fixes is not None else None
        self.view = FoxgloveView(
            frames,
            context=self.context,
            topics=topics,
            fix_topics=() if self.fixes is None else self.fixes.topics,
        )
        self.server: ViewServer | None = None
        self._mcap: Any = None
        self._mcap_part: Path | None = None
        self._pacer = Pacer(options.rate) if options.rate is not None else None
        self._handler = _ToView(self.view)
        try:
            if options.mcap_path is not None:
                self._open_mcap(options.mcap_path)
            if options.address is not None:
                self.server = start_view_server(options.address, self.context)
        except BaseException:
            self._abort()
            raise
        logging.getLogger("roboloc").addHandler(self._handler)
        self._statics = list(static_transforms)
        self._started = False

    def _open_mcap(self, path: Path) -> None:
        fg = require_foxglove()
        part = path.with_name(path.name + ".part")
        mark_foxglove_started()
        try:
            self._mcap = fg.open_mcap(part, allow_overwrite=True, context=self.context)
        except (OSError, RuntimeError) as err:
            raise DataError(f"The MCAP file {path} cannot be written: {err}") from err
        self._mcap_part = part

    @property
    def url(self) -> str | None:
        """The server's ``ws://host:port`` (None without one)."""
        return None if self.server is None else self.server.address.url

    def wait_for_client(self) -> bool:
        """Wait up to ``options.wait_s`` for a viewer to subscribe; whether one did."""
        if self.server is None:
            return False
        return self.server.wait_for_client(self.options.wait_s)

    # -- the runner's callbacks ---------------------------------------------------------------
    def estimate(self, estimate: Gaussian) -> None:
        self.estimate_of(EstimateBatch.of((estimate,)), 0)

    def estimate_of(self, batch: EstimateBatch, i: int) -> None:
        """:meth:`estimate` of the estimate ``i`` of a batch (what a view process is given)."""
        stamp = batch.stamps[i]
        if not self._started:
            self._started = True
            self.view.last_stamp = stamp
            self.view.static_transforms(self._statics)
        if self._pacer is not None:
            self._pacer(stamp)
        if self.fixes is not None:
            self.fixes.until(stamp, self.view)
        self.view.estimate_of(batch, i)

    def outcome(self, measurement: AnyMeasurement, outcome: Outcome) -> None:
        self.view.outcome(measurement, outcome)

    def replay(
        self,
        estimates: Iterable[Gaussian],
        outcomes: Iterable[tuple[AnyMeasurement, Outcome]],
    ) -> None:
        """A finished run's estimates and measurement outcomes, merged in time order (what a
        smoother shows: its estimates exist only after the backward pass)."""
        replay_into(self, estimates, outcomes)

    # -- the end ------------------------------------------------------------------------------
    def finish(self) -> None:
        """The rest of the fixes, the whole path and counts; the MCAP file closed and in place."""
        logging.getLogger("roboloc").removeHandler(self._handler)
        if self.fixes is not None:
            self.fixes.rest(self.view)
            self.fixes.close()
        self.view.finish()
        if self._mcap is not None and self._mcap_part is not None:
            self._mcap.close()
            self._mcap = None
            path = self.options.mcap_path
            if path is not None:
                os.replace(self._mcap_part, path)

    def linger(self) -> None:
        """Keep the server up after the run (``options.linger_s``; None: until Ctrl-C)."""
        if self.server is not None:
            self.server.linger(self.options.linger_s)

    def close(self) -> None:
        """Stop the server; an unfinished MCAP file is removed."""
        self._abort()

    def _abort(self) -> None:
        logging.getLogger("roboloc").removeHandler(self._handler)
        if self.fixes is not None:
            self.fixes.close()
        if self._mcap is not None:
            self._mcap.close()
            self._mcap = None
            if self._mcap_part is not None:
                self._mcap_part.unlink(missing_ok=True)
        if self.server is not None:
            self.server.stop()
            self.server = None

    def __enter__(self) -> ViewSession:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
