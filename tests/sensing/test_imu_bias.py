"""An IMU's gyro and accelerometer bias blocks: the keys, the layout, the rows' bias terms
through the mounting rotation, and a bias learnt from a synthetic stream."""

from __future__ import annotations

import math

import numpy as np
import pytest

from roboloc.config import parse_filter_params
from roboloc.core.layout import BiasState
from roboloc.errors import ConfigError
from roboloc.frames import Transform
from roboloc.localize.runner import Localizer, StaticTf
from tests._records import T0_NS, Item, drive, imu_msg, stamps, twist_msg, update_vector

YAW90_MOUNT: StaticTf = (
    "base_link",
    "imu_link",
    Transform.from_xyz_rpy(0, 0, 0, 0, 0, math.pi / 2.0),
)
GYRO = ("imu0_gyro_bias_x", "imu0_gyro_bias_y", "imu0_gyro_bias_z")
ACCEL = ("imu0_accel_bias_x", "imu0_accel_bias_y", "imu0_accel_bias_z")


def _params(**extra: object) -> dict[str, object]:
    return {
        "frequency": 50,
        "imu0": "/imu",
        "imu0_config": update_vector("vroll", "vpitch", "vyaw", "ax", "ay", "az"),
        "twist0": "/wheels",
        "twist0_config": update_vector("vx", "vy", "vyaw"),
        **extra,
    }


# -- the keys ---------------------------------------------------------------------------------


def test_the_bias_blocks_follow_the_motion_variables_in_axis_order() -> None:
    config = parse_filter_params(_params(imu0_gyro_bias=True, imu0_accel_bias=True))
    layout = config.layout
    assert layout.names[15:] == GYRO + ACCEL
    gyro = config.sensor("imu0").gyro_bias_states
    assert gyro[0] == BiasState("imu0_gyro_bias_x", initial=0.0, variance=3.0e-4, noise=1.0e-8)
    accel = config.sensor("imu0").accel_bias_states
    assert accel[2] == BiasState("imu0_accel_bias_z", initial=0.0, variance=0.04, noise=1.0e-6)


def test_initial_values_variances_and_noise_take_one_number_or_three() -> None:
    config = parse_filter_params(
        _params(
            imu0_gyro_bias=True,
            imu0_gyro_bias_initial=[0.01, -0.02, 0.005],
            imu0_gyro_bias_initial_variance=1e-3,
            imu0_gyro_bias_noise=[1e-9, 2e-9, 0.0],
        )
    )
    states = config.sensor("imu0").gyro_bias_states
    assert [s.initial for s in states] == [0.01, -0.02, 0.005]
    assert [s.variance for s in states] == [1e-3] * 3
    assert [s.noise for s in states] == [1e-9, 2e-9, 0.0]
    assert config.layout.size == 18  # no accelerometer block


