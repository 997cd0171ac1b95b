"""The fusion loop: tick semantics, lagged data replay, history limits, timeouts."""

from __future__ import annotations

import math

import numpy as np

from roboloc.core.ekf import Ekf
from roboloc.core.fusion import FusionLoop, FusionSettings
from roboloc.core.measurement import Measurement, Outcome
from roboloc.core.state import STATE_SIZE


def _ekf() -> Ekf:
    return Ekf(
        process_noise=np.diag(np.linspace(0.01, 0.05, STATE_SIZE)),
        initial_covariance=np.eye(STATE_SIZE),
    )


def _stream(n: int, seed: int = 0) -> list[Measurement]:
    """Alternating twist and pose-ish measurements, 50 Hz, noisy."""
    rng = np.random.default_rng(seed)
    out = []
    for k in range(n):
        t = 1.0 + 0.02 * k
        if k % 2:
            idx, z, var = [6, 7, 11], rng.normal([1.0, 0.0, 0.2], 0.05), 0.0025
        else:
            idx, z, var = [0, 1, 5], rng.normal([0.02 * k, 0.0, 0.004 * k], 0.1), 0.01
        out.append(Measurement.create("s", f"/s{k % 2}", t, np.array(idx, dtype=np.int64),
                               np.array(z), np.eye(3) * var))  # fmt: skip
    return out


def _run(order: list[Measurement], settings: FusionSettings, tick_every: int = 1) -> FusionLoop:
    loop = FusionLoop(_ekf(), settings)
    for k, m in enumerate(order):
        loop.add(m)
        if k % tick_every == 0:
            loop.update(max(mm.stamp for mm in order[: k + 1]))
    loop.drain()
    return loop


def test_in_order_stream_fuses_everything() -> None:
    outcomes: list[Outcome] = []
    loop = FusionLoop(_ekf(), FusionSettings(), lambda m, o: outcomes.append(o))
    for m in _stream(100):
        loop.add(m)
        loop.update(m.stamp)
    assert loop.stats.processed == 100
    assert [o.status for o in outcomes].count("fused") == 99
    assert outcomes[0].status == "initialized"


def test_lagged_measurements_replayed_equal_in_order_fusion() -> None:
    stream = _stream(200)
    reference = _run(stream, FusionSettings(smooth_lagged_data=True, history_length=1.0))
    # deliver every 10th measurement 5 steps late
    shuffled = list(stream)
    for k in range(10, 190, 10):
        shuffled.insert(k + 5, shuffled.pop(k))
    lagged = _run(shuffled, FusionSettings(smooth_lagged_data=True, history_length=1.0))
    assert lagged.stats.lagged_replayed > 0
    assert lagged.stats.lagged_dropped == 0
    np.testing.assert_allclose(lagged.filter.x, reference.filter.x, rtol=0, atol=1e-9)
    np.testing.assert_allclose(lagged.filter.P, reference.filter.P, rtol=0, atol=1e-9)


def test_lagged_beyond_history_is_dropped_and_counted() -> None:
    stream = _stream(100)
    late = stream.pop(10)  # stamp 1.2 s
    statuses: list[str] = []
    loop = FusionLoop(
        _ekf(),
        FusionSettings(smooth_lagged_data=True, history_length=0.5),
        lambda m, o: statuses.append(o.status),
    )
    for m in stream:
        loop.add(m)
        loop.update(m.stamp)
    before = loop.filter.snapshot()
    loop.add(late)
    loop.update(stream[-1].stamp)
    assert loop.stats.lagged_dropped == 1
    assert statuses[-1] == "lagged"
    np.testing.assert_array_equal(loop.filter.x, before.x)
    np.testing.assert_array_equal(loop.filter.P, before.P)


def test_lagged_without_smoothing_is_dropped() -> None:
    stream = _stream(20)
    late = stream.pop(5)
    loop = FusionLoop(_ekf(), FusionSettings())
    for m in stream:
        loop.add(m)
        loop.update(m.stamp)
    loop.add(late)
    loop.update(stream[-1].stamp)
    assert loop.stats.lagged_dropped == 1


def test_measurements_wait_for_their_tick() -> None:
    loop = FusionLoop(_ekf(), FusionSettings())
    m = _stream(1)[0]
    loop.add(m)
    assert loop.update(m.stamp - 0.01) is None
    assert len(loop) == 1
    assert loop.update(m.stamp) is not None
    assert len(loop) == 0


def test_sensor_timeout_predicts_to_tick() -> None:
    loop = FusionLoop(_ekf(), FusionSettings(frequency=10.0, sensor_timeout=0.25))
    m = Measurement.create("s", "/s", 1.0, np.array([0, 6]), np.array([0.0, 2.0]), np.eye(2) * 1e-4)
    loop.add(m)
    loop.update(1.0)
    loop.update(1.1)
    assert loop.filter.last_measurement_time == 1.0  # not yet timed out
    est = loop.update(1.3)
    assert est is not None and math.isclose(est.stamp, 1.3)
    assert loop.stats.timeout_predictions == 1
    assert est.x[0] > 0.5  # moved forward at 2 m/s for 0.3 s


def test_predict_to_current_time_every_tick() -> None:
    loop = FusionLoop(_ekf(), FusionSettings(predict_to_current_time=True))
    m = Measurement.create("s", "/s", 1.0, np.array([6]), np.array([1.0]), np.eye(1) * 1e-4)
    loop.add(m)
    est = loop.update(1.05)
    assert est is not None and math.isclose(est.stamp, 1.05)


def test_reset_clears_everything() -> None:
    loop = FusionLoop(_ekf(), FusionSettings(smooth_lagged_data=True, history_length=1.0))
    for m in _stream(10):
        loop.add(m)
    loop.update(10.0)
    loop.reset()
    assert not loop.filter.initialized and len(loop) == 0


def test_every_measurement_reported_once_with_smoothing_over_a_long_stream() -> None:
    # measurements leave the history and are freed (Python may reuse their ids); each must
    # still be reported exactly once, so none are kept alive here
    statuses: list[str] = []
    loop = FusionLoop(
        _ekf(),
        FusionSettings(smooth_lagged_data=True, history_length=0.2),
        lambda m, o: statuses.append(o.status),
    )
    held: Measurement | None = None
    n = 3000
    for k in range(n):
        m = _stream(1, seed=k)[0]
        m = Measurement(m.source, m.topic, 1.0 + 0.02 * k, m.packed, m.threshold)
        if k % 37 == 20:
            held = m  # delivered three steps late
            continue
        loop.add(m)
        if held is not None and k % 37 == 23:
            loop.add(held)
            held = None
        loop.update(m.stamp)
    loop.drain()
    assert loop.stats.lagged_replayed > 0
    assert len(statuses) == n
    assert statuses.count("fused") + statuses.count("initialized") == n
