"""EKF correction: against a textbook dense implementation, gating, SPD over long runs."""

from __future__ import annotations

import math

import numpy as np
import pytest

from roboloc.core import _kernels
from roboloc.core.ekf import Ekf, ekf_correct, ekf_predict
from roboloc.core.measurement import Measurement
from roboloc.core.state import STATE_SIZE, StateIndex, wrap_angle
from roboloc.errors import ConfigError, DataError
from tests.core.test_bias_states import _textbook_update

_ANGLES = np.array([3, 4, 5], dtype=np.int64)  # roll, pitch, yaw of the peer's layout


def _meas(idx: list[int], z: list[float], var: float, *, stamp: float = 1.0,
          threshold: float = math.inf) -> Measurement:  # fmt: skip
    n = len(idx)
    return Measurement.create(
        "test", "/test", stamp, np.array(idx, dtype=np.int64), np.array(z, float),
        np.eye(n) * var, threshold,
    )  # fmt: skip


def _dense_correct(x: np.ndarray, P: np.ndarray, m: Measurement) -> tuple[np.ndarray, np.ndarray]:
    """Textbook EKF update with an explicit H, a matrix inverse and the Joseph form."""
    H = np.zeros((len(m.indices), STATE_SIZE))
    H[np.arange(len(m.indices)), m.indices] = 1.0
    y = m.z - H @ x
    for k, i in enumerate(m.indices):
        if i in (3, 4, 5):
            y[k] = wrap_angle(float(y[k]))
    S = H @ P @ H.T + m.R
    K = P @ H.T @ np.linalg.inv(S)
    x2 = x + K @ y
    for i in (3, 4, 5):
        x2[i] = wrap_angle(float(x2[i]))
    IKH = np.eye(STATE_SIZE) - K @ H
    return x2, IKH @ P @ IKH.T + K @ m.R @ K.T


def _spd(rng: np.random.Generator) -> np.ndarray:
    A = rng.normal(size=(STATE_SIZE, STATE_SIZE))
    return A @ A.T / STATE_SIZE + 0.1 * np.eye(STATE_SIZE)


@pytest.mark.parametrize("idx", [[0, 1, 5], [6, 7, 8, 9, 10, 11], list(range(15)), [3, 4, 5]])
def test_correct_matches_dense_textbook(idx: list[int]) -> None:
    rng = np.random.default_rng(len(idx))
    x = rng.normal(size=STATE_SIZE)
    x[5] = 3.0
    P = _spd(rng)
    A = rng.normal(size=(len(idx), len(idx)))
    R = A @ A.T + 0.05 * np.eye(len(idx))
    z = rng.normal(size=len(idx))
    if 5 in idx:
        z[idx.index(5)] = -3.0  # innovation across the +-pi seam
    m = Measurement.create("t", "/t", 1.0, np.array(idx, dtype=np.int64), z, R)
    x2, P2, outcome = ekf_correct(x, P, m)
    xr, Pr = _dense_correct(x, P, m)
    assert outcome.status == "fused"
    np.testing.assert_allclose(x2, xr, rtol=0, atol=1e-10)
    np.testing.assert_allclose(P2, Pr, rtol=0, atol=1e-10)


def test_compiled_and_python_correct_agree() -> None:
    rng = np.random.default_rng(3)
    x, P = rng.normal(size=STATE_SIZE), _spd(rng)
    m = _meas([0, 1, 5, 6], [1.0, 2.0, 0.5, 0.1], 0.2)
    results = []
    for kernel in (_kernels.correct_inplace, _kernels.correct_inplace.py_func):
        xi, Pi = x.copy(), P.copy()
        w = [np.zeros((15, 15)) for _ in range(5)]
        idx = np.zeros(15, dtype=np.int64)
        status = kernel(
            xi, Pi, m.packed, m.threshold, idx, w[0], w[1], w[2], w[3], w[4], np.zeros(15),
            np.zeros(1),
        )  # fmt: skip
        results.append((status, xi, Pi))
    assert results[0][0] == results[1][0] == _kernels.ACCEPTED
    np.testing.assert_allclose(results[0][1], results[1][1], rtol=0, atol=1e-12)
    np.testing.assert_allclose(results[0][2], results[1][2], rtol=0, atol=1e-12)


def test_mahalanobis_gate_rejects_and_leaves_state() -> None:
    x, P = np.zeros(STATE_SIZE), np.eye(STATE_SIZE)
    m = _meas([0], [10.0], 1.0, threshold=3.0)  # NIS = 100 / 2 = 50 >= 9
    x2, P2, outcome = ekf_correct(x, P, m)
    assert outcome.status == "rejected"
    assert outcome.nis == pytest.approx(50.0)
    np.testing.assert_array_equal(x2, x)
    np.testing.assert_array_equal(P2, P)
    ok = _meas([0], [10.0], 1.0, threshold=8.0)  # 50 < 64
    assert ekf_correct(x, P, ok)[2].status == "fused"


