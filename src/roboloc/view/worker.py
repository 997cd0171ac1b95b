"""A view session in a process of its own: the run pays only for handing its outputs over.

Building, encoding and serving the view's ~110,000 messages of a test1.bag run costs more CPU
than the run itself (docs/view.md, "What it costs").  :class:`ViewProcess` has the surface of
:class:`~roboloc.view.session.ViewSession` that a run uses (``estimate``, ``outcome``,
``wait_for_client``, ``finish``, ``linger``, ``close``, ``url``) and runs the session, with its
server, MCAP file and GPS fixes, in a child process.  Each estimate (its stamp and the bytes of
its mean and covariance) and each measurement's outcome (:func:`~roboloc.view.sink.
outcome_record`) is appended to a list; the list goes over a pipe every :data:`BATCH` items or
:data:`PERIOD_S` of wall time, and the child plays it, in order, into the same
:class:`~roboloc.view.session.ViewSession` the run would have used in its own process.

The run is held back only when the pipe is full (the child fell behind). Pacing (``--rate``)
stays with the run; warnings of the ``roboloc`` logger are handed over in order with the rest.
"""

from __future__ import annotations

import contextlib
import dataclasses
import logging
import multiprocessing
import os
import signal
import threading
import time
from collections.abc import Iterable
from multiprocessing.connection import Connection
from multiprocessing.context import ForkContext, SpawnContext
from typing import Any

import numpy as np

from roboloc.core.fusion import AnyMeasurement
from roboloc.core.layout import StateLayout
from roboloc.core.measurement import Outcome
from roboloc.core.state import Gaussian
from roboloc.errors import ConfigError, DataError, RobolocError
from roboloc.frames import Transform
from roboloc.view._sdk import foxglove_started, require_foxglove
from roboloc.view.session import Pacer, ViewOptions, ViewSession, replay_into
from roboloc.view.sink import ViewFrames, outcome_record

__all__ = ["BATCH", "PERIOD_S", "ViewProcess"]

#: Items handed over at once (one pipe write, one pickle).
BATCH = 512
#: ... or after this much wall time, so a paced or slow run is shown as it goes.
PERIOD_S = 0.05
_ESTIMATE, _OUTCOME, _LOG, _LAYOUT = 0, 1, 2, 3
_ERRORS: dict[str, type[RobolocError]] = {"ConfigError": ConfigError, "DataError": DataError}


class _ToList(logging.Handler):
    """The ``roboloc`` logger's records into the items handed over."""

    def __init__(self, items: ViewProcess) -> None:
        super().__init__(logging.INFO)
        self.items = items

    def emit(self, record: logging.LogRecord) -> None:
        self.items._add((_LOG, record.levelname, record.getMessage(), record.name))


