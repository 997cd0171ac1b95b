"""The sensor pipeline: messages to measurements, frames, masks, covariances, modes, gating.

Expected numbers are derived by hand in the comments.  Frame conventions: a static transform
``(parent, child, T)`` is ``parent_from_child``; a sensor mounted in ``imu_link`` gives
``base_from_imu``.  Two mounts recur:

* yaw 90 degrees: ``base_from_imu = Rz(90) = [[0, -1, 0], [1, 0, 0], [0, 0, 1]]``, so an IMU
  vector ``(a, b, c)`` is ``(-b, a, c)`` in base_link;
* the peer's bag1 IMU, ``"0 -0.3 0.52 -1.570796327 0 1.570796327 base_link imu_link"`` (yaw -90,
  pitch 0, roll 90): ``Rz(-90) @ Rx(90) = [[0, 0, -1], [-1, 0, 0], [0, 1, 0]]``, so ``(a, b, c)``
  is ``(-c, -a, b)`` in base_link (to 1e-9: 1.570796327 is not exactly pi/2).
"""

from __future__ import annotations

import logging
import math

import numpy as np
import pytest

from roboloc.core.measurement import Measurement
from roboloc.core.state import STATE_SIZE
from roboloc.frames import (
    Transform,
    matrix_from_rpy,
    parse_static_transform_args,
    quaternion_from_matrix,
    quaternion_from_rpy,
)
from roboloc.localize.runner import Localizer, StaticTf
from roboloc.sensing.sensors import MIN_VARIANCE
from tests._records import (
    NS_PER_S,
    T0_NS,
    Item,
    config,
    drive,
    imu_msg,
    odom_msg,
    pose_msg,
    stamps,
    twist_msg,
    update_vector,
)

G = 9.80665
HALF_PI = math.pi / 2.0
YAW90_MOUNT: StaticTf = ("base_link", "imu_link", Transform.from_xyz_rpy(0, 0, 0, 0, 0, HALF_PI))
ROLL90_MOUNT: StaticTf = ("base_link", "imu_link", Transform.from_xyz_rpy(0, 0, 0, HALF_PI, 0, 0))
BAG1_MOUNT: StaticTf = parse_static_transform_args(
    "0 -0.3 0.52 -1.570796327 0 1.570796327 base_link imu_link"
)


def _localizer(params: dict[str, object], *mounts: StaticTf) -> Localizer:
    return Localizer(config({"frequency": 50, **params}), static_transforms=mounts)


def _by_source(measurements: list[Measurement]) -> dict[str, Measurement]:
    out = {m.source: m for m in measurements}
    assert len(out) == len(measurements), "two measurements of one source"
    return out


def _only(measurements: list[Measurement]) -> Measurement:
    assert len(measurements) == 1, [m.source for m in measurements]
    return measurements[0]


def _indices(*names: str) -> list[int]:
    return [i for i, used in enumerate(update_vector(*names)) if used]


# ---------------------------------------------------------------------------------------------
# The peer's interface tests: one sensor, a fixed message, 50 Hz


def test_pose_sensor_converges_on_the_fused_variables_only() -> None:
    loc = _localizer({"pose0": "/pose", "pose0_config": update_vector("x", "y")})
    stream: list[Item] = [("/pose", pose_msg(t, (20.0, 10.0, -40.0))) for t in stamps(50)]
    final = drive(loc, stream)
    assert final is not None
    assert abs(final.x[0] - 20.0) < 0.01 and abs(final.x[1] - 10.0) < 0.01
    assert final.x[2] == 0.0  # z = -40 is not fused
    assert final.P[0, 0] < 0.5 and final.P[1, 1] < 0.5
    # the first message initialises x and y with its variance 2; later ones shrink it
    assert final.P[0, 0] < 2.0 / 10
    stats = loc.diagnostics.stats("/pose")
    assert (stats.read, stats.fused, stats.dropped_total) == (50, 50, 0)


def test_twist_sensor_moves_the_pose_along_an_arc() -> None:
    loc = _localizer({"twist0": "/twist", "twist0_config": update_vector("vx", "vyaw")})
    stream: list[Item] = [
        ("/twist", twist_msg(t, (5.0, 0.0, 0.0), (0.0, 0.0, 0.2))) for t in stamps(51)
    ]
    final = drive(loc, stream)
    assert final is not None
    assert final.stamp == pytest.approx(T0_NS * 1e-9 + 1.0, abs=1e-9)
    # The first message sets vx = 5, vyaw = 0.2; every later one agrees with the prediction,
    # so the pose is the motion model's Euler integration over 50 steps of dt = 0.02 s:
    # step k moves v dt (cos, sin)(k w dt) with the yaw before the step.  With th = w dt:
    # sum_k cos(k th) = sin(N th / 2) cos((N - 1) th / 2) / sin(th / 2), likewise for sin.
    v, w, dt, n = 5.0, 0.2, 0.02, 50
    th = w * dt
    common = v * dt * math.sin(n * th / 2) / math.sin(th / 2)
    x_expected = common * math.cos((n - 1) * th / 2)
    y_expected = common * math.sin((n - 1) * th / 2)
    assert final.x[0] == pytest.approx(x_expected, abs=1e-9)
    assert final.x[1] == pytest.approx(y_expected, abs=1e-9)
    assert final.x[5] == pytest.approx(0.2, abs=1e-12)
    # ... which is within 0.01 of the exact arc of radius v / w = 25 m
    assert final.x[0] == pytest.approx(25.0 * math.sin(0.2), abs=0.01)
    assert final.x[1] == pytest.approx(25.0 * (1.0 - math.cos(0.2)), abs=0.01)
    np.testing.assert_array_equal(final.x[[6, 11]], [5.0, 0.2])
    assert final.x[2] == 0.0 and final.x[7] == 0.0


