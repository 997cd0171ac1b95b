"""frames: the one reading of an estimate as a pose, and the REP-105 transforms built on it."""

from __future__ import annotations

import numpy as np
import pytest

from roboloc.core.state import STATE_SIZE, Gaussian
from roboloc.errors import FrameError
from roboloc.frames import (
    Transform,
    TransformTree,
    estimate_pose,
    map_from_odom,
    matrix_from_rpy,
    quaternion_from_rpy,
    world_from_base,
)


def _estimate(seed: int = 3, biases: int = 0) -> Gaussian:
    rng = np.random.default_rng(seed)
    n = STATE_SIZE + biases
    a = rng.normal(size=(n, n))
    return Gaussian(12.5, rng.normal(size=n), a @ a.T)


def test_estimate_pose_reads_each_block() -> None:
    estimate = _estimate()
    x, P = estimate.x, estimate.P
    pose = estimate_pose(estimate)
    assert pose.stamp == 12.5
    np.testing.assert_array_equal(pose.position, x[0:3])
    assert pose.rpy == (float(x[3]), float(x[4]), float(x[5]))
    np.testing.assert_array_equal(pose.linear_velocity, x[6:9])
    np.testing.assert_array_equal(pose.angular_velocity, x[9:12])
    np.testing.assert_array_equal(pose.linear_acceleration, x[12:15])
    np.testing.assert_array_equal(pose.pose_covariance, P[0:6, 0:6])
    np.testing.assert_array_equal(pose.twist_covariance, P[6:12, 6:12])
    np.testing.assert_array_equal(pose.acceleration_covariance, P[12:15, 12:15])
    np.testing.assert_array_equal(pose.q_xyzw, quaternion_from_rpy(*x[3:6]))
    np.testing.assert_array_equal(pose.rotation, matrix_from_rpy(*x[3:6]))


def test_bias_states_are_ignored_and_the_arrays_are_copies() -> None:
    estimate = _estimate(biases=2)
    pose = estimate_pose(estimate)
    assert pose.pose_covariance.shape == (6, 6) and pose.acceleration_covariance.shape == (3, 3)
    pose.position[0] += 1.0  # the estimate is read-only; the pose's arrays are not shared
    assert pose.position[0] == estimate.x[0] + 1.0


def test_world_from_base_maps_the_body_origin_to_the_position() -> None:
    estimate = _estimate(seed=5)
    T = world_from_base(estimate)
    np.testing.assert_allclose(T.apply(np.zeros(3)), estimate.x[0:3], atol=1e-15)
    np.testing.assert_allclose(T.rpy, estimate_pose(estimate).world_from_base.rpy, atol=1e-12)


def test_map_from_odom_closes_the_rep105_loop() -> None:
    estimate = _estimate(seed=7)
    odom_from_base = Transform.from_xyz_rpy(1.0, -2.0, 0.1, 0.0, 0.05, 0.4)
    m = map_from_odom(estimate, odom_from_base)
    composed = m @ odom_from_base
    np.testing.assert_allclose(composed.rotation, world_from_base(estimate).rotation, atol=1e-12)
    np.testing.assert_allclose(composed.translation, estimate.x[0:3], atol=1e-12)


def test_forget_before_keeps_recent_samples_and_the_latest_one() -> None:
    tree = TransformTree(max_extrapolation=0.5)
    for t in range(10):
        tree.add_dynamic("odom", "base_link", float(t), Transform(np.eye(3), np.array([t, 0, 0])))
    tree.forget_before(7.5)
    assert tree.lookup("odom", "base_link", 8.5).translation[0] == pytest.approx(8.5)
    with pytest.raises(FrameError, match=r"first sample is at 8\.000"):
        tree.lookup("odom", "base_link", 7.0)
    tree.forget_before(100.0)  # the latest sample stays
    assert tree.lookup("odom", "base_link", 9.2).translation[0] == pytest.approx(9.0)
