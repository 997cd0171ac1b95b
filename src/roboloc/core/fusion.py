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

Two protections live here (docs/reliability.md):

* *gate recovery*: a source (one part of one sensor, e.g. ``pose0_pose``) whose measurements the
  default gate (:attr:`~roboloc.core.measurement.Measurement.default_gate`) rejected
  ``gate_recovery_count`` times in a row is re-admitted: its measurements are fused without the
  gate until as many in a row fall inside it again, so a real jump (a robot carried away, a GPS
  re-acquired after a tunnel) is followed instead of being ignored for ever, while a single
  outlier is still rejected.  A configured threshold (the peer's ``*_rejection_threshold``) is
  never waived;
* *jump report*: a step (one tick's fused measurements) that moves the estimated position
  further than ``max_step_speed * (dt + 1 s)`` (``dt``: the time the step covers) is reported,
  naming the last measurement fused in it.

Both are told to ``on_event(measurement, kind, message)`` ("readmitted", "estimate jump") and
counted in :class:`FusionStats`.

Three more are opt-in (:mod:`roboloc.core.adaptive`, docs/adaptive.md): measurement-noise
scales per source (``adaptive_noise``), a process-noise scale (``adaptive_process_noise``) and
the divergence recovery (``divergence``: a source whose windowed squared distances fail a
chi-square test, or that the gate recovery re-admits, has the covariance of the states it
measures inflated; told as "divergence" and counted).  A replayed measurement does not teach
them twice.

With a control input on the filter (``use_control``), a replay re-fuses each measurement with
the command it was first fused with (kept in its snapshot); the lagged one takes the command of
the state it is fused into, and the newest command is back in force when the replay is done.

A live node needs a small ``reorder_window`` even without smoothing: its topics arrive with
different transport delays, so messages come slightly out of stamp order; a log replayed offline
is already in order.
"""

from __future__ import annotations

import dataclasses
import heapq
import itertools
import math
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

from roboloc.core.adaptive import Adaptation, AdaptiveNoise, DivergenceSettings, Recovery
from roboloc.core.control import ControlCommand
from roboloc.core.filter_base import FilterSnapshot, KalmanFilter
from roboloc.core.measurement import Measurement, Outcome
from roboloc.core.models import ModelMeasurement
from roboloc.core.state import Gaussian
from roboloc.core.strapdown import ImuSample

__all__ = [
    "AnyMeasurement",
    "EventCallback",
    "FusionLoop",
    "FusionSettings",
    "FusionStats",
    "OutcomeCallback",
    "jump_message",
    "readmitted_message",
]

#: what the loop queues: measurements, and the samples of an IMU that drives the prediction
AnyMeasurement = Measurement | ModelMeasurement | ImuSample
OutcomeCallback = Callable[[AnyMeasurement, Outcome], None]
#: ``on_event(measurement, kind, message)``: a protection acted on ``measurement``
EventCallback = Callable[[AnyMeasurement, str, str], None]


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
    #: default-gate rejections in a row after which a source is re-admitted (0: never)
    gate_recovery_count: int = 0
    #: the fastest plausible motion (m/s); a larger jump of the estimate is reported (inf: off)
    max_step_speed: float = math.inf
    #: ``(sensor name, estimator)``: the sensors whose measurement noise is scaled
    adaptive_noise: tuple[tuple[str, AdaptiveNoise], ...] = ()
    #: the process-noise scale's estimator (None: ``Q`` as configured)
    adaptive_process_noise: AdaptiveNoise | None = None
    #: the divergence monitor (None: off)
    divergence: DivergenceSettings | None = None
    #: the states measured as constants with every measurement (two_d_mode): not counted in
    #: the adaptive estimators' degrees of freedom, never inflated
    pinned_states: tuple[int, ...] = ()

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
    readmitted: int = 0
    estimate_jumps: int = 0
    divergences: int = 0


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
        on_event: EventCallback | None = None,
    ) -> None:
        self.filter = filter
        self.settings = settings
        self.stats = FusionStats()
        self._on_outcome = on_outcome
        self._on_event = on_event
        self._recovery = _GateRecovery(settings.gate_recovery_count)
        adaptation = Adaptation(
            filter,
            noise=dict(settings.adaptive_noise),
            process=settings.adaptive_process_noise,
            divergence=settings.divergence,
            pinned=settings.pinned_states,
        )
        #: the noise scales and the divergence monitor (None when none is configured)
        self.adaptation = adaptation if adaptation.active else None
        position = [filter.layout.find(name) for name in ("x", "y", "z")]
        self._position = tuple(i for i in position if i >= 0)
        self._jump_check = math.isfinite(settings.max_step_speed) and bool(self._position)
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
        self._recovery.reset()
        if self.adaptation is not None:
            self.adaptation.reset()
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
        # the jump report compares the position before and after the step (once per tick)
        watch = self._jump_check and self.filter.initialized
        before = self._positions() if watch else []
        t0 = self.filter.last_measurement_time
        last: AnyMeasurement | None = None
        while self._queue and self._queue[0][0] <= now:
            stamp, _, measurement, replay = heapq.heappop(self._queue)
            replayed = replay is not None
            if control is not None:
                control.command = live if replay is None else replay.command
            if self.filter.initialized and stamp < self.filter.last_measurement_time:
                if not (keep_history and self._revert_to(stamp)):
                    if self.settings.late_without_prediction:
                        outcome = self._process(measurement, replayed)  # correct only: older
                        if outcome.status == "fused":
                            last = measurement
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
            outcome = self._process(measurement, replayed)
            if outcome.status == "fused":
                last = measurement
            self.stats.processed += 1
            if report is not None and not replayed:
                report(measurement, outcome)
            if keep_history:
                self._history.append(_Entry(measurement, self.filter.snapshot()))
        if control is not None:
            control.command = live
        if watch and last is not None:
            self._check_jump(before, t0, last)
        if keep_history:
            self._trim_history()

    def _process(self, measurement: AnyMeasurement, replayed: bool = False) -> Outcome:
        """The filter's ``process``, through the gate recovery, the adaptive noise and the
        divergence recovery (which a replayed measurement does not teach again)."""
        recovery = self._recovery
        gated: Measurement | None = None
        if recovery.active and isinstance(measurement, Measurement) and measurement.default_gate:
            gated = measurement
        fused = measurement
        if gated is not None and gated.source in recovery.open:
            fused = dataclasses.replace(gated, threshold=math.inf)
        adaptation = self.adaptation
        if adaptation is not None:
            fused = adaptation.prepare(fused)
        outcome = self.filter.process(fused)
        readmitted = False
        if gated is not None and recovery.record(gated, outcome):
            readmitted = True
            self.stats.readmitted += 1
            if self._on_event is not None:
                self._on_event(
                    measurement,
                    "readmitted",
                    readmitted_message(measurement.source, recovery.count),
                )
        if adaptation is not None and not replayed and self.filter.initialized:
            done = adaptation.learn(measurement, outcome, readmitted)
            if done is not None:
                self._report_recovery(measurement, done)
        return outcome

    def _report_recovery(self, measurement: AnyMeasurement, done: Recovery) -> None:
        self.stats.divergences += 1
        if self._on_event is None:
            return
        names = self.filter.layout.names
        why = (
            "re-admitted by the gate recovery"
            if done.readmitted
            else "its windowed squared distances failed the chi-square test"
        )
        self._on_event(
            measurement,
            "divergence",
            f"{done.source} inconsistent with the estimate at {measurement.stamp:.3f} s ({why}): "
            f"the covariance of {', '.join(names[i] for i in done.states)} inflated "
            f"{done.factor:.3g}x",
        )

    def _positions(self) -> list[float]:
        item = self.filter.x.item
        return [item(i) for i in self._position]

    def _check_jump(self, before: list[float], t0: float, last: AnyMeasurement) -> None:
        """Report a move of the position since ``before`` (the state at ``t0``) beyond any
        plausible motion; ``last`` is the last measurement fused in the step."""
        filt = self.filter
        moved2 = 0.0
        for b, a in zip(before, self._positions(), strict=True):
            moved2 += (a - b) * (a - b)
        limit = self.settings.max_step_speed * (max(filt.last_measurement_time - t0, 0.0) + 1.0)
        if moved2 > limit * limit:
            self.stats.estimate_jumps += 1
            if self._on_event is not None:
                self._on_event(
                    last, "estimate jump", jump_message(last.source, last.stamp, moved2, limit)
                )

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


def readmitted_message(source: str, count: int) -> str:
    """The warning of a source the gate recovery re-admits after ``count`` rejections."""
    return (
        f"{source} re-admitted after {count} rejections in a row by the default gate (fused "
        "without it until as many in a row fall inside it)"
    )


def jump_message(source: str, stamp: float, moved2: float, limit: float) -> str:
    """The warning of a step that moved the estimate by ``sqrt(moved2)`` m, beyond ``limit``;
    ``source`` at ``stamp`` was the last measurement fused in it."""
    return (
        f"{source} at {stamp:.3f} s moved the estimate by {math.sqrt(moved2):.6g} m in one "
        f"step, more than any plausible motion ({limit:g} m)"
    )


class _GateRecovery:
    """Which sources the default gate has rejected ``count`` times in a row (0: never
    re-admit): those are fused without the gate until ``count`` measurements in a row fall
    inside it again (one alone may be a swing of the state on its way to the new position)."""

    def __init__(self, count: int) -> None:
        self.count = count
        self.active = count > 0
        self._rejected: dict[str, int] = {}
        self._inside: dict[str, int] = {}
        #: the sources fused without their default gate
        self.open: set[str] = set()

    def reset(self) -> None:
        self._rejected.clear()
        self._inside.clear()
        self.open.clear()

    def record(self, measurement: Measurement, outcome: Outcome) -> bool:
        """Note what the filter did with a default-gated measurement; True when its source is
        re-admitted by it."""
        source = measurement.source
        if source in self.open:
            limit = measurement.threshold
            inside = self._inside.get(source, 0) + 1 if outcome.nis < limit * limit else 0
            self._inside[source] = inside
            if inside >= self.count:  # as many in a row inside the gate: close it again
                self.open.discard(source)
                self._rejected[source] = 0
                self._inside[source] = 0
            return False
        if outcome.status == "rejected":
            n = self._rejected.get(source, 0) + 1
            self._rejected[source] = n
            if n >= self.count:
                self.open.add(source)
                return True
        elif outcome.status == "fused":
            self._rejected[source] = 0
        return False