def test_odometry_gives_a_pose_part_and_a_twist_part() -> None:
    loc = _localizer(
        {
            "odom0": "/odom",
            "odom0_config": update_vector("x", "y", "yaw", "vx", "vyaw"),
        }
    )
    pose_cov = np.diag([0.5, 0.6, 0.7, 0.8, 0.9, 0.4])
    twist_cov = np.diag([0.1, 0.2, 0.3, 0.4, 0.5, 0.06])
    msg = odom_msg(
        T0_NS,
        (1.0, 2.0, 3.0),
        rpy=(0.0, 0.0, 0.3),
        linear=(0.5, 0.25, 0.0),
        angular=(0.0, 0.0, 0.1),
        pose_covariance=pose_cov,
        twist_covariance=twist_cov,
    )
    parts = _by_source(loc.pipeline.convert("/odom", msg))
    assert set(parts) == {"odom0_pose", "odom0_twist"}
    pose, twist = parts["odom0_pose"], parts["odom0_twist"]
    assert pose.indices.tolist() == [0, 1, 5]
    np.testing.assert_allclose(pose.z, [1.0, 2.0, 0.3], rtol=0, atol=1e-12)
    np.testing.assert_array_equal(pose.R, np.diag([0.5, 0.6, 0.4]))
    assert twist.indices.tolist() == [6, 11]
    np.testing.assert_array_equal(twist.z, [0.5, 0.1])
    np.testing.assert_array_equal(twist.R, np.diag([0.1, 0.06]))
    assert pose.stamp == twist.stamp == T0_NS * 1e-9


def test_odometry_stream_converges() -> None:
    loc = _localizer(
        {
            "odom0": "/odom",
            "odom0_config": update_vector("x", "y", "yaw", "vx", "vyaw"),
        }
    )
    stream: list[Item] = [
        ("/odom", odom_msg(t, (20.0, 10.0, -40.0), rpy=(0.0, 0.0, 0.5))) for t in stamps(50)
    ]
    final = drive(loc, stream)
    assert final is not None
    np.testing.assert_allclose(final.x[[0, 1, 5]], [20.0, 10.0, 0.5], rtol=0, atol=0.01)
    assert final.x[2] == 0.0
    # the yaw read back from the quaternion differs from 0.5 by rounding only
    np.testing.assert_allclose(final.x[[6, 11]], 0.0, rtol=0, atol=1e-12)
    stats = loc.diagnostics.stats("/odom")
    assert (stats.read, stats.measurements, stats.fused) == (50, 100, 100)


def test_odometry_twist_in_a_rotated_child_frame() -> None:
    # base_from_wheel = Rz(90): the wheel frame's x axis is base_link's y axis
    mount: StaticTf = ("base_link", "wheel", Transform.from_xyz_rpy(0, 0, 0, 0, 0, HALF_PI))
    loc = _localizer({"odom0": "/odom", "odom0_config": update_vector("vx")}, mount)
    msg = odom_msg(T0_NS, linear=(1.5, 0.0, 0.0), twist_covariance=0.3, child_frame_id="wheel")
    twist = _only(loc.pipeline.convert("/odom", msg))
    assert twist.source == "odom0_twist"
    assert twist.indices.tolist() == [7]  # the wheel's vx is base_link's vy
    np.testing.assert_allclose(twist.z, [1.5], rtol=0, atol=1e-12)
    np.testing.assert_allclose(twist.R, [[0.3]], rtol=0, atol=1e-12)


# ---------------------------------------------------------------------------------------------
# IMU: orientation, angular velocity, acceleration, gravity

IMU_ALL = update_vector("roll", "pitch", "yaw", "vroll", "vpitch", "vyaw", "ax", "ay", "az")


