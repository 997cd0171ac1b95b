"""The fusion loop compiled: sensor conversion, queue, timer ticks and EKF steps in one call.

The offline runner's fast path (:mod:`roboloc.localize._fastpath`) hands over a block of
events in log order: timer ticks and messages already checked in Python (stamps, frames, record
shapes: nothing there reads the filter).  :func:`run_events` does, per event, what
:class:`~roboloc.core.fusion.FusionLoop` and :class:`~roboloc.sensing.sensors.SensorPipeline`
do for the peer's 15 variables with the EKF: a message's parts are prepared with the same
kernels (:func:`~roboloc.core._prep_kernels.imu_parts`, ``twist_part``, ``compact``) from the
state of that moment, checked against the plausibility limits, given their gate and queued; a
tick fuses every queued measurement stamped at or before it in (stamp, arrival) order with the
same predict and correct kernels, with the late-measurement rule, the gate recovery, the
estimate-jump check and the sensor timeout of the Python loop.  What Python must report (drops,
rejections, events) is written to an event table in the order it happened; the estimates of the
ticks are written to arrays.  Nothing here allocates per measurement beyond the kernels' own
packed arrays.

Every state of the loop lives in arrays the caller owns, so a long log is fed block by block.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from roboloc.core._kernels import correct_inplace, predict_inplace
from roboloc.core._prep_kernels import OK, compact, first_beyond, imu_parts, twist_part

__all__ = [
    "EV_FAILED",
    "EV_IMPLAUSIBLE",
    "EV_JUMP",
    "EV_LAGGED",
    "EV_PART_CODE",
    "EV_READMITTED",
    "EV_REJECTED",
    "EV_ROLLED_BACK",
    "IMU",
    "PACKED_WIDTH",
    "ST_ESTIMATE_JUMPS",
    "ST_LAGGED_DROPPED",
    "ST_LATE_CORRECTED",
    "ST_PROCESSED",
    "ST_READMITTED",
    "ST_TIMEOUT_PREDICTIONS",
    "S_INITIALIZED",
    "S_LAST_EMITTED",
    "S_LAST_TIME",
    "S_LAST_UPDATE",
    "S_SEQ",
    "TICK",
    "TWIST",
    "run_events",
]

#: event kinds of the input
TICK = 0
IMU = 1
TWIST = 2

#: the widest packed measurement of the peer's 15 variables: [m, 15 indices, 15 z, 15x15 R]
PACKED_WIDTH = 1 + 2 * 15 + 15 * 15

#: kinds of the output event table (what Python reports)
EV_PART_CODE = 1  # a part failed a check; code: the kernel's code
EV_IMPLAUSIBLE = 2  # a part beyond a plausibility limit; its packed copy in out_packed
EV_REJECTED = 3  # f0: nis, f1: threshold
EV_FAILED = 4
EV_ROLLED_BACK = 5
EV_LAGGED = 6  # f0: stamp
EV_READMITTED = 7
EV_JUMP = 8  # f0: stamp of the last fused, f1: squared move, f2: limit

#: the scalars of the loop's state (``scal``)
S_INITIALIZED = 0
S_LAST_TIME = 1  # the filter's last measurement time
S_LAST_UPDATE = 2  # the loop's last update time (NaN: none yet)
S_SEQ = 3  # arrival counter of the queue
S_LAST_EMITTED = 4  # stamp of the last estimate written out

#: counters (``stats``), as in FusionStats
ST_PROCESSED = 0
ST_LATE_CORRECTED = 1
ST_LAGGED_DROPPED = 2
ST_TIMEOUT_PREDICTIONS = 3
ST_READMITTED = 4
ST_ESTIMATE_JUMPS = 5

#: settings (``cfg``)
_C_SENSOR_TIMEOUT = 0
_C_PREDICT_NOW = 1
_C_LATE_CORRECT = 2
_C_GATE_COUNT = 3
_C_MAX_STEP_SPEED = 4  # inf: no jump check
_C_GRAVITY = 5
_C_FORCED_VARIANCE = 6
_C_MIN_VARIANCE = 7
_C_LIMITED = 8

#: the gate part (0 pose, 1 twist, 2 linear acceleration) of each part of a sensor
_GATE_OF_PART = (0, 1, 2, 1)
_INITIALIZED = 10  # a status beside the kernel's: the measurement started the filter


@njit(cache=True, error_model="numpy")
def _emit_event(
    out_ev: np.ndarray,
    out_f: np.ndarray,
    out_n: np.ndarray,
    kind: int,
    source: int,
    topic: int,
    code: int,
    f0: float,
    f1: float,
    f2: float,
) -> None:  # pragma: no cover - compiled
    n = out_n[0]
    out_ev[n, 0] = kind
    out_ev[n, 1] = source
    out_ev[n, 2] = topic
    out_ev[n, 3] = code
    out_f[n, 0] = f0
    out_f[n, 1] = f1
    out_f[n, 2] = f2
    out_n[0] = n + 1


@njit(cache=True, error_model="numpy")
def _queue_part(
    packed: np.ndarray,
    stamp: float,
    source: int,
    topic: int,
    gate_row: np.ndarray,
    default_row: np.ndarray,
    limits: np.ndarray,
    out_packed: np.ndarray,
    loop: tuple,  # type: ignore[type-arg]
) -> None:  # pragma: no cover - compiled
    """A prepared part into the queue, or its drop as "implausible value"."""
    cfg, scal = loop[5], loop[6]
    queue_f, queue_i, queue_packed, queue_n = loop[7], loop[8], loop[9], loop[10]
    topic_counts = loop[13]
    out_ev, out_f, out_n = loop[14], loop[15], loop[16]
    m = int(packed[0])
    if m == 0:
        return
    width = packed.shape[0]
    if cfg[_C_LIMITED] != 0.0 and first_beyond(packed, limits) >= 0:
        k = out_n[1]
        out_packed[k, :width] = packed
        out_n[1] = k + 1
        _emit_event(out_ev, out_f, out_n, EV_IMPLAUSIBLE, source, topic, k, 0.0, 0.0, 0.0)
        return
    q = queue_n[0]
    queue_f[q, 0] = stamp
    queue_f[q, 1] = gate_row[m]
    queue_i[q, 0] = int(scal[S_SEQ])
    queue_i[q, 1] = source
    queue_i[q, 2] = topic
    queue_i[q, 3] = 1 if default_row[m] else 0
    queue_packed[q, :width] = packed
    scal[S_SEQ] += 1.0
    queue_n[0] = q + 1
    topic_counts[topic, 0] += 1


@njit(cache=True, error_model="numpy")
def _pop_first(
    queue_f: np.ndarray,
    queue_i: np.ndarray,
    queue_packed: np.ndarray,
    queue_n: np.ndarray,
    slot: np.ndarray,
    slot_packed: np.ndarray,
) -> None:  # pragma: no cover - compiled
    """The queued measurement first in (stamp, arrival) order into ``slot``/``slot_packed``,
    taken out of the queue (the last one fills its place)."""
    n = queue_n[0]
    best = 0
    for k in range(1, n):
        s = queue_f[k, 0]
        b = queue_f[best, 0]
        if s < b or (s == b and queue_i[k, 0] < queue_i[best, 0]):
            best = k
    slot[0] = queue_f[best, 0]
    slot[1] = queue_f[best, 1]
    slot[2] = queue_i[best, 1]
    slot[3] = queue_i[best, 2]
    slot[4] = queue_i[best, 3]
    m = int(queue_packed[best, 0])
    width = 1 + 2 * m + m * m
    slot_packed[:width] = queue_packed[best, :width]
    last = n - 1
    if best != last:
        queue_f[best, 0] = queue_f[last, 0]
        queue_f[best, 1] = queue_f[last, 1]
        for c in range(4):
            queue_i[best, c] = queue_i[last, c]
        m2 = int(queue_packed[last, 0])
        width2 = 1 + 2 * m2 + m2 * m2
        queue_packed[best, :width2] = queue_packed[last, :width2]
    queue_n[0] = last


@njit(cache=True, error_model="numpy")
def _first_stamp(queue_f: np.ndarray, queue_n: np.ndarray) -> float:  # pragma: no cover
    """The smallest queued stamp (inf: the queue is empty)."""
    best = math.inf
    for k in range(queue_n[0]):
        if queue_f[k, 0] < best:
            best = queue_f[k, 0]
    return best


@njit(cache=True, error_model="numpy")
def _initialize(
    x: np.ndarray, P: np.ndarray, packed: np.ndarray, stamp: float, scal: np.ndarray
) -> None:  # pragma: no cover - compiled
    """The filter's first measurement sets the measured variables and their covariance."""
    m = int(packed[0])
    for a in range(m):
        i = int(packed[1 + a])
        x[i] = packed[1 + m + a]
        for b in range(m):
            P[i, int(packed[1 + b])] = packed[1 + 2 * m + a * m + b]
    for i in range(3, 6):  # the peer's angles, wrapped as core.state.wrap_angle does
        x[i] = (x[i] + math.pi) % (2.0 * math.pi) - math.pi
    scal[S_INITIALIZED] = 1.0
    scal[S_LAST_TIME] = stamp


