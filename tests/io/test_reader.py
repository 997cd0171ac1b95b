"""Reading logs: the real robot_localization bags, synthetic logs of every kind, every error."""

from __future__ import annotations

import dataclasses
import math
import re
import shutil
from collections import Counter
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest
from rosbags.highlevel import AnyReader
from rosbags.rosbag1 import Writer as Rosbag1Writer
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Rosbag2Writer
from rosbags.typesys import Stores, get_typestore

from roboloc.errors import DataError
from roboloc.io import LogReader, TopicInfo, open_log, to_record, write_records
from roboloc.io._ros1fast import ROS1_DECODERS
from roboloc.sensing.messages import (
    ImuMsg,
    NavSatFixMsg,
    OdometryMsg,
    PoseMsg,
    PoseWithCovariance,
    TransformMsg,
    TwistMsg,
    TwistWithCovariance,
)

DATA = Path(__file__).resolve().parents[2].parent / "shared" / "data" / "robot_localization"
IMU1, ODOM1, FIX1 = "/imu/data", "/husky_velocity_controller/odom", "/fix"
IMU2, ODOM2 = "/imu/data", "/jackal_velocity_controller/odom"


def _real_bag(name: str) -> Path:
    path = DATA / name
    if not path.is_file():
        pytest.skip(f"real data {path} is absent (../shared/data is not next to the repository)")
    return path


# ---------------------------------------------------------------------------------------------
# helpers


def assert_same_record(got: object, want: object) -> None:
    """Equal records: same type, equal scalars, arrays equal in value, dtype and shape."""
    assert type(got) is type(want)
    if isinstance(want, list):
        assert isinstance(got, list)
        assert len(got) == len(want)
        for g, w in zip(got, want, strict=True):
            assert_same_record(g, w)
        return
    assert dataclasses.is_dataclass(want)
    for field in dataclasses.fields(want):
        g, w = getattr(got, field.name), getattr(want, field.name)
        if isinstance(w, np.ndarray):
            assert isinstance(g, np.ndarray), field.name
            assert g.dtype == np.float64, field.name
            assert g.shape == w.shape, field.name
            np.testing.assert_array_equal(g, w, err_msg=field.name)
        elif dataclasses.is_dataclass(w):
            assert_same_record(g, w)
        else:
            assert g == w, field.name


def _arrays(record: object) -> list[np.ndarray]:
    if isinstance(record, list):
        return [a for item in record for a in _arrays(item)]
    out: list[np.ndarray] = []
    for field in dataclasses.fields(record):  # type: ignore[arg-type]
        value = getattr(record, field.name)
        if isinstance(value, np.ndarray):
            out.append(value)
        elif dataclasses.is_dataclass(value):
            out.extend(_arrays(value))
    return out


def _cov(n: int, scale: float) -> np.ndarray:
    return (np.arange(n * n, dtype=np.float64).reshape(n, n) + 1.0) * scale


def _pose(k: int) -> PoseWithCovariance:
    q = np.array([0.1 * k, -0.2, 0.3, 0.9], dtype=np.float64)
    return PoseWithCovariance(
        position=np.array([1.5 + k, -2.25, 0.125]),
        q_xyzw=q / np.linalg.norm(q),
        covariance=_cov(6, 0.01),
    )


def _twist(k: int) -> TwistWithCovariance:
    return TwistWithCovariance(
        linear=np.array([0.5, 0.01 * k, -0.02]),
        angular=np.array([0.0, 0.001, 0.3]),
        covariance=_cov(6, 0.001),
    )


