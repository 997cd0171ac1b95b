"""The accelerometer as the direction of gravity (imuN_gravity): model, reading, keys, filter."""

from __future__ import annotations

import math

import numpy as np
import pytest

from roboloc.config import GRAVITY_TIME_CONSTANT_S, GravitySettings
from roboloc.core.layout import OMNI_3D
from roboloc.core.models import numerical_jacobian
from roboloc.core.strapdown import exp_so3
from roboloc.errors import ConfigError
from roboloc.frames import matrix_from_rpy
from roboloc.localize.runner import Localizer
from roboloc.sensing._checks import DropError
from roboloc.sensing._gravity import GravityDirection, GravityLowPass, gravity_reading

from .._records import NS_PER_S, T0_NS, config, drive, imu_msg, update_vector

G = 9.80665
IMU = "/imu/data"
ATTITUDES = [
    (0.0, 0.0, 0.0),
    (0.3, -0.2, 1.0),
    (-2.5, 0.7, -3.0),
    (1.2, 1.45, 0.4),
    (0.1, -1.5, 2.0),
]


def _state(roll: float, pitch: float, yaw: float) -> np.ndarray:
    x = np.zeros(OMNI_3D.size)
    x[OMNI_3D.index("roll") : OMNI_3D.index("roll") + 3] = (roll, pitch, yaw)
    return x


@pytest.mark.parametrize("rpy", ATTITUDES)
def test_the_model_is_gravity_in_the_body_frame(rpy: tuple[float, float, float]) -> None:
    model = GravityDirection(G)
    x = _state(*rpy)
    expected = matrix_from_rpy(*rpy).T @ np.array([0.0, 0.0, G])
    np.testing.assert_allclose(model.h(x), expected, atol=1e-12)
    np.testing.assert_allclose(model.jacobian(x), numerical_jacobian(model, x), atol=1e-7)


def test_a_reading_is_the_direction_scaled_to_gravity_with_adaptive_noise() -> None:
    settings = GravitySettings(variance=0.25, norm_tolerance=2.0)
    base_from_imu = matrix_from_rpy(0.0, 0.0, math.pi / 2)  # the IMU yawed by 90 degrees
    accel = np.array([0.0, 1.0, 10.0])  # |f| = 10.05: 0.24 above g
    cov = np.diag([0.01, 0.02, 0.03]).reshape(-1)
    z, R = gravity_reading(accel, cov, base_from_imu, gravity=G, settings=settings)
    norm = math.sqrt(101.0)
    np.testing.assert_allclose(z, base_from_imu @ accel * G / norm, atol=1e-12)
    assert np.linalg.norm(z) == pytest.approx(G)
    expected = 0.02 * (G / norm) ** 2 + 0.25 + (norm - G) ** 2
    np.testing.assert_allclose(R, np.eye(3) * expected, rtol=1e-12)
    # a covariance marked "not provided" (-1 first) adds nothing of its own
    unknown = np.zeros(9)
    unknown[0] = -1.0
    _, R2 = gravity_reading(accel, unknown, np.eye(3), gravity=G, settings=settings)
    assert R2[0, 0] == pytest.approx(0.25 + (norm - G) ** 2)


@pytest.mark.parametrize(
    ("accel", "reason", "match"),
    [
        ((0.0, 0.0, 12.0), "accelerating", r"norm is 12 m/s\^2, \+2.19 from gravity"),
        ((0.0, 0.0, 7.5), "accelerating", r"norm is 7.5 m/s\^2, -2.31 from gravity"),
        ((0.0, 0.0, 0.0), "zero acceleration", r"reads zero"),
        ((0.0, math.nan, 9.8), "non-finite value", r"not finite"),
    ],
)
def test_bad_or_accelerating_samples_are_dropped(
    accel: tuple[float, ...], reason: str, match: str
) -> None:
    settings = GravitySettings(norm_tolerance=2.0)
    with pytest.raises(DropError, match=match) as info:
        gravity_reading(np.array(accel), np.zeros(9), np.eye(3), gravity=G, settings=settings)
    assert info.value.reason == reason


def test_the_low_pass_turns_with_the_gyro_and_averages_the_motion_out() -> None:
    """A body tumbling about a tilted axis, shaken horizontally (5 m/s^2 at 1.3 and 0.9 Hz):
    single samples point up to 36 degrees off gravity; the low-passed vector, turned with the
    gyro, stays within 2.5 degrees of it once it has settled (measured: 2.2; a first-order
    low-pass over 3 s passes 1/17 of 0.9 Hz)."""
    dt, tau = 0.005, 3.0
    rate = np.array([0.4, -0.3, 1.1])  # rad/s, in body axes
    low_pass = GravityLowPass(tau)
    R = matrix_from_rpy(0.2, -0.4, 0.5)  # world_from_body
    worst_sample = worst_filtered = 0.0
    for k in range(round(30.0 / dt)):
        t = k * dt
        shake = 5.0 * np.array(
            [math.sin(2.0 * math.pi * 1.3 * t), math.cos(2.0 * math.pi * 0.9 * t), 0.0]
        )
        f = R.T @ (np.array([0.0, 0.0, G]) + shake)
        up = R.T @ np.array([0.0, 0.0, 1.0])
        v = low_pass.update(f, rate, t)
        if t > 4.0 * tau:
            worst_sample = max(worst_sample, math.acos(min(1.0, f @ up / np.linalg.norm(f))))
            worst_filtered = max(worst_filtered, math.acos(min(1.0, v @ up / np.linalg.norm(v))))
        R = R @ exp_so3(rate * dt)
    assert math.degrees(worst_sample) > 30.0
    assert math.degrees(worst_filtered) < 2.5
    # turned with a wrong rate, the vector follows that rate instead (it trusts the gyro)
    still = GravityLowPass(tau)
    f0 = np.array([0.0, 0.0, G])
    for k in range(200):
        v = still.update(f0, np.array([0.05, 0.0, 0.0]), k * dt)
    assert abs(float(v[1])) > 0.02
    # a restart: a gap longer than the time constant, or a stamp that does not advance
    np.testing.assert_allclose(still.update(np.array([1.0, 2.0, 9.0]), rate, 10.0), [1, 2, 9])
    np.testing.assert_allclose(still.update(np.array([3.0, 2.0, 9.0]), rate, 10.0), [3, 2, 9])
    still.reset()
    assert still.vector is None


