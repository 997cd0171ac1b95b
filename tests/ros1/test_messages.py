"""rospy messages out of estimates and back through to_record; the peer's service types; tf2."""

from __future__ import annotations

import hashlib
import io
import math

import numpy as np
import pytest

from roboloc.core.state import Gaussian
from roboloc.errors import FrameError
from roboloc.frames import Transform
from roboloc.io import to_record
from roboloc.sensing.messages import OdometryMsg, TransformMsg

from ._ros import missing_ros

_missing = missing_ros()
pytestmark = pytest.mark.skipif(_missing is not None, reason=_missing or "")


def _estimate() -> Gaussian:
    rng = np.random.default_rng(5)
    x = rng.normal(size=15)
    a = rng.normal(size=(15, 15))
    return Gaussian(123.456789, x, a @ a.T + np.eye(15))


def test_odometry_round_trip() -> None:
    from roboloc.ros1._messages import odometry_message

    estimate = _estimate()
    msg = odometry_message(estimate, world_frame="odom", child_frame="base_link")
    assert msg.header.stamp.secs == 123 and msg.header.stamp.nsecs == 456789000
    record = to_record(msg, msg._type, topic="/odometry/filtered")
    assert isinstance(record, OdometryMsg)
    assert (record.frame_id, record.child_frame_id) == ("odom", "base_link")
    np.testing.assert_allclose(record.pose.position, estimate.x[:3])
    np.testing.assert_allclose(Transform.from_xyz_quaternion(
        record.pose.position, record.pose.q_xyzw).rpy, estimate.x[3:6], atol=1e-9)  # fmt: skip
    np.testing.assert_allclose(record.pose.covariance, estimate.P[:6, :6])
    np.testing.assert_allclose(record.twist.linear, estimate.x[6:9])
    np.testing.assert_allclose(record.twist.angular, estimate.x[9:12])
    np.testing.assert_allclose(record.twist.covariance, estimate.P[6:12, 6:12])
    buffer = io.BytesIO()
    msg.serialize(buffer)  # a valid message on the wire
    assert len(buffer.getvalue()) > 600


def test_acceleration_message() -> None:
    from roboloc.ros1._messages import accel_message

    estimate = _estimate()
    msg = accel_message(estimate, frame="base_link")
    a = msg.accel.accel.linear
    np.testing.assert_allclose((a.x, a.y, a.z), estimate.x[12:15])
    covariance = np.array(msg.accel.covariance).reshape(6, 6)
    np.testing.assert_allclose(covariance[:3, :3], estimate.P[12:15, 12:15])
    assert not covariance[3:, :].any() and not covariance[:, 3:].any()


def test_transform_round_trip() -> None:
    from tf2_msgs.msg import TFMessage

    from roboloc.ros1._messages import transform_message

    t = Transform.from_xyz_rpy(1.0, 2.0, 3.0, 0.1, -0.2, 2.5)
    msg = transform_message(t, parent="odom", child="base_link", stamp=10.5)
    records = to_record(TFMessage(transforms=[msg]), "tf2_msgs/TFMessage", topic="/tf")
    assert isinstance(records, list) and isinstance(records[0], TransformMsg)
    back = Transform.from_xyz_quaternion(records[0].translation, records[0].q_xyzw)
    np.testing.assert_allclose(back.rotation, t.rotation, atol=1e-12)
    np.testing.assert_allclose(back.translation, t.translation)
    assert records[0].stamp_ns == 10_500_000_000


def test_diagnostics_levels() -> None:
    from diagnostic_msgs.msg import DiagnosticStatus

    from roboloc.diagnostics import TopicStats
    from roboloc.ros1._messages import diagnostics_message

    stats = {"/odom": TopicStats(read=5, fused=4), "/imu": TopicStats(read=3, fused=3)}
    stats["/odom"].dropped["non-finite value"] = 1
    msg = diagnostics_message(node_name="/ekf", stamp=1.0, topics=stats,
                              state={"enabled": True}, warnings=["/odom: 1 dropped"])  # fmt: skip
    levels = {s.name: s.level for s in msg.status}
    assert levels == {"ekf: filter": DiagnosticStatus.WARN, "ekf: /imu": DiagnosticStatus.OK,
                      "ekf: /odom": DiagnosticStatus.WARN}  # fmt: skip
    odom = next(s for s in msg.status if s.name == "ekf: /odom")
    assert {kv.key: kv.value for kv in odom.values}["dropped: non-finite value"] == "1"


def test_service_md5_follows_ros() -> None:
    """The MD5 rule used for the peer's services reproduces a service ROS generated."""
    from std_srvs.srv import SetBool

    from roboloc.ros1._srv import _message_class, _service_class

    request = _message_class("test_srvs/SetBoolRequest", "bool data\n")
    response = _message_class("test_srvs/SetBoolResponse", "bool success\nstring message\n")
    built = _service_class("test_srvs/SetBool", request, response,
                           "bool data" + "bool success\nstring message")  # fmt: skip
    assert built._md5sum == SetBool._md5sum
    assert request._md5sum == SetBool._request_class._md5sum


def test_the_peer_service_types() -> None:
    from geometry_msgs.msg import PoseWithCovarianceStamped

    from roboloc.ros1._srv import set_pose_service_class, toggle_service_class

    set_pose = set_pose_service_class()
    assert set_pose._type == "robot_localization/SetPose"
    expected = hashlib.md5(f"{PoseWithCovarianceStamped._md5sum} pose".encode()).hexdigest()
    assert set_pose._md5sum == expected
    request = set_pose._request_class()
    request.pose.pose.pose.position.x = 4.5
    buffer = io.BytesIO()
    request.serialize(buffer)
    back = set_pose._request_class()
    back.deserialize(buffer.getvalue())
    assert back.pose.pose.pose.position.x == 4.5
    toggle = toggle_service_class()
    assert toggle._type == "robot_localization/ToggleFilterProcessing"
    assert toggle._request_class(on=True).on is True
    assert toggle._response_class(status=False).status is False


def test_tf2_frames() -> None:
    import tf2_ros

    from roboloc.ros1._frames import Tf2Frames

    warnings: list[str] = []
    frames = Tf2Frames(tf2_ros.Buffer(debug=False), warn=warnings.append)
    frames.add_static("base_link", "imu", Transform.from_xyz_rpy(0.1, 0, 0, 0, 0, math.pi / 2))
    for stamp, x in ((10.0, 0.0), (11.0, 1.0)):
        frames.add_dynamic("/odom", "base_link", stamp, Transform.from_xyz_rpy(x, 0, 0, 0, 0, 0))
    assert frames.frames() == {"odom", "base_link", "imu"}
    assert frames.can_transform("odom", "imu")
    assert not frames.can_transform("odom", "gps")
    assert frames.lookup("imu", "/imu", 3.0).is_identity()
    base_from_imu = frames.lookup("base_link", "imu", 0.0)
    np.testing.assert_allclose(base_from_imu.translation, [0.1, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(frames.lookup("odom", "imu", 10.5).translation, [0.6, 0.0, 0.0])
    assert not warnings
    # outside the cached times: the latest transform, with a warning (the peer's fallback)
    np.testing.assert_allclose(frames.lookup("odom", "base_link", 50.0).translation, [1, 0, 0])
    assert len(warnings) == 1 and "using the latest" in warnings[0]
    with pytest.raises(FrameError, match="'gps' to frame 'odom'"):
        frames.lookup("odom", "gps", 10.0)
