"""A view session in a process of its own: the run pays only for handing its outputs over.

Building, encoding and serving the view's ~110,000 messages of a test1.bag run costs more CPU
than the run itself (docs/view.md, "What it costs").  :class:`ViewProcess` has the surface of
:class:`~roboloc.view.session.ViewSession` that a run uses (``estimate``, ``outcome``,
``wait_for_client``, ``finish``, ``linger``, ``close``, ``url``) and runs the session, with its
server, MCAP file and GPS fixes, in a child process.  The estimates are gathered as columns
(their stamps; the bytes of their means and of their covariances' x-y blocks) and each
measurement's outcome as a record (:func:`~roboloc.view.sink.outcome_record`), in order;
the batch goes over a pipe every :data:`BATCH` items or :data:`PERIOD_S` of wall time, and the
child plays it, in order, into the same :class:`~roboloc.view.session.ViewSession` the run
would have used in its own process, the batch's poses and ellipses computed together
(:class:`~roboloc.view.sink.EstimateBatch`).
While no measurement or NIS channel has a listener (the child says so in a shared flag) the run
sends only how many outcomes each topic had of each status.

The run is held back only when the pipe is full (the child fell behind). Pacing (``--rate``)
stays with the run; warnings of the ``roboloc`` logger are handed over in order with the rest.
"""

from __future__ import annotations

import contextlib
import cProfile
import dataclasses
import logging
import multiprocessing
import os
import signal
import threading
import time
from collections.abc import Callable, Iterable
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
from roboloc.view.sink import (
    EstimateBatch,
    OutcomeRecord,
    ViewFrames,
    outcome_record,
    xy_block_of,
)

__all__ = ["BATCH", "PERIOD_S", "PROFILE_ENV", "ViewProcess"]

#: Items handed over at once (one pipe write, one pickle).
BATCH = 512
#: ... or after this much wall time, so a paced or slow run is shown as it goes.
PERIOD_S = 0.05
#: An environment variable: a file name for the view process's profile (cProfile, pstats).
PROFILE_ENV = "ROBOLOC_VIEW_PROFILE"
_ESTIMATE, _OUTCOME, _LOG = 0, 1, 2
_ERRORS: dict[str, type[RobolocError]] = {"ConfigError": ConfigError, "DataError": DataError}