def _params(**extra: object) -> dict[str, object]:
    params: dict[str, object] = {
        "frequency": 50,
        "process_model": "imu",
        "imu0": IMU,
        "imu0_config": update_vector(),
        "imu0_gyro_bias": True,
    }
    params.update(extra)
    return params


def test_the_keys_are_parsed_and_checked() -> None:
    (sensor,) = config(_params()).sensors
    assert sensor.gravity is None
    # the IMU-driven model with gyro-bias states: the low-pass is on by default
    (sensor,) = config(_params(imu0_gravity=True)).sensors
    assert sensor.gravity == GravitySettings(time_constant=GRAVITY_TIME_CONSTANT_S)
    assert GRAVITY_TIME_CONSTANT_S == 3.0
    (sensor,) = config(
        _params(imu0_gravity=True, imu0_gravity_variance=0.5, imu0_gravity_norm_tolerance=1.5,
                imu0_gravity_time_constant=0.0)
    ).sensors  # fmt: skip
    assert sensor.gravity == GravitySettings(variance=0.5, norm_tolerance=1.5)
    # without the bias states, or under the peer's model, each sample is fused as it comes
    (sensor,) = config(_params(imu0_gravity=True, imu0_gyro_bias=False)).sensors
    assert sensor.gravity == GravitySettings()
    (sensor,) = config(
        _params(imu0_gravity=True, process_model="omni", imu0_config=update_vector("vyaw"))
    ).sensors
    assert sensor.gravity == GravitySettings()
    (sensor,) = config(
        _params(imu0_gravity=True, imu0_gyro_bias=False, imu0_gravity_time_constant=2.5)
    ).sensors
    assert sensor.gravity == GravitySettings(time_constant=2.5)


@pytest.mark.parametrize(
    ("extra", "match"),
    [
        ({"imu0_gravity_variance": 0.5}, r"'imu0_gravity_variance' parameter only applies"),
        ({"imu0_gravity_norm_tolerance": 1.0}, r"'imu0_gravity_norm_tolerance' parameter only"),
        ({"imu0_gravity": True, "imu0_gravity_variance": -1.0}, r"must be at least 0"),
        ({"imu0_gravity": True, "imu0_gravity_norm_tolerance": 0}, r"must be greater than 0"),
        ({"imu0_gravity_time_constant": 3.0}, r"'imu0_gravity_time_constant' parameter only"),
        ({"imu0_gravity": True, "imu0_gravity_time_constant": -1.0}, r"must be at least 0"),
        ({"imu0_gravity": "yes"}, r"'imu0_gravity'"),
    ],
)
def test_bad_keys_are_errors(extra: dict[str, object], match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        config(_params(**extra))


def _tilted_still(
    roll: float, pitch: float, seconds: float, rate_hz: int = 100
) -> list[tuple[str, object]]:
    """An IMU lying still at ``roll``, ``pitch``, its gyro biased by 0.01 rad/s on x."""
    f = matrix_from_rpy(roll, pitch, 0.0).T @ np.array([0.0, 0.0, G])
    return [
        (IMU, imu_msg(
            T0_NS + k * NS_PER_S // rate_hz, angular_velocity=(0.01, 0.0, 0.0),
            linear_acceleration=f, orientation_covariance=-1.0,
            angular_velocity_covariance=1e-6, linear_acceleration_covariance=1e-3,
        ))
        for k in range(round(seconds * rate_hz))
    ]  # fmt: skip


@pytest.mark.parametrize("filter_kind", ["imu", "omni"])
def test_the_gravity_direction_holds_the_tilt_and_learns_the_gyro_bias(filter_kind: str) -> None:
    """An IMU tilted by (0.35, -0.1), its gyro biased: with imu0_gravity the filter finds the
    tilt (the peer's model starts level) and holds it against the bias; without it the roll
    drifts."""
    roll, pitch = 0.35, -0.1
    stream = _tilted_still(roll, pitch, 20.0)
    imu_keys: dict[str, object] = (
        {} if filter_kind == "imu" else {
            "process_model": "omni", "imu0_config": update_vector("vroll", "vpitch", "vyaw"),
        }
    )  # fmt: skip
    with_gravity = drive(Localizer(config(_params(imu0_gravity=True, **imu_keys))), stream)
    without = drive(Localizer(config(_params(**imu_keys))), stream)
    assert with_gravity is not None and without is not None
    o = with_gravity.layout.index("roll")
    assert with_gravity.x[o] == pytest.approx(roll, abs=0.01)
    assert with_gravity.x[o + 1] == pytest.approx(pitch, abs=0.01)
    assert abs(float(without.x[o]) - roll) > 0.05
    if filter_kind == "imu":
        # driven by the gyro, the roll drifts by the bias unless the bias state takes it (the
        # peer's model splits the gyro reading between its rate state and the bias instead)
        b = with_gravity.layout.index("imu0_gyro_bias_x")
        assert with_gravity.x[b] == pytest.approx(0.01, abs=0.002)
