"""sensor_msgs/NavSatFix to and from the NavSatFixMsg record, through every log format."""

from __future__ import annotations

import math
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from roboloc.errors import DataError
from roboloc.io import CONVERTED_TYPES, open_log, to_record, write_records
from roboloc.sensing.messages import NavSatFixMsg


def _fixes() -> list[NavSatFixMsg]:
    cov = np.array([[0.81, 0.1, 0.0], [0.1, 0.64, 0.02], [0.0, 0.02, 3.24]])
    return [
        NavSatFixMsg(
            stamp_ns=1_432_235_498_039_089_918 + k * 400_000_000,
            frame_id="/gps",
            status=status,
            service=service,
            latitude_deg=42.375812 + 1e-6 * k,
            longitude_deg=-71.14739466666667,
            altitude_m=altitude,
            position_covariance=cov * (k + 1),
            covariance_type=covariance_type,
        )
        for k, (status, service, altitude, covariance_type) in enumerate(
            [(1, 1, 7.3, 1), (-1, 1, math.nan, 0), (2, 9, -24.5, 3), (0, 2, 0.0, 2)]
        )
    ]


def _same(a: NavSatFixMsg, b: NavSatFixMsg) -> None:
    assert (a.stamp_ns, a.frame_id, a.status, a.service, a.covariance_type) == (
        b.stamp_ns, b.frame_id, b.status, b.service, b.covariance_type
    )  # fmt: skip
    assert a.latitude_deg == b.latitude_deg and a.longitude_deg == b.longitude_deg
    assert a.altitude_m == b.altitude_m or (math.isnan(a.altitude_m) and math.isnan(b.altitude_m))
    np.testing.assert_array_equal(a.position_covariance, b.position_covariance)
    assert b.position_covariance.shape == (3, 3)


@pytest.mark.parametrize("suffix", [".bag", ".mcap", ".db3", ""])
def test_navsat_fix_round_trip(tmp_path: Path, suffix: str) -> None:
    fixes = _fixes()
    path = tmp_path / f"fixes{suffix}"
    write_records(path, [("/fix", f.stamp_ns, f) for f in fixes])
    with open_log(path) as log:
        assert log.topics["/fix"].msgtype == "sensor_msgs/msg/NavSatFix"
        read = [record for _, _, record in log.messages(["/fix"])]
    assert len(read) == len(fixes)
    for original, back in zip(fixes, read, strict=True):
        assert isinstance(back, NavSatFixMsg)
        _same(original, back)


def _message(**changes: object) -> SimpleNamespace:
    fields: dict[str, object] = {
        "header": SimpleNamespace(stamp=SimpleNamespace(secs=12, nsecs=5), frame_id="gps"),
        "status": SimpleNamespace(status=0, service=1),
        "latitude": 1.5,
        "longitude": 2.5,
        "altitude": 3.5,
        "position_covariance": [1.0, 0, 0, 0, 2.0, 0, 0, 0, 3.0],
        "position_covariance_type": 2,
    }
    fields.update(changes)
    return SimpleNamespace(**fields)


def test_rospy_style_message_converts() -> None:
    assert "sensor_msgs/msg/NavSatFix" in CONVERTED_TYPES
    record = to_record(_message(), "sensor_msgs/NavSatFix", topic="/fix")
    assert isinstance(record, NavSatFixMsg)
    assert record.stamp_ns == 12_000_000_005
    assert (record.latitude_deg, record.longitude_deg, record.altitude_m) == (1.5, 2.5, 3.5)
    np.testing.assert_array_equal(record.position_covariance, np.diag([1.0, 2.0, 3.0]))


def test_bad_navsat_messages_name_the_topic() -> None:
    with pytest.raises(DataError, match=r"NavSatFix message on topic '/fix'.*9 values"):
        to_record(
            _message(position_covariance=[1.0] * 6), "sensor_msgs/msg/NavSatFix", topic="/fix"
        )
    with pytest.raises(DataError, match="topic '/fix'"):
        to_record(_message(status=None), "sensor_msgs/msg/NavSatFix", topic="/fix")
