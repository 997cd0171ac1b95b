"""The one linear update: every compiled entry point against its Python body and a textbook
dense update; EKF and UKF through the same path (bias terms included); pure functions against
the stateful filters; the measurement protocol; holding a filter's time."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import pytest

from roboloc.core import _kernels, _ukf_kernels, _update_kernels
from roboloc.core.ekf import Ekf, ekf_correct
from roboloc.core.filter_base import KalmanFilter, check_bias_terms
from roboloc.core.layout import OMNI_3D, BiasState, StateLayout
from roboloc.core.measurement import Fuser, Measurement, Observation, Outcome, pack_measurement
from roboloc.core.models import ModelMeasurement, RangeBearingToLandmark, RangeToBeacon
from roboloc.core.ukf import Ukf, ukf_correct
from roboloc.errors import DataError

PEER_ANGLES = np.array([3, 4, 5], dtype=np.int64)
BIASES = (BiasState("gyro_bias", variance=0.04), BiasState("range_bias", variance=0.09))
LAYOUT = OMNI_3D.with_biases(BIASES)  # 17 variables: the peer's 15, then two bias states
N = LAYOUT.size


def _spd(rng: np.random.Generator, n: int) -> np.ndarray:
    A = rng.normal(size=(n, n))
    return A @ A.T / n + 0.1 * np.eye(n)


def _wrap(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def _textbook(
    x: np.ndarray, P: np.ndarray, H: np.ndarray, y: np.ndarray, R: np.ndarray,
    angles: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, float]:  # fmt: skip
    """A dense Kalman update with a matrix inverse and the Joseph form; and the NIS."""
    S = H @ P @ H.T + R
    S_inv = np.linalg.inv(S)
    K = P @ H.T @ S_inv
    x2 = x + K @ y
    for a in angles:
        x2[a] = _wrap(float(x2[a]))
    IKH = np.eye(x.shape[0]) - K @ H
    return x2, IKH @ P @ IKH.T + K @ R @ K.T, float(y @ S_inv @ y)


def _selection(m: Measurement, n: int) -> np.ndarray:
    """The dense H of a direct measurement: its rows, plus each bias term's coefficient."""
    H = np.zeros((m.size, n))
    H[np.arange(m.size), m.indices] = 1.0
    for row, index, coefficient in m.biases:
        H[row, index] += coefficient
    return H


def _innovation(x: np.ndarray, m: Measurement, layout: StateLayout) -> np.ndarray:
    y: np.ndarray = m.z - _selection(m, x.shape[0]) @ x
    for k, i in enumerate(m.indices):
        if i in layout.angles:
            y[k] = _wrap(float(y[k]))
    return y


def _biased(rng: np.random.Generator, *, threshold: float = math.inf) -> Measurement:
    """A twist-and-yaw reading: the yaw rate (row 2) reads its gyro bias, yaw (row 0) wraps."""
    idx = [5, 6, 11]
    R = _spd(rng, 3) * 0.05
    z = np.array([3.1, 0.4, -0.2])  # yaw near +pi: the innovation crosses the seam
    packed = pack_measurement(idx, z, R)
    return Measurement("imu0", "/imu", 1.0, packed, threshold, biases=((2, 15, 1.0),))


def _state(rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray]:
    x = rng.normal(size=n) * 0.3
    x[5] = -3.0
    return x, _spd(rng, n)


# -- the compiled entry points ---------------------------------------------------------------


def _layout_kernel(
    kernel: Callable[..., int], x: np.ndarray, P: np.ndarray, m: Measurement
) -> tuple[int, float]:
    n = x.shape[0]
    bias = np.zeros(1 + 3 * len(m.biases))
    m.bias_terms(bias)
    w = np.zeros((5, n, n))
    nis = np.zeros(1)
    status = kernel(
        x, P, m.packed, m.threshold, LAYOUT.angles, np.zeros(n, dtype=np.int64), bias, w[0],
        w[1], w[2], w[3], w[4], np.zeros(n), nis,
    )  # fmt: skip
    return status, float(nis[0])


