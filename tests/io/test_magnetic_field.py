"""sensor_msgs/MagneticField: written into every kind of log and read back as the same record."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from roboloc.errors import DataError
from roboloc.io import open_log, to_record, write_records
from roboloc.sensing.messages import MagneticFieldMsg
from tests.io.test_reader import LOG_NAMES, assert_same_record


def _fields(n: int) -> list[tuple[str, int, object]]:
    items: list[tuple[str, int, object]] = []
    for k in range(n):
        stamp = 1_700_000_000_000_000_000 + 3_500_000 * k
        field = np.array([2e-6 * k, 15e-6, -40e-6])
        cov = np.diag([1e-13, 2e-13, 3e-13]) if k else np.zeros((3, 3))
        items.append(("/imu/mag", stamp, MagneticFieldMsg(stamp, "imu_link", field, cov)))
    return items


@pytest.mark.parametrize("name", LOG_NAMES)
def test_magnetic_field_round_trip(tmp_path: Path, name: str) -> None:
    path = tmp_path / name
    items = _fields(4)
    write_records(path, items)
    with open_log(path) as log:
        assert log.topics["/imu/mag"].msgtype == "sensor_msgs/msg/MagneticField"
        got = list(log.messages(["/imu/mag"]))
    assert [ns for _, ns, _ in got] == [ns for _, ns, _ in items]
    for (_, _, grec), (_, _, wrec) in zip(got, items, strict=True):
        assert_same_record(grec, wrec)


def _stamp() -> SimpleNamespace:
    return SimpleNamespace(secs=12, nsecs=500)


def test_rospy_like_magnetic_field() -> None:
    msg = SimpleNamespace(
        header=SimpleNamespace(stamp=_stamp(), frame_id="mag"),
        magnetic_field=SimpleNamespace(x=1e-5, y=2e-5, z=-4e-5),
        magnetic_field_covariance=[1e-12, 0, 0, 0, 1e-12, 0, 0, 0, 1e-12],
    )
    record = to_record(msg, "sensor_msgs/MagneticField", topic="/mag")
    assert isinstance(record, MagneticFieldMsg)
    assert record.stamp_ns == 12_000_000_500
    np.testing.assert_array_equal(record.field_tesla, [1e-5, 2e-5, -4e-5])
    assert record.covariance.shape == (3, 3) and record.covariance[2, 2] == 1e-12


def test_magnetic_field_with_a_short_covariance() -> None:
    msg = SimpleNamespace(
        header=SimpleNamespace(stamp=_stamp(), frame_id="mag"),
        magnetic_field=SimpleNamespace(x=0.0, y=0.0, z=0.0),
        magnetic_field_covariance=[0.0] * 4,
    )
    with pytest.raises(DataError, match="MagneticField message on topic '/mag' cannot be read"):
        to_record(msg, "sensor_msgs/msg/MagneticField", topic="/mag")
