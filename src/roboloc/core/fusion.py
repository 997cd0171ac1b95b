"""The time-ordered fusion loop: a measurement queue, timer ticks, history and replay.

This is the timer logic of robot_localization's node, independent of where time comes from (a
log's clock offline, the ROS clock live):

* measurements wait in a queue ordered by stamp; each :meth:`FusionLoop.update` (a timer tick at
  ``frequency`` Hz) fuses every queued measurement stamped at or before the tick, in stamp order;
* with no measurement for ``sensor_timeout`` seconds the state is predicted to the tick;
  ``predict_to_current_time`` predicts to every tick;
* a measurement older than the last fused one is *lagged*.  Within the replay window
  (``history_length`` with ``smooth_lagged_data``, else ``reorder_window``) the filter is put
  back to its state before the measurement and everything after it is fused again in order (the
  result equals in-order fusion).  An older one is dropped and counted, or, with
  ``late_without_prediction`` (the peer's behaviour when it does not smooth), corrected into the
  current state without predicting, and counted.

With a control input on the filter (``use_control``), a replay re-fuses each measurement with
the command it was first fused with (kept in its snapshot); the lagged one takes the command of
the state it is fused into, and the newest command is back in force when the replay is done.

A live node needs a small ``reorder_window`` even without smoothing: its topics arrive with
different transport delays, so messages come slightly out of stamp order; a log replayed offline
is already in order.
"""

from __future__ import annotations

import heapq
import itertools
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

from roboloc.core.control import ControlCommand
from roboloc.core.filter_base import FilterSnapshot, KalmanFilter
from roboloc.core.measurement import Measurement, Outcome
from roboloc.core.models import ModelMeasurement
from roboloc.core.state import Gaussian
from roboloc.core.strapdown import ImuSample

__all__ = ["AnyMeasurement", "FusionLoop", "FusionSettings", "FusionStats", "OutcomeCallback"]

#: what the loop queues: measurements, and the samples of an IMU that drives the prediction
AnyMeasurement = Measurement | ModelMeasurement | ImuSample
OutcomeCallback = Callable[[AnyMeasurement, Outcome], None]


@dataclass(frozen=True)
class FusionSettings:
    """Timer and history settings (seconds, Hz)."""

    frequency: float = 30.0
    sensor_timeout: float = 1.0 / 30.0
    smooth_lagged_data: bool = False
    history_length: float = 0.0
    predict_to_current_time: bool = False
    reorder_window: float = 0.0
    late_without_prediction: bool = False

    @property
    def replay_window(self) -> float:
        """How far back a lagged measurement is replayed in order (0: never)."""
        return self.history_length if self.smooth_lagged_data else self.reorder_window


@dataclass
class FusionStats:
    """Counts of what the loop did, besides the per-measurement outcomes."""

    processed: int = 0
    lagged_replayed: int = 0
    lagged_dropped: int = 0
    replays: int = 0
    timeout_predictions: int = 0
    late_corrected: int = 0


@dataclass
class _Entry:
    measurement: AnyMeasurement
    after: FilterSnapshot


@dataclass(frozen=True)
class _Replay:
    """A measurement queued again by a replay, with the command it was first fused with."""

    command: ControlCommand | None