@njit(cache=True, error_model="numpy")
def _process(slot: np.ndarray, packed: np.ndarray, loop: tuple) -> int:  # type: ignore[type-arg]  # pragma: no cover
    """FusionLoop._process and the filter's process of one measurement: its status."""
    x, P, Q, dynamic, ws, cfg, scal = loop[0], loop[1], loop[2], loop[3], loop[4], loop[5], loop[6]
    recovery, stats = loop[11], loop[12]
    out_ev, out_f, out_n = loop[14], loop[15], loop[16]
    J, work, idx, Rw, L, rows, K, A, y, nis = ws
    stamp = slot[0]
    threshold = slot[1]
    source = int(slot[2])
    topic = int(slot[3])
    gate_count = int(cfg[_C_GATE_COUNT])
    gated = gate_count > 0 and slot[4] != 0.0
    if gated and recovery[source, 2] != 0:
        threshold = math.inf
    nis_value = math.nan
    if scal[S_INITIALIZED] == 0.0:
        _initialize(x, P, packed, stamp, scal)
        status = _INITIALIZED
    else:
        dt = stamp - scal[S_LAST_TIME]
        if dt > 0.0:
            predict_inplace(x, P, dt, Q, dynamic, J, work)
        status = correct_inplace(x, P, packed, threshold, idx, Rw, L, rows, K, A, y, nis)
        nis_value = nis[0]
        if dt >= 0.0:
            scal[S_LAST_TIME] = stamp
    if gated:  # _GateRecovery.record
        if recovery[source, 2] != 0:
            limit = slot[1]
            inside = recovery[source, 1] + 1 if nis_value < limit * limit else 0
            recovery[source, 1] = inside
            if inside >= gate_count:
                recovery[source, 2] = 0
                recovery[source, 0] = 0
                recovery[source, 1] = 0
        elif status == 1:  # rejected
            n = recovery[source, 0] + 1
            recovery[source, 0] = n
            if n >= gate_count:
                recovery[source, 2] = 1
                stats[ST_READMITTED] += 1
                _emit_event(out_ev, out_f, out_n, EV_READMITTED, source, topic, 0, stamp, 0.0, 0.0)
        elif status == 0:
            recovery[source, 0] = 0
    slot[5] = nis_value
    return status