def test_imu_in_base_link_gives_three_parts() -> None:
    loc = _localizer({"imu0": "/imu", "imu0_config": IMU_ALL})
    msg = imu_msg(
        T0_NS,
        q_xyzw=quaternion_from_rpy(0.1, -0.2, 0.3),
        angular_velocity=(0.01, 0.02, 0.3),
        linear_acceleration=(0.5, -0.2, G),
        orientation_covariance=np.diag([0.01, 0.02, 0.03]),
        angular_velocity_covariance=np.diag([0.004, 0.005, 0.006]),
        linear_acceleration_covariance=np.diag([0.7, 0.8, 0.9]),
    )
    parts = _by_source(loc.pipeline.convert("/imu", msg))
    assert set(parts) == {"imu0_orientation", "imu0_angular_velocity", "imu0_acceleration"}
    orientation = parts["imu0_orientation"]
    assert orientation.indices.tolist() == [3, 4, 5]
    np.testing.assert_allclose(orientation.z, [0.1, -0.2, 0.3], rtol=0, atol=1e-12)
    np.testing.assert_allclose(orientation.R, np.diag([0.01, 0.02, 0.03]), rtol=0, atol=1e-15)
    angular = parts["imu0_angular_velocity"]
    assert angular.indices.tolist() == [9, 10, 11]
    np.testing.assert_allclose(angular.z, [0.01, 0.02, 0.3], rtol=0, atol=1e-15)
    np.testing.assert_allclose(angular.R, np.diag([0.004, 0.005, 0.006]), rtol=0, atol=1e-15)
    acceleration = parts["imu0_acceleration"]
    assert acceleration.indices.tolist() == [12, 13, 14]
    # gravity is kept unless asked to remove it
    np.testing.assert_allclose(acceleration.z, [0.5, -0.2, G], rtol=0, atol=1e-12)
    np.testing.assert_allclose(acceleration.R, np.diag([0.7, 0.8, 0.9]), rtol=0, atol=1e-15)


def test_level_imu_gravity_removed() -> None:
    loc = _localizer(
        {
            "imu0": "/imu",
            "imu0_config": update_vector("ax", "ay", "az"),
            "imu0_remove_gravitational_acceleration": True,
        }
    )
    msg = imu_msg(T0_NS, linear_acceleration=(0.0, 0.0, G))
    acceleration = _only(loc.pipeline.convert("/imu", msg))
    assert acceleration.indices.tolist() == [12, 13, 14]
    np.testing.assert_allclose(acceleration.z, [0.0, 0.0, 0.0], rtol=0, atol=1e-12)


def test_tilted_imu_gravity_removed_with_its_orientation() -> None:
    # rolled 0.3 rad and pitched -0.2: gravity reads imu_from_world @ (0, 0, g)
    world_from_imu = matrix_from_rpy(0.3, -0.2, 1.0)
    reading = world_from_imu.T @ np.array([0.0, 0.0, G])
    loc = _localizer(
        {
            "imu0": "/imu",
            "imu0_config": update_vector("ax", "ay", "az"),
            "imu0_remove_gravitational_acceleration": True,
        }
    )
    msg = imu_msg(
        T0_NS,
        q_xyzw=quaternion_from_matrix(world_from_imu),
        linear_acceleration=reading + np.array([0.25, 0.0, 0.0]),
    )
    acceleration = _only(loc.pipeline.convert("/imu", msg))
    np.testing.assert_allclose(acceleration.z, [0.25, 0.0, 0.0], rtol=0, atol=1e-12)


def test_imu_stream_level_and_still() -> None:
    loc = _localizer(
        {
            "imu0": "/imu",
            "imu0_config": IMU_ALL,
            "imu0_remove_gravitational_acceleration": True,
        }
    )
    q = quaternion_from_rpy(0.0, 0.0, 0.3)
    stream: list[Item] = [
        ("/imu", imu_msg(t, q_xyzw=q, linear_acceleration=(0.0, 0.0, G))) for t in stamps(50)
    ]
    final = drive(loc, stream)
    assert final is not None
    np.testing.assert_allclose(final.x[3:6], [0.0, 0.0, 0.3], rtol=0, atol=1e-12)
    np.testing.assert_allclose(final.x[9:15], 0.0, rtol=0, atol=1e-12)
    assert loc.diagnostics.stats("/imu").fused == 150


def test_imu_without_orientation_removes_gravity_with_the_filter_orientation() -> None:
    # orientation_covariance[0] = -1: no orientation part; gravity is removed with the filter's
    # roll 0.3 (from initial_state), not with the message's (identity) quaternion.
    initial = [0.0] * STATE_SIZE
    initial[3] = 0.3
    loc = _localizer(
        {
            "imu0": "/imu",
            "imu0_config": IMU_ALL,
            "imu0_remove_gravitational_acceleration": True,
            "initial_state": initial,
        }
    )
    absent = np.diag([-1.0, 0.0, 0.0])
    # a body rolled by 0.3 feels gravity as R^T (0, 0, g) = (0, g sin 0.3, g cos 0.3)
    reading = (0.0, G * math.sin(0.3), G * math.cos(0.3))
    msg = imu_msg(T0_NS, linear_acceleration=reading, orientation_covariance=absent)
    parts = _by_source(loc.pipeline.convert("/imu", msg))
    assert set(parts) == {"imu0_angular_velocity", "imu0_acceleration"}
    np.testing.assert_allclose(parts["imu0_acceleration"].z, 0.0, rtol=0, atol=1e-12)


