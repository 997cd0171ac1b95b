"""The direct decoders of the fixed-layout messages give rosbags' records, field for field.

ROS 1 bags and ROS 2 (CDR: a .db3 bag and an MCAP file) logs of a simulated robot and of every
record kind with frame ids of every length (CDR's alignment after a string depends on it) are
read both ways; a CDR message the direct decoders do not parse goes to rosbags' path and is
reported as before.  (The peer's bags: tests/io/test_reader.py.)
"""

from __future__ import annotations

import dataclasses
import struct
from pathlib import Path

import numpy as np
import pytest
from rosbags.highlevel import AnyReader
from rosbags.rosbag2 import Writer as Rosbag2Writer
from rosbags.typesys import Stores, get_typestore

from roboloc.errors import DataError
from roboloc.io import open_log, to_record, write_records
from roboloc.io._cdrfast import CDR_DECODERS, decode_imu, decode_odometry
from roboloc.sensing.messages import ImuMsg, OdometryMsg, PoseMsg, TwistMsg
from roboloc.sim import get_scenario, simulate

from .test_reader import assert_same_record, sample_messages

DIRECT = (ImuMsg, OdometryMsg, PoseMsg, TwistMsg)


def _rosbags_records(path: Path) -> list[tuple[str, int, object]]:
    """Every message of the log through rosbags' deserialiser and the converter."""
    files = sorted(path.glob("*.db3")) if path.is_dir() else [path]
    with AnyReader([files[0].parent if path.is_dir() else path]) as reader:
        return [
            (c.topic, t, to_record(reader.deserialize(raw, c.msgtype), c.msgtype, topic=c.topic,
                                   static_tf=c.topic == "/tf_static"))
            for c, t, raw in reader.messages()
        ]  # fmt: skip


def _compare(path: Path) -> int:
    """Assert both paths agree on every message of ``path``; how many took the direct path."""
    want = _rosbags_records(path)
    with open_log(path) as log:
        got = list(log.messages(log.topics))
    assert [(t, ns) for t, ns, _ in got] == [(t, ns) for t, ns, _ in want]
    for (_, _, g), (_, _, w) in zip(got, want, strict=True):
        assert_same_record(g, w)
    return sum(isinstance(w, DIRECT) for _, _, w in want)


def _with_frames(items: list[tuple[str, int, object]]) -> list[tuple[str, int, object]]:
    """``items`` again with frame ids of 0 to 9 characters (and one not ASCII)."""
    names = ["", "a", "ab", "abc", "abcd", "abcde", "abcdef", "abcdefg", "abcdefgh", "rad\u00e9"]
    out = list(items)
    for k, name in enumerate(names):
        for topic, ns, record in items:
            if isinstance(record, DIRECT):
                changed = dataclasses.replace(record, frame_id=name)
                if isinstance(changed, OdometryMsg):
                    changed = dataclasses.replace(changed, child_frame_id=names[-1 - k])
                out.append((topic, ns + 100_000_000 * (k + 1), changed))
    return sorted(out, key=lambda item: item[1])


@pytest.mark.parametrize("name", ["log.bag", "log.mcap", "log.db3"])
def test_every_record_kind_and_frame_length(tmp_path: Path, name: str) -> None:
    path = tmp_path / name
    write_records(path, _with_frames(sample_messages()))
    assert _compare(path) == 4 * 3 * 11


@pytest.mark.parametrize("name", ["sim.bag", "sim.mcap", "sim.db3"])
def test_a_simulated_robot(tmp_path: Path, name: str) -> None:
    run = simulate(get_scenario("gradual_turns"), np.random.default_rng(7))
    path = tmp_path / name
    write_records(path, list(run.items))
    assert _compare(path) > 1000


def _imu_bytes() -> bytes:
    header = struct.pack("<iII", 12, 34, 5) + b"imu0\x00"
    return b"\x00\x01\x00\x00" + header + b"\x00" * 7 + struct.pack("<37d", *range(37))


def test_what_the_direct_path_does_not_parse_goes_to_rosbags() -> None:
    good = _imu_bytes()
    record = decode_imu(good)
    assert isinstance(record, ImuMsg)
    assert record.frame_id == "imu0" and record.stamp_ns == 12_000_000_034
    np.testing.assert_array_equal(record.linear_acceleration_covariance.ravel(), range(28, 37))
    assert decode_imu(b"\x00\x00" + good[2:]) is None  # big endian
    assert decode_imu(good[:-8]) is None  # short
    assert decode_imu(good + b"\x00" * 8) is None  # long
    assert decode_imu(good[:16] + b"\xff" + good[17:]) is None  # not UTF-8
    assert decode_odometry(good) is None  # no child frame id and too few doubles
    assert set(CDR_DECODERS) == {
        "sensor_msgs/msg/Imu", "nav_msgs/msg/Odometry",
        "geometry_msgs/msg/PoseWithCovarianceStamped",
        "geometry_msgs/msg/TwistWithCovarianceStamped",
    }  # fmt: skip


def test_a_damaged_ros2_message_is_reported_by_rosbags(tmp_path: Path) -> None:
    bag = tmp_path / "bad"
    store = get_typestore(Stores.ROS2_HUMBLE)
    with Rosbag2Writer(bag, version=8) as writer:
        connection = writer.add_connection("/bad", "sensor_msgs/msg/Imu", typestore=store)
        writer.write(connection, 5, _imu_bytes()[:-8])
    with open_log(bag) as log:
        with pytest.raises(DataError, match=r"Message 0 on topic '/bad' .*Could not deserialize"):
            list(log.messages(["/bad"]))
        dropped: list[tuple[str, int, str]] = []
        assert list(log.messages(["/bad"], on_undecodable=lambda *a: dropped.append(a))) == []
    assert [(t, i) for t, i, _ in dropped] == [("/bad", 0)]
