"""The shared timestamp check of the sensor pipeline and the model sensors."""

from __future__ import annotations

import pytest

from roboloc.errors import DataError
from roboloc.sensing._checks import DropError, check_stamp


def test_newer_stamps_are_recorded_per_key() -> None:
    last: dict[str, int] = {}
    check_stamp(last, "odom0", 5)
    check_stamp(last, "imu0", 3)
    check_stamp(last, "odom0", 7)
    assert last == {"odom0": 7, "imu0": 3}


@pytest.mark.parametrize(
    ("stamp_ns", "reason", "match"),
    [
        (0, "zero timestamp", "zero or negative timestamp"),
        (-1, "zero timestamp", "zero or negative timestamp"),
        (2_000_000_000, "repeated timestamp", r"stamp 2\.000000000 s for id 'b3' is not after"),
        (1_000_000_000, "timestamp went back", r"not after the previous 2\.000000000 s"),
    ],
)
def test_bad_stamps_are_dropped_with_their_reason(stamp_ns: int, reason: str, match: str) -> None:
    last = {("range0", "b3"): 2_000_000_000}
    with pytest.raises(DropError, match=match) as caught:
        check_stamp(last, ("range0", "b3"), stamp_ns, what=" for id 'b3'")
    assert caught.value.reason == reason
    assert isinstance(caught.value, DataError)
    assert last == {("range0", "b3"): 2_000_000_000}  # a dropped stamp is not recorded
