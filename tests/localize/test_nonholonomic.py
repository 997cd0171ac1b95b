"""``nonholonomic: true``: its keys, its pseudo-measurements, and a heading started 180 degrees
off recovered by the sign of the wheel odometry's forward speed (EKF and UKF)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from roboloc.config.schema import NonholonomicSettings
from roboloc.core.constraints import NONHOLONOMIC_TOPIC
from roboloc.core.state import Gaussian
from roboloc.errors import ConfigError
from roboloc.localize.runner import Localizer
from roboloc.sensing.messages import WheelSpeedsMsg
from tests._records import NS_PER_S, T0_NS, Item, config, drive, pose_msg, twist_msg, update_vector

#: the driving: 1 m/s forward, turning at 0.1 rad/s, from the start
SPEED, TURN = 1.0, 0.1
DT = 0.05


def _params(**extra: object) -> dict[str, object]:
    return {
        "frequency": 20,
        "two_d_mode": True,
        "world_frame": "map",
        "twist0": "/odom",
        "twist0_config": update_vector("vx", "vy", "vyaw"),
        "twist0_rejection_threshold": 5.0,
        "pose0": "/gps",
        "pose0_config": update_vector("x", "y"),
        **extra,
    }


def _stream(seed: int, seconds: float) -> tuple[list[Item], np.ndarray]:
    """GPS-like fixes (std 0.2 m, 10 Hz) and wheel odometry (20 Hz); truth rows (t, x, y,
    yaw)."""
    rng = np.random.default_rng(seed)
    x = y = yaw = 0.0
    items: list[Item] = []
    truth = []
    fix_cov = np.diag([0.04, 0.04, 1e6, 1e6, 1e6, 1e6])
    odom_cov = np.diag([0.05**2] * 3 + [0.02**2] * 3)
    for k in range(round(seconds / DT)):
        t = k * DT
        ns = T0_NS + round(t * NS_PER_S)
        if k % 2 == 0:  # a fix first: it initialises the filter
            fix = (x + rng.normal(0.0, 0.2), y + rng.normal(0.0, 0.2), 0.0)
            items.append(("/gps", pose_msg(ns, fix, covariance=fix_cov, frame_id="map")))
        linear = (SPEED + rng.normal(0.0, 0.05), 0.0, 0.0)
        angular = (0.0, 0.0, TURN + rng.normal(0.0, 0.02))
        items.append(("/odom", twist_msg(ns, linear, angular, covariance=odom_cov)))
        truth.append((t, x, y, yaw))
        x += SPEED * math.cos(yaw) * DT
        y += SPEED * math.sin(yaw) * DT
        yaw += TURN * DT
    return items, np.array(truth)


def _heading_errors(filter_type: str, **extra: object) -> tuple[np.ndarray, Localizer]:
    """(t, heading error in degrees) of every estimate, started at the true position and
    world-frame velocity, with the heading 180 degrees off (variance 0.1 rad^2) and so the
    forward speed backwards (-1 m/s, variance 0.01): the state of a filter whose positions
    track while its heading is reversed."""
    params = _params(
        filter_type=filter_type,
        initial_state=[0, 0, 0, 0, 0, math.pi, -SPEED] + [0] * 8,
        initial_estimate_covariance=[0.04, 0.04, 1e-9, 1e-9, 1e-9, 0.1, 0.01] + [1.0] * 8,
        **extra,
    )
    estimates: list[Gaussian] = []
    loc = Localizer(config(params), on_estimate=estimates.append)
    items, truth = _stream(7, 20.0)
    drive(loc, items)
    rows = []
    for e in estimates:
        t = e.stamp - T0_NS / NS_PER_S
        true_yaw = float(np.interp(t, truth[:, 0], truth[:, 3]))
        rows.append((t, math.degrees(abs(math.remainder(e.x[5] - true_yaw, 2 * math.pi)))))
    return np.array(rows), loc


def test_the_constraint_is_off_by_default_and_takes_its_keys() -> None:
    assert config(_params()).nonholonomic is None
    assert config(_params(nonholonomic=True)).nonholonomic == NonholonomicSettings()
    tuned = config(
        _params(nonholonomic=True, nonholonomic_variance=0.01, nonholonomic_reversal_threshold=5)
    ).nonholonomic
    assert tuned == NonholonomicSettings(variance=0.01, reversal_threshold=5.0)
    # checked, and kept without effect, while off
    assert config(_params(nonholonomic_variance=0.5)).nonholonomic is None


@pytest.mark.parametrize(
    ("extra", "match"),
    [
        ({"nonholonomic": 1}, r"The 'nonholonomic' parameter must be a boolean"),
        ({"nonholonomic_variance": 0.0}, r"The 'nonholonomic_variance' parameter must be "
         r"greater than 0. Got 0"),
        ({"nonholonomic_reversal_threshold": "high"}, r"The 'nonholonomic_reversal_threshold' "
         r"parameter must be a number"),
        ({"nonholonomic": True, "twist0_config": update_vector("vyaw")},
         r"The 'nonholonomic' parameter needs a sensor of the forward speed"),
        ({"nonholonom": True}, r"Unknown parameter 'nonholonom'"),
    ],
)  # fmt: skip
def test_the_keys_are_checked(extra: dict[str, object], match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        config(_params(**extra))


def test_the_constraint_needs_the_omni_process_model() -> None:
    params = {
        "frequency": 50,
        "imu0": "/imu",
        "imu0_config": update_vector("vroll", "vpitch", "vyaw", "ax", "ay", "az"),
        "process_model": "imu",
        "process_model_imu": "imu0",
        "twist0": "/odom",
        "twist0_config": update_vector("vx"),
        "nonholonomic": True,
    }
    with pytest.raises(ConfigError, match=r"The 'nonholonomic' parameter .* is available with "):
        Localizer(config(params))


def test_each_odometry_message_adds_one_pseudo_measurement_of_zero_lateral_speed() -> None:
    loc = Localizer(config(_params(nonholonomic=True)))
    assert loc.handle("/odom", twist_msg(T0_NS, (1.0, 0.3, 0.0))) == 2
    assert loc.handle("/gps", pose_msg(T0_NS, frame_id="map")) == 1
    loc.finish()
    stats = loc.topic_stats[NONHOLONOMIC_TOPIC]
    assert (stats.measurements, stats.fused) == (1, 1)
    # the lateral speed, measured 0.3 by the twist (variance 0.1), is held near zero
    assert abs(loc.filter.x[7]) < 0.01
    plain = Localizer(config(_params()))
    assert plain.handle("/odom", twist_msg(T0_NS, (1.0, 0.3, 0.0))) == 1


def test_a_wheels_sensor_gives_its_mean_wheel_speed() -> None:
    params = {
        "frequency": 20,
        "two_d_mode": True,
        "wheels0": "/wheels",
        "wheels0_track": 0.5,
        "nonholonomic": True,
    }
    loc = Localizer(config(params))
    msg = WheelSpeedsMsg(T0_NS, "base_link", 0.8, 1.2, 0.01, 0.03)
    assert loc.nonholonomic is not None
    pseudo = loc.nonholonomic.pseudo("/wheels", msg, ())
    assert pseudo is not None
    assert (pseudo.forward_speed, pseudo.forward_variance) == pytest.approx((1.0, 0.01))
    assert loc.nonholonomic.pseudo("/other", msg, ()) is None


@pytest.mark.parametrize("filter_type", ["ekf", "ukf"])
def test_a_heading_started_180_degrees_off_is_recovered_with_the_constraint(
    filter_type: str,
) -> None:
    errors, loc = _heading_errors(filter_type, nonholonomic=True)
    # recovered within 10 s of driving, and stays so
    after = errors[errors[:, 0] >= 10.0, 1]
    assert after.size > 0 and float(after.max()) < 20.0
    # in fact at the first odometry reading: one reversal, counted and warned about
    soon = errors[errors[:, 0] >= 1.0, 1]
    assert float(soon.max()) < 20.0
    assert loc.topic_stats[NONHOLONOMIC_TOPIC].events["heading reversed"] == 1
    assert loc.topic_stats["/odom"].rejected <= 2


@pytest.mark.parametrize("filter_type", ["ekf", "ukf"])
def test_without_the_constraint_the_reversed_heading_lingers(filter_type: str) -> None:
    errors, loc = _heading_errors(filter_type)
    # the positions track their fixes with the velocity estimated backwards: the odometry is
    # rejected by its gate at first, and the heading is still reversed after 2 s of driving
    # (it turns round only as the two pull against each other, about 6 s in)
    at = errors[np.searchsorted(errors[:, 0], 2.0), 1]
    assert at > 90.0
    assert loc.topic_stats["/odom"].rejected > 5
    assert NONHOLONOMIC_TOPIC not in loc.topic_stats
