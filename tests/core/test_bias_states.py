"""Bias states after the 15: augmented prediction, dense correction, models, k = 0 unchanged."""

from __future__ import annotations

import math

import numpy as np
import pytest

from roboloc.core import _kernels
from roboloc.core.ekf import Ekf, ekf_correct, ekf_predict
from roboloc.core.layout import BiasState
from roboloc.core.measurement import Measurement
from roboloc.core.models import (
    DiffDriveWheelSpeeds,
    Heading,
    ModelMeasurement,
    Position,
    RangeBearingToLandmark,
    RangeToBeacon,
    numerical_jacobian,
)
from roboloc.core.motion import transition, transition_jacobian
from roboloc.core.state import STATE_SIZE, StateIndex
from roboloc.core.ukf import Ukf
from roboloc.errors import ConfigError, DataError

BEACONS = ((0.0, 0.0), (6.0, 0.0), (6.0, 5.0), (0.0, 5.0))
N = STATE_SIZE


def _spd(rng: np.random.Generator, n: int) -> np.ndarray:
    A = rng.normal(size=(n, n))
    return A @ A.T / n + 0.1 * np.eye(n)


def _state(rng: np.random.Generator, k: int) -> np.ndarray:
    x = rng.normal(size=N + k)
    x[3:6] = rng.uniform(-0.8, 0.8, size=3)
    return x


def _filter(biases: tuple[BiasState, ...], **kwargs: object) -> Ekf:
    return Ekf(
        process_noise=0.01 * np.eye(N),
        initial_covariance=np.eye(N),
        biases=biases,
        **kwargs,  # type: ignore[arg-type]
    )


@pytest.mark.parametrize("cls", [Ekf, Ukf])
def test_static_robot_learns_a_range_bias(cls: type[Ekf] | type[Ukf]) -> None:
    """4 beacons, ranges +0.5 m long: the bias and the position within 0.05 m (either filter)."""
    rng = np.random.default_rng(7)
    truth = np.array([2.0, 3.0])
    initial = np.zeros(N)
    initial[0:2] = (2.6, 2.5)  # 0.78 m off
    ekf = cls(
        process_noise=np.diag([1e-4] * 6 + [1e-3] * 6 + [1e-3] * 3),
        initial_covariance=np.diag([1.0, 1.0] + [1e-2] * 13),
        initial_state=initial,
        biases=(BiasState("range0_bias", initial=0.0, variance=4.0, noise=1e-8),),
    )
    ekf.initialized = True
    models = [
        RangeToBeacon(np.array([bx, by, 0.0]), planar=True, bias_index=N) for bx, by in BEACONS
    ]
    still = [2, 3, 4, 6, 7, 8, 9, 10, 11]  # z, roll, pitch and the twist are 0 (the robot is still)
    for step in range(400):
        t = 0.05 * (step + 1)
        ekf.process(Measurement.create("odom", "/odom", t, still, np.zeros(9), 1e-4 * np.eye(9)))
        model = models[step % 4]
        true_range = math.hypot(truth[0] - model.beacon[0], truth[1] - model.beacon[1])
        z = np.array([true_range + 0.5 + rng.normal(0.0, 0.05)])
        outcome = ekf.process(ModelMeasurement("range0", "/uwb", t, model, z, np.array([[0.0025]])))
        assert outcome.status == "fused"
    assert abs(ekf.x[N] - 0.5) < 0.05
    assert float(np.hypot(*(ekf.x[0:2] - truth))) < 0.05
    # the estimate is consistent: the errors are within 3 sigma of the filter's belief, which
    # shrank from the prior's 2 m
    assert abs(ekf.x[N] - 0.5) < 3.0 * math.sqrt(ekf.P[N, N])
    assert math.sqrt(ekf.P[N, N]) < 0.02


@pytest.mark.parametrize("dynamic", [False, True])
def test_prediction_matches_a_dense_textbook_ekf(dynamic: bool) -> None:
    rng = np.random.default_rng(11)
    k, dt = 3, 0.07
    biases = tuple(
        BiasState(f"b{i}", initial=0.0, variance=1.0, noise=0.01 * (i + 1)) for i in range(k)
    )
    x, P = _state(rng, k), _spd(rng, N + k)
    Q = np.diag(rng.uniform(0.001, 0.05, size=N))
    F = np.eye(N + k)
    F[:N, :N] = transition_jacobian(x[:N], dt)
    Qn = np.zeros((N + k, N + k))
    scale = float(np.sum(x[6:12] ** 2)) if dynamic else 1.0
    Qn[:N, :N] = Q * dt
    if dynamic:
        Qn[:6, :6] *= scale
    Qn[N:, N:] = np.diag([b.noise for b in biases]) * dt
    expected_P = F @ P @ F.T + Qn
    expected_x = np.concatenate((transition(x[:N], dt), x[N:]))

    x2, P2 = ekf_predict(
        x, P, dt, Q, dynamic_process_noise=dynamic, bias_noise=[b.noise for b in biases]
    )
    np.testing.assert_allclose(x2, expected_x, rtol=0, atol=1e-10)
    np.testing.assert_allclose(P2, expected_P, rtol=0, atol=1e-10)
    ekf = Ekf(
        process_noise=Q, initial_covariance=np.eye(N), biases=biases, dynamic_process_noise=dynamic
    )
    ekf.x[:], ekf.P[:] = x, P
    ekf.predict(dt)
    np.testing.assert_array_equal(ekf.x, x2)
    np.testing.assert_array_equal(ekf.P, P2)