def test_not_positive_definite_innovation_leaves_state() -> None:
    x, P = np.ones(STATE_SIZE), np.zeros((STATE_SIZE, STATE_SIZE))
    m = Measurement.create(
        "t", "/t", 1.0, np.array([0, 1]), np.zeros(2), np.array([[1.0, 2.0], [2.0, 1.0]])
    )
    x2, P2, outcome = ekf_correct(x, P, m)
    assert outcome.status == "failed"
    np.testing.assert_array_equal(x2, x)
    np.testing.assert_array_equal(P2, P)


def _filter() -> Ekf:
    return Ekf(process_noise=np.eye(STATE_SIZE) * 0.01, initial_covariance=np.eye(STATE_SIZE))


def test_first_measurement_initialises_measured_variables() -> None:
    ekf = _filter()
    outcome = ekf.process(_meas([0, 1], [3.0, 4.0], 0.5, stamp=2.0))
    assert outcome.status == "initialized"
    assert ekf.initialized and ekf.last_measurement_time == 2.0
    np.testing.assert_array_equal(ekf.x[:2], [3.0, 4.0])
    assert ekf.P[0, 0] == 0.5 and ekf.P[2, 2] == 1.0


def test_process_predicts_only_forward() -> None:
    ekf = _filter()
    ekf.process(_meas([6], [1.0], 0.01, stamp=1.0))
    ekf.process(_meas([6], [1.0], 0.01, stamp=2.0))
    assert ekf.x[StateIndex.X] == pytest.approx(1.0, abs=0.05)
    before = ekf.x.copy()
    ekf.process(_meas([6], [1.0], 0.01, stamp=1.5))  # older: correct only, time unchanged
    assert ekf.last_measurement_time == 2.0
    assert ekf.x[StateIndex.X] == pytest.approx(before[StateIndex.X])


def test_covariance_stays_symmetric_positive_definite_over_long_run() -> None:
    rng = np.random.default_rng(11)
    ekf = Ekf(process_noise=np.diag(np.linspace(0.01, 0.1, 15)), initial_covariance=np.eye(15))
    t = 0.0
    ekf.process(_meas([0, 1, 5], [0.0, 0.0, 0.0], 0.1, stamp=t))
    for step in range(20000):
        t += 0.02
        if step % 3 == 0:
            m = _meas([6, 7, 11], list(rng.normal([1.0, 0.0, 0.3], 0.05)), 0.0025, stamp=t)
        else:
            m = _meas([3, 4, 5, 9, 10, 11, 12, 13, 14],
                      list(rng.normal(0.0, 0.01, 9)), 0.0001, stamp=t)  # fmt: skip
        ekf.process(m)
    assert ekf.is_finite()
    np.testing.assert_array_equal(ekf.P, ekf.P.T)
    assert np.linalg.eigvalsh(ekf.P).min() > 0.0


def test_unobserved_covariance_entries_are_flushed_not_subnormal() -> None:
    Q = np.zeros((STATE_SIZE, STATE_SIZE))
    ekf = Ekf(process_noise=Q, initial_covariance=np.eye(STATE_SIZE) * 1e-9)
    ekf.process(_meas([0], [0.0], 1.0, stamp=0.0))
    for k in range(1, 3000):
        ekf.process(_meas([0, 1, 2, 3, 4, 5], [0.0] * 6, 1e-9, stamp=k * 0.01))
    tiny = np.abs(ekf.P[(ekf.P != 0.0)])
    assert tiny.size == 0 or tiny.min() >= np.finfo(np.float64).tiny


def test_pure_and_stateful_filters_agree() -> None:
    Q = np.eye(STATE_SIZE) * 0.02
    ekf = Ekf(process_noise=Q, initial_covariance=np.eye(STATE_SIZE))
    ekf.initialized = True
    x, P = ekf.x.copy(), ekf.P.copy()
    m = _meas([0, 6], [1.0, 0.5], 0.1)
    ekf.predict(0.1)
    ekf.correct(m)
    x, P = ekf_predict(x, P, 0.1, Q)
    x, P, _ = ekf_correct(x, P, m)
    np.testing.assert_allclose(ekf.x, x, rtol=0, atol=1e-12)
    np.testing.assert_allclose(ekf.P, P, rtol=0, atol=1e-12)


