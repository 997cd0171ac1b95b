"""Ground truth: scripted segments, kidnaps and the random-acceleration walk."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.stats import chi2

from roboloc.errors import ConfigError
from roboloc.sim import (
    Kidnap,
    arc,
    random_walk_truth,
    scripted_truth,
    stop,
    strafe,
    straight,
    turn_in_place,
)


def test_turn_in_place_keeps_the_commanded_angle_despite_the_rate_limit() -> None:
    truth = scripted_truth([turn_in_place(math.pi / 2.0, 0.8), stop(2.0)])
    assert truth.yaw[-1] == pytest.approx(math.pi / 2.0, abs=1e-9)
    assert np.abs(truth.x).max() == 0.0 and np.abs(truth.y).max() == 0.0
    # the angular acceleration never exceeds the limit
    assert np.abs(truth.dwz).max() <= 2.0 + 1e-9


def test_straight_distance_and_acceleration_limit() -> None:
    truth = scripted_truth([straight(10.0, 1.0), stop(3.0)], dt_s=0.01)
    # ramp-up and ramp-down areas cancel: 10 s at 1 m/s is 10 m
    assert truth.x[-1] == pytest.approx(10.0, abs=1e-9)
    assert np.abs(truth.ax).max() <= 1.0 + 1e-9
    assert truth.vx[-1] == 0.0


def test_arc_radius_and_centripetal_acceleration() -> None:
    truth = scripted_truth([arc(40.0, 1.0, 0.2)])
    steady = (truth.t >= 2.0) & (truth.t < 2.0 + 2.0 * math.pi / 0.2)
    # on a circle of radius v / w the body's lateral acceleration is v * w
    assert truth.ay[steady] == pytest.approx(0.2, rel=1e-3)
    # one full revolution: the mean position is the centre, every point 5 m from it
    cx, cy = truth.x[steady].mean(), truth.y[steady].mean()
    radius = np.hypot(truth.x[steady] - cx, truth.y[steady] - cy)
    assert radius == pytest.approx(5.0, abs=0.01)


def test_kidnap_teleports_the_pose_but_not_the_velocity() -> None:
    truth = scripted_truth(
        [straight(5.0, 1.0), Kidnap(dx_m=3.0, dy_m=-4.0, dyaw_rad=1.0), straight(5.0, 1.0)]
    )
    (event,) = truth.kidnaps
    assert event.t_s == pytest.approx(5.0)
    k = int(np.searchsorted(truth.t, event.t_s))
    assert truth.x[k] - truth.x[k - 1] == pytest.approx(3.0 + 0.01, abs=1e-6)
    assert truth.y[k] - truth.y[k - 1] == pytest.approx(-4.0, abs=1e-6)
    assert truth.yaw[k] - truth.yaw[k - 1] == pytest.approx(1.0, abs=1e-12)
    assert truth.vx[k] == truth.vx[k - 1]


def test_a_differential_drive_cannot_strafe() -> None:
    with pytest.raises(ConfigError, match=r"lateral velocity of 0.3 m/s"):
        scripted_truth([strafe(5.0, 1.0, 0.3)])
    omni = scripted_truth([strafe(5.0, 1.0, 0.3), stop(2.0)], base="omni")
    assert omni.y[-1] == pytest.approx(1.5, abs=1e-9)


@pytest.mark.parametrize(
    ("segments", "message"),
    [
        ([], "at least one motion"),
        ([straight(-1.0, 1.0)], "duration_s"),
        ([Kidnap(dx_m=1.0, dy_m=0.0, dyaw_rad=0.0)], "motion before it"),
    ],
)
def test_bad_scripts(segments: list[object], message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        scripted_truth(segments)  # type: ignore[arg-type]


def test_turn_needs_a_rate() -> None:
    with pytest.raises(ConfigError, match=r"rate > 0"):
        turn_in_place(1.0, 0.0)


def test_random_walk_increments_have_the_stated_variance() -> None:
    q_vx, q_wz, dt = 0.004, 0.0004, 0.01
    truth = random_walk_truth(
        np.random.default_rng(7), duration_s=200.0, dt_s=dt, q_vx=q_vx, q_wz=q_wz
    )
    n = len(truth) - 1
    for values, q in ((truth.vx, q_vx), (truth.wz, q_wz)):
        statistic = float(np.sum(np.diff(values) ** 2) / (q * dt))
        # the sum of n squared standard normals is chi-square(n)
        assert chi2.ppf(0.001, n) < statistic < chi2.ppf(0.999, n)
    assert np.all(truth.vy == 0.0)


def test_random_walk_is_deterministic_per_seed() -> None:
    a = random_walk_truth(np.random.default_rng(3), duration_s=5.0, q_vx=0.01, q_wz=0.01)
    b = random_walk_truth(np.random.default_rng(3), duration_s=5.0, q_vx=0.01, q_wz=0.01)
    c = random_walk_truth(np.random.default_rng(4), duration_s=5.0, q_vx=0.01, q_wz=0.01)
    assert np.array_equal(a.x, b.x) and np.array_equal(a.yaw, b.yaw)
    assert not np.array_equal(a.x, c.x)
