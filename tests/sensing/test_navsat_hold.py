"""The navsat transform pairs a fix with the filter's estimate at the fix's stamp, and holds a
fix newer than every estimate (bounded) until one at or after it arrives."""

from __future__ import annotations

import logging
import math
from typing import Any

import numpy as np
import pytest

from roboloc.config import Datum
from roboloc.core.state import STATE_SIZE, Gaussian
from roboloc.errors import ConfigError
from roboloc.frames import estimate_pose, quaternion_from_rpy
from roboloc.sensing.messages import NavSatFixMsg
from roboloc.sensing.navsat import NavSatTransform
from roboloc.sensing.odometry_history import FixHold, OdometryHistory, interpolate_pose

from .._records import imu_msg
from .test_navsat import estimate, fix_at, navsat_config, t_ns


def where(fix: NavSatFixMsg) -> tuple[float, float, float]:
    return fix.latitude_deg, fix.longitude_deg, fix.altitude_m


def held(params: dict[str, object] | None = None, hold: FixHold | None = None) -> NavSatTransform:
    config = navsat_config(**{"use_local_cartesian": True, **(params or {})})
    return NavSatTransform(
        config, world_frame="map", base_link_frame="base_link", hold=hold or FixHold()
    )


def test_interpolation_is_linear_in_position_and_wraps_the_yaw() -> None:
    before = estimate_pose(estimate(10.0, x=0.0, y=2.0, yaw=math.pi - 0.1))
    after = estimate_pose(estimate(11.0, x=4.0, y=2.0, yaw=-math.pi + 0.1))
    quarter = interpolate_pose(before, after, 10.25)
    assert quarter.stamp == 10.25
    assert quarter.position[:2] == pytest.approx([1.0, 2.0])
    assert quarter.rpy[2] == pytest.approx(math.pi - 0.05)  # the short way, across +-pi
    assert interpolate_pose(before, after, 10.75).rpy[2] == pytest.approx(-math.pi + 0.05)
    assert interpolate_pose(before, before, 10.0) is before  # no span: the later one


def test_history_reads_the_pose_at_a_stamp() -> None:
    history = OdometryHistory(span_s=1.0)
    assert history.pose_at(5.0) is None and not history.covers(5.0)
    for k in range(25):  # 5.0 to 8.0 s, 8 Hz, x = k
        history.add(estimate(5.0 + 0.125 * k, x=float(k)))
    pose = history.pose_at(7.0625)
    assert pose is not None and pose.position[0] == pytest.approx(16.5)
    exact = history.pose_at(7.5)
    assert exact is not None and exact.position[0] == pytest.approx(20.0)
    assert history.covers(8.0) and not history.covers(8.01)
    latest = history.pose_at(9.0)
    assert latest is not None and latest.position[0] == pytest.approx(24.0)  # newer: the latest
    # only the last second is kept: an older stamp reads the first estimate kept
    assert len(history) == 9 and history.before_first(6.95) and not history.before_first(7.0)
    first = history.pose_at(6.0)
    assert first is not None and first.position[0] == pytest.approx(16.0)
    history.add(estimate(8.0, x=-1.0))  # the same stamp again replaces it
    assert len(history) == 9
    history.add(estimate(2.0, x=7.0))  # back in time (a reset): a new history
    assert len(history) == 1
    again = history.pose_at(8.0)
    assert again is not None and again.position[0] == pytest.approx(7.0)