@pytest.mark.parametrize(
    ("extra", "match"),
    [
        ({"imu0_gyro_bias_nosie": 1e-8}, r"Unknown parameter 'imu0_gyro_bias_nosie'.*Did you "
         r"mean 'imu0_gyro_bias_noise'\?"),
        ({"imu0_accel_bias_initial_variance": 0.1}, r"The 'imu0_accel_bias_initial_variance' "
         r"parameter only applies to an estimated bias: set 'imu0_accel_bias' to true"),
        ({"imu0_gyro_bias": True, "imu0_gyro_bias_initial_variance": 0.0},
         r"The 'imu0_gyro_bias_initial_variance' parameter must be a number or a list of 3 "
         r"positive variances .* Got 0.0"),
        ({"imu0_gyro_bias": True, "imu0_gyro_bias_noise": [1e-8, -1e-8, 0.0]},
         r"'imu0_gyro_bias_noise' parameter must be a number or a list of 3 non-negative"),
        ({"imu0_gyro_bias": True, "imu0_gyro_bias_initial": [0.0, 0.1]},
         r"'imu0_gyro_bias_initial' parameter must be a number or a list of 3 numbers "
         r"\(rad/s\). Got 2 values"),
        ({"imu0_gyro_bias": "yes"}, r"'imu0_gyro_bias'"),
        ({"twist0_gyro_bias": True}, r"Unknown parameter 'twist0_gyro_bias'"),
    ],
)  # fmt: skip
def test_bias_block_keys_are_checked(extra: dict[str, object], match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        parse_filter_params(_params(**extra))


# -- the rows' bias terms ---------------------------------------------------------------------


def test_a_yawed_imu_reads_its_x_gyro_bias_on_the_body_y_axis() -> None:
    """Mounted yawed by 90 degrees, the IMU's x axis is the body's y: its x gyro bias shows up
    in the body's pitch rate, its y bias (negated) in the roll rate; z stays z."""
    config = parse_filter_params(_params(imu0_gyro_bias=True, imu0_accel_bias=True))
    loc = Localizer(config, static_transforms=(YAW90_MOUNT,))
    msg = imu_msg(T0_NS, angular_velocity=(0.1, 0.0, 0.0), frame_id="imu_link")
    parts = {m.source: m for m in loc.pipeline.convert("/imu", msg)}
    layout = config.layout
    n = layout.size
    rate = parts["imu0_angular_velocity"]
    H = rate.jacobian(n)
    rows = {layout.names[i]: r for r, i in enumerate(rate.indices)}
    gyro = layout.indices(GYRO)
    np.testing.assert_allclose(H[rows["vroll"], gyro], [0.0, -1.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(H[rows["vpitch"], gyro], [1.0, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(H[rows["vyaw"], gyro], [0.0, 0.0, 1.0], atol=1e-12)
    assert not H[:, layout.indices(ACCEL)].any()
    assert len(rate.biases) == 3  # the rotation's zeros add no term
    accel = parts["imu0_acceleration"]
    H = accel.jacobian(n)
    rows = {layout.names[i]: r for r, i in enumerate(accel.indices)}
    np.testing.assert_allclose(H[rows["ay"], layout.indices(ACCEL)], [1.0, 0.0, 0.0], atol=1e-12)
    assert not H[:, gyro].any()


def test_an_arbitrary_mount_couples_each_body_axis_through_its_rotation_row() -> None:
    mount = Transform.from_xyz_rpy(0, 0, 0, 0.3, -0.4, 1.1)
    config = parse_filter_params(_params(imu0_gyro_bias=True))
    loc = Localizer(config, static_transforms=(("base_link", "imu_link", mount),))
    [rate, _] = loc.pipeline.convert("/imu", imu_msg(T0_NS, frame_id="imu_link"))
    H = rate.jacobian(config.layout.size)
    body = [
        rate.indices.tolist().index(config.layout.index(v)) for v in ("vroll", "vpitch", "vyaw")
    ]
    np.testing.assert_allclose(H[np.ix_(body, config.layout.indices(GYRO))], mount.rotation)


def test_two_d_mode_pins_roll_and_pitch_rates_without_a_bias() -> None:
    config = parse_filter_params(_params(imu0_gyro_bias=True, two_d_mode=True))
    loc = Localizer(config, static_transforms=(YAW90_MOUNT,))
    [rate, _] = loc.pipeline.convert("/imu", imu_msg(T0_NS, frame_id="imu_link"))
    vyaw_row = rate.indices.tolist().index(config.layout.index("vyaw"))
    assert [(r, i) for r, i, _ in rate.biases] == [(vyaw_row, config.layout.index(GYRO[2]))]


def test_a_sensor_without_bias_blocks_reads_no_bias() -> None:
    loc = Localizer(parse_filter_params(_params()))
    assert all(not m.biases for m in loc.pipeline.convert("/imu", imu_msg(T0_NS)))


# -- a bias learnt from the data ----------------------------------------------------------------


@pytest.mark.parametrize("filter_type", ["ekf", "ukf"])
def test_a_constant_gyro_and_accelerometer_bias_is_estimated(filter_type: str) -> None:
    """A robot driving straight, speeding up and slowing down from a steady start: the wheels
    measure the true velocity, the yawed IMU reads the rates and accelerations plus constant
    biases in its own axes (no gravity, none removed); the filter finds them within 3 sigma."""
    rng = np.random.default_rng(5)
    gyro_bias = np.array([0.004, -0.006, 0.0052])  # rad/s (0.3 deg/s on z)
    accel_bias = np.array([0.05, -0.03, 0.04])  # m/s^2
    imu_from_base = YAW90_MOUNT[2].rotation.T
    stream: list[Item] = []
    gyro_sd, accel_sd, speed_sd = 0.002, 0.02, 0.01
    for k, t_ns in enumerate(stamps(3000, rate_hz=50.0)):
        t = (t_ns - T0_NS) * 1e-9
        speed, accel = 0.9 - 0.3 * math.cos(0.4 * t), 0.12 * math.sin(0.4 * t)
        gyro = gyro_bias + rng.normal(size=3) * gyro_sd
        acc = imu_from_base @ np.array([accel, 0.0, 0.0]) + accel_bias
        acc += rng.normal(size=3) * accel_sd
        stream.append(("/imu", imu_msg(
            t_ns, angular_velocity=gyro, linear_acceleration=acc, frame_id="imu_link",
            angular_velocity_covariance=gyro_sd**2, linear_acceleration_covariance=accel_sd**2,
        )))  # fmt: skip
        if k % 2 == 0:
            stream.append(("/wheels", twist_msg(
                t_ns, linear=(speed, 0.0, 0.0) + rng.normal(size=3) * speed_sd,
                angular=rng.normal(size=3) * gyro_sd, covariance=np.diag(
                    [speed_sd**2] * 3 + [gyro_sd**2] * 3),
            )))  # fmt: skip
    params = _params(
        filter_type=filter_type,
        imu0_gyro_bias=True,
        imu0_accel_bias=True,
        twist0_config=update_vector("vx", "vy", "vz", "vroll", "vpitch", "vyaw"),
    )
    loc = Localizer(parse_filter_params(params), static_transforms=(YAW90_MOUNT,))
    final = drive(loc, stream)
    assert final is not None
    layout = final.layout
    for names, truth, prior in ((GYRO, gyro_bias, 3e-4), (ACCEL, accel_bias, 0.04)):
        at = layout.indices(names)
        estimate, sigma = final.x[at], np.sqrt(np.diag(final.P)[at])
        assert np.all(np.abs(estimate - truth) <= 3.0 * sigma), (estimate, truth, sigma)
        assert np.all(sigma < 0.1 * math.sqrt(prior)), sigma  # learnt: a tenth of the prior