def test_imu_absent_parts_are_skipped() -> None:
    loc = _localizer({"imu0": "/imu", "imu0_config": IMU_ALL})
    absent = np.diag([-1.0, 0.0, 0.0])
    msg = imu_msg(T0_NS, angular_velocity_covariance=absent, linear_acceleration_covariance=absent)
    assert [m.source for m in loc.pipeline.convert("/imu", msg)] == ["imu0_orientation"]
    assert loc.diagnostics.stats("/imu").dropped_total == 0


# ---------------------------------------------------------------------------------------------
# IMU mounted rotated


@pytest.mark.parametrize("mount", [YAW90_MOUNT, BAG1_MOUNT], ids=["yaw90", "bag1"])
def test_rotated_imu_orientation_is_the_body_orientation(mount: StaticTf) -> None:
    # world_from_imu = world_from_base @ base_from_imu; the pipeline must recover the body
    _, _, base_from_imu = mount
    world_from_base = matrix_from_rpy(0.1, -0.2, 0.3)
    q = quaternion_from_matrix(world_from_base @ base_from_imu.rotation)
    loc = _localizer({"imu0": "/imu", "imu0_config": IMU_ALL}, mount)
    msg = imu_msg(T0_NS, q_xyzw=q, frame_id="imu_link")
    orientation = _by_source(loc.pipeline.convert("/imu", msg))["imu0_orientation"]
    assert orientation.indices.tolist() == [3, 4, 5]
    np.testing.assert_allclose(orientation.z, [0.1, -0.2, 0.3], rtol=0, atol=1e-9)


def test_yaw90_imu_vectors_and_covariances_in_base_link() -> None:
    loc = _localizer({"imu0": "/imu", "imu0_config": IMU_ALL}, YAW90_MOUNT)
    msg = imu_msg(
        T0_NS,
        angular_velocity=(0.1, 0.2, 0.3),
        linear_acceleration=(1.0, 2.0, 3.0),
        orientation_covariance=np.diag([0.01, 0.02, 0.03]),
        angular_velocity_covariance=np.diag([1.0, 2.0, 3.0]),
        linear_acceleration_covariance=np.diag([4.0, 5.0, 6.0]),
        frame_id="imu_link",
    )
    parts = _by_source(loc.pipeline.convert("/imu", msg))
    # (a, b, c) in imu_link is (-b, a, c) in base_link; variances swap x and y
    angular, acceleration = parts["imu0_angular_velocity"], parts["imu0_acceleration"]
    np.testing.assert_allclose(angular.z, [-0.2, 0.1, 0.3], rtol=0, atol=1e-12)
    np.testing.assert_allclose(angular.R, np.diag([2.0, 1.0, 3.0]), rtol=0, atol=1e-12)
    np.testing.assert_allclose(acceleration.z, [-2.0, 1.0, 3.0], rtol=0, atol=1e-12)
    np.testing.assert_allclose(acceleration.R, np.diag([5.0, 4.0, 6.0]), rtol=0, atol=1e-12)
    np.testing.assert_allclose(
        parts["imu0_orientation"].R, np.diag([0.02, 0.01, 0.03]), rtol=0, atol=1e-12
    )


def test_bag1_imu_vectors_and_covariances_in_base_link() -> None:
    loc = _localizer({"imu0": "/imu", "imu0_config": IMU_ALL}, BAG1_MOUNT)
    # a correlation d between the IMU's x and y: base y = -imu x, base z = imu y, so the
    # base_link covariance is [[c, 0, 0], [0, a, -d], [0, -d, b]]
    a, b, c, d = 1.0, 2.0, 3.0, 0.5
    cov = np.array([[a, d, 0.0], [d, b, 0.0], [0.0, 0.0, c]])
    msg = imu_msg(
        T0_NS,
        angular_velocity=(0.1, 0.2, 0.3),
        linear_acceleration=(1.0, 2.0, 3.0),
        angular_velocity_covariance=cov,
        frame_id="imu_link",
    )
    parts = _by_source(loc.pipeline.convert("/imu", msg))
    angular = parts["imu0_angular_velocity"]
    assert angular.indices.tolist() == [9, 10, 11]
    # (a, b, c) in imu_link is (-c, -a, b) in base_link
    np.testing.assert_allclose(angular.z, [-0.3, -0.1, 0.2], rtol=0, atol=1e-9)
    expected = np.array([[c, 0.0, 0.0], [0.0, a, -d], [0.0, -d, b]])
    np.testing.assert_allclose(angular.R, expected, rtol=0, atol=1e-9)
    # the filter is at rest, so the 0.52 m lever arm adds no centripetal term
    np.testing.assert_allclose(parts["imu0_acceleration"].z, [-3.0, -1.0, 2.0], rtol=0, atol=1e-9)