def sample_messages() -> list[tuple[str, int, object]]:
    """Every record kind, with distinct values, log times a little after the header stamps."""
    base = 1_700_000_000 * 10**9
    items: list[tuple[str, int, object]] = [
        (
            "/tf_static",
            base,
            [
                TransformMsg(
                    stamp_ns=base,
                    parent_frame="base_link",
                    child_frame="imu_link",
                    translation=np.array([0.0, -0.3, 0.52]),
                    q_xyzw=np.array([0.5, -0.5, 0.5, 0.5]),
                    static=True,
                )
            ],
        )
    ]
    for k in range(3):
        stamp = base + 10_000_000 * (k + 1) + 123
        items += [
            (
                "/odom",
                stamp + 1000,
                OdometryMsg(
                    stamp_ns=stamp,
                    frame_id="odom",
                    child_frame_id="base_link",
                    pose=_pose(k),
                    twist=_twist(k),
                ),
            ),
            (
                "/imu",
                stamp + 2000,
                ImuMsg(
                    stamp_ns=stamp,
                    frame_id="imu_link",
                    q_xyzw=np.array([0.0, 0.0, math.sin(0.1 * k), math.cos(0.1 * k)]),
                    orientation_covariance=_cov(3, 1e-3),
                    angular_velocity=np.array([0.01, -0.02, 0.03 * k]),
                    angular_velocity_covariance=_cov(3, 1e-4),
                    linear_acceleration=np.array([0.1, 0.2, 9.81]),
                    linear_acceleration_covariance=np.full((3, 3), -1.0),
                ),
            ),
            ("/pose", stamp + 3000, PoseMsg(stamp_ns=stamp, frame_id="map", pose=_pose(k + 10))),
            (
                "/twist",
                stamp + 4000,
                TwistMsg(stamp_ns=stamp, frame_id="base_link", twist=_twist(k + 10)),
            ),
            (
                "/tf",
                stamp + 5000,
                [
                    TransformMsg(
                        stamp_ns=stamp,
                        parent_frame="odom",
                        child_frame="base_link",
                        translation=np.array([1.0 * k, 2.0, 0.0]),
                        q_xyzw=np.array([0.0, 0.0, 0.0, 1.0]),
                        static=False,
                    ),
                    TransformMsg(
                        stamp_ns=stamp + 1,
                        parent_frame="map",
                        child_frame="odom",
                        translation=np.array([0.0, 0.0, 0.0]),
                        q_xyzw=np.array([0.0, 0.0, 1.0, 0.0]),
                        static=False,
                    ),
                ],
            ),
        ]
    return items


SAMPLE_TYPES = {
    "/tf_static": "tf2_msgs/msg/TFMessage",
    "/tf": "tf2_msgs/msg/TFMessage",
    "/odom": "nav_msgs/msg/Odometry",
    "/imu": "sensor_msgs/msg/Imu",
    "/pose": "geometry_msgs/msg/PoseWithCovarianceStamped",
    "/twist": "geometry_msgs/msg/TwistWithCovarianceStamped",
}
LOG_NAMES = ["log.bag", "log.mcap", "log.db3", "logdir"]


# ---------------------------------------------------------------------------------------------
# the real bags


@pytest.mark.integration
def test_test1_topics() -> None:
    with open_log(_real_bag("test1.bag")) as log:
        assert dict(log.topics) == {
            FIX1: TopicInfo(FIX1, "sensor_msgs/msg/NavSatFix", 989),
            ODOM1: TopicInfo(ODOM1, "nav_msgs/msg/Odometry", 3952),
            IMU1: TopicInfo(IMU1, "sensor_msgs/msg/Imu", 11865),
        }
        assert log.duration_s == pytest.approx(395.3, abs=0.05)
        assert log.end_ns - log.start_ns == round(log.duration_s * 1e9)


@pytest.mark.integration
def test_test1_messages() -> None:
    with open_log(_real_bag("test1.bag")) as log:
        items = list(log.messages([IMU1, ODOM1, FIX1]))
        start_ns, end_ns = log.start_ns, log.end_ns
    assert Counter(topic for topic, _, _ in items) == {IMU1: 11865, ODOM1: 3952, FIX1: 989}
    times = [t for _, t, _ in items]
    assert times == sorted(times)
    assert (times[0], times[-1]) == (start_ns, end_ns)
    first: dict[str, object] = {}
    for topic, _, record in items:
        first.setdefault(topic, record)
    imu, odom, fix = first[IMU1], first[ODOM1], first[FIX1]
    assert isinstance(imu, ImuMsg)
    assert imu.frame_id == "imu_link"
    assert imu.orientation_covariance.shape == (3, 3)
    assert imu.linear_acceleration_covariance.shape == (3, 3)
    assert all(np.isfinite(a).all() for a in _arrays(imu))
    assert np.linalg.norm(imu.q_xyzw) == pytest.approx(1.0, abs=1e-6)
    assert isinstance(odom, OdometryMsg)
    assert (odom.frame_id, odom.child_frame_id) == ("odom", "base_link")
    assert odom.pose.covariance.shape == (6, 6) and odom.twist.covariance.shape == (6, 6)
    assert all(np.isfinite(a).all() for a in _arrays(odom))
    assert abs(odom.stamp_ns - start_ns) < 10**9
    # NavSatFix becomes a record too (issue 4), its frame id as recorded
    assert isinstance(fix, NavSatFixMsg)
    assert fix.frame_id == "/gps"
    assert fix.latitude_deg == pytest.approx(42.3758, abs=1e-3)
    assert fix.longitude_deg == pytest.approx(-71.1474, abs=1e-3)


