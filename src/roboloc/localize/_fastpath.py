"""The offline runner's fast path: the fusion loop compiled, fed block by block.

:func:`fast_path_problem` says whether a run can take it; :class:`FastRun` plays the log through
:func:`~roboloc.localize.runner.replay_log` as the per-message path does, but a message is only
checked here (its shapes, stamp, type and frames: nothing that reads the filter) and turned into
a row of arrays; the timer ticks become rows too.  Every :data:`BLOCK` rows go to
:func:`roboloc.core._fusion_kernels.run_events`, which prepares each message's parts from the
state of that moment and runs the ticks; what it reports (drops, rejections, events, estimates)
is then counted and passed on here in order, through the Localizer's own counting.

It takes the EKF over the peer's 15 variables with odometry, IMU and twist sensors (their twist,
orientation, angular velocity and acceleration parts), without what needs the Python loop: a
pose part, ``_relative`` or ``_differential``, covariance scales, bias or scale states, the
gravity direction, zero-velocity updates, the non-holonomic constraint, the control input, the
IMU-driven model, adaptive noise or divergence recovery, lagged-data replay (history or a
reorder window), an ``on_outcome`` callback or a step recorder.  The live nodes never take it.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import TYPE_CHECKING, cast

import numpy as np
import numpy.typing as npt

from roboloc.core import _fusion_kernels as _fk
from roboloc.core.ekf import Ekf
from roboloc.core.fusion import jump_message, readmitted_message
from roboloc.core.layout import OMNI_3D
from roboloc.core.state import Gaussian
from roboloc.diagnostics import Diagnostics
from roboloc.peer import PEER_POSE
from roboloc.sensing.kinds import DIRECT_RECORD_TYPES, MODEL_RECORD_TYPES
from roboloc.sensing.messages import ImuMsg, OdometryMsg, SensorMsg, TwistMsg
from roboloc.sensing.record_shapes import MALFORMED, record_problem
from roboloc.sensing.sensors import FAST_PARTS

__all__ = ["BLOCK", "ENABLED", "FastRun", "fast_path_problem"]

FloatArray = npt.NDArray[np.float64]

#: rows (messages and ticks) per call of the compiled loop
BLOCK = 2048
#: the fast path is taken when a run allows it (tests switch it off to compare both paths)
ENABLED = True
_WIDTH = 54  # the widest row: a twist's frame (12), its values (6) and covariance (36)
_STATUS_OF_EVENT = {
    _fk.EV_REJECTED: "rejected",
    _fk.EV_FAILED: "failed",
    _fk.EV_ROLLED_BACK: "rolled back",
    _fk.EV_LAGGED: "lagged",
}

if TYPE_CHECKING:
    from roboloc.localize.runner import Localizer


def fast_path_problem(localizer: Localizer, *, plain: bool) -> str | None:
    """Why a run of ``localizer`` cannot take the fast path (None: it can); ``plain``: the run
    has neither an ``on_outcome`` callback nor a step recorder."""
    config = localizer.config
    settings = localizer.settings
    if not ENABLED:
        return "switched off"
    if not plain:
        return "an outcome callback or a step recorder"
    if type(localizer.filter) is not Ekf or config.layout != OMNI_3D or config.bias_states:
        return "not the EKF over the peer's 15 variables"
    if localizer.filter.control is not None or localizer.nonholonomic is not None:
        return "a control input or the non-holonomic constraint"
    if localizer.imu_input is not None or config.zero_velocity is not None:
        return "the IMU-driven model or zero-velocity updates"
    if settings.replay_window > 0.0 or settings.smooth_lagged_data:
        return "lagged-data replay"
    if settings.adaptive_noise or settings.adaptive_process_noise or settings.divergence:
        return "adaptive noise or divergence recovery"
    for s in config.sensors:
        if s.kind not in ("odom", "imu", "twist"):
            return f"the {s.kind} sensor {s.name}"
        if s.differential or s.relative or s.covariance_scale != 1.0 or s.gravity is not None:
            return f"{s.name}: differential, relative, a covariance scale or gravity"
        if s.yaw_rate_bias_state or s.scale_state or s.gyro_bias_states or s.accel_bias_states:
            return f"{s.name}: bias or scale states"
        if s.kind == "odom" and any(s.update_vector[PEER_POSE]):
            return f"{s.name}: a pose part"
    return None


class FastRun:
    """One offline run's fast path over ``localizer`` (see the module's docstring): give
    :meth:`tick` the timer ticks and :meth:`handle` the messages in log order, then
    :meth:`finish`."""

    def __init__(self, localizer: Localizer) -> None:
        self.localizer = localizer
        pipeline = localizer.pipeline
        self._tables = pipeline.fast_tables()
        self._topic_id = {t: i for i, t in enumerate(localizer.topics)}
        self._topics = list(self._topic_id)
        self._sources = [
            f"{s.name}_{part}" for s in localizer.config.sensors for part in FAST_PARTS
        ]
        filt = cast(Ekf, localizer.filter)  # fast_path_problem took nothing else
        self._filter = filt
        # the predict and correct kernels' workspaces (J zero outside its pattern)
        square = [np.zeros((15, 15)) for _ in range(7)]
        self._ws = (
            square[0],
            square[1],
            np.zeros(15, dtype=np.int64),
            *square[2:7],
            np.zeros(15),
            np.zeros(1),
        )
        settings = localizer.settings
        config = localizer.config

        self._cfg = np.array(
            [
                settings.sensor_timeout,
                1.0 if settings.predict_to_current_time else 0.0,
                1.0 if settings.late_without_prediction else 0.0,
                float(settings.gate_recovery_count),
                settings.max_step_speed,  # inf: no jump check (the peer's layout has x, y, z)
                config.gravitational_acceleration,
                self._tables.forced_variance,
                self._tables.min_variance,
                1.0 if self._tables.limited else 0.0,
            ]
        )
        self._scal = np.array(
            [0.0, filt.last_measurement_time, math.nan, 0.0, localizer._last_estimate_stamp]
        )
        self._ev_int = np.zeros((BLOCK, 4), dtype=np.int64)
        self._ev_time = np.zeros(BLOCK)
        self._ev_data = np.zeros((BLOCK, _WIDTH))
        self._n = 0
        self._queue_f = np.zeros((256, 2))
        self._queue_i = np.zeros((256, 4), dtype=np.int64)
        self._queue_packed = np.zeros((256, _fk.PACKED_WIDTH))
        self._queue_n = np.zeros(1, dtype=np.int64)
        self._recovery = np.zeros((len(self._sources), 3), dtype=np.int64)
        self._stats = np.zeros(6, dtype=np.int64)
        self._topic_counts = np.zeros((len(self._topics), 2), dtype=np.int64)
        self._out_n = np.zeros(3, dtype=np.int64)
        self._out_ev = np.zeros((0, 4), dtype=np.int64)
        self._out_f = np.zeros((0, 3))
        self._out_packed = np.zeros((0, _fk.PACKED_WIDTH))
        self._est_x = np.zeros((BLOCK, 15))
        self._est_P = np.zeros((BLOCK, 15, 15))
        self._est_t = np.zeros(BLOCK)

    # -- input ----------------------------------------------------------------------------------
    def tick(self, now: float) -> None:
        """A timer tick at ``now`` (what :meth:`Localizer.tick` does, in the next block)."""
        n = self._n
        self._ev_int[n, 0] = _fk.TICK
        self._ev_time[n] = now
        self._next()

    def handle(self, topic: str, record: object) -> None:
        """:meth:`Localizer.handle` up to the kernels: the checks that read no state here, the
        message's parts as rows of the next block."""
        localizer = self.localizer
        problem = record_problem(record)
        if problem is not None:
            localizer.count_dropped(topic, MALFORMED, f"{type(record).__name__}: {problem}")
            return
        diagnostics: Diagnostics = localizer.diagnostics
        diagnostics.stats(topic).read += 1
        if isinstance(record, MODEL_RECORD_TYPES):
            localizer.pipeline.convert_model(topic, record)  # no model sensor here: drops it
            return
        if not isinstance(record, DIRECT_RECORD_TYPES):
            diagnostics.drop(topic, "unsupported type", f"{type(record).__name__} messages")
            return
        msg: SensorMsg = record  # type: ignore[assignment]
        parts = localizer.pipeline.fast_parts(topic, msg)
        topic_id = self._topic_id[topic]
        stamp = msg.stamp_ns * 1e-9
        for is_imu, sensor, base_from_sensor, flags in parts:
            n = self._n
            row = self._ev_data[n]
            ints = self._ev_int[n]
            ints[1] = sensor
            ints[2] = topic_id
            ints[3] = flags
            self._ev_time[n] = stamp
            row[0:9] = base_from_sensor.rotation.ravel()
            row[9:12] = base_from_sensor.translation
            if is_imu and isinstance(msg, ImuMsg):
                ints[0] = _fk.IMU
                row[12:16] = msg.q_xyzw
                row[16:25] = msg.orientation_covariance.ravel()
                row[25:28] = msg.angular_velocity
                row[28:37] = msg.angular_velocity_covariance.ravel()
                row[37:40] = msg.linear_acceleration
                row[40:49] = msg.linear_acceleration_covariance.ravel()
            elif isinstance(msg, OdometryMsg | TwistMsg):
                ints[0] = _fk.TWIST
                twist = msg.twist
                row[12:15] = twist.linear
                row[15:18] = twist.angular
                row[18:54] = twist.covariance.ravel()
            self._next()

    def _next(self) -> None:
        self._n += 1
        if self._n == BLOCK:
            self._run(drain=False)

    # -- the compiled loop and what it reports --------------------------------------------------
    def _ensure(self, n_events: int) -> None:
        """Room in the queue and the output tables for a block of ``n_events`` rows."""
        queued = int(self._queue_n[0])
        need = queued + 3 * n_events + 1
        if need > self._queue_f.shape[0]:
            size = max(need, 2 * self._queue_f.shape[0])
            for name in ("_queue_f", "_queue_i", "_queue_packed"):
                old = getattr(self, name)
                new = np.zeros((size, *old.shape[1:]), dtype=old.dtype)
                new[: old.shape[0]] = old
                setattr(self, name, new)
        events = 9 * n_events + 2 * queued + 16
        if events > self._out_ev.shape[0]:
            self._out_ev = np.zeros((events, 4), dtype=np.int64)
            self._out_f = np.zeros((events, 3))
        if 3 * n_events + 1 > self._out_packed.shape[0]:
            self._out_packed = np.zeros((3 * n_events + 1, _fk.PACKED_WIDTH))

    def _run(self, *, drain: bool) -> None:
        n = self._n
        self._ensure(n)
        filt = self._filter
        self._scal[_fk.S_INITIALIZED] = 1.0 if filt.initialized else 0.0
        self._scal[_fk.S_LAST_TIME] = filt.last_measurement_time
        self._out_n[:] = 0
        tables = self._tables
        _fk.run_events(
            self._ev_int,
            self._ev_time,
            self._ev_data,
            n,
            drain,
            tables.update_vectors,
            tables.gates,
            tables.default_gates,
            filt.x,
            filt.P,
            filt.Q,
            bool(filt.dynamic_process_noise),
            self._ws,
            self._cfg,
            tables.forced,
            tables.state_at,
            tables.limits,
            self._scal,
            self._queue_f,
            self._queue_i,
            self._queue_packed,
            self._queue_n,
            self._recovery,
            self._stats,
            self._topic_counts,
            self._out_ev,
            self._out_f,
            self._out_packed,
            self._out_n,
            self._est_x,
            self._est_P,
            self._est_t,
        )
        self._n = 0
        filt.initialized = self._scal[_fk.S_INITIALIZED] != 0.0
        filt.last_measurement_time = float(self._scal[_fk.S_LAST_TIME])
        self._report()

    def _report(self) -> None:
        localizer = self.localizer
        pipeline = localizer.pipeline
        out_ev, out_f = self._out_ev, self._out_f
        gate_count = localizer.settings.gate_recovery_count
        for k in range(int(self._out_n[0])):
            kind, source, topic_id, code = (int(v) for v in out_ev[k])
            topic = self._topics[topic_id]
            if kind == _fk.EV_PART_CODE:
                pipeline.fast_drop(topic, source, code, None)
            elif kind == _fk.EV_IMPLAUSIBLE:
                pipeline.fast_drop(topic, source, 0, self._out_packed[code])
            elif kind == _fk.EV_READMITTED:
                message = readmitted_message(self._sources[source], gate_count)
                localizer._event_on(topic, "readmitted", message)
            elif kind == _fk.EV_JUMP:
                f = out_f[k]
                message = jump_message(self._sources[source], float(f[0]), float(f[1]), float(f[2]))
                localizer._event_on(topic, "estimate jump", message)
            else:
                f = out_f[k]
                localizer._count_outcome(
                    topic,
                    self._sources[source],
                    _STATUS_OF_EVENT[kind],
                    nis=float(f[0]),
                    threshold=float(f[1]),
                    stamp=float(f[0]),
                )
        layout = self._filter.layout
        emit = localizer._emit
        for k in range(int(self._out_n[2])):
            emit(
                Gaussian(
                    float(self._est_t[k]), self._est_x[k].copy(), self._est_P[k].copy(), layout
                )
            )

    def finish(self) -> None:
        """Run what is left, fuse everything still queued and hand the counts over: then
        :meth:`Localizer.finish` takes the final estimate as after the per-message path."""
        self._run(drain=True)
        localizer = self.localizer
        stats = localizer.loop.stats
        s = self._stats
        stats.processed += int(s[_fk.ST_PROCESSED])
        stats.late_corrected += int(s[_fk.ST_LATE_CORRECTED])
        stats.lagged_dropped += int(s[_fk.ST_LAGGED_DROPPED])
        stats.timeout_predictions += int(s[_fk.ST_TIMEOUT_PREDICTIONS])
        stats.readmitted += int(s[_fk.ST_READMITTED])
        stats.estimate_jumps += int(s[_fk.ST_ESTIMATE_JUMPS])
        if not math.isnan(self._scal[_fk.S_LAST_UPDATE]):
            localizer.loop.last_update_time = float(self._scal[_fk.S_LAST_UPDATE])
        for topic_id, topic in enumerate(self._topics):
            counts = self._topic_counts[topic_id]
            if counts[0] or counts[1]:
                topic_stats = localizer.diagnostics.stats(topic)
                topic_stats.measurements += int(counts[0])
                topic_stats.fused += int(counts[1])


def run_ticks(
    period: float, localizer: Localizer, tick: Callable[[float], object]
) -> Callable[[float, bool], None]:
    """The ``advance`` of :func:`~roboloc.localize.runner.replay_log`: the timer ticks due when
    the data clock moves to ``clock``, each given to ``tick``."""
    from roboloc.localize.runner import bounded_ticks

    next_tick = math.inf

    def advance(clock: float, first: bool) -> None:
        nonlocal next_tick
        if first:
            next_tick = clock
        next_tick, skipped = bounded_ticks(next_tick, clock, period)
        if skipped:
            localizer.skip_ticks(skipped, clock)
        while next_tick <= clock:
            tick(next_tick)
            next_tick += period

    return advance