@pytest.mark.parametrize("compiled", [True, False])
def test_the_layout_kernel_with_a_bias_column_matches_the_textbook(compiled: bool) -> None:
    rng = np.random.default_rng(1)
    x, P = _state(rng, N)
    m = _biased(rng)
    kernel = _kernels.correct_layout_inplace
    x2, P2 = x.copy(), P.copy()
    status, nis = _layout_kernel(kernel if compiled else kernel.py_func, x2, P2, m)
    want_x, want_P, want_nis = _textbook(
        x, P, _selection(m, N), _innovation(x, m, LAYOUT), m.R, LAYOUT.angles
    )
    assert status == _kernels.ACCEPTED
    assert nis == pytest.approx(want_nis, rel=1e-12)
    np.testing.assert_allclose(x2, want_x, rtol=0, atol=1e-12)
    np.testing.assert_allclose(P2, want_P, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(P2, P2.T)


def test_compiled_and_python_layout_kernels_agree() -> None:
    rng = np.random.default_rng(2)
    x, P = _state(rng, N)
    m = _biased(rng)
    results = []
    for kernel in (_kernels.correct_layout_inplace, _kernels.correct_layout_inplace.py_func):
        xi, Pi = x.copy(), P.copy()
        results.append((*_layout_kernel(kernel, xi, Pi, m), xi, Pi))
    assert results[0][0] == results[1][0] == _kernels.ACCEPTED
    assert results[0][1] == pytest.approx(results[1][1], rel=1e-12)
    np.testing.assert_allclose(results[0][2], results[1][2], rtol=0, atol=1e-12)
    np.testing.assert_allclose(results[0][3], results[1][3], rtol=0, atol=1e-12)


def test_the_peer_fast_path_and_the_layout_kernel_give_the_same_bits() -> None:
    rng = np.random.default_rng(3)
    x, P = _state(rng, 15)
    m = Measurement.create("odom0", "/odom", 1.0, [0, 1, 5, 6, 11], rng.normal(size=5),
                           _spd(rng, 5) * 0.1)  # fmt: skip
    fast_x, fast_P = x.copy(), P.copy()
    w = np.zeros((5, 15, 15))
    status = _kernels.correct_inplace(
        fast_x, fast_P, m.packed, m.threshold, np.zeros(15, dtype=np.int64), w[0], w[1], w[2],
        w[3], w[4], np.zeros(15), np.zeros(1),
    )  # fmt: skip
    any_x, any_P = x.copy(), P.copy()
    w = np.zeros((5, 15, 15))
    status_any = _kernels.correct_layout_inplace(
        any_x, any_P, m.packed, m.threshold, PEER_ANGLES, np.zeros(15, dtype=np.int64),
        np.zeros(1), w[0], w[1], w[2], w[3], w[4], np.zeros(15), np.zeros(1),
    )  # fmt: skip
    assert status == status_any == _kernels.ACCEPTED
    np.testing.assert_array_equal(fast_x, any_x)
    np.testing.assert_array_equal(fast_P, any_P)


@pytest.mark.parametrize("compiled", [True, False])
def test_the_body_with_a_selection_and_a_robust_threshold_matches_the_textbook(
    compiled: bool,
) -> None:
    """The Huber step on a selection H: R scaled by sqrt(NIS) / k before the gain."""
    rng = np.random.default_rng(4)
    n, robust = 15, 1.5
    x, P = _state(rng, n)
    idx = np.array([0, 1, 6], dtype=np.int64)
    bias = np.full(3, -1, dtype=np.int64)
    y = np.array([4.0, -3.0, 2.0])  # far outside 1.5 sigma
    R = np.diag([0.2, 0.3, 0.1])
    H = np.zeros((3, n))
    H[np.arange(3), idx] = 1.0
    body = _update_kernels.linear_update if compiled else _update_kernels.linear_update.py_func
    x2, P2, nis = x.copy(), P.copy(), np.zeros(1)
    Rw = R.copy()
    w = np.zeros((4, n, n))
    status = body(
        x2, P2, 3, idx, bias, H, False, y, Rw, math.inf, robust, w[0], w[1], w[2], w[3], nis, n,
        PEER_ANGLES,
    )  # fmt: skip
    assert status == _update_kernels.ACCEPTED
    _, _, plain_nis = _textbook(x, P, H, y, R, PEER_ANGLES)
    assert nis[0] == pytest.approx(plain_nis, rel=1e-12)  # the NIS reported is the plain one
    scale = math.sqrt(plain_nis) / robust
    want_x, want_P, _ = _textbook(x, P, H, y, R * scale, PEER_ANGLES)
    np.testing.assert_allclose(Rw, R * scale, rtol=1e-12, atol=0)
    np.testing.assert_allclose(x2, want_x, rtol=0, atol=1e-12)
    np.testing.assert_allclose(P2, want_P, rtol=0, atol=1e-12)


@pytest.mark.parametrize("compiled", [True, False])
def test_the_dense_kernel_matches_the_textbook(compiled: bool) -> None:
    rng = np.random.default_rng(5)
    x, P = _state(rng, N)
    H = rng.normal(size=(2, N))
    H[:, 7] = 0.0  # a column the reading does not depend on
    y, R = np.array([0.3, -0.2]), np.diag([0.2, 0.1])
    kernel = _kernels.dense_correct_inplace
    x2, P2, nis = x.copy(), P.copy(), np.zeros(1)
    run = kernel if compiled else kernel.py_func
    assert run(x2, P2, H, y, R, math.inf, math.inf, nis, LAYOUT.angles) == _kernels.ACCEPTED
    want_x, want_P, want_nis = _textbook(x, P, H, y, R, LAYOUT.angles)
    assert nis[0] == pytest.approx(want_nis, rel=1e-12)
    np.testing.assert_allclose(x2, want_x, rtol=0, atol=1e-12)
    np.testing.assert_allclose(P2, want_P, rtol=0, atol=1e-12)


def test_the_ukf_kernel_is_the_same_update_compiled_and_in_python() -> None:
    rng = np.random.default_rng(6)
    x, P = _state(rng, N)
    m = _biased(rng)
    want_x, want_P, want_nis = _textbook(
        x, P, _selection(m, N), _innovation(x, m, LAYOUT), m.R, LAYOUT.angles
    )
    for kernel in (_ukf_kernels.correct_layout_inplace,
                   _ukf_kernels.correct_layout_inplace.py_func):  # fmt: skip
        mats = np.zeros((_ukf_kernels.MATS, N, N))
        mats[1] = math.nan  # no cached factor yet
        vecs = np.zeros((_ukf_kernels.VECS, N))
        idx = np.zeros((1, N), dtype=np.int64)
        bias = np.zeros(1 + 3 * len(m.biases))
        m.bias_terms(bias)
        x2, P2 = x.copy(), P.copy()
        status = kernel(x2, P2, m.packed, m.threshold, mats, vecs, idx, bias, LAYOUT.angles)
        assert status == _ukf_kernels.ACCEPTED
        assert vecs[-1, 0] == pytest.approx(want_nis, rel=1e-12)
        np.testing.assert_allclose(x2, want_x, rtol=0, atol=1e-12)
        np.testing.assert_allclose(P2, want_P, rtol=0, atol=1e-12)
        # the cached factor is that of the new P
        np.testing.assert_array_equal(mats[1], P2)
        np.testing.assert_allclose(np.tril(mats[0]) @ np.tril(mats[0]).T, P2, atol=1e-12)


def test_a_result_that_is_not_finite_leaves_the_state() -> None:
    rng = np.random.default_rng(7)
    x, P = _state(rng, 15)
    for z in (math.inf, math.nan):
        m = Measurement.create("odom0", "/odom", 1.0, [0, 6], [z, 0.1], np.eye(2))
        x2, P2, outcome = ekf_correct(x, P, m)
        assert outcome.status == "failed"
        np.testing.assert_array_equal(x2, x)
        np.testing.assert_array_equal(P2, P)
        x3, P3, outcome = ukf_correct(x, P, m)
        assert outcome.status == "failed"
        np.testing.assert_array_equal(x3, x)
        np.testing.assert_array_equal(P3, P)
    # the body itself reports NON_FINITE; the EKF's entry points call it NOT_POSITIVE_DEFINITE
    n = 15
    y = np.array([math.inf])
    w = np.zeros((4, n, n))
    one, none = np.zeros(1, dtype=np.int64), np.full(1, -1, dtype=np.int64)
    status = _update_kernels.linear_update(
        x.copy(), P.copy(), 1, one, none, w[0], False, y, np.eye(1), math.inf, math.inf,
        w[0], w[1], w[2], w[3], np.zeros(1), n, PEER_ANGLES,
    )  # fmt: skip
    assert status == _update_kernels.NON_FINITE


def test_tiny_covariance_entries_are_flushed_to_zero() -> None:
    x, P = np.zeros(15), np.eye(15)
    P[2, 9] = P[9, 2] = 1e-300  # would decay into subnormals
    m = Measurement.create("odom0", "/odom", 1.0, [0], [0.1], np.eye(1))
    _, P2, outcome = ekf_correct(x, P, m)
    assert outcome.status == "fused"
    assert P2[2, 9] == 0.0 and P2[9, 2] == 0.0


def test_the_gate_compares_the_nis_with_the_threshold_squared() -> None:
    x, P = np.zeros(N), np.eye(N)
    reading = Measurement("imu0", "/imu", 1.0, pack_measurement([11], [3.0], np.eye(1)),
                          1.7, biases=((0, 15, 1.0),))  # fmt: skip
    for correct in (ekf_correct, ukf_correct):
        # S = P[11, 11] + P[15, 15] + R = 3: NIS 9 / 3 = 3 >= 1.7^2 = 2.89
        x2, P2, outcome = correct(x, P, reading, layout=LAYOUT)
        assert outcome.status == "rejected" and outcome.nis == pytest.approx(3.0)
        np.testing.assert_array_equal(x2, x)
        np.testing.assert_array_equal(P2, P)


# -- the filters through one path ------------------------------------------------------------


def test_ekf_and_ukf_fuse_a_biased_reading_with_the_same_update() -> None:
    rng = np.random.default_rng(8)
    x, P = _state(rng, N)
    m = _biased(rng)
    ex, eP, e_out = ekf_correct(x, P, m, layout=LAYOUT)
    ux, uP, u_out = ukf_correct(x, P, m, layout=LAYOUT)
    want_x, want_P, _ = _textbook(
        x, P, _selection(m, N), _innovation(x, m, LAYOUT), m.R, LAYOUT.angles
    )
    assert e_out.status == u_out.status == "fused"
    assert e_out.nis == pytest.approx(u_out.nis, rel=1e-12)
    np.testing.assert_allclose(ex, ux, rtol=0, atol=1e-12)
    np.testing.assert_allclose(eP, uP, rtol=0, atol=1e-12)
    np.testing.assert_allclose(ex, want_x, rtol=0, atol=1e-12)
    np.testing.assert_allclose(eP, want_P, rtol=0, atol=1e-12)


def _filters() -> list[KalmanFilter]:
    rng = np.random.default_rng(9)
    Q, P0 = np.diag(rng.uniform(0.01, 0.05, 15)), np.eye(15) * 0.5
    return [
        Ekf(process_noise=Q, initial_covariance=P0, biases=BIASES),
        Ukf(process_noise=Q, initial_covariance=P0, biases=BIASES),
    ]


def _readings() -> list[Measurement | ModelMeasurement]:
    rng = np.random.default_rng(10)
    beacon = RangeToBeacon(np.array([4.0, 3.0, 0.0]), bias_index=16, layout=LAYOUT)
    landmark = RangeBearingToLandmark(np.array([-2.0, 5.0]), layout=LAYOUT)
    odom_R, lm_R = np.eye(4) * 0.05, np.diag([0.04, 0.01])
    return [
        _biased(rng),
        Measurement.create("odom0", "/odom", 1.0, [0, 1, 6, 7], [0.1, -0.2, 0.5, 0.0], odom_R),
        ModelMeasurement("range0", "/uwb", 1.0, beacon, np.array([5.2]), np.eye(1) * 0.01),
        ModelMeasurement(
            "landmark0", "/lm", 1.0, landmark, np.array([5.5, 2.0]), lm_R, robust_threshold=1.0
        ),
    ]


@pytest.mark.parametrize("index", range(2))
def test_pure_corrections_and_stateful_filters_agree(index: int) -> None:
    for m in _readings():
        filt = _filters()[index]
        filt.initialized = True
        filt.x[:] = np.random.default_rng(11).normal(size=N) * 0.2
        x, P = filt.x.copy(), filt.P.copy()
        outcome = filt.correct(m)
        pure = ekf_correct if isinstance(filt, Ekf) else ukf_correct
        x2, P2, pure_outcome = pure(x, P, m, layout=filt.layout)
        assert outcome.status == pure_outcome.status == "fused", m.source
        assert outcome.nis == pytest.approx(pure_outcome.nis, rel=1e-12)
        np.testing.assert_allclose(filt.x, x2, rtol=0, atol=1e-12)
        np.testing.assert_allclose(filt.P, P2, rtol=0, atol=1e-12)


def test_the_stateful_ekf_leaves_no_bias_column_behind() -> None:
    """After a biased reading the workspace is reset: a plain reading of the same rows then
    gives what a fresh filter gives."""
    rng = np.random.default_rng(12)
    used, fresh = _filters()[0], _filters()[0]
    for filt in (used, fresh):
        filt.initialized = True
    used.correct(_biased(rng))
    fresh.x[:], fresh.P[:] = used.x, used.P
    plain = Measurement.create("imu0", "/imu", 1.0, [5, 6, 11], [3.0, 0.4, -0.2],
                               np.eye(3) * 0.05)  # fmt: skip
    assert used.correct(plain).status == fresh.correct(plain).status == "fused"
    np.testing.assert_array_equal(used.x, fresh.x)
    np.testing.assert_array_equal(used.P, fresh.P)


def test_one_bias_state_twice_on_one_row_is_a_data_error() -> None:
    packed = pack_measurement([11], [0.1], np.eye(1))
    m = Measurement("imu0", "/imu", 1.0, packed, biases=((0, 15, 1.0), (0, 15, 0.5)))
    with pytest.raises(
        DataError, match=r"imu0: the bias terms must name each \(row, state\) pair at most once"
    ):
        check_bias_terms(m, LAYOUT)
    for filt in _filters():
        filt.initialized = True
        with pytest.raises(DataError, match=r"Got row 0, state 15 twice"):
            filt.correct(m)


def test_a_bias_term_with_a_coefficient_that_is_not_finite_is_a_data_error() -> None:
    packed = pack_measurement([11], [0.1], np.eye(1))
    m = Measurement("imu0", "/imu", 1.0, packed, biases=((0, 15, math.nan),))
    with pytest.raises(DataError, match=r"imu0: the coefficient of the bias term \(row 0, "):
        check_bias_terms(m, LAYOUT)


def test_one_row_may_read_several_bias_states_with_coefficients() -> None:
    """A rotated IMU's yaw rate reads two gyro biases: the update is the textbook one."""
    rng = np.random.default_rng(21)
    x, P = _state(rng, N)
    m = Measurement("imu0", "/imu", 1.0, pack_measurement([5, 11], [3.1, -0.2], _spd(rng, 2)),
                    biases=((1, 15, 0.6), (1, 16, -0.8), (0, 16, 0.25)))  # fmt: skip
    want_x, want_P, want_nis = _textbook(
        x, P, _selection(m, N), _innovation(x, m, LAYOUT), m.R, LAYOUT.angles
    )
    for filt in _filters():
        filt.initialized = True
        filt.x[:], filt.P[:] = x, P
        outcome = filt.correct(m)
        assert outcome.status == "fused"
        assert outcome.nis == pytest.approx(want_nis, rel=1e-12)
        np.testing.assert_allclose(filt.x, want_x, rtol=0, atol=1e-12)
        np.testing.assert_allclose(filt.P, want_P, rtol=0, atol=1e-12)


# -- the measurement protocol ----------------------------------------------------------------


class _Recorder:
    """A fuser that records which update a measurement asked for."""

    def __init__(self) -> None:
        self.calls: list[str] = []

    def fuse_direct(self, measurement: Measurement) -> Outcome:
        self.calls.append(f"direct {measurement.source}")
        return Outcome("fused", 1.0)

    def fuse_model(self, measurement: ModelMeasurement) -> Outcome:
        self.calls.append(f"model {measurement.source}")
        return Outcome("rejected", 2.0)


def test_each_measurement_picks_its_update() -> None:
    recorder = _Recorder()
    fuser: Fuser = recorder
    readings: list[Observation] = list(_readings())
    outcomes = [m.fuse(fuser) for m in readings]
    assert recorder.calls == ["direct imu0", "direct odom0", "model range0", "model landmark0"]
    assert [o.status for o in outcomes] == ["fused", "fused", "rejected", "rejected"]


def test_a_first_model_reading_is_fused_and_a_first_direct_one_sets_its_variables() -> None:
    for filt in _filters():
        direct, _, model, _ = _readings()
        first = filt.process(model)
        assert first.status == "initialized" and math.isfinite(first.nis)
        assert filt.initialized and filt.last_measurement_time == 1.0
        filt.reset()
        assert filt.process(direct).status == "initialized"
        np.testing.assert_allclose(filt.x[[5, 6]], [3.1, 0.4], atol=0)
        assert filt.x[11] == pytest.approx(-0.2 - filt.x[15])  # the reading includes the bias


def test_bias_terms_pack_the_rows_states_and_coefficients() -> None:
    out = np.full(6, 7.0)
    _biased(np.random.default_rng(0)).bias_terms(out)
    np.testing.assert_array_equal(out, [1, 2, 15, 1.0, 7, 7])  # beyond the terms: left as is


# -- holding the filter's time ---------------------------------------------------------------


def test_hold_until_moves_time_forward_without_predicting() -> None:
    for filt in _filters():
        filt.hold_until(5.0)  # not initialised: nothing
        assert filt.last_measurement_time == 0.0
        filt.process(_readings()[1])
        x, P = filt.x.copy(), filt.P.copy()
        filt.hold_until(3.0)
        assert filt.last_measurement_time == 3.0
        filt.hold_until(2.0)  # never backwards
        assert filt.last_measurement_time == 3.0
        np.testing.assert_array_equal(filt.x, x)
        np.testing.assert_array_equal(filt.P, P)


def test_the_dense_kernel_takes_more_readings_than_state_variables() -> None:
    rng = np.random.default_rng(13)
    x, P = rng.normal(size=2), _spd(rng, 2)
    H, y, R = rng.normal(size=(3, 2)), np.array([0.1, -0.3, 0.2]), np.diag([0.5, 0.4, 0.3])
    x2, P2, nis = x.copy(), P.copy(), np.zeros(1)
    no_angles = np.zeros(0, dtype=np.int64)
    status = _kernels.dense_correct_inplace(x2, P2, H, y, R, math.inf, math.inf, nis, no_angles)
    want_x, want_P, want_nis = _textbook(x, P, H, y, R, no_angles)
    assert status == _kernels.ACCEPTED
    assert nis[0] == pytest.approx(want_nis, rel=1e-12)
    np.testing.assert_allclose(x2, want_x, rtol=0, atol=1e-12)
    np.testing.assert_allclose(P2, want_P, rtol=0, atol=1e-12)