def _textbook_update(
    x: np.ndarray, P: np.ndarray, H: np.ndarray, y: np.ndarray, R: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    S = H @ P @ H.T + R
    K = P @ H.T @ np.linalg.inv(S)
    I_KH = np.eye(x.shape[0]) - K @ H
    return x + K @ y, I_KH @ P @ I_KH.T + K @ R @ K.T


def test_direct_measurement_with_a_bias_row_matches_the_textbook() -> None:
    rng = np.random.default_rng(5)
    k = 2
    x, P = _state(rng, k), _spd(rng, N + k)
    idx = [6, 11]
    z = np.array([0.4, 0.2])
    R = np.diag([0.01, 0.002])
    m = Measurement(
        "twist0_twist",
        "/odom",
        1.0,
        Measurement.create("", "", 1.0, idx, z, R).packed,
        biases=((1, N + 1, 1.0),),
    )
    H = np.zeros((2, N + k))
    H[0, 6] = H[1, 11] = H[1, N + 1] = 1.0
    y = z - H @ x
    want_x, want_P = _textbook_update(x, P, H, y, R)
    x2, P2, outcome = ekf_correct(x, P, m)
    assert outcome.status == "fused"
    np.testing.assert_allclose(x2, want_x, atol=1e-10)
    np.testing.assert_allclose(P2, want_P, atol=1e-10)


def test_range_with_bias_and_scale_states_matches_the_textbook() -> None:
    rng = np.random.default_rng(9)
    x, P = _state(rng, 2), _spd(rng, N + 2)
    x[3:5] = 0.0
    x[N], x[N + 1] = 0.3, 0.05  # offset, scale
    model = RangeToBeacon(
        np.array([4.0, -2.0, 1.0]), lever=np.array([0.2, 0.1, 0.0]), bias_index=N, scale_index=N + 1
    )
    d = np.linalg.norm(model._delta(x)[0])
    assert model.h(x)[0] == pytest.approx(1.05 * d + 0.3, abs=1e-12)
    H = model.jacobian(x)
    np.testing.assert_allclose(H, numerical_jacobian(model, x), atol=1e-7)
    assert H[0, N] == 1.0 and H[0, N + 1] == pytest.approx(d)
    z = np.array([model.h(x)[0] + 0.2])
    m = ModelMeasurement("range0", "/uwb", 1.0, model, z, np.array([[0.04]]))
    want_x, want_P = _textbook_update(x, P, H, z - model.h(x), m.R)
    x2, P2, _ = ekf_correct(x, P, m)
    np.testing.assert_allclose(x2, want_x, atol=1e-10)
    np.testing.assert_allclose(P2, want_P, atol=1e-10)


@pytest.mark.parametrize(
    "model",
    [
        RangeToBeacon(np.array([3.0, 1.0, 0.5]), lever=np.array([0.1, -0.2, 0.3])),
        RangeBearingToLandmark(np.array([3.0, 1.0, 0.0]), lever=np.array([0.1, 0.2, 0.0])),
        Position(dims=3, lever=np.array([0.3, 0.1, 0.0])),
        Heading(offset=0.1),
        DiffDriveWheelSpeeds(0.4),
    ],
)
def test_models_take_their_size_from_the_state(model: object) -> None:
    from roboloc.core.models import MeasurementModel

    assert isinstance(model, MeasurementModel)
    rng = np.random.default_rng(2)
    x = _state(rng, 3)
    J = model.jacobian(x)
    assert J.shape == (model.size, N + 3)
    np.testing.assert_allclose(J, numerical_jacobian(model, x), atol=1e-6)
    np.testing.assert_array_equal(J[:, N:], 0.0)
    np.testing.assert_array_equal(J[:, :N], model.jacobian(x[:N]))
    np.testing.assert_array_equal(model.h(x), model.h(x[:N]))


def test_without_bias_states_the_compiled_kernels_run_bit_for_bit() -> None:
    rng = np.random.default_rng(4)
    Q = np.diag(rng.uniform(0.001, 0.05, size=N))
    ekf = Ekf(process_noise=Q, initial_covariance=np.eye(N))
    assert ekf.size == N and ekf.x.shape == (N,) and ekf.P.shape == (N, N)
    x, P = _state(rng, 0), _spd(rng, N)
    ekf.x[:], ekf.P[:] = x, P
    J, work = np.zeros((N, N)), np.zeros((N, N))
    for step in range(20):
        ekf.predict(0.05)
        _kernels.predict_inplace(x, P, 0.05, Q, False, J, work)
        m = Measurement.create(
            "p", "/p", 1.0, [0, 1, 5, 6, 11], rng.normal(size=5), 0.05 * np.eye(5)
        )
        outcome = ekf.correct(m)
        R, L, rows, K, A = (np.zeros((N, N)) for _ in range(5))
        idx, y, nis = np.zeros(N, dtype=np.int64), np.zeros(N), np.zeros(1)
        status = _kernels.correct_inplace(
            x, P, m.packed, m.threshold, idx, R, L, rows, K, A, y, nis
        )
        assert outcome.status == ("fused", "rejected", "failed")[status], step
        np.testing.assert_array_equal(ekf.x, x)
        np.testing.assert_array_equal(ekf.P, P)


def test_initialising_from_a_biased_reading_removes_the_bias() -> None:
    ekf = _filter((BiasState("twist0_yaw_rate_bias", initial=0.02, variance=1e-4),))
    packed = Measurement.create("", "", 1.0, [6, 11], [1.0, 0.12], 0.01 * np.eye(2)).packed
    ekf.process(Measurement("twist0_twist", "/odom", 1.0, packed, biases=((1, N, 1.0),)))
    assert ekf.x[StateIndex.VYAW] == pytest.approx(0.10)
    assert ekf.x[StateIndex.VX] == 1.0


def test_bias_state_checks() -> None:
    with pytest.raises(
        ConfigError, match=r"initial variance of the bias 'b' must be a positive number"
    ):
        BiasState("b", variance=-1.0)
    with pytest.raises(
        ConfigError, match=r"random-walk noise of the bias 'b' must be a non-negative"
    ):
        BiasState("b", noise=-1e-6)
    with pytest.raises(ConfigError, match=r"initial value of the bias 'b' must be finite"):
        BiasState("b", initial=math.nan)
    with pytest.raises(ConfigError, match=r"distinct names"):
        _filter((BiasState("b"), BiasState("b")))
    with pytest.raises(ConfigError, match=r"distinct names"):  # the UKF takes bias states too
        Ukf(process_noise=np.eye(N), initial_covariance=np.eye(N),
            biases=(BiasState("b"), BiasState("b")))  # fmt: skip
    ukf = Ukf(process_noise=np.eye(N), initial_covariance=np.eye(N),
              biases=(BiasState("b", initial=0.2, variance=0.5),))  # fmt: skip
    assert ukf.size == N + 1 and ukf.x[N] == 0.2 and ukf.P[N, N] == 0.5
    with pytest.raises(
        DataError, match=r"bias_index of a RangeToBeacon must be a bias state \(>= 15\)"
    ):
        RangeToBeacon(np.zeros(3), bias_index=5)
    with pytest.raises(DataError, match=r"needs a state of more than 15 variables. Got 15"):
        RangeToBeacon(np.zeros(3), bias_index=15).h(np.zeros(N))
    with pytest.raises(DataError, match=r"bias_noise must have 1 entries"):
        ekf_predict(np.zeros(N + 1), np.eye(N + 1), 0.1, np.eye(N), bias_noise=[0.1, 0.2])


def test_a_bias_row_the_filter_lacks_is_a_data_error() -> None:
    packed = Measurement.create("", "", 1.0, [11], [0.1], [[0.01]]).packed
    m = Measurement("twist0_twist", "/odom", 1.0, packed, biases=((0, N, 1.0),))
    ekf = Ekf(process_noise=np.eye(N), initial_covariance=np.eye(N))
    ekf.initialized = True
    with pytest.raises(
        DataError, match=r"twist0_twist: the bias term \(row 0, state 15\) does not fit"
    ):
        ekf.correct(m)
    with pytest.raises(DataError, match=r"does not fit a measurement of 1 variables"):
        Ukf(process_noise=np.eye(N), initial_covariance=np.eye(N)).correct(m)


def test_augmented_prediction_caps_angles_with_their_cross_terms() -> None:
    rng = np.random.default_rng(21)
    k = 2
    x = _state(rng, k)
    A = rng.normal(size=(N + k, N + k))
    P = A @ A.T + np.eye(N + k) * 20.0  # angle variances above pi^2, correlated with the biases
    Q = np.eye(N) * 0.01
    noise = np.array([1e-3, 2e-3])
    x2, P2 = ekf_predict(x, P, 0.05, Q, bias_noise=noise)
    F = np.eye(N + k)
    F[:N, :N] = transition_jacobian(x[:N], 0.05)
    G = np.zeros((N + k, N + k))
    G[:N, :N] = 0.05 * Q
    G[N:, N:] = np.diag(0.05 * noise)
    uncapped = F @ P @ F.T + G
    d = np.ones(N + k)
    for a in (3, 4, 5):
        d[a] = min(1.0, math.sqrt(_kernels.ANGLE_VARIANCE_CAP / uncapped[a, a]))
    assert np.all(d[3:6] < 1.0)
    np.testing.assert_allclose(x2[:N], transition(x[:N], 0.05), atol=1e-12)
    np.testing.assert_allclose(P2, d[:, None] * uncapped * d[None, :], rtol=1e-10, atol=1e-10)
    assert np.linalg.eigvalsh(P2).min() > 0.0
