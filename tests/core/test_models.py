"""Measurement models: analytic Jacobians, and the EKF localizing with ranges and bearings."""

from __future__ import annotations

import numpy as np
import pytest

from roboloc.core.ekf import Ekf, ekf_correct
from roboloc.core.models import (
    DiffDriveWheelSpeeds,
    Heading,
    MeasurementModel,
    ModelMeasurement,
    Position,
    RangeBearingToLandmark,
    RangeToBeacon,
    numerical_jacobian,
)
from roboloc.core.state import STATE_SIZE, StateIndex
from roboloc.errors import DataError

MODELS: list[MeasurementModel] = [
    RangeToBeacon(np.array([3.0, -1.0, 2.0]), lever=np.array([0.2, 0.1, 0.3])),
    RangeToBeacon(np.array([3.0, -1.0, 2.0]), planar=True, bias=0.1),
    RangeBearingToLandmark(np.array([4.0, 2.0, 0.0])),
    RangeBearingToLandmark(np.array([-4.0, 2.0, 0.0]), lever=np.array([0.3, -0.1, 0.0])),
    Position(2),
    Position(3, lever=np.array([0.5, 0.2, 1.0])),
    Heading(offset=0.3),
    DiffDriveWheelSpeeds(0.4),
]


@pytest.mark.parametrize("model", MODELS, ids=lambda m: type(m).__name__)
def test_analytic_jacobian_matches_numerical(model: MeasurementModel) -> None:
    rng = np.random.default_rng(5)
    for _ in range(5):
        x = rng.normal(size=STATE_SIZE)
        x[StateIndex.YAW] = rng.uniform(-np.pi, np.pi)
        np.testing.assert_allclose(model.jacobian(x), numerical_jacobian(model, x), atol=1e-6)


def test_bearing_residual_wraps() -> None:
    model = RangeBearingToLandmark(np.array([1.0, 0.0, 0.0]))
    r = model.residual(np.array([1.0, np.pi - 0.05]), np.array([1.0, -np.pi + 0.05]))
    assert r[1] == pytest.approx(-0.1)


def _filter(P0: float = 4.0) -> Ekf:
    return Ekf(process_noise=np.eye(STATE_SIZE) * 1e-4, initial_covariance=np.eye(STATE_SIZE) * P0)


def test_ranges_to_four_beacons_localize_a_static_robot() -> None:
    rng = np.random.default_rng(1)
    beacons = [np.array(b, dtype=float) for b in ([0, 0, 0], [10, 0, 0], [10, 8, 0], [0, 8, 0])]
    truth = np.array([3.0, 5.0, 0.0])
    ekf = _filter()
    ekf.x[0:2] = [5.0, 4.0]
    t = 0.0
    for _ in range(50):
        for b in beacons:
            t += 0.01
            model = RangeToBeacon(b, planar=True)
            z = np.array([np.linalg.norm(truth[:2] - b[:2]) + rng.normal(0, 0.05)])
            ekf.process(ModelMeasurement("uwb", "/uwb", t, model, z, np.eye(1) * 0.0025))
    assert np.linalg.norm(ekf.x[:2] - truth[:2]) < 0.05
    assert np.linalg.eigvalsh(ekf.P).min() > 0.0


def test_range_bearing_observations_fix_position_and_heading() -> None:
    rng = np.random.default_rng(2)
    landmarks = [np.array([4.0, 1.0, 0.0]), np.array([-2.0, 3.0, 0.0]), np.array([1.0, -4.0, 0.0])]
    x_true, y_true, yaw_true = 0.5, 0.2, 0.7
    ekf = _filter(P0=0.5)
    t = 0.0
    for _ in range(60):
        for lm in landmarks:
            t += 0.01
            model = RangeBearingToLandmark(lm)
            dx, dy = lm[0] - x_true, lm[1] - y_true
            z = np.array([np.hypot(dx, dy), np.arctan2(dy, dx) - yaw_true])
            z += rng.normal(0, [0.05, 0.02])
            R = np.diag([0.0025, 0.0004])
            ekf.process(ModelMeasurement("cam", "/cam", t, model, z, R))
    assert abs(ekf.x[0] - x_true) < 0.03 and abs(ekf.x[1] - y_true) < 0.03
    assert abs(ekf.x[StateIndex.YAW] - yaw_true) < 0.02


def test_wheel_speeds_give_forward_and_turn_rate() -> None:
    ekf = _filter(P0=1.0)
    model = DiffDriveWheelSpeeds(0.5)
    for k in range(40):
        z = np.array([0.9, 1.1])  # vx = 1.0, vyaw = 0.2 / 0.5 = 0.4
        ekf.process(ModelMeasurement("wheels", "/w", 0.02 * k, model, z, np.eye(2) * 1e-4))
    assert ekf.x[StateIndex.VX] == pytest.approx(1.0, abs=0.01)
    assert ekf.x[StateIndex.VYAW] == pytest.approx(0.4, abs=0.01)


def test_model_gate_rejects_and_keeps_state() -> None:
    x, P = np.zeros(STATE_SIZE), np.eye(STATE_SIZE) * 0.01
    model = RangeToBeacon(np.array([5.0, 0.0, 0.0]), planar=True)
    far = ModelMeasurement("uwb", "/uwb", 0.0, model, np.array([50.0]), np.eye(1) * 0.01, 3.0)
    x2, P2, outcome = ekf_correct(x, P, far)
    assert outcome.status == "rejected"
    np.testing.assert_array_equal(x2, x)
    np.testing.assert_array_equal(P2, P)


def test_model_measurement_validates_shapes_and_noise() -> None:
    model = RangeBearingToLandmark(np.zeros(3))
    with pytest.raises(DataError, match=r"needs z of shape \(2,\)"):
        ModelMeasurement("cam", "/c", 0.0, model, np.zeros(1), np.eye(2))
    with pytest.raises(DataError, match="not finite"):
        ModelMeasurement("cam", "/c", 0.0, model, np.array([np.nan, 0.0]), np.eye(2))
    with pytest.raises(DataError, match="positive variances"):
        ModelMeasurement("cam", "/c", 0.0, model, np.zeros(2), -np.eye(2))
    with pytest.raises(DataError, match="2 or 3"):
        Position(4)
    with pytest.raises(DataError, match="positive length"):
        DiffDriveWheelSpeeds(0.0)


def test_first_model_measurement_initializes_from_prior() -> None:
    ekf = _filter()
    model = Heading()
    outcome = ekf.process(ModelMeasurement("yaw", "/yaw", 1.0, model, np.array([0.5]), np.eye(1)))
    assert outcome.status == "initialized" and ekf.initialized
    assert 0.0 < ekf.x[StateIndex.YAW] < 0.5