@pytest.mark.parametrize(
    ("fields", "match"),
    [({"max_s": 0.0}, "'max_s' parameter must be greater than 0"),
     ({"max_fixes": 0}, "'max_fixes' parameter must be at least 1")],
)  # fmt: skip
def test_bad_hold_bounds(fields: dict[str, Any], match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        FixHold(**fields)


def test_the_transform_uses_the_estimate_at_the_fix_stamp() -> None:
    """The robot drives 1 m/s along x; the fix at 0.3 s waits for an estimate after it and gets
    the pose between the estimates around it."""
    nav = held({"use_odometry_yaw": True})
    nav.add_odometry(estimate(1000.0, x=0.0))
    assert nav.add_fix(fix_at(t_ns(0.3))) is None
    assert nav.held_fixes == 1 and nav.stats.held == 1 and nav.take_released() == []
    nav.add_odometry(estimate(1000.2, x=0.2))  # still before the fix: it waits
    assert nav.held_fixes == 1 and nav.transform is None
    nav.add_odometry(estimate(1000.4, x=0.4))
    assert nav.held_fixes == 0
    (first,) = nav.take_released()
    assert nav.take_released() == []  # taken once
    assert nav.transform is not None and first.stamp_ns == t_ns(0.3)
    # the grid origin (the first fix) sits where the robot was at the fix
    assert nav.from_ll(*where(fix_at(t_ns(0.3))))[0] == pytest.approx(0.3)
    assert first.pose.position[0] == pytest.approx(0.3)
    assert not nav.stats.waiting  # nothing dropped while it waited


def test_without_the_hold_a_newer_fix_takes_the_latest_estimate() -> None:
    """The peer's way (a NavSatTransform made without ``hold``): at once, the latest estimate;
    a fix between two estimates still gets the pose at its stamp."""
    config = navsat_config(use_local_cartesian=True, use_odometry_yaw=True)
    nav = NavSatTransform(config, world_frame="map", base_link_frame="base_link")
    nav.add_odometry(estimate(1000.0, x=0.0))
    assert nav.add_fix(fix_at(t_ns(0.3))) is not None
    assert nav.from_ll(*where(fix_at(t_ns(0.3))))[0] == pytest.approx(0.0)
    late = NavSatTransform(config, world_frame="map", base_link_frame="base_link")
    late.add_odometry(estimate(1000.0, x=0.0))
    late.add_odometry(estimate(1000.4, x=0.4))
    assert late.add_fix(fix_at(t_ns(0.3))) is not None
    assert late.from_ll(*where(fix_at(t_ns(0.3))))[0] == pytest.approx(0.3)


def test_no_fix_is_dropped_for_want_of_the_first_estimate() -> None:
    nav = held({"use_odometry_yaw": True})
    assert nav.add_fix(fix_at(t_ns(0.1))) is None
    assert nav.add_fix(fix_at(t_ns(0.5), east_m=0.4)) is None  # behind the first, in order
    assert nav.held_fixes == 2 and not nav.stats.waiting
    nav.add_odometry(estimate(1000.0, x=-0.1))
    nav.add_odometry(estimate(1000.6, x=0.5))
    first, second = nav.take_released()
    assert (first.stamp_ns, second.stamp_ns) == (t_ns(0.1), t_ns(0.5))
    assert nav.stats.before_first_estimate == 0  # between two estimates
    assert first.pose.position[0] == pytest.approx(0.0, abs=1e-9)
    assert second.pose.position[0] == pytest.approx(0.4, abs=1e-6)
    assert nav.add_fix(fix_at(t_ns(0.9), east_m=0.8)) is not None  # known now: at once


def test_a_fix_before_the_first_estimate_received_is_counted() -> None:
    nav = held({"use_odometry_yaw": True})
    assert nav.add_fix(fix_at(t_ns(0.1))) is None
    nav.add_odometry(estimate(1000.5, x=0.5))  # the filter's earlier estimates were missed
    (first,) = nav.take_released()
    assert first.stamp_ns == t_ns(0.1) and nav.stats.before_first_estimate == 1
    assert nav.from_ll(*where(fix_at(t_ns(0.1))))[0] == pytest.approx(0.5)


def test_a_fix_held_too_long_is_paired_with_the_latest_estimate(
    caplog: pytest.LogCaptureFixture,
) -> None:
    caplog.set_level(logging.WARNING)
    nav = held({"use_odometry_yaw": True}, FixHold(max_s=1.0, max_fixes=2))
    nav.add_odometry(estimate(1000.0, x=3.0))
    assert nav.add_fix(fix_at(t_ns(0.2))) is None
    assert nav.add_fix(fix_at(t_ns(0.6), east_m=1.0)) is None
    assert nav.add_fix(fix_at(t_ns(1.0), east_m=2.0)) is None
    # three held, two allowed: the oldest is converted with the latest estimate, the rest too
    # (the transform is known now), warned about on the gps topic
    released = nav.take_released()
    assert [m.stamp_ns for m in released] == [t_ns(0.2), t_ns(0.6), t_ns(1.0)]
    assert nav.stats.hold_expired == 1 and nav.held_fixes == 0
    assert nav.from_ll(*where(fix_at(t_ns(0.2))))[0] == pytest.approx(3.0)
    assert "fix at 1000.200 s: no estimate at or after it within 1 s / 2 fixes" in caplog.text

    by_time = held({"use_odometry_yaw": True}, FixHold(max_s=1.0))
    by_time.add_odometry(estimate(1000.0))
    assert by_time.add_fix(fix_at(t_ns(0.2))) is None
    by_time.add_odometry(estimate(1000.1))  # the filter's stamps lag behind the fixes
    assert by_time.held_fixes == 1
    assert by_time.add_fix(fix_at(t_ns(1.5))) is None  # 1.3 s after the held one
    assert by_time.stats.hold_expired == 1
    assert len(by_time.take_released()) == 2


def test_without_any_estimate_a_held_fix_is_dropped_at_the_bound() -> None:
    nav = held({"use_odometry_yaw": True}, FixHold(max_s=1.0))
    assert nav.add_fix(fix_at(t_ns(0.1))) is None
    assert nav.add_fix(fix_at(t_ns(1.5))) is None
    assert nav.stats.waiting["waiting for the filter's odometry"] == 1 and nav.held_fixes == 1
    assert nav.stats.hold_expired == 0


def test_fixes_that_do_not_need_the_pose_are_not_held() -> None:
    nav = held({"delay": 1.0, "use_odometry_yaw": True})
    nav.add_odometry(estimate(1000.0))
    assert nav.add_fix(fix_at(t_ns(0.5))) is None  # inside the delay: dropped at once
    assert nav.stats.waiting["waiting for the delay"] == 1 and nav.held_fixes == 0
    nav.add_odometry(estimate(1002.0))
    assert nav.add_fix(fix_at(t_ns(1.5))) is not None  # an estimate after it: converted at once
    # the IMU heading waits for an IMU orientation, then is paired the same way
    imu = held()
    imu.add_odometry(estimate(1000.0))
    imu.add_imu(imu_msg(t_ns(0.0), q_xyzw=quaternion_from_rpy(0.0, 0.0, 0.0)))
    assert imu.add_fix(fix_at(t_ns(0.1))) is None and imu.held_fixes == 1
    imu.add_odometry(estimate(1000.2, x=2.0))
    (out,) = imu.take_released()
    assert imu.transform is not None and out.pose.position[0] == pytest.approx(1.0)


def test_a_datum_releases_the_held_fixes() -> None:
    nav = held({"use_odometry_yaw": True})
    assert nav.add_fix(fix_at(t_ns(0.1), east_m=5.0)) is None
    lat, lon, alt = where(fix_at(t_ns(0.0)))
    nav.set_datum(Datum(lat, lon, 0.0), altitude_m=alt)  # facing east at the datum
    (out,) = nav.take_released()
    assert out.pose.position[:2] == pytest.approx([5.0, 0.0], abs=1e-6)


def test_the_estimate_is_a_gaussian_with_the_state_layout() -> None:
    """The history reads any estimate the filter gives (here the full state, with velocities)."""
    x = np.zeros(STATE_SIZE)
    x[0], x[6] = 1.0, 2.0
    history = OdometryHistory()
    history.add(Gaussian(1.0, x, np.eye(STATE_SIZE)))
    pose = history.pose_at(1.0)
    assert pose is not None and pose.linear_velocity[0] == 2.0