def test_bag1_imu_tilted_body_gravity_removed() -> None:
    # the body rolled 0.2 and pitched 0.1; the IMU feels only gravity
    _, _, base_from_imu = BAG1_MOUNT
    world_from_imu = matrix_from_rpy(0.2, 0.1, -0.7) @ base_from_imu.rotation
    reading = world_from_imu.T @ np.array([0.0, 0.0, G])
    loc = _localizer(
        {
            "imu0": "/imu",
            "imu0_config": IMU_ALL,
            "imu0_remove_gravitational_acceleration": True,
        },
        BAG1_MOUNT,
    )
    msg = imu_msg(
        T0_NS,
        q_xyzw=quaternion_from_matrix(world_from_imu),
        linear_acceleration=reading,
        frame_id="imu_link",
    )
    parts = _by_source(loc.pipeline.convert("/imu", msg))
    np.testing.assert_allclose(parts["imu0_orientation"].z, [0.2, 0.1, -0.7], rtol=0, atol=1e-9)
    np.testing.assert_allclose(parts["imu0_acceleration"].z, 0.0, rtol=0, atol=1e-9)


@pytest.mark.parametrize(
    ("mount", "fused", "expected_index", "expected_value"),
    [
        # Rz(90): the IMU's z axis is base_link's z axis
        (YAW90_MOUNT, "vyaw", 11, 0.3),
        # Rx(90): the IMU's z axis is base_link's -y axis, so vyaw measures -vpitch
        (ROLL90_MOUNT, "vyaw", 10, -0.3),
        # bag1: the IMU's z axis is base_link's -x axis, so vyaw measures -vroll
        (BAG1_MOUNT, "vyaw", 9, -0.3),
        # bag1: the IMU's x axis is base_link's -y axis
        (BAG1_MOUNT, "vroll", 10, -0.1),
    ],
    ids=["yaw90-vyaw", "roll90-vyaw", "bag1-vyaw", "bag1-vroll"],
)
def test_rotated_imu_update_mask(
    mount: StaticTf, fused: str, expected_index: int, expected_value: float
) -> None:
    loc = _localizer({"imu0": "/imu", "imu0_config": update_vector(fused)}, mount)
    msg = imu_msg(
        T0_NS,
        angular_velocity=(0.1, 0.2, 0.3),
        angular_velocity_covariance=np.diag([0.01, 0.02, 0.03]),
        frame_id="imu_link",
    )
    angular = _only(loc.pipeline.convert("/imu", msg))
    assert angular.indices.tolist() == [expected_index]
    np.testing.assert_allclose(angular.z, [expected_value], rtol=0, atol=1e-9)
    # the variance of the measured IMU axis goes along
    variance = {"vroll": 0.01, "vyaw": 0.03}[fused]
    np.testing.assert_allclose(angular.R, [[variance]], rtol=0, atol=1e-9)


def test_rotated_imu_acceleration_mask() -> None:
    # bag1: the IMU's y axis (ay) is base_link's z axis
    loc = _localizer({"imu0": "/imu", "imu0_config": update_vector("ay")}, BAG1_MOUNT)
    msg = imu_msg(T0_NS, linear_acceleration=(1.0, 2.0, 3.0), frame_id="imu_link")
    acceleration = _only(loc.pipeline.convert("/imu", msg))
    assert acceleration.indices.tolist() == [14]
    np.testing.assert_allclose(acceleration.z, [2.0], rtol=0, atol=1e-9)


# ---------------------------------------------------------------------------------------------
# Twist frames: rotation and lever arm


def test_twist_in_a_rotated_frame() -> None:
    mount: StaticTf = ("base_link", "sensor", Transform.from_xyz_rpy(0, 0, 0, 0, 0, HALF_PI))
    loc = _localizer({"twist0": "/twist", "twist0_config": update_vector("vx", "vyaw")}, mount)
    cov = np.diag([0.1, 0.2, 0.3, 0.4, 0.5, 0.6])
    msg = twist_msg(T0_NS, (2.0, 0.0, 0.0), (0.0, 0.0, 0.4), covariance=cov, frame_id="sensor")
    twist = _only(loc.pipeline.convert("/twist", msg))
    # the sensor's x is base_link's y; z stays z
    assert twist.indices.tolist() == [7, 11]
    np.testing.assert_allclose(twist.z, [2.0, 0.4], rtol=0, atol=1e-12)
    np.testing.assert_allclose(twist.R, np.diag([0.1, 0.6]), rtol=0, atol=1e-12)


@pytest.mark.parametrize(
    ("offset", "measured", "expected"),
    [
        # r = (1, 0, 0), w = (0, 0, 0.5): r x w = (0, -0.5, 0)
        ((1.0, 0.0, 0.0), (2.0, 0.0), (2.0, -0.5)),
        # r = (0, 2, 0): r x w = (2 * 0.5, 0, 0) = (1, 0, 0)
        ((0.0, 2.0, 0.0), (3.0, 0.0), (4.0, 0.0)),
        # r = (0, 0, 1) is on the rotation axis: no lever-arm term
        ((0.0, 0.0, 1.0), (3.0, 0.5), (3.0, 0.5)),
    ],
)
def test_twist_lever_arm_uses_the_filter_angular_velocity(
    offset: tuple[float, float, float],
    measured: tuple[float, float],
    expected: tuple[float, float],
) -> None:
    # v_base = v_sensor - w x r = v_sensor + r x w, with w the filter's (vyaw = 0.5 from
    # initial_state), not the message's angular velocity (-7 here, and not fused)
    mount: StaticTf = ("base_link", "sensor", Transform.from_xyz_rpy(*offset, 0, 0, 0))
    initial = [0.0] * STATE_SIZE
    initial[11] = 0.5
    loc = _localizer(
        {"twist0": "/twist", "twist0_config": update_vector("vx", "vy"), "initial_state": initial},
        mount,
    )
    msg = twist_msg(T0_NS, (*measured, 0.0), (0.0, 0.0, -7.0), frame_id="sensor")
    twist = _only(loc.pipeline.convert("/twist", msg))
    assert twist.indices.tolist() == [6, 7]
    np.testing.assert_allclose(twist.z, expected, rtol=0, atol=1e-12)


