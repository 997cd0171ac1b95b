"""Sensor models: error models, frames, rates, outages, and what the pipeline makes of them."""

from __future__ import annotations

import math

import numpy as np
import pytest

from roboloc.errors import ConfigError
from roboloc.frames import matrix_from_quaternion, rpy_from_matrix
from roboloc.sensing.messages import ImuMsg, OdometryMsg, PoseMsg
from roboloc.sim import (
    GroundTruth,
    Imu,
    PositionFix,
    SlipWindow,
    Truth,
    WheelOdometry,
    scripted_truth,
    stop,
    straight,
    turn_in_place,
)

START_NS = 1_000_000_000_000


def _truth() -> Truth:
    return scripted_truth([straight(10.0, 1.0), turn_in_place(math.pi / 2, 0.5), stop(1.0)])


def test_odometry_scale_error_slip_and_latency() -> None:
    truth = scripted_truth([straight(20.0, 1.0), stop(1.0)])
    model = WheelOdometry(
        sigma_vx_mps=0.0,
        sigma_vy_mps=0.0,
        sigma_wz_radps=0.0,
        scale_vx=1.05,
        slip=(SlipWindow(start_s=5.0, end_s=10.0, ratio=0.5),),
    )
    items = model.simulate(truth, np.random.default_rng(0), START_NS)
    assert len(items) == 21 * 50 + 1
    topic, log_ns, msg = items[300]  # t = 6 s, inside the slip window, at full speed
    assert isinstance(msg, OdometryMsg) and topic == "/wheel/odom"
    assert log_ns - msg.stamp_ns == 10_000_000
    assert msg.twist.linear[0] == pytest.approx(1.05 * 2.0)
    outside = items[750][2]
    assert isinstance(outside, OdometryMsg)
    assert outside.twist.linear[0] == pytest.approx(1.05)
    # the integrated pose: 20 m scaled by 1.05 plus 5 m of slip (doubled), scaled
    last = items[-1][2]
    assert isinstance(last, OdometryMsg)
    assert last.pose.position[0] == pytest.approx(1.05 * 25.0, abs=0.05)
    assert msg.twist.covariance[0, 0] == 0.0


def test_odometry_noise_matches_its_covariance() -> None:
    truth = scripted_truth([straight(200.0, 1.0)])
    model = WheelOdometry(sigma_vx_mps=0.1, sigma_vy_mps=0.02, sigma_wz_radps=0.05)
    items = model.simulate(truth, np.random.default_rng(1), START_NS)
    msgs = [m for _, _, m in items if isinstance(m, OdometryMsg)][200:-200]
    residual = np.array([[m.twist.linear[0] - 1.0, m.twist.linear[1], m.twist.angular[2]]
                         for m in msgs])  # fmt: skip
    cov = msgs[0].twist.covariance
    reported = np.sqrt([cov[0, 0], cov[1, 1], cov[5, 5]])
    assert residual.std(axis=0) == pytest.approx(reported, rel=0.05)
    assert np.abs(residual.mean(axis=0)).max() < 0.01


def test_imu_at_rest_measures_gravity_in_its_own_frame() -> None:
    truth = scripted_truth([stop(2.0)])
    imu = Imu(
        mount_rpy_rad=(math.pi, 0.0, math.pi / 2),  # upside down, turned left
        sigma_gyro_radps=0.0,
        gyro_bias_radps=(0.0, 0.0, 0.0),
        gyro_bias_walk=0.0,
        sigma_accel_mps2=0.0,
        accel_bias_mps2=(0.0, 0.0, 0.0),
        accel_bias_walk=0.0,
        sigma_tilt_rad=0.0,
        sigma_heading_rad=0.0,
        heading_drift_walk_rad=0.0,
    )
    items = imu.simulate(truth, np.random.default_rng(0), START_NS)
    msg = items[10][2]
    assert isinstance(msg, ImuMsg) and msg.frame_id == "imu_link"
    # upside down: gravity's reaction points along the IMU's -z
    np.testing.assert_allclose(msg.linear_acceleration, [0.0, 0.0, -9.80665], atol=1e-12)
    np.testing.assert_allclose(msg.angular_velocity, 0.0, atol=1e-12)
    tf = imu.static_transform(START_NS)
    assert tf.static and (tf.parent_frame, tf.child_frame) == ("base_link", "imu_link")
    # the orientation of the IMU in the world composed with imu_from_base is the base's
    world_from_imu = matrix_from_quaternion(msg.q_xyzw)
    base_from_imu = matrix_from_quaternion(tf.q_xyzw)
    np.testing.assert_allclose(world_from_imu @ base_from_imu.T, np.eye(3), atol=1e-12)


