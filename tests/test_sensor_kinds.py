"""The sensor-kind table: every kind in it is parsed, routed, converted and known to ROS 1.

A kind added to :data:`roboloc.config.sensor_kinds.SENSOR_TABLE` without its record, its
converter or its sample below fails here, naming the kind.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from roboloc.config import parse_filter_params
from roboloc.config.sensor_kinds import (
    MODEL_SENSOR_KINDS,
    SENSOR_KINDS,
    SENSOR_SUFFIXES,
    SENSOR_TABLE,
    SensorKindSpec,
)
from roboloc.errors import ConfigError
from roboloc.io import CONVERTED_TYPES
from roboloc.localize.runner import Localizer
from roboloc.peer import PEER_SIZE
from roboloc.sensing.kinds import DIRECT_RECORD_TYPES, MODEL_RECORD_TYPES, RECORD_OF_KIND
from roboloc.sensing.messages import (
    SENSOR_RECORD_TYPES,
    ImuMsg,
    LandmarkObservationMsg,
    MagneticFieldMsg,
    OdometryMsg,
    PoseMsg,
    RangeObservationMsg,
    TwistMsg,
    WheelSpeedsMsg,
)
from tests._records import T0_NS, imu_msg, odom_msg, pose_msg, twist_msg

from .ros1._ros import missing_ros

KINDS = list(SENSOR_KINDS)

#: A valid message of each record type, for a sensor on the beacon/landmark "a" at (3, 0).
SAMPLES: dict[type, Callable[[int], object]] = {
    OdometryMsg: lambda stamp: odom_msg(stamp),
    ImuMsg: lambda stamp: imu_msg(stamp),
    PoseMsg: lambda stamp: pose_msg(stamp),
    TwistMsg: lambda stamp: twist_msg(stamp),
    RangeObservationMsg: lambda stamp: RangeObservationMsg(stamp, "base_link", "a", 3.0, 0.01),
    LandmarkObservationMsg: lambda stamp: LandmarkObservationMsg(
        stamp, "base_link", "a", 3.0, 0.0, 0.01, 0.001
    ),
    WheelSpeedsMsg: lambda stamp: WheelSpeedsMsg(stamp, "base_link", 0.5, 0.5, 0.01, 0.01),
    MagneticFieldMsg: lambda stamp: MagneticFieldMsg(
        stamp, "base_link", np.array([0.0, 2e-5, -4e-5]), np.eye(3) * 1e-14
    ),
}


def _params(kind: str, folder: Path) -> dict[str, object]:
    """The parameters of one sensor ``<kind>0`` on ``/in``: fusing all 15 variables when the
    kind takes an update vector, with a value for every suffix it requires."""
    landmarks = folder / "landmarks.yaml"
    landmarks.write_text("a: [3.0, 0.0]\n", encoding="utf-8")
    required: dict[str, object] = {"map": str(landmarks), "track": 0.5}
    params: dict[str, object] = {f"{kind}0": "/in"}
    spec = SENSOR_TABLE[kind]
    if "config" in spec.suffixes:
        params[f"{kind}0_config"] = [True] * PEER_SIZE
    for suffix in spec.required:
        params[f"{kind}0_{suffix}"] = required[suffix]
    return params


@pytest.mark.parametrize("kind", KINDS)
def test_the_parser_accepts_every_kind(kind: str, tmp_path: Path) -> None:
    config = parse_filter_params(_params(kind, tmp_path), source="test")
    (sensor,) = config.sensors
    assert (sensor.name, sensor.kind, sensor.topic) == (f"{kind}0", kind, "/in")
    with pytest.raises(ConfigError, match=f"{kind} sensors take: "):
        parse_filter_params({**_params(kind, tmp_path), f"{kind}0_no_such": 1}, source="test")


@pytest.mark.parametrize("kind", KINDS)
def test_the_pipeline_routes_every_kind(kind: str, tmp_path: Path) -> None:
    config = parse_filter_params(_params(kind, tmp_path), source="test")
    localizer = Localizer(config)
    record_type = RECORD_OF_KIND[kind]
    assert record_type in (
        MODEL_RECORD_TYPES if kind in MODEL_SENSOR_KINDS else DIRECT_RECORD_TYPES
    )
    queued = localizer.handle("/in", SAMPLES[record_type](T0_NS))
    stats = localizer.topic_stats["/in"]
    assert queued >= 1 and stats.measurements == queued
    assert dict(stats.dropped) == {}
    # a record of another kind's type on the topic is dropped for its type, not fused
    other = next(t for t in SAMPLES if t is not record_type)
    assert localizer.handle("/in", SAMPLES[other](T0_NS + 1_000_000)) == 0
    assert set(stats.dropped) <= {"wrong message type", "unsupported type"}
    assert sum(stats.dropped.values()) == 1


@pytest.mark.parametrize("kind", KINDS)
def test_every_kind_has_a_record_and_a_log_converter(kind: str) -> None:
    message_type = SENSOR_TABLE[kind].message_type
    assert message_type in CONVERTED_TYPES
    assert SENSOR_RECORD_TYPES[message_type] is RECORD_OF_KIND[kind]


def test_the_table_is_the_parsers_key_table() -> None:
    assert KINDS[:4] == ["odom", "imu", "pose", "twist"]  # the peer's kinds, in its order
    assert sorted(MODEL_SENSOR_KINDS) == ["landmark", "mag", "range", "wheels"]
    assert all(SENSOR_SUFFIXES[k] == SENSOR_TABLE[k].suffixes for k in KINDS)
    assert set(DIRECT_RECORD_TYPES).isdisjoint(MODEL_RECORD_TYPES)


def test_an_entry_naming_a_suffix_it_lacks_is_refused() -> None:
    with pytest.raises(ConfigError, match="'sonar' names the suffix 'gate'"):
        SensorKindSpec(
            kind="sonar",
            message_type="sensor_msgs/msg/Range",
            suffixes=frozenset({"rejection_threshold"}),
            pose_threshold="gate",
        )
    with pytest.raises(ConfigError, match="'sonar' names the suffix 'map'"):
        SensorKindSpec(
            kind="sonar",
            message_type="sensor_msgs/msg/Range",
            suffixes=frozenset(),
            required=frozenset({"map"}),
        )


_missing_ros = missing_ros()


@pytest.mark.skipif(_missing_ros is not None, reason=_missing_ros or "")
@pytest.mark.parametrize("kind", KINDS)
def test_the_ros1_message_layer_knows_every_kind(kind: str, tmp_path: Path) -> None:
    """A kind either subscribes with the rospy class of its type, whose messages convert into
    its record, or is refused with a clear message (roboloc_msgs is not built for ROS 1)."""
    from roboloc.io import to_record
    from roboloc.ros1._messages import MESSAGE_CLASSES, message_class

    (sensor,) = parse_filter_params(_params(kind, tmp_path), source="test").sensors
    message_type = SENSOR_TABLE[kind].message_type
    if message_type.startswith("roboloc_msgs/"):
        with pytest.raises(ConfigError, match=f"{kind} sensors have no ROS 1 message type yet"):
            message_class(sensor, "/in")
        return
    found = message_class(sensor, "/in")
    assert found is MESSAGE_CLASSES[kind]
    package, name = message_type.split("/msg/")
    assert found._type == f"{package}/{name}"
    msg = found()
    msg.header.stamp.secs = 5
    if hasattr(msg, "orientation"):
        msg.orientation.w = 1.0
    record = to_record(msg, found._type, topic="/in")
    assert isinstance(record, RECORD_OF_KIND[kind])
    assert getattr(record, "stamp_ns", None) == 5_000_000_000