# ---------------------------------------------------------------------------------------------
# Frame ids


def test_frames_with_a_leading_slash() -> None:
    mount: StaticTf = ("/base_link", "/imu_link", Transform.from_xyz_rpy(0, 0, 0, 0, 0, HALF_PI))
    loc = _localizer(
        {
            "imu0": "/imu",
            "imu0_config": update_vector("vroll", "vpitch", "vyaw"),
            "pose0": "/pose",
            "pose0_config": update_vector("x", "y"),
            "odom0": "/odom",
            "odom0_config": update_vector("vx"),
            "base_link_frame": "/base_link",
            "odom_frame": "/odom",
        },
        mount,
    )
    angular = _only(
        loc.pipeline.convert(
            "/imu", imu_msg(T0_NS, angular_velocity=(0.1, 0.2, 0.3), frame_id="/imu_link")
        )
    )
    np.testing.assert_allclose(angular.z, [-0.2, 0.1, 0.3], rtol=0, atol=1e-12)
    pose = _only(loc.pipeline.convert("/pose", pose_msg(T0_NS, (1.0, 2.0, 0.0), frame_id="/odom")))
    np.testing.assert_array_equal(pose.z, [1.0, 2.0])
    odom = odom_msg(T0_NS, linear=(0.7, 0.0, 0.0), frame_id="/odom", child_frame_id="/base_link")
    np.testing.assert_array_equal(_only(loc.pipeline.convert("/odom", odom)).z, [0.7])
    assert all(s.dropped_total == 0 for s in loc.diagnostics.topics.values())


def test_unknown_frame_is_dropped_naming_both_frames(caplog: pytest.LogCaptureFixture) -> None:
    loc = _localizer({"pose0": "/pose", "pose0_config": update_vector("x", "y")})
    with caplog.at_level(logging.WARNING, logger="roboloc"):
        assert loc.handle("/pose", pose_msg(T0_NS, (1.0, 2.0, 0.0), frame_id="gps")) == 0
    assert loc.diagnostics.stats("/pose").dropped == {"unknown frame": 1}
    text = caplog.text
    assert "/pose" in text and "'gps'" in text and "'odom'" in text


def test_imu_in_an_unknown_frame_is_dropped(caplog: pytest.LogCaptureFixture) -> None:
    loc = _localizer({"imu0": "/imu", "imu0_config": IMU_ALL})
    with caplog.at_level(logging.WARNING, logger="roboloc"):
        assert loc.handle("/imu", imu_msg(T0_NS, frame_id="imu_link")) == 0
    assert loc.diagnostics.stats("/imu").dropped == {"unknown frame": 1}
    assert "'imu_link'" in caplog.text and "'base_link'" in caplog.text


# ---------------------------------------------------------------------------------------------
# Relative and differential modes