def test_imu_gyro_turns_and_lever_arm() -> None:
    truth = scripted_truth([turn_in_place(math.pi, 1.0), stop(1.0)])
    imu = Imu(
        mount_xyz_m=(0.5, 0.0, 0.0),
        mount_rpy_rad=(0.0, 0.0, math.pi / 2),
        sigma_gyro_radps=0.0,
        gyro_bias_radps=(0.0, 0.0, 0.0),
        gyro_bias_walk=0.0,
        sigma_accel_mps2=0.0,
        accel_bias_mps2=(0.0, 0.0, 0.0),
        accel_bias_walk=0.0,
        heading_drift_walk_rad=0.0,
        sigma_heading_rad=0.0,
        sigma_tilt_rad=0.0,
    )
    items = imu.simulate(truth, np.random.default_rng(0), START_NS)
    msg = items[100][2]  # t = 2 s, turning at 1 rad/s
    assert isinstance(msg, ImuMsg)
    w = truth.wz[200]
    assert w == pytest.approx(1.0, rel=1e-3)
    np.testing.assert_allclose(msg.angular_velocity, [0.0, 0.0, w], atol=1e-12)
    # centripetal acceleration at 0.5 m ahead points back (base -x), which is imu +y
    np.testing.assert_allclose(msg.linear_acceleration, [0.0, 0.5 * w * w, 9.80665], atol=1e-9)
    _, _, yaw = rpy_from_matrix(matrix_from_quaternion(msg.q_xyzw))
    expected = truth.yaw[200] + math.pi / 2
    assert math.remainder(yaw - expected, 2 * math.pi) == pytest.approx(0.0, abs=1e-9)


def test_fix_outage_multipath_and_rate() -> None:
    truth = scripted_truth([straight(30.0, 1.0)])
    fix = PositionFix(
        rate_hz=5.0,
        sigma_xy_m=0.0,
        sigma_z_m=0.0,
        outages=((10.0, 20.0),),
        multipath=((2.0, 4.0),),
        multipath_offset_m=8.0,
    )
    items = fix.simulate(truth, np.random.default_rng(0), START_NS)
    stamps = np.array(
        [(m.stamp_ns - START_NS) * 1e-9 for _, _, m in items if isinstance(m, PoseMsg)]
    )
    assert not np.any((stamps >= 10.0) & (stamps < 20.0))
    assert len(items) == 30 * 5 + 1 - 10 * 5
    for _, _, msg in items:
        assert isinstance(msg, PoseMsg)
        t = (msg.stamp_ns - START_NS) * 1e-9
        k = round(t / truth.dt_s)
        offset = np.hypot(msg.pose.position[0] - truth.x[k], msg.pose.position[1] - truth.y[k])
        expected = 8.0 if 2.0 <= t < 4.0 else 0.0
        assert offset == pytest.approx(expected, abs=1e-9)


def test_random_multipath_is_drawn_from_the_generator() -> None:
    truth = scripted_truth([straight(600.0, 1.0)])
    fix = PositionFix(multipath_rate_hz=0.05)
    windows = fix.multipath_windows(truth, np.random.default_rng(5))
    again = fix.multipath_windows(truth, np.random.default_rng(5))
    assert windows == again
    assert 10 <= len(windows) <= 55  # Poisson(30)


def test_rates_must_divide_the_truth_rate() -> None:
    truth = _truth()
    with pytest.raises(ConfigError, match=r"rate 33.0 Hz must divide the truth rate 100 Hz"):
        WheelOdometry(rate_hz=33.0).simulate(truth, np.random.default_rng(0), START_NS)
    with pytest.raises(ConfigError, match=r"must be a number > 0 Hz"):
        GroundTruth(rate_hz=0.0).simulate(truth, np.random.default_rng(0), START_NS)
    with pytest.raises(ConfigError, match=r"sigma_xy_m"):
        PositionFix(sigma_xy_m=-1.0).simulate(truth, np.random.default_rng(0), START_NS)
    with pytest.raises(ConfigError, match=r"slip ratio"):
        WheelOdometry(slip=(SlipWindow(start_s=0, end_s=1, ratio=1.0),)).simulate(
            truth, np.random.default_rng(0), START_NS
        )
