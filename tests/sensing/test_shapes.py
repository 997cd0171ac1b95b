"""Records whose arrays have the wrong shape are dropped as "malformed message", not raised."""

from __future__ import annotations

import dataclasses
import re

import numpy as np
import pytest

from roboloc.localize.runner import Localizer
from roboloc.sensing.messages import PoseWithCovariance, TransformMsg, VelocityCommandMsg
from roboloc.sensing.record_shapes import MALFORMED, record_problem
from tests._records import T0_NS, config, imu_msg, odom_msg, pose_msg, twist_msg, update_vector


def _localizer() -> Localizer:
    return Localizer(
        config(
            {
                "frequency": 20,
                "odom0": "/odom",
                "odom0_config": update_vector("x", "y", "yaw", "vx"),
                "imu0": "/imu",
                "imu0_config": update_vector("yaw", "vyaw"),
            }
        )
    )


def test_records_of_the_documented_shapes_have_no_problem() -> None:
    for record in (odom_msg(T0_NS), imu_msg(T0_NS), pose_msg(T0_NS), twist_msg(T0_NS)):
        assert record_problem(record) is None
    assert record_problem("not a record") is None  # no arrays to check: the pipeline decides


@pytest.mark.parametrize(
    ("covariance", "match"),
    [
        (np.eye(6).reshape(36), r"'pose.covariance' must have the shape \(6, 6\)\. Got \(36,\)"),
        (np.eye(5), r"'pose.covariance' must have the shape \(6, 6\)\. Got \(5, 5\)"),
        (np.full((6, 6), "a"), r"'pose.covariance' must be an array of numbers\. Got ndarray"),
        ([[1.0, 2.0], [3.0]], r"'pose.covariance' must be an array of numbers\. Got list"),
    ],
)
def test_a_bad_covariance_is_named(covariance: object, match: str) -> None:
    good = odom_msg(T0_NS)
    pose = PoseWithCovariance(good.pose.position, good.pose.q_xyzw, covariance)  # type: ignore[arg-type]
    problem = record_problem(dataclasses.replace(good, pose=pose))
    assert problem is not None and re.search(match, problem)


def test_a_malformed_message_is_dropped_and_counted_and_the_next_one_is_used() -> None:
    localizer = _localizer()
    bad_imu = dataclasses.replace(imu_msg(T0_NS), angular_velocity=np.zeros(4))
    assert localizer.handle("/imu", bad_imu) == 0
    queued = localizer.handle("/imu", imu_msg(T0_NS + 1))  # orientation and rate parts
    stats = localizer.topic_stats["/imu"]
    assert queued == 2
    assert (stats.read, stats.dropped[MALFORMED], stats.measurements) == (2, 1, 2)


def test_a_malformed_command_is_dropped() -> None:
    localizer = Localizer(
        config(
            {
                "frequency": 20,
                "odom0": "/odom",
                "odom0_config": update_vector("vx"),
                "use_control": True,
                "control_config": [True, False, False, False, False, False],
                "acceleration_limits": [1.0, 0.0, 0.0, 0.0, 0.0, 0.0],
            }
        )
    )
    command = VelocityCommandMsg(T0_NS, "", np.zeros(2), np.zeros(3), stamped=True)
    assert localizer.handle("/cmd_vel", command) == 0
    assert localizer.topic_stats["/cmd_vel"].dropped[MALFORMED] == 1


def test_a_transform_of_the_wrong_shape_is_a_bad_transform() -> None:
    localizer = _localizer()
    tf = TransformMsg(
        T0_NS, "base_link", "imu", np.zeros(2), np.array([0.0, 0.0, 0.0, 1.0]), static=True
    )
    localizer.add_transforms([tf])
    assert localizer.topic_stats["/tf_static"].dropped["bad transform"] == 1
    assert "imu" not in localizer.tree.frames()