class FusionLoop:
    """Fuses queued measurements into ``filter`` in stamp order, tick by tick.

    ``on_outcome(measurement, outcome)`` is called once per measurement when it is first fused,
    rejected or dropped as lagged (``Outcome("lagged")``); replays do not call it again.
    """

    def __init__(
        self,
        filter: KalmanFilter,
        settings: FusionSettings,
        on_outcome: OutcomeCallback | None = None,
    ) -> None:
        self.filter = filter
        self.settings = settings
        self.stats = FusionStats()
        self._on_outcome = on_outcome
        # (stamp, sequence, measurement, replay): a replayed one (replay not None) was reported
        # when first fused
        self._queue: list[tuple[float, int, AnyMeasurement, _Replay | None]] = []
        self._seq = itertools.count()
        self._history: deque[_Entry] = deque()
        self._base = filter.snapshot()
        self.last_update_time: float | None = None

    def __len__(self) -> int:
        return len(self._queue)

    def add(self, measurement: AnyMeasurement) -> None:
        """Queue a measurement; it is fused at the first tick at or after its stamp."""
        heapq.heappush(self._queue, (measurement.stamp, next(self._seq), measurement, None))

    def reset(self) -> None:
        """Empty the queue and history and reset the filter (the peer's ``reset`` service)."""
        self._queue.clear()
        self._history.clear()
        self.filter.reset()
        self._base = self.filter.snapshot()
        self.last_update_time = None

    def update(self, now: float) -> Gaussian | None:
        """One timer tick at time ``now``; returns the estimate if the filter is initialised."""
        predict_now = self.settings.predict_to_current_time
        if self._queue and self._queue[0][0] <= now:
            self._integrate(now)
            self.last_update_time = now
        elif self.filter.initialized:
            last = self.last_update_time if self.last_update_time is not None else now
            if now - last >= self.settings.sensor_timeout:
                predict_now = True
                self.stats.timeout_predictions += 1
        if self.filter.initialized and predict_now:
            self.filter.predict_to(now)
        if self.last_update_time is None:
            self.last_update_time = now
        return self.filter.estimate() if self.filter.initialized else None

    def drain(self) -> Gaussian | None:
        """Fuse everything still queued, whatever its stamp (end of a log)."""
        if self._queue:
            self._integrate(max(item[0] for item in self._queue))
        return self.filter.estimate() if self.filter.initialized else None

    # -- internals --------------------------------------------------------------------------------
    def _integrate(self, now: float) -> None:
        keep_history = self.settings.replay_window > 0.0 or self.settings.smooth_lagged_data
        report = self._on_outcome
        control = self.filter.control
        live = None if control is None else control.command
        while self._queue and self._queue[0][0] <= now:
            stamp, _, measurement, replay = heapq.heappop(self._queue)
            replayed = replay is not None
            if control is not None:
                control.command = live if replay is None else replay.command
            if self.filter.initialized and stamp < self.filter.last_measurement_time:
                if not (keep_history and self._revert_to(stamp)):
                    if self.settings.late_without_prediction:
                        outcome = self.filter.process(measurement)  # correct only: it is older
                        self.stats.processed += 1
                        self.stats.late_corrected += 1
                        if report is not None and not replayed:
                            report(measurement, outcome)
                        continue
                    self.stats.lagged_dropped += 1
                    if report is not None:
                        report(measurement, Outcome("lagged"))
                    continue
                self.stats.lagged_replayed += 1
            outcome = self.filter.process(measurement)
            self.stats.processed += 1
            if report is not None and not replayed:
                report(measurement, outcome)
            if keep_history:
                self._history.append(_Entry(measurement, self.filter.snapshot()))
        if control is not None:
            control.command = live
        if keep_history:
            self._trim_history()

    def _revert_to(self, stamp: float) -> bool:
        """Put the filter back to its state before ``stamp``; re-queue what came after."""
        if stamp < self._base.last_measurement_time and self._base.initialized:
            return False
        while self._history and self._history[-1].measurement.stamp > stamp:
            entry = self._history.pop()
            m = entry.measurement
            replay = _Replay(entry.after.control)
            heapq.heappush(self._queue, (m.stamp, next(self._seq), m, replay))
        snapshot = self._history[-1].after if self._history else self._base
        self.filter.restore(snapshot)
        self.stats.replays += 1
        return True

    def _trim_history(self) -> None:
        cutoff = self.filter.last_measurement_time - self.settings.replay_window
        while self._history and self._history[0].measurement.stamp < cutoff:
            self._base = self._history.popleft().after