def test_bad_filter_parameters_are_config_errors() -> None:
    with pytest.raises(ConfigError, match="15x15"):
        Ekf(process_noise=np.eye(14), initial_covariance=np.eye(15))
    bad = np.eye(15)
    bad[0, 1] = 1.0
    with pytest.raises(ConfigError, match="symmetric"):
        Ekf(process_noise=bad, initial_covariance=np.eye(15))
    with pytest.raises(ConfigError, match="initial_state"):
        Ekf(process_noise=np.eye(15), initial_covariance=np.eye(15), initial_state=[np.nan] * 15)


def test_measurement_shapes_are_checked() -> None:
    with pytest.raises(DataError, match="2 variables needs z of shape"):
        Measurement.create("s", "/t", 0.0, np.array([0, 1]), np.zeros(3), np.eye(2))
    with pytest.raises(DataError, match="ascending state indices"):
        Measurement.create("s", "/t", 0.0, np.array([1, 1]), np.zeros(2), np.eye(2))
    with pytest.raises(DataError, match="at least one variable"):
        Measurement.create("s", "/t", 0.0, np.array([], dtype=int), np.zeros(0), np.eye(0))
    ekf = Ekf(process_noise=np.eye(15), initial_covariance=np.eye(15))
    outside = Measurement.create("s", "/t", 1.0, [3, 15], [0.0, 0.0], np.eye(2))
    with pytest.raises(DataError, match="state index 15 is outside the filter's state of 15"):
        ekf.process(outside)


def test_packed_measurement_round_trips() -> None:
    R = np.array([[1.0, 0.2], [0.2, 2.0]])
    m = Measurement.create("s", "/t", 0.0, [3, 6], [0.5, 1.5], R)
    assert m.size == 2 and m.variables() == ("roll", "vx")
    np.testing.assert_array_equal(m.indices, [3, 6])
    np.testing.assert_array_equal(m.z, [0.5, 1.5])
    np.testing.assert_array_equal(m.R, R)
    np.testing.assert_array_equal(m.is_angle(), [True, False])


def test_dense_kernel_matches_the_textbook_plain_and_robust() -> None:
    rng = np.random.default_rng(11)
    n, m = 18, 2
    B = rng.normal(size=(n, n))
    P = B @ B.T / n + np.eye(n) * 0.1
    x = rng.normal(size=n) * 0.1
    H = rng.normal(size=(m, n))
    R = np.diag([0.2, 0.1])
    for y, robust in ((np.array([0.3, -0.2]), math.inf), (np.array([9.0, -7.0]), 1.0)):
        x2, P2, nis = x.copy(), P.copy(), np.empty(1)
        status = _kernels.dense_correct_inplace(x2, P2, H, y, R, math.inf, robust, nis, _ANGLES)
        assert status == _kernels.ACCEPTED
        S = H @ P @ H.T + R
        assert nis[0] == pytest.approx(float(y @ np.linalg.solve(S, y)), rel=1e-12)
        # the robust update fuses the outlier with R scaled by sqrt(NIS) / k (Huber)
        scale = 1.0 if nis[0] <= robust**2 else math.sqrt(nis[0]) / robust
        want_x, want_P = _textbook_update(x, P, H, y, R * scale)
        assert scale > 1.0 or math.isinf(robust)
        np.testing.assert_allclose(x2, want_x, atol=1e-12)
        np.testing.assert_allclose(P2, want_P, atol=1e-12)
        np.testing.assert_array_equal(P2, P2.T)


def test_dense_kernel_leaves_the_state_on_rejection_and_failure() -> None:
    n = 17
    P, x = np.eye(n), np.zeros(n)
    H = np.zeros((1, n))
    H[0, 0] = 1.0
    H_inf = H.copy()
    H_inf[0, 0] = math.inf
    cases = [
        (H, np.array([50.0]), np.eye(1), _kernels.REJECTED),  # 50 sigma against a 5-sigma gate
        (H, np.array([0.1]), -np.eye(1) * 2.0, _kernels.NOT_POSITIVE_DEFINITE),  # S < 0
        (H, np.array([math.nan]), np.eye(1), _kernels.NOT_POSITIVE_DEFINITE),
        (H_inf, np.array([0.1]), np.eye(1), _kernels.NOT_POSITIVE_DEFINITE),
    ]
    for Hc, y, R, expected in cases:
        x2, P2, nis = x.copy(), P.copy(), np.empty(1)
        assert (
            _kernels.dense_correct_inplace(x2, P2, Hc, y, R, 5.0, math.inf, nis, _ANGLES)
            == expected
        )
        np.testing.assert_array_equal(x2, x)
        np.testing.assert_array_equal(P2, P)