@njit(cache=True, error_model="numpy")
def _report(
    status: int,
    slot: np.ndarray,
    topic_counts: np.ndarray,
    out_ev: np.ndarray,
    out_f: np.ndarray,
    out_n: np.ndarray,
) -> None:  # pragma: no cover - compiled
    """Localizer._count: a fused one counted here, anything else reported to Python."""
    source = int(slot[2])
    topic = int(slot[3])
    if status == 0 or status == _INITIALIZED:
        topic_counts[topic, 1] += 1
    elif status == 1:
        _emit_event(out_ev, out_f, out_n, EV_REJECTED, source, topic, 0, slot[5], slot[1], 0.0)
    elif status == 6:
        _emit_event(out_ev, out_f, out_n, EV_ROLLED_BACK, source, topic, 0, slot[0], 0.0, 0.0)
    else:
        _emit_event(out_ev, out_f, out_n, EV_FAILED, source, topic, status, slot[0], 0.0, 0.0)


@njit(cache=True, error_model="numpy")
def _integrate(now: float, loop: tuple) -> None:  # type: ignore[type-arg]  # pragma: no cover
    """FusionLoop._integrate without history: fuse every queued measurement up to ``now``.

    ``loop``: the state of the loop, as :func:`run_events` bundles it."""
    x, cfg, scal = loop[0], loop[5], loop[6]
    queue_f, queue_i, queue_packed, queue_n = loop[7], loop[8], loop[9], loop[10]
    stats, topic_counts = loop[12], loop[13]
    out_ev, out_f, out_n = loop[14], loop[15], loop[16]
    max_speed = cfg[_C_MAX_STEP_SPEED]
    watch = math.isfinite(max_speed) and scal[S_INITIALIZED] != 0.0
    b0 = x[0]
    b1 = x[1]
    b2 = x[2]
    t0 = scal[S_LAST_TIME]
    slot = np.empty(6)
    packed = np.empty(PACKED_WIDTH)
    last_source = -1
    last_topic = -1
    last_stamp = 0.0
    while queue_n[0] > 0 and _first_stamp(queue_f, queue_n) <= now:
        _pop_first(queue_f, queue_i, queue_packed, queue_n, slot, packed)
        stamp = slot[0]
        m = int(packed[0])
        view = packed[: 1 + 2 * m + m * m]
        late = scal[S_INITIALIZED] != 0.0 and stamp < scal[S_LAST_TIME]
        if late and cfg[_C_LATE_CORRECT] == 0.0:
            stats[ST_LAGGED_DROPPED] += 1
            _emit_event(
                out_ev, out_f, out_n, EV_LAGGED, int(slot[2]), int(slot[3]), 0, stamp, 0.0, 0.0
            )
            continue
        status = _process(slot, view, loop)  # a late one: corrected only (it is older)
        if status == 0:
            last_source = int(slot[2])
            last_topic = int(slot[3])
            last_stamp = stamp
        stats[ST_PROCESSED] += 1
        if late:
            stats[ST_LATE_CORRECTED] += 1
        _report(status, slot, topic_counts, out_ev, out_f, out_n)
    if watch and last_source >= 0:  # FusionLoop._check_jump
        moved2 = 0.0
        d = x[0] - b0
        moved2 += d * d
        d = x[1] - b1
        moved2 += d * d
        d = x[2] - b2
        moved2 += d * d
        limit = max_speed * (max(scal[S_LAST_TIME] - t0, 0.0) + 1.0)
        if moved2 > limit * limit:
            stats[ST_ESTIMATE_JUMPS] += 1
            _emit_event(
                out_ev, out_f, out_n, EV_JUMP, last_source, last_topic, 0, last_stamp, moved2, limit
            )