class ViewProcess:
    """A :class:`~roboloc.view.session.ViewSession` in a child process (same arguments).

    Raises:
        ConfigError: foxglove-sdk is missing, or the server's port is in use.
        DataError: the MCAP file cannot be created, or the view's process stopped.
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
        require_foxglove()
        self.options = options
        context = _start_method()
        ours, theirs = context.Pipe()
        self._conn: Connection | None = ours
        self._process = context.Process(
            target=_serve,
            args=(theirs, ours, frames, options, list(topics), fixes, list(static_transforms)),
            name="roboloc-view",
            daemon=True,
        )
        self._process.start()
        theirs.close()
        self.url: str | None = self._reply("ready")
        self._items: list[tuple[Any, ...]] = []
        self._last = time.monotonic()
        self._layout: StateLayout | None = None
        self._pacer = Pacer(options.rate) if options.rate is not None else None
        self._handler = _ToList(self)
        logging.getLogger("roboloc").addHandler(self._handler)

    # -- the pipe ---------------------------------------------------------------------------
    def _request(self, *message: Any) -> None:
        conn = self._conn
        if conn is None:
            raise DataError("The Foxglove view is closed; nothing more can be shown.")
        try:
            conn.send(message)
        except (BrokenPipeError, ConnectionResetError, EOFError) as err:
            self._conn = None
            raise DataError(
                f"The Foxglove view's process stopped (exit code {self._process.exitcode}); "
                "see its error above."
            ) from err

    def _reply(self, expected: str) -> Any:
        conn = self._conn
        if conn is None:
            raise DataError("The Foxglove view is closed; nothing more can be shown.")
        try:
            answer = conn.recv()
        except (EOFError, ConnectionResetError) as err:
            self._conn = None
            self._process.join(5.0)
            raise DataError(
                f"The Foxglove view's process stopped (exit code {self._process.exitcode}); "
                "see its error above."
            ) from err
        if answer[0] == "error":
            _, kind, text = answer
            self._conn = None
            self._process.join(5.0)
            raise _ERRORS.get(kind, DataError)(text)
        if answer[0] != expected:
            raise DataError(
                f"The Foxglove view's process answered {answer[0]!r}, not {expected!r}."
            )
        return answer[1]

    def _add(self, item: tuple[Any, ...]) -> None:
        items = self._items
        items.append(item)
        if len(items) >= BATCH:
            self._send()

    def _send(self) -> None:
        items, self._items = self._items, []
        self._last = time.monotonic()
        if items:
            self._request("items", items)

    # -- the runner's callbacks -------------------------------------------------------------
    def wait_for_client(self) -> bool:
        """Wait up to ``options.wait_s`` for a viewer to subscribe; whether one did."""
        if self.url is None:
            return False
        self._request("wait")
        return bool(self._reply("waited"))

    def estimate(self, estimate: Gaussian) -> None:
        if self._pacer is not None:
            self._pacer(estimate.stamp)
        if estimate.layout is not self._layout:
            self._layout = estimate.layout
            self._items.append((_LAYOUT, estimate.layout))
        self._add((_ESTIMATE, estimate.stamp, estimate.x.tobytes(), estimate.P.tobytes()))
        if time.monotonic() - self._last >= PERIOD_S:
            self._send()

    def outcome(self, measurement: AnyMeasurement, outcome: Outcome) -> None:
        self._add((_OUTCOME, outcome_record(measurement, outcome)))

    def replay(
        self,
        estimates: Iterable[Gaussian],
        outcomes: Iterable[tuple[AnyMeasurement, Outcome]],
    ) -> None:
        """A finished run's estimates and outcomes in time order (:func:`~roboloc.view.
        session.replay_into`)."""
        replay_into(self, estimates, outcomes)

    # -- the end ----------------------------------------------------------------------------
    def finish(self) -> None:
        """Hand over the rest; the child publishes the end of the run and puts the MCAP file in
        place (this returns when it has)."""
        logging.getLogger("roboloc").removeHandler(self._handler)
        self._send()
        self._request("finish")
        self._reply("finished")

    def linger(self) -> None:
        """Keep the server up after the run (``options.linger_s``; None: until Ctrl-C)."""
        if self.url is None or self._conn is None:
            return
        self._request("linger")
        with contextlib.suppress(KeyboardInterrupt):
            self._reply("lingered")

    def close(self) -> None:
        """Stop the child (its server; an unfinished MCAP file is removed)."""
        logging.getLogger("roboloc").removeHandler(self._handler)
        conn, self._conn = self._conn, None
        if conn is not None:
            with contextlib.suppress(OSError):
                conn.send(("close",))
            conn.close()
        self._process.join(10.0)
        if self._process.is_alive():
            self._process.terminate()
            self._process.join(5.0)

    def __enter__(self) -> ViewProcess:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _start_method() -> ForkContext | SpawnContext:
    """fork (the child starts at once, the run's modules imported) when this process has one
    thread and has started no foxglove server or writer; else spawn (a forked child would
    inherit foxglove-sdk's runtime, or another thread's locks, without the threads: a server
    started in this process before makes the child's hang)."""
    if (
        "fork" in multiprocessing.get_all_start_methods()
        and threading.active_count() == 1
        and not foxglove_started()
    ):
        return multiprocessing.get_context("fork")
    return multiprocessing.get_context("spawn")


def _serve(
    conn: Connection,
    runs_end: Connection,
    frames: ViewFrames,
    options: ViewOptions,
    topics: list[str],
    fixes: str | os.PathLike[str] | None,
    statics: list[tuple[str, str, Transform]],
) -> None:
    """The child: a session fed from ``conn`` until told to close (or the run goes away)."""
    runs_end.close()  # a forked child holds it too: the run's end, so its exit reads as EOF
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the run's to handle
    try:
        session = ViewSession(
            frames,
            dataclasses.replace(options, rate=None),
            topics=topics,
            fixes=fixes,
            static_transforms=statics,
        )
    except RobolocError as err:
        conn.send(("error", type(err).__name__, str(err)))
        return
    with session:
        conn.send(("ready", session.url))
        _play(conn, session, options.linger_s)


def _play(conn: Connection, session: ViewSession, linger_s: float | None) -> None:
    layout: StateLayout | None = None
    view = session.view
    while True:
        try:
            message = conn.recv()
        except (EOFError, OSError):
            return
        kind = message[0]
        if kind == "items":
            for item in message[1]:
                tag = item[0]
                if tag == _ESTIMATE:
                    if layout is None:
                        raise DataError("An estimate came before its state layout.")
                    x = np.frombuffer(item[2], dtype=np.float64)
                    P = np.frombuffer(item[3], dtype=np.float64).reshape(x.size, x.size)
                    session.estimate(Gaussian(item[1], x, P, layout))
                elif tag == _OUTCOME:
                    view.measured(item[1])
                elif tag == _LOG:
                    view.log(item[1], item[2], name=item[3])
                elif tag == _LAYOUT:
                    layout = item[1]
        elif kind == "wait":
            conn.send(("waited", session.wait_for_client()))
        elif kind == "finish":
            try:
                session.finish()
            except RobolocError as err:
                conn.send(("error", type(err).__name__, str(err)))
                return
            conn.send(("finished", None))
        elif kind == "linger":
            # until the time is up, or the run says close (Ctrl-C there)
            if conn.poll(None if linger_s is None else max(linger_s, 0.0)):
                return
            conn.send(("lingered", None))
        elif kind == "close":
            return