@pytest.mark.integration
def test_test2_counts() -> None:
    with open_log(_real_bag("test2.bag")) as log:
        assert {name: info.count for name, info in log.topics.items()} == {IMU2: 3061, ODOM2: 3060}
        counts = Counter(topic for topic, _, _ in log.messages([IMU2]))
        assert log.start_ns == 47_580_000_000
    assert counts == {IMU2: 3061}


def _scalars(record: object) -> list[object]:
    return [
        (f.name, getattr(record, f.name))
        for f in dataclasses.fields(record)  # type: ignore[arg-type]
        if isinstance(getattr(record, f.name), int | str)
    ]


@pytest.mark.integration
@pytest.mark.parametrize("name", ["test1.bag", "test2.bag"])
def test_direct_decoder_equals_rosbags_path(name: str) -> None:
    path = _real_bag(name)
    with AnyReader([path]) as reader:
        want = [
            (c.topic, t, to_record(reader.deserialize(raw, c.msgtype), c.msgtype, topic=c.topic))
            for c, t, raw in reader.messages()
        ]
    with open_log(path) as log:
        got = list(log.messages(log.topics))
    assert [(t, ns) for t, ns, _ in got] == [(t, ns) for t, ns, _ in want]
    pairs = [(g, w) for (_, _, g), (_, _, w) in zip(got, want, strict=True)]
    pairs = [(g, w) for g, w in pairs if isinstance(w, ImuMsg | OdometryMsg)]
    assert len(pairs) > 6000
    for g, w in pairs[:: len(pairs) // 50]:  # a full field-by-field check of a sample ...
        assert_same_record(g, w)
    # ... and of every value of every message
    assert [type(g) for g, _ in pairs] == [type(w) for _, w in pairs]
    assert [_scalars(g) for g, _ in pairs] == [_scalars(w) for _, w in pairs]
    got_values = np.concatenate([a.ravel() for g, _ in pairs for a in _arrays(g)])
    want_values = np.concatenate([a.ravel() for _, w in pairs for a in _arrays(w)])
    np.testing.assert_array_equal(got_values, want_values)


def test_direct_decoders_are_for_the_standard_definitions() -> None:
    store = get_typestore(Stores.ROS1_NOETIC)
    for msgtype, md5 in ROS1_DECODERS:
        assert store.generate_msgdef(msgtype)[1] == md5


@pytest.mark.integration
def test_truncated_real_bag(tmp_path: Path) -> None:
    truncated = tmp_path / "truncated.bag"
    truncated.write_bytes(_real_bag("test2.bag").read_bytes()[:100_000])
    with pytest.raises(DataError, match=r"Cannot read the log .*truncated\.bag"):
        open_log(truncated)


# ---------------------------------------------------------------------------------------------
# synthetic logs of every kind


@pytest.mark.parametrize("name", LOG_NAMES)
def test_written_log_reads_back(tmp_path: Path, name: str) -> None:
    path = tmp_path / name
    items = sample_messages()
    write_records(path, items)
    with open_log(path) as log:
        assert {t: i.msgtype for t, i in log.topics.items()} == SAMPLE_TYPES
        assert log.topics["/odom"].count == 3
        assert log.start_ns == items[0][1]
        assert log.end_ns == items[-1][1]
        got = list(log.messages(["/odom", "/imu", "/pose", "/twist"]))
    want = sorted(items, key=lambda item: item[1])
    assert [(t, ns) for t, ns, _ in got] == [(t, ns) for t, ns, _ in want]
    for (_, _, grec), (_, _, wrec) in zip(got, want, strict=True):
        assert_same_record(grec, wrec)
    for _, _, record in got:
        assert all(a.flags.writeable for a in _arrays(record)), "arrays must be copies"


def test_tf_topics_come_with_any_request(tmp_path: Path) -> None:
    path = tmp_path / "log.bag"
    write_records(path, sample_messages())
    with open_log(path) as log:
        topics = Counter(t for t, _, _ in log.messages(["/imu"]))
        static = [r for t, _, r in log.messages([]) if t == "/tf_static"]
    assert topics == {"/imu": 3, "/tf": 3, "/tf_static": 1}
    assert isinstance(static[0], list) and static[0][0].static is True


def test_db3_file_inside_a_bag_directory_reads_the_bag(tmp_path: Path) -> None:
    bag = tmp_path / "logdir"
    write_records(bag, sample_messages())
    with open_log(bag / "logdir.db3") as log:
        assert log.topics["/imu"].count == 3
    with LogReader(bag) as log:
        assert log.is_open
        assert Counter(t for t, _, _ in log.messages(["/pose"]))["/pose"] == 3
    assert not log.is_open


def test_mcap_bag_directory_and_its_file(tmp_path: Path) -> None:
    bare = tmp_path / "bare.mcap"
    write_records(bare, sample_messages())
    bag = tmp_path / "mcapdir"
    store = get_typestore(Stores.ROS2_HUMBLE)
    with (
        AnyReader([bare]) as reader,
        Rosbag2Writer(bag, version=9, storage_plugin=StoragePlugin.MCAP) as writer,
    ):
        connections = {}
        for c in reader.connections:
            connections[c.id] = writer.add_connection(c.topic, c.msgtype, typestore=store)
        for c, t, raw in reader.messages():
            writer.write(connections[c.id], t, raw)
    want = [r for t, _, r in sample_messages() if t == "/odom"]
    for path in (bag, bag / "mcapdir.mcap"):
        with open_log(path) as log:
            got = [r for t, _, r in log.messages(["/odom"]) if t == "/odom"]
        assert len(got) == 3
        for g, w in zip(got, want, strict=True):
            assert_same_record(g, w)


def test_empty_log(tmp_path: Path) -> None:
    path = tmp_path / "empty.bag"
    write_records(path, [])
    with open_log(path) as log:
        assert dict(log.topics) == {}
        assert (log.start_ns, log.end_ns, log.duration_s) == (0, 0, 0.0)
        assert list(log.messages([])) == []


def test_string_topic_is_one_topic(tmp_path: Path) -> None:
    path = tmp_path / "log.mcap"
    write_records(path, sample_messages())
    with open_log(path) as log:
        assert {t for t, _, _ in log.messages("/pose")} == {"/pose", "/tf", "/tf_static"}


# ---------------------------------------------------------------------------------------------
# to_record on other message objects


def _ns(**kwargs: Any) -> SimpleNamespace:
    return SimpleNamespace(**kwargs)


def _rospy_odometry() -> SimpleNamespace:
    """An object laid out like a rospy nav_msgs/Odometry: secs/nsecs, tuples for arrays."""
    vec = _ns(x=1.0, y=2.0, z=3.0)
    return _ns(
        header=_ns(seq=7, stamp=_ns(secs=12, nsecs=345), frame_id="/odom"),
        child_frame_id="base_link",
        pose=_ns(
            pose=_ns(position=vec, orientation=_ns(x=0.0, y=0.0, z=0.0, w=1.0)),
            covariance=tuple(range(36)),
        ),
        twist=_ns(twist=_ns(linear=vec, angular=vec), covariance=[0.5] * 36),
    )


def test_to_record_accepts_rospy_like_objects() -> None:
    record = to_record(_rospy_odometry(), "nav_msgs/Odometry", topic="/odom")
    assert isinstance(record, OdometryMsg)
    assert record.stamp_ns == 12_000_000_345
    assert record.frame_id == "/odom"
    np.testing.assert_array_equal(record.pose.covariance, np.arange(36.0).reshape(6, 6))
    np.testing.assert_array_equal(record.twist.linear, [1.0, 2.0, 3.0])


def test_to_record_tf_and_static_flag() -> None:
    transform = _ns(
        header=_ns(stamp=_ns(sec=1, nanosec=2), frame_id="odom"),
        child_frame_id="base_link",
        transform=_ns(
            translation=_ns(x=1.0, y=0.0, z=0.0), rotation=_ns(x=0.0, y=0.0, z=0.0, w=1.0)
        ),
    )
    for msgtype in ("tf2_msgs/msg/TFMessage", "tf/tfMessage"):
        record = to_record(_ns(transforms=[transform]), msgtype, topic="/tf_static", static_tf=True)
        assert isinstance(record, list)
        assert record[0].stamp_ns == 1_000_000_002
        assert (record[0].parent_frame, record[0].child_frame, record[0].static) == (
            "odom",
            "base_link",
            True,
        )


def test_to_record_leaves_other_types_alone() -> None:
    # NavSatFix is converted since issue 4, MagneticField since issue 11
    msg = _ns(temperature=21.5)
    assert to_record(msg, "sensor_msgs/msg/Temperature", topic="/temp") is msg


def test_to_record_missing_field() -> None:
    msg = _rospy_odometry()
    del msg.child_frame_id
    with pytest.raises(
        DataError, match=r"nav_msgs/Odometry message on topic '/odom' cannot be read"
    ):
        to_record(msg, "nav_msgs/Odometry", topic="/odom")


def test_to_record_wrong_covariance_size() -> None:
    msg = _rospy_odometry()
    msg.pose.covariance = (1.0,) * 35
    with pytest.raises(DataError, match=r"must have 36 values, got 35"):
        to_record(msg, "nav_msgs/msg/Odometry", topic="/odom")


# ---------------------------------------------------------------------------------------------
# errors


def test_missing_file(tmp_path: Path) -> None:
    with pytest.raises(DataError, match=r"The log .*nothere\.bag does not exist"):
        open_log(tmp_path / "nothere.bag")


def test_directory_that_is_not_a_bag(tmp_path: Path) -> None:
    with pytest.raises(DataError, match=r"is not a ROS 2 bag: it has no metadata\.yaml"):
        open_log(tmp_path)


@pytest.mark.parametrize("name", ["text.bag", "text.mcap", "text.db3"])
def test_file_that_is_not_a_log(tmp_path: Path, name: str) -> None:
    path = tmp_path / name
    path.write_text("this is not a bag\n")
    with pytest.raises(DataError, match=rf"Cannot read the log .*{re.escape(name)}"):
        open_log(path)


def test_truncated_log(tmp_path: Path) -> None:
    path = tmp_path / "log.bag"
    write_records(path, sample_messages())
    truncated = tmp_path / "cut.bag"
    truncated.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    with pytest.raises(DataError, match=r"Cannot read the log .*cut\.bag"):
        open_log(truncated)


def test_unknown_extension(tmp_path: Path) -> None:
    path = tmp_path / "log.txt"
    path.write_text("x")
    with pytest.raises(
        DataError, match=r"unsupported extension '\.txt'; roboloc reads ROS 1 '\.bag'"
    ):
        open_log(path)


def test_missing_topic(tmp_path: Path) -> None:
    path = tmp_path / "log.bag"
    write_records(path, [item for item in sample_messages() if item[0] in ("/odom", "/pose")])
    with open_log(path) as log:
        expected = f"Topic '/imu' is not in {path}; it has: /odom, /pose"
        with pytest.raises(DataError, match=re.escape(expected)):
            log.messages(["/imu"])
        with pytest.raises(DataError, match=r"Topics '/a', '/b' are not in"):
            log.messages(["/odom", "/a", "/b"])


def test_messages_of_a_closed_log(tmp_path: Path) -> None:
    path = tmp_path / "log.bag"
    write_records(path, sample_messages())
    log = open_log(path)
    log.close()
    log.close()
    with pytest.raises(DataError, match=r"is not open"):
        log.messages(["/odom"])


def _garbage_ros1_bag(path: Path, msgtype: str) -> None:
    store = get_typestore(Stores.ROS1_NOETIC)
    with Rosbag1Writer(path) as writer:
        connection = writer.add_connection("/bad", msgtype, typestore=store)
        writer.write(connection, 5, b"\x01\x00\x00\x00\x02")


@pytest.mark.parametrize(
    "msgtype",
    ["sensor_msgs/msg/Imu", "nav_msgs/msg/Odometry", "geometry_msgs/msg/PoseWithCovarianceStamped"],
)
def test_message_that_does_not_deserialize_ros1(tmp_path: Path, msgtype: str) -> None:
    path = tmp_path / "bad.bag"
    _garbage_ros1_bag(path, msgtype)
    with open_log(path) as log:
        messages = log.messages(["/bad"])
        with pytest.raises(
            DataError, match=rf"Message 0 on topic '/bad' in .*bad\.bag cannot be read as {msgtype}"
        ):
            next(messages)


def test_message_that_does_not_deserialize_ros2(tmp_path: Path) -> None:
    bag = tmp_path / "bad"
    store = get_typestore(Stores.ROS2_HUMBLE)
    with Rosbag2Writer(bag, version=8) as writer:
        connection = writer.add_connection("/bad", "sensor_msgs/msg/Imu", typestore=store)
        writer.write(connection, 5, b"\x00\x01\x00\x00\x07")
    with open_log(bag) as log, pytest.raises(DataError, match=r"Message 0 on topic '/bad'"):
        list(log.messages(["/bad"]))


def test_damaged_bag_directory(tmp_path: Path) -> None:
    bag = tmp_path / "logdir"
    write_records(bag, sample_messages())
    (bag / "logdir.db3").unlink()
    with pytest.raises(DataError, match=r"Cannot read the log .*logdir"):
        open_log(bag)


def test_moved_db3_is_read_alone(tmp_path: Path) -> None:
    bag = tmp_path / "logdir"
    write_records(bag, sample_messages())
    alone = tmp_path / "alone.db3"
    shutil.move(bag / "logdir.db3", alone)
    with open_log(alone) as log:
        assert log.topics["/twist"].count == 3
