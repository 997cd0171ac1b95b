"""The core's protections: constant-time angle wrap, the update's integrity check, the gate
recovery and the jump report of the fusion loop (issue 13, items 3 and 4)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from roboloc.core import _update_kernels
from roboloc.core.ekf import Ekf, ekf_correct
from roboloc.core.fusion import FusionLoop, FusionSettings
from roboloc.core.measurement import Measurement, Outcome
from roboloc.core.state import STATE_SIZE, wrap_angle
from roboloc.core.ukf import Ukf, ukf_correct

TWO_PI = 2.0 * math.pi
_wrap = _update_kernels._wrap


@pytest.mark.parametrize(
    "angle",
    [0.0, 1.0, -1.0, math.pi, -math.pi, 3.5, -3.5, 7.0, -7.0, 12.0, 100.0, -1e3, 1e10, 1e17,
     -1e17, 1e20, 1e300, -1e300],
)  # fmt: skip
def test_wrap_is_exact_for_any_finite_angle(angle: float) -> None:
    wrapped = _wrap(angle)
    assert -math.pi <= wrapped <= math.pi
    # the same angle: math.remainder is exact too, and agrees up to the sign at +-pi
    want = math.remainder(angle, TWO_PI)
    assert wrapped == pytest.approx(want, abs=1e-15) or abs(abs(wrapped) - math.pi) < 1e-15
    assert _wrap.py_func(angle) == wrapped


def test_wrap_gives_the_old_loops_values_where_it_was_exact() -> None:
    rng = np.random.default_rng(13)
    for angle in rng.uniform(-4.0 * math.pi, 4.0 * math.pi, 2000):
        loop = float(angle)
        while loop > math.pi:
            loop -= TWO_PI
        while loop < -math.pi:
            loop += TWO_PI
        assert _wrap(float(angle)) == loop


@pytest.mark.parametrize("angle", [math.nan, math.inf, -math.inf])
def test_wrap_of_a_non_finite_angle_is_nan(angle: float) -> None:
    assert math.isnan(_wrap(angle))
    assert math.isnan(wrap_angle(angle))


def test_wrap_angle_is_in_range_for_huge_values() -> None:
    for angle in (1e17, -1e17, 1e300):
        assert -math.pi <= wrap_angle(angle) < math.pi


def test_an_odometry_yaw_rate_of_1e20_is_fused_in_constant_time() -> None:
    """The hang of issue 13: the wrap looped 1e19 times; with the limits off it is fused."""
    ekf = Ekf(process_noise=np.eye(STATE_SIZE) * 0.01, initial_covariance=np.eye(STATE_SIZE))
    ekf.process(Measurement.create("odom0_twist", "/odom", 1.0, [11], [1e20], [[0.01]]))
    ekf.process(Measurement.create("odom0_twist", "/odom", 1.1, [11], [1e20], [[0.01]]))
    assert ekf.is_finite()
    assert -math.pi <= ekf.x[5] <= math.pi


@pytest.mark.parametrize("filter_class", [Ekf, Ukf])
def test_a_process_noise_of_1e150_predicts_without_hanging(filter_class: type) -> None:
    """The core survives the noise the config now refuses (above 1e12): angles wrap at once."""
    f = filter_class(
        process_noise=np.eye(STATE_SIZE) * 1e150, initial_covariance=np.eye(STATE_SIZE)
    )
    f.process(Measurement.create("odom0_twist", "/odom", 1.0, [6, 11], [1.0, 0.5], np.eye(2)))
    for k in range(1, 20):
        f.process(
            Measurement.create("odom0_twist", "/odom", 1.0 + 0.1 * k, [6, 11], [1.0, 0.5],
                               np.eye(2))
        )  # fmt: skip
        for i in (3, 4, 5):
            assert -math.pi <= f.x[i] <= math.pi or not math.isfinite(f.x[i])


def _corrupt_prior() -> tuple[np.ndarray, np.ndarray]:
    """A state whose covariance is not one: |P[0, 1]| is twice the root of its variances."""
    x = np.zeros(STATE_SIZE)
    P = np.eye(STATE_SIZE)
    P[0, 1] = P[1, 0] = 2.0
    return x, P


def test_an_update_that_leaves_an_impossible_correlation_is_rolled_back() -> None:
    x, P = _corrupt_prior()
    m = Measurement.create("pose0_pose", "/p", 1.0, [2], [0.5], [[1.0]])
    x2, P2, outcome = ekf_correct(x, P, m)
    assert outcome.status == "rolled back"
    np.testing.assert_array_equal(x2, x)
    np.testing.assert_array_equal(P2, P)
    # the same update on a valid covariance is fused
    x3, _, ok = ekf_correct(x, np.eye(STATE_SIZE), m)
    assert ok.status == "fused" and x3[2] == pytest.approx(0.25)
    # the UKF repairs a covariance it cannot factor before its update (UkfStats.repairs)
    _, P4, repaired = ukf_correct(x, P, m)
    assert repaired.status == "fused"
    assert np.all(np.linalg.eigvalsh(P4) > 0.0)


def test_an_update_whose_result_overflows_is_rolled_back() -> None:
    """A finite NIS, but x[0] + K y overflows: the covariance makes the update non-finite."""
    x = np.zeros(STATE_SIZE)
    x[0] = 1.797e308
    P = np.eye(STATE_SIZE)
    P[0, 0], P[0, 1], P[1, 0] = 1e305, 1e152, 1e152
    m = Measurement.create("odom0_pose", "/o", 1.0, [1], [1e154], [[1.0]])
    x2, P2, outcome = ekf_correct(x, P, m)
    assert math.isfinite(outcome.nis)
    assert outcome.status == "rolled back"
    np.testing.assert_array_equal(x2, x)
    np.testing.assert_array_equal(P2, P)


def test_a_negative_variance_after_an_update_is_rolled_back() -> None:
    n = STATE_SIZE
    x, P = np.zeros(n), np.eye(n)
    P[3, 3] = -1.0  # a corrupt prior: the unobserved variance stays negative
    m = Measurement.create("odom0_twist", "/o", 1.0, [6], [0.1], [[1.0]])
    assert ekf_correct(x, P, m)[2].status == "rolled back"


def test_the_integrity_check_allows_the_rounding_of_a_badly_conditioned_update() -> None:
    """A variance of 1e12 measured with 1e-3: the result is committed, not rolled back."""
    n = STATE_SIZE
    x, P = np.zeros(n), np.eye(n) * 1e12
    P[0, 6] = P[6, 0] = 0.999e12
    m = Measurement.create("odom0_pose", "/o", 1.0, [0], [1.0], [[1e-3]])
    x2, _, outcome = ekf_correct(x, P, m)
    assert outcome.status == "fused"
    assert x2[0] == pytest.approx(1.0, abs=1e-6)


# -- the gate recovery and the jump report in the fusion loop ---------------------------------
def _pose(
    stamp: float, x: float, *, default_gate: bool = True, threshold: float = 6.1
) -> Measurement:
    m = Measurement.create("pose0_pose", "/p", stamp, [0, 1], [x, 0.0], np.eye(2) * 0.01)
    return Measurement(m.source, m.topic, m.stamp, m.packed, threshold, (), default_gate)


def _loop(count: int, *, speed: float = math.inf) -> tuple[FusionLoop, list[tuple[str, str]]]:
    ekf = Ekf(process_noise=np.eye(STATE_SIZE) * 1e-2, initial_covariance=np.eye(STATE_SIZE))
    events: list[tuple[str, str]] = []
    settings = FusionSettings(gate_recovery_count=count, max_step_speed=speed)
    loop = FusionLoop(ekf, settings, on_event=lambda m, kind, text: events.append((kind, text)))
    return loop, events


def _run(loop: FusionLoop, measurements: list[Measurement]) -> list[Outcome]:
    outcomes: list[Outcome] = []
    loop._on_outcome = lambda m, o: outcomes.append(o)
    for m in measurements:
        loop.add(m)
        loop.update(m.stamp)
    return outcomes


def test_a_source_rejected_n_times_in_a_row_is_readmitted_and_follows_a_real_jump() -> None:
    loop, events = _loop(5)
    before = [_pose(0.1 * k, 0.0) for k in range(10)]
    after = [_pose(1.0 + 0.1 * k, 100.0) for k in range(100)]  # carried 100 m away
    outcomes = _run(loop, before + after)
    statuses = [o.status for o in outcomes[10:]]
    assert statuses[:5] == ["rejected"] * 5
    assert all(s == "fused" for s in statuses[5:])
    assert loop.filter.x[0] == pytest.approx(100.0, abs=0.5)  # the velocity learnt settles
    assert loop.stats.readmitted == 1
    assert [kind for kind, _ in events] == ["readmitted"]
    assert "re-admitted after 5 rejections in a row" in events[0][1]
    # back inside the gate, so it is closed again: one outlier is rejected once more
    assert _run(loop, [_pose(11.5, 200.0)])[0].status == "rejected"


def test_a_single_outlier_is_rejected_and_the_counter_restarts() -> None:
    loop, _ = _loop(5)
    stream = [_pose(0.1 * k, 0.0) for k in range(10)]
    for k in (3, 5, 7, 9):  # outliers that never come 5 in a row
        stream[k] = _pose(0.1 * k, 50.0)
    outcomes = _run(loop, stream)
    assert [o.status for o in outcomes].count("rejected") == 4
    assert loop.stats.readmitted == 0 and abs(loop.filter.x[0]) < 0.01


def test_a_configured_threshold_is_never_waived() -> None:
    """The peer's explicit rejection thresholds keep their meaning: rejected for ever."""
    loop, _ = _loop(5)
    before = [_pose(0.1 * k, 0.0, default_gate=False) for k in range(10)]
    after = [_pose(1.0 + 0.1 * k, 100.0, default_gate=False) for k in range(20)]
    outcomes = _run(loop, before + after)
    assert all(o.status == "rejected" for o in outcomes[10:])
    assert loop.stats.readmitted == 0


def test_a_recovery_count_of_0_never_readmits() -> None:
    loop, _ = _loop(0)
    outcomes = _run(loop, [_pose(0.0, 0.0)] + [_pose(0.1 * k, 100.0) for k in range(1, 20)])
    assert all(o.status == "rejected" for o in outcomes[1:])


def test_a_jump_beyond_any_plausible_motion_is_reported() -> None:
    loop, events = _loop(0, speed=10.0)
    far = Measurement.create("odom0_pose", "/o", 0.2, [0, 1], [500.0, 0.0], np.eye(2) * 1e-4)
    near = Measurement.create("odom0_pose", "/o", 0.3, [0, 1], [500.5, 0.0], np.eye(2) * 1e-4)
    _run(loop, [_pose(0.0, 0.0, default_gate=False, threshold=math.inf), far, near])
    assert loop.stats.estimate_jumps == 1
    assert events[0][0] == "estimate jump"
    assert "moved the estimate by 4" in events[0][1] and "(12 m)" in events[0][1]
