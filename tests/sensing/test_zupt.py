"""Zero-velocity updates: the settings, the stillness decision, and a gyro bias learnt parked."""

from __future__ import annotations

import math

import numpy as np
import pytest

from roboloc.config import parse_filter_params
from roboloc.config.schema import ZeroVelocitySettings
from roboloc.errors import ConfigError
from roboloc.localize.runner import Localizer
from roboloc.sensing.zupt import ZUPT_TOPIC, StillnessDetector
from tests._records import Item, drive, imu_msg, stamps, twist_msg, update_vector

G = 9.80665


def _params(**extra: object) -> dict[str, object]:
    return {
        "frequency": 50,
        "two_d_mode": True,
        "imu0": "/imu",
        "imu0_config": update_vector("vyaw"),
        "imu0_gyro_bias": True,
        "twist0": "/wheels",
        "twist0_config": update_vector("vx", "vy", "vyaw"),
        **extra,
    }


# -- the settings -----------------------------------------------------------------------------


def test_zero_velocity_updates_are_off_by_default_and_take_their_keys() -> None:
    assert parse_filter_params(_params()).zero_velocity is None
    on = parse_filter_params(_params(zero_velocity_update=True))
    assert on.zero_velocity == ZeroVelocitySettings()
    tuned = parse_filter_params(
        _params(
            zero_velocity_update=True, zero_velocity_hold_time=2, zero_velocity_gyro_threshold=0.2
        )
    )
    assert tuned.zero_velocity is not None
    assert (tuned.zero_velocity.hold_time, tuned.zero_velocity.gyro_threshold) == (2.0, 0.2)
    # checked, and kept without effect, while off
    assert parse_filter_params(_params(zero_velocity_hold_time=3.0)).zero_velocity is None


