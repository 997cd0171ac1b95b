"""``<sensor>_covariance_scale``: parsed strictly, and a constant factor on the noise of every
part a sensor's messages give (two_d_mode's pinned variables keep their own variance)."""

from __future__ import annotations

import numpy as np
import pytest

from roboloc.errors import ConfigError
from roboloc.frames import quaternion_from_rpy
from roboloc.localize.runner import Localizer
from tests._records import T0_NS, config, imu_msg, odom_msg, pose_msg, update_vector

G = 9.80665
ODOM = {"odom0": "/odom", "odom0_config": update_vector("x", "y", "yaw", "vx", "vyaw")}


def test_the_scale_defaults_to_1_and_is_read_per_sensor() -> None:
    parsed = config({**ODOM, "odom0_covariance_scale": 4, "pose0": "/p",
                     "pose0_config": update_vector("x", "y")})  # fmt: skip
    assert {s.name: s.covariance_scale for s in parsed.sensors} == {"odom0": 4.0, "pose0": 1.0}


@pytest.mark.parametrize(
    ("value", "message"),
    [
        (0.0, "'odom0_covariance_scale' parameter must be greater than 0. Got 0"),
        (-2.0, "'odom0_covariance_scale' parameter must be greater than 0. Got -2"),
        (float("inf"), "'odom0_covariance_scale' parameter must be a finite number"),
        ("big", "'odom0_covariance_scale' parameter must be a number"),
    ],
)
def test_a_bad_scale_is_a_config_error(value: object, message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        config({**ODOM, "odom0_covariance_scale": value})


def test_a_model_sensor_does_not_take_the_key() -> None:
    params = {"wheels0": "/w", "wheels0_track": 0.5, "wheels0_covariance_scale": 2.0}
    with pytest.raises(ConfigError, match="wheels0_covariance_scale"):
        config(params)


def _odom_parts(scale: float | None, *, two_d: bool = False) -> dict[str, np.ndarray]:
    params: dict[str, object] = {"frequency": 50, **ODOM, "two_d_mode": two_d}
    if scale is not None:
        params["odom0_covariance_scale"] = scale
    loc = Localizer(config(params))
    msg = odom_msg(
        T0_NS, (1.0, 2.0, 0.0), rpy=(0.0, 0.0, 0.3), linear=(0.5, 0.0, 0.0),
        angular=(0.0, 0.0, 0.1), pose_covariance=np.diag([0.5, 0.6, 0.7, 0.8, 0.9, 0.4]),
        twist_covariance=np.diag([0.1, 0.2, 0.3, 0.4, 0.5, 0.06]),
    )  # fmt: skip
    return {m.source: m.R.copy() for m in loc.pipeline.convert("/odom", msg)}


def test_the_scale_multiplies_the_pose_and_twist_noise() -> None:
    plain, scaled = _odom_parts(None), _odom_parts(2.5)
    assert set(scaled) == {"odom0_pose", "odom0_twist"}
    np.testing.assert_array_equal(scaled["odom0_pose"], np.diag([0.5, 0.6, 0.4]) * 2.5)
    np.testing.assert_array_equal(scaled["odom0_twist"], np.diag([0.1, 0.06]) * 2.5)
    for source, R in plain.items():
        np.testing.assert_allclose(scaled[source], R * 2.5, rtol=1e-15)
    # 1, written or not, changes nothing
    for source, R in _odom_parts(1.0).items():
        np.testing.assert_array_equal(R, plain[source])


def test_two_d_mode_pinned_variables_keep_their_variance() -> None:
    parts = _odom_parts(100.0, two_d=True)
    # the pose part: x, y and yaw measured, z, roll, pitch, vz, vroll, vpitch, az pinned at 1e-6
    pinned = [1e-6] * 3
    np.testing.assert_allclose(
        np.diag(parts["odom0_pose"]), [50.0, 60.0, *pinned, 40.0, *pinned, 1e-6], rtol=1e-15
    )
    assert np.count_nonzero(parts["odom0_pose"] - np.diag(np.diag(parts["odom0_pose"]))) == 0


def test_imu_parts_and_pose_sensor_are_scaled() -> None:
    imu_config = update_vector("roll", "pitch", "yaw", "vroll", "vpitch", "vyaw", "ax", "ay", "az")
    params = {"frequency": 50, "imu0": "/imu", "imu0_config": imu_config,
              "imu0_covariance_scale": 0.5, "pose0": "/p",
              "pose0_config": update_vector("x", "y"), "pose0_covariance_scale": 3.0}  # fmt: skip
    loc = Localizer(config(params))
    msg = imu_msg(
        T0_NS, q_xyzw=quaternion_from_rpy(0.1, -0.2, 0.3), angular_velocity=(0.01, 0.02, 0.3),
        linear_acceleration=(0.5, -0.2, G), orientation_covariance=np.diag([0.01, 0.02, 0.03]),
        angular_velocity_covariance=np.diag([0.004, 0.005, 0.006]),
        linear_acceleration_covariance=np.diag([0.7, 0.8, 0.9]),
    )  # fmt: skip
    parts = {m.source: m.R for m in loc.pipeline.convert("/imu", msg)}
    np.testing.assert_allclose(parts["imu0_orientation"], np.diag([0.005, 0.01, 0.015]))
    np.testing.assert_allclose(parts["imu0_angular_velocity"], np.diag([0.002, 0.0025, 0.003]))
    np.testing.assert_allclose(parts["imu0_acceleration"], np.diag([0.35, 0.4, 0.45]))
    (fix,) = loc.pipeline.convert("/p", pose_msg(T0_NS, (1.0, 2.0, 0.0), covariance=0.25))
    np.testing.assert_allclose(fix.R, np.diag([0.75, 0.75]))