def test_relative_pose_starts_at_the_origin() -> None:
    loc = _localizer(
        {
            "pose0": "/pose",
            "pose0_config": update_vector("x", "y", "yaw"),
            "pose0_relative": True,
        }
    )
    first = pose_msg(T0_NS, (5.0, 5.0, 0.0), rpy=(0.0, 0.0, 0.5))
    # one metre ahead along the first heading, turned by 0.2 more
    ahead = (5.0 + math.cos(0.5), 5.0 + math.sin(0.5), 0.0)
    second = pose_msg(T0_NS + NS_PER_S // 10, ahead, rpy=(0.0, 0.0, 0.7))
    m1 = _only(loc.pipeline.convert("/pose", first))
    np.testing.assert_allclose(m1.z, [0.0, 0.0, 0.0], rtol=0, atol=1e-12)
    m2 = _only(loc.pipeline.convert("/pose", second))
    np.testing.assert_allclose(m2.z, [1.0, 0.0, 0.2], rtol=0, atol=1e-12)


def test_differential_pose_becomes_a_body_twist() -> None:
    loc = _localizer(
        {
            "pose0": "/pose",
            "pose0_config": update_vector("x", "y", "yaw"),
            "pose0_differential": True,
        }
    )
    first = pose_msg(T0_NS, (5.0, 5.0, 0.0), rpy=(0.0, 0.0, 0.5))
    # 0.1 s later: 0.1 m ahead along the heading, 0.02 rad turned -> vx = 1, vy = 0, vyaw = 0.2
    ahead = (5.0 + 0.1 * math.cos(0.5), 5.0 + 0.1 * math.sin(0.5), 0.0)
    second = pose_msg(T0_NS + NS_PER_S // 10, ahead, rpy=(0.0, 0.0, 0.52))
    assert loc.handle("/pose", first) == 0  # the first message is only the reference
    assert loc.diagnostics.stats("/pose").dropped_total == 0
    twist = _only(loc.pipeline.convert("/pose", second))
    assert twist.source == "pose0_pose"
    assert twist.indices.tolist() == [6, 7, 11]
    np.testing.assert_allclose(twist.z, [1.0, 0.0, 0.2], rtol=0, atol=1e-9)
    # the peer's covariance: (C_previous + C_now) * dt = (2 + 2) * 0.1
    np.testing.assert_allclose(twist.R, np.eye(3) * 0.4, rtol=0, atol=1e-12)


def test_differential_stream_estimates_the_velocity() -> None:
    loc = _localizer(
        {
            "pose0": "/pose",
            "pose0_config": update_vector("x", "y", "yaw"),
            "pose0_differential": True,
        }
    )
    # straight along x at 2 m/s, heading 0, 50 Hz
    stream: list[Item] = [
        ("/pose", pose_msg(t, (2.0 * k * 0.02, 0.0, 0.0), covariance=0.01))
        for k, t in enumerate(stamps(26))
    ]
    final = drive(loc, stream)
    assert final is not None
    # the second message initialises vx = 2 exactly; later ones agree
    assert final.x[6] == pytest.approx(2.0, abs=1e-9)
    assert final.x[0] == pytest.approx(2.0 * 0.02 * 24, abs=1e-9)
    assert loc.diagnostics.stats("/pose").measurements == 25


def test_relative_imu_orientation_starts_at_zero() -> None:
    # imu0_relative (docs/config.md: kinds odom, imu, pose): the first orientation is the origin
    loc = _localizer(
        {
            "imu0": "/imu",
            "imu0_config": update_vector("yaw"),
            "imu0_relative": True,
        }
    )
    first = imu_msg(T0_NS, q_xyzw=quaternion_from_rpy(0.0, 0.0, 0.5))
    second = imu_msg(T0_NS + NS_PER_S // 10, q_xyzw=quaternion_from_rpy(0.0, 0.0, 0.7))
    np.testing.assert_allclose(_only(loc.pipeline.convert("/imu", first)).z, [0.0], atol=1e-12)
    np.testing.assert_allclose(_only(loc.pipeline.convert("/imu", second)).z, [0.2], atol=1e-12)


def test_differential_imu_orientation_becomes_a_yaw_rate() -> None:
    # imu0_differential: orientation changes become an angular velocity, as for poses
    loc = _localizer(
        {
            "imu0": "/imu",
            "imu0_config": update_vector("yaw"),
            "imu0_differential": True,
        }
    )
    first = imu_msg(T0_NS, q_xyzw=quaternion_from_rpy(0.0, 0.0, 0.5), orientation_covariance=0.01)
    second = imu_msg(
        T0_NS + NS_PER_S // 10,
        q_xyzw=quaternion_from_rpy(0.0, 0.0, 0.7),
        orientation_covariance=0.01,
    )
    assert loc.pipeline.convert("/imu", first) == []
    rate = _only(loc.pipeline.convert("/imu", second))
    # 0.2 rad in 0.1 s; variance (0.01 + 0.01) * 0.1
    assert rate.indices.tolist() == [11]
    np.testing.assert_allclose(rate.z, [2.0], rtol=0, atol=1e-9)
    np.testing.assert_allclose(rate.R, [[0.002]], rtol=0, atol=1e-12)


# ---------------------------------------------------------------------------------------------
# two_d_mode and the variance floor

TWO_D = [2, 3, 4, 8, 9, 10, 14]


def _two_d_expected(fused: dict[int, tuple[float, float]]) -> tuple[list[int], list[float]]:
    indices = sorted({*fused, *TWO_D})
    return indices, [fused[i][1] if i in fused else 1e-6 for i in indices]


def test_two_d_mode_forces_the_planar_variables() -> None:
    loc = _localizer(
        {
            "two_d_mode": True,
            "pose0": "/pose",
            "pose0_config": update_vector("x", "y", "z", "roll", "yaw"),
            "twist0": "/twist",
            "twist0_config": update_vector("vx", "vyaw"),
        }
    )
    pose = _only(
        loc.pipeline.convert(
            "/pose", pose_msg(T0_NS, (1.0, 2.0, -40.0), rpy=(0.1, 0.2, 0.3), covariance=2.0)
        )
    )
    indices, variances = _two_d_expected({0: (1.0, 2.0), 1: (2.0, 2.0), 5: (0.3, 2.0)})
    assert pose.indices.tolist() == indices
    values = dict(zip(indices, pose.z.tolist(), strict=True))
    assert values[0] == pytest.approx(1.0, abs=1e-12)
    assert values[1] == pytest.approx(2.0, abs=1e-12)
    assert all(values[i] == 0.0 for i in TWO_D)  # z = -40 and roll = 0.1 are overridden
    np.testing.assert_array_equal(np.diag(pose.R), variances)
    # no correlation between a forced variable and any other
    off = pose.R - np.diag(np.diag(pose.R))
    forced_rows = [indices.index(i) for i in TWO_D]
    assert np.all(off[forced_rows, :] == 0.0) and np.all(off[:, forced_rows] == 0.0)

    twist = _only(
        loc.pipeline.convert(
            "/twist", twist_msg(T0_NS, (1.0, 0.0, 3.0), (0.5, 0.5, 0.25), covariance=0.1)
        )
    )
    indices, variances = _two_d_expected({6: (1.0, 0.1), 11: (0.25, 0.1)})
    assert twist.indices.tolist() == indices
    values = dict(zip(indices, twist.z.tolist(), strict=True))
    assert values[6] == 1.0 and values[11] == 0.25
    assert all(values[i] == 0.0 for i in TWO_D)
    np.testing.assert_array_equal(np.diag(twist.R), variances)


def test_two_d_mode_imu_parts() -> None:
    loc = _localizer(
        {
            "two_d_mode": True,
            "imu0": "/imu",
            "imu0_config": update_vector("yaw", "vyaw", "ax"),
        }
    )
    msg = imu_msg(
        T0_NS,
        q_xyzw=quaternion_from_rpy(0.0, 0.0, 0.4),
        angular_velocity=(0.3, 0.3, 0.1),
        linear_acceleration=(0.5, 0.0, 1.0),
    )
    parts = _by_source(loc.pipeline.convert("/imu", msg))
    for source, own in (
        ("imu0_orientation", 5),
        ("imu0_angular_velocity", 11),
        ("imu0_acceleration", 12),
    ):
        m = parts[source]
        assert m.indices.tolist() == sorted({own, *TWO_D}), source
        values = dict(zip(m.indices.tolist(), m.z.tolist(), strict=True))
        assert all(values[i] == 0.0 for i in TWO_D), source
    orientation = parts["imu0_orientation"]
    yaw = orientation.z[orientation.indices.tolist().index(5)]
    assert yaw == pytest.approx(0.4, abs=1e-12)
    angular = parts["imu0_angular_velocity"]
    assert angular.z[angular.indices.tolist().index(11)] == pytest.approx(0.1, abs=1e-15)


@pytest.mark.parametrize(
    ("variance", "expected"),
    [(0.0, MIN_VARIANCE), (1e-12, MIN_VARIANCE), (5e-10, MIN_VARIANCE), (2e-9, 2e-9)],
)
def test_small_variances_raised_to_the_floor(variance: float, expected: float) -> None:
    assert MIN_VARIANCE == 1e-9
    loc = _localizer({"pose0": "/pose", "pose0_config": update_vector("x", "y")})
    cov = np.diag([variance, 3.0, 1.0, 1.0, 1.0, 1.0])
    pose = _only(loc.pipeline.convert("/pose", pose_msg(T0_NS, (1.0, 2.0, 0.0), covariance=cov)))
    np.testing.assert_array_equal(pose.R, np.diag([expected, 3.0]))


def test_twist_variance_floor() -> None:
    loc = _localizer({"twist0": "/twist", "twist0_config": update_vector("vx", "vyaw")})
    twist = _only(loc.pipeline.convert("/twist", twist_msg(T0_NS, covariance=0.0)))
    np.testing.assert_array_equal(twist.R, np.eye(2) * MIN_VARIANCE)


# ---------------------------------------------------------------------------------------------
# Mahalanobis gating


def test_outlier_pose_rejected_by_the_gate(caplog: pytest.LogCaptureFixture) -> None:
    loc = _localizer(
        {
            "pose0": "/pose",
            "pose0_config": update_vector("x", "y"),
            "pose0_rejection_threshold": 2,
        }
    )
    times = stamps(52)
    stream: list[Item] = [("/pose", pose_msg(t, (20.0, 10.0, 0.0))) for t in times[:50]]
    converged = drive(loc, stream)
    assert converged is not None
    with caplog.at_level(logging.WARNING, logger="roboloc"):
        after = drive(loc, [("/pose", pose_msg(times[50], (120.0, 10.0, 0.0)))])
    assert after is not None
    stats = loc.diagnostics.stats("/pose")
    assert (stats.fused, stats.rejected, stats.dropped_total) == (50, 1, 0)
    # at rest, the prediction to the outlier's stamp does not move the mean
    np.testing.assert_array_equal(after.x, converged.x)
    assert "/pose" in caplog.text and "rejected" in caplog.text
    # a pose inside the gate (0.5 m away: squared distance about 0.25 / 2.06 < 4) is fused
    nearby = drive(loc, [("/pose", pose_msg(times[51], (20.5, 10.0, 0.0)))])
    assert nearby is not None
    assert stats.fused == 51 and stats.rejected == 1
    assert 20.0 < nearby.x[0] < 20.5