@pytest.mark.parametrize(
    ("extra", "match"),
    [
        ({"zero_velocity_hold_time": 0.0}, r"The 'zero_velocity_hold_time' parameter must be "
         r"greater than 0. Got 0"),
        ({"zero_velocity_update": True, "zero_velocity_linear_variance": "small"},
         r"The 'zero_velocity_linear_variance' parameter must be a number"),
        ({"zero_velocity_hold": 1.0}, r"Unknown parameter 'zero_velocity_hold'.*Did you mean "
         r"'zero_velocity_hold_time'\?"),
        ({"zero_velocity_update": True, "twist0_config": update_vector("x")},
         r"The 'zero_velocity_update' parameter needs a sensor of wheel speeds"),
    ],
)  # fmt: skip
def test_zero_velocity_keys_are_checked(extra: dict[str, object], match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        parse_filter_params(_params(**extra))


# -- the decision -----------------------------------------------------------------------------


def _detector(**settings: float) -> StillnessDetector:
    config = parse_filter_params(_params(zero_velocity_update=True))
    return StillnessDetector(
        ZeroVelocitySettings(**settings),
        config.sensors,
        config.layout,
        pinned=config.pinned_state_indices,
        gravity=G,
    )


_STILL_GYRO = np.array([0.0, 0.0, 0.005])  # a bias, well below the threshold
_STILL_ACCEL = np.array([0.05, -0.02, G + 0.1])
_ZERO = np.zeros(3)


def _feed(d: StillnessDetector, t: float, *, speed: float = 0.0, gyro: float = 0.0) -> bool:
    d.imu("imu0", t, _STILL_GYRO + np.array([0.0, 0.0, gyro]), _STILL_ACCEL)
    return d.speed("twist0", t, np.array([speed, 0.0, 0.0]), _ZERO) is not None


def test_a_zupt_comes_after_the_hold_time_of_stillness_and_measures_the_velocities() -> None:
    d = _detector(hold_time=1.0)
    fired = [_feed(d, 0.1 * k) for k in range(16)]
    assert fired == [False] * 10 + [True] * 6  # from 1.0 s after the first samples
    zupt = d.speed("twist0", 1.6, _ZERO, _ZERO)
    assert zupt is not None and zupt.source == zupt.topic == ZUPT_TOPIC
    config = parse_filter_params(_params())
    # two_d_mode pins vz, vroll, vpitch already: the ZUPT measures vx, vy, vyaw
    assert zupt.variables(config.layout) == ("vx", "vy", "vyaw")
    np.testing.assert_array_equal(zupt.z, 0.0)
    np.testing.assert_array_equal(np.diag(zupt.R), [1e-4, 1e-4, 1e-6])


@pytest.mark.parametrize(
    ("moving", "field"),
    [({"speed": 0.05}, "wheel speed"), ({"gyro": 0.2}, "gyro rate")],
)
def test_any_moving_sample_restarts_the_hold_time(moving: dict[str, float], field: str) -> None:
    d = _detector(hold_time=1.0)
    for k in range(12):
        _feed(d, 0.1 * k)
    assert d.still(1.1)
    _feed(d, 1.2, **moving)
    assert not d.still(1.2), field
    fired = [_feed(d, 1.2 + 0.1 * k) for k in range(1, 12)]
    assert fired == [False] * 9 + [True] * 2  # again 1.0 s after the moving sample


def test_an_accelerometer_off_gravity_or_a_nan_counts_as_moving() -> None:
    d = _detector(hold_time=0.5)
    for k in range(10):
        _feed(d, 0.1 * k)
    assert d.still(0.9)
    d.imu("imu0", 0.95, _STILL_GYRO, _STILL_ACCEL + np.array([0.0, 0.0, 0.6]))  # a bump
    assert not d.still(0.95)
    for k in range(10):
        _feed(d, 1.0 + 0.1 * k)
    assert d.still(1.9)
    assert d.speed("twist0", 2.0, np.array([math.nan, 0.0, 0.0]), _ZERO) is None
    assert not d.still(2.0)


def test_a_silent_source_stops_the_zupts() -> None:
    d = _detector(hold_time=0.5)
    for k in range(10):
        _feed(d, 0.1 * k)
    assert d.speed("twist0", 1.0, _ZERO, _ZERO) is not None
    # the IMU's last sample is older than the hold time: no decision without it
    assert d.speed("twist0", 1.6, _ZERO, _ZERO) is None
    d.reset()
    assert not d.still(1.6)


# -- a gyro bias learnt while parked ------------------------------------------------------------


def _parked(rng: np.random.Generator, seconds: float) -> list[Item]:
    """A parked robot: the wheels read 0 exactly, the IMU its gyro bias plus noise."""
    stream: list[Item] = []
    for k, t in enumerate(stamps(round(seconds * 50), rate_hz=50.0)):
        gyro = np.array([0.0, 0.0, 0.0052]) + rng.normal(size=3) * 0.005
        accel = np.array([0.0, 0.0, G]) + rng.normal(size=3) * 0.05
        stream.append(("/imu", imu_msg(
            t, angular_velocity=gyro, linear_acceleration=accel,
            angular_velocity_covariance=0.005**2, linear_acceleration_covariance=0.05**2,
        )))  # fmt: skip
        if k % 5 == 0:
            cov = np.diag([0.02**2, 0.01**2, 1.0, 1.0, 1.0, 0.01**2])
            stream.append(("/wheels", twist_msg(t, covariance=cov)))
    return stream


@pytest.mark.parametrize("filter_type", ["ekf", "ukf"])
def test_zupts_make_the_gyro_bias_observable_while_parked(filter_type: str) -> None:
    stream = _parked(np.random.default_rng(3), 60.0)
    sigma = {}
    for zupt in (False, True):
        loc = Localizer(
            parse_filter_params(_params(filter_type=filter_type, zero_velocity_update=zupt))
        )
        final = drive(loc, stream)
        assert final is not None
        at = final.layout.index("imu0_gyro_bias_z")
        estimate, sigma[zupt] = final.x[at], math.sqrt(final.P[at, at])
        assert abs(estimate - 0.0052) <= 3.0 * sigma[zupt], (zupt, estimate, sigma[zupt])
        stats = loc.topic_stats
        if zupt:
            # every wheel message from 1 s on, counted on its own row
            assert stats[ZUPT_TOPIC].fused == stats[ZUPT_TOPIC].measurements
            assert 590 >= stats[ZUPT_TOPIC].fused >= 580
            assert stats["/wheels"].measurements == 600
        else:
            assert ZUPT_TOPIC not in stats
    # the ZUPT's rate (std 0.001 rad/s) is tighter than the wheels' (0.01): the gyro reading is
    # then nearly all bias, and the bias is as sure as the gyro's own noise allows
    assert sigma[True] < 0.7 * sigma[False]