@njit(cache=True, error_model="numpy")
def run_events(
    ev_int: np.ndarray,
    ev_time: np.ndarray,
    ev_data: np.ndarray,
    n_events: int,
    drain: bool,
    uv: np.ndarray,
    gates: np.ndarray,
    defaults: np.ndarray,
    x: np.ndarray,
    P: np.ndarray,
    Q: np.ndarray,
    dynamic: bool,
    ws: tuple,  # type: ignore[type-arg]
    cfg: np.ndarray,
    forced: np.ndarray,
    state_at: np.ndarray,
    limits: np.ndarray,
    scal: np.ndarray,
    queue_f: np.ndarray,
    queue_i: np.ndarray,
    queue_packed: np.ndarray,
    queue_n: np.ndarray,
    recovery: np.ndarray,
    stats: np.ndarray,
    topic_counts: np.ndarray,
    out_ev: np.ndarray,
    out_f: np.ndarray,
    out_packed: np.ndarray,
    out_n: np.ndarray,
    est_x: np.ndarray,
    est_P: np.ndarray,
    est_t: np.ndarray,
) -> None:  # pragma: no cover - compiled
    """Run ``n_events`` events, then (``drain``) fuse everything still queued.

    ``ev_int[e]``: (kind, sensor, topic, flags) with flags, for an IMU, the bits of its wanted
    parts (1 orientation, 2 angular velocity, 4 acceleration) and its gravity mode times 8;
    ``ev_time[e]``: the tick's time or the message's stamp (seconds); ``ev_data[e]``: the
    message's arrays (see :mod:`roboloc.localize._fastpath`).  ``uv`` (S, 15): each sensor's
    update vector; ``gates``/``defaults`` (S, 3, 16): the threshold of each sensor's gate part
    by measurement size and whether it is the default gate.  ``out_n``: the numbers of output
    events, packed copies and estimates written.
    """
    z = np.zeros(15)
    Rm = np.zeros((15, 15))
    mask = np.zeros(15, dtype=np.bool_)
    codes = np.zeros(3, dtype=np.int64)
    wanted = np.zeros(3, dtype=np.bool_)
    R3 = np.empty((3, 3))
    r3 = np.empty(3)
    q4 = np.empty(4)
    c_or = np.empty((3, 3))
    w3 = np.empty(3)
    c_w = np.empty((3, 3))
    a3 = np.empty(3)
    c_a = np.empty((3, 3))
    lin = np.empty(3)
    cov6 = np.empty((6, 6))
    used6 = np.empty(6, dtype=np.bool_)
    gravity = cfg[_C_GRAVITY]
    forced_variance = cfg[_C_FORCED_VARIANCE]
    min_variance = cfg[_C_MIN_VARIANCE]
    loop = (x, P, Q, dynamic, ws, cfg, scal, queue_f, queue_i, queue_packed, queue_n, recovery,
            stats, topic_counts, out_ev, out_f, out_n)  # fmt: skip
    for e in range(n_events):
        kind = ev_int[e, 0]
        now = ev_time[e]
        if kind == TICK:  # FusionLoop.update
            predict_now = cfg[_C_PREDICT_NOW] != 0.0
            if queue_n[0] > 0 and _first_stamp(queue_f, queue_n) <= now:
                _integrate(now, loop)
                scal[S_LAST_UPDATE] = now
            elif scal[S_INITIALIZED] != 0.0:
                last = scal[S_LAST_UPDATE]
                if math.isnan(last):
                    last = now
                if now - last >= cfg[_C_SENSOR_TIMEOUT]:
                    predict_now = True
                    stats[ST_TIMEOUT_PREDICTIONS] += 1
            if scal[S_INITIALIZED] != 0.0 and predict_now:
                dt = now - scal[S_LAST_TIME]
                if dt > 0.0:
                    predict_inplace(x, P, dt, Q, dynamic, ws[0], ws[1])
                    scal[S_LAST_TIME] = now
            if math.isnan(scal[S_LAST_UPDATE]):
                scal[S_LAST_UPDATE] = now
            if scal[S_INITIALIZED] != 0.0 and scal[S_LAST_TIME] > scal[S_LAST_EMITTED]:
                k = out_n[2]
                est_x[k] = x
                est_P[k] = P
                est_t[k] = scal[S_LAST_TIME]
                scal[S_LAST_EMITTED] = scal[S_LAST_TIME]
                out_n[2] = k + 1
            continue
        sensor = ev_int[e, 1]
        topic = ev_int[e, 2]
        flags = ev_int[e, 3]
        row = ev_data[e]
        z[:] = 0.0
        Rm[:, :] = 0.0
        mask[:] = False
        if kind == IMU:
            for i in range(3):
                for j in range(3):
                    R3[i, j] = row[3 * i + j]
                    c_or[i, j] = row[16 + 3 * i + j]
                    c_w[i, j] = row[28 + 3 * i + j]
                    c_a[i, j] = row[40 + 3 * i + j]
                r3[i] = row[9 + i]
                w3[i] = row[25 + i]
                a3[i] = row[37 + i]
            for i in range(4):
                q4[i] = row[12 + i]
            wanted[0] = (flags & 1) != 0
            wanted[1] = (flags & 2) != 0
            wanted[2] = (flags & 4) != 0
            parts = imu_parts(
                R3,
                r3,
                x,
                q4,
                c_or,
                w3,
                c_w,
                a3,
                c_a,
                uv[sensor],
                wanted,
                flags >> 3,
                gravity,
                forced,
                forced_variance,
                min_variance,
                state_at,
                codes,
                z,
                Rm,
                mask,
            )
            for k in range(3):
                code = codes[k]
                if code < 0:
                    continue
                source = 4 * sensor + k
                if code != OK:
                    _emit_event(
                        out_ev, out_f, out_n, EV_PART_CODE, source, topic, code, now, 0.0, 0.0
                    )
                    continue
                gate = _GATE_OF_PART[k]
                _queue_part(
                    parts[k],
                    now,
                    source,
                    topic,
                    gates[sensor, gate],
                    defaults[sensor, gate],
                    limits,
                    out_packed,
                    loop,
                )
        else:  # TWIST: an odometry's or a twist message's twist, in the frame of row[:12]
            for i in range(3):
                for j in range(3):
                    R3[i, j] = row[3 * i + j]
                r3[i] = row[9 + i]
                lin[i] = row[12 + i]
                w3[i] = row[15 + i]
            for i in range(6):
                for j in range(6):
                    cov6[i, j] = row[18 + 6 * i + j]
                used6[i] = uv[sensor, 6 + i]
            source = 4 * sensor + 3
            code = twist_part(R3, r3, x, lin, w3, cov6, used6, z, Rm, mask)
            if code != OK:
                _emit_event(out_ev, out_f, out_n, EV_PART_CODE, source, topic, code, now, 0.0, 0.0)
                continue
            packed = compact(z, Rm, mask, forced, forced_variance, min_variance, state_at)
            _queue_part(
                packed,
                now,
                source,
                topic,
                gates[sensor, 1],
                defaults[sensor, 1],
                limits,
                out_packed,
                loop,
            )
    if drain and queue_n[0] > 0:  # FusionLoop.drain
        latest = -math.inf
        for k in range(queue_n[0]):
            latest = max(latest, queue_f[k, 0])
        _integrate(latest, loop)