class _ToList(logging.Handler):
    """The ``roboloc`` logger's records into the items handed over."""

    def __init__(self, items: ViewProcess) -> None:
        super().__init__(logging.INFO)
        self.items = items

    def emit(self, record: logging.LogRecord) -> None:
        self.items._log(record.levelname, record.getMessage(), record.name)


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
        #: set by the child: 1 while a measurement or NIS channel has a listener (or MCAP)
        self._wanted: Any = context.RawValue("b", 0)
        self._process = context.Process(
            target=_serve,
            args=(
                theirs,
                ours,
                self._wanted,
                frames,
                options,
                list(topics),
                fixes,
                list(static_transforms),
            ),
            name="roboloc-view",
            daemon=True,
        )
        self._process.start()
        theirs.close()
        self.url: str | None = self._reply("ready")
        self._wants_outcomes = bool(self._wanted.value)
        # the batch being gathered: what each item is, in order, and the items by kind
        self._kinds = bytearray()
        self._stamps: list[float] = []
        self._states: list[bytes] = []
        self._covariances: list[bytes] = []
        self._outcomes: list[OutcomeRecord] = []
        self._logs: list[tuple[str, str, str]] = []
        self._tally: dict[tuple[str, str], int] = {}
        self._last = time.monotonic()
        self._layout: StateLayout | None = None
        self._xy_block: Callable[[np.ndarray], np.ndarray] = np.asarray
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

    def _log(self, level: str, text: str, name: str) -> None:
        self._kinds.append(_LOG)
        self._logs.append((level, text, name))

    def _send(self) -> None:
        """Hand the batch over (one pickle: the kinds as bytes, the estimates' means and
        covariances' x-y blocks as two byte strings, the outcome records, the warnings, and
        the tally of the outcomes not shown) and read whether the child wants the outcomes now."""
        self._last = time.monotonic()
        if self._kinds or self._tally:
            message = (
                "items",
                bytes(self._kinds),
                self._layout,
                self._stamps,
                b"".join(self._states),
                b"".join(self._covariances),
                self._outcomes,
                self._logs,
                self._tally,
            )
            self._kinds = bytearray()
            self._stamps, self._states, self._covariances = [], [], []
            self._outcomes, self._logs, self._tally = [], [], {}
            self._request(*message)
        self._wants_outcomes = bool(self._wanted.value)

    # -- the runner's callbacks -------------------------------------------------------------
    def wait_for_client(self) -> bool:
        """Wait up to ``options.wait_s`` for a viewer to subscribe; whether one did."""
        if self.url is None:
            return False
        self._request("wait")
        waited = bool(self._reply("waited"))
        self._wants_outcomes = bool(self._wanted.value)
        return waited

    def estimate(self, estimate: Gaussian) -> None:
        if self._pacer is not None:
            self._pacer(estimate.stamp)
        if estimate.layout is not self._layout:
            if self._stamps:
                self._send()  # one layout per batch
            self._layout = estimate.layout
            self._xy_block = xy_block_of(estimate.layout)
        self._kinds.append(_ESTIMATE)
        self._stamps.append(estimate.stamp)
        self._states.append(estimate.x.tobytes())
        self._covariances.append(self._xy_block(estimate.P).tobytes())
        if len(self._kinds) >= BATCH or time.monotonic() - self._last >= PERIOD_S:
            self._send()

    def outcome(self, measurement: AnyMeasurement, outcome: Outcome) -> None:
        """A measurement's outcome: its record when the child wants them (a listener on a
        measurement or NIS channel, or an MCAP file), else only its count (for the counts)."""
        if self._wants_outcomes:
            self._kinds.append(_OUTCOME)
            self._outcomes.append(outcome_record(measurement, outcome))
            if len(self._kinds) >= BATCH:
                self._send()
        else:
            key = (measurement.topic, outcome.status)
            tally = self._tally
            tally[key] = tally.get(key, 0) + 1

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
    wanted: Any,
    frames: ViewFrames,
    options: ViewOptions,
    topics: list[str],
    fixes: str | os.PathLike[str] | None,
    statics: list[tuple[str, str, Transform]],
) -> None:
    """The child: a session fed from ``conn`` until told to close (or the run goes away);
    profiled into the file :data:`PROFILE_ENV` names, when it is set."""
    runs_end.close()  # a forked child holds it too: the run's end, so its exit reads as EOF
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the run's to handle
    arguments = (conn, wanted, frames, options, topics, fixes, statics)
    target = os.environ.get(PROFILE_ENV)
    if not target:
        _serve_session(*arguments)
        return
    profile = cProfile.Profile()
    try:
        profile.runcall(_serve_session, *arguments)
    finally:
        profile.dump_stats(target)


def _serve_session(
    conn: Connection,
    wanted: Any,
    frames: ViewFrames,
    options: ViewOptions,
    topics: list[str],
    fixes: str | os.PathLike[str] | None,
    statics: list[tuple[str, str, Transform]],
) -> None:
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
        wanted.value = session.view.wants_outcomes()
        conn.send(("ready", session.url))
        _play(conn, session, wanted, options.linger_s)


def _play(conn: Connection, session: ViewSession, wanted: Any, linger_s: float | None) -> None:
    view = session.view
    while True:
        try:
            message = conn.recv()
        except (EOFError, OSError):
            return
        kind = message[0]
        if kind == "items":
            _play_items(session, *message[1:])
            wanted.value = view.wants_outcomes()
        elif kind == "wait":
            waited = session.wait_for_client()
            wanted.value = view.wants_outcomes()
            conn.send(("waited", waited))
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


def _play_items(
    session: ViewSession,
    kinds: bytes,
    layout: StateLayout | None,
    stamps: list[float],
    states: bytes,
    covariances: bytes,
    outcomes: list[OutcomeRecord],
    logs: list[tuple[str, str, str]],
    tally: dict[tuple[str, str], int],
) -> None:
    """One batch of the run's items into the session, in the run's order."""
    view = session.view
    if tally:
        view.tally(tally)
    batch = None
    if stamps:
        if layout is None:
            raise DataError("An estimate came before its state layout.")
        count, size = len(stamps), layout.size
        batch = EstimateBatch(
            stamps,
            np.frombuffer(states, dtype=np.float64).reshape(count, size),
            np.frombuffer(covariances, dtype=np.float64).reshape(count, 2, 2),
            layout,
        )
    estimates = measured = logged = 0
    for kind in kinds:
        if kind == _ESTIMATE and batch is not None:
            session.estimate_of(batch, estimates)
            estimates += 1
        elif kind == _OUTCOME:
            view.measured(outcomes[measured])
            measured += 1
        elif kind == _LOG:
            level, text, name = logs[logged]
            view.log(level, text, name=name)
            logged += 1
