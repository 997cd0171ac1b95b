"""Time sanity per topic (roboloc.sensing.stamps): stamps far from their arrival, nanosec out of
range, a sensor clock that really jumps."""

from __future__ import annotations

import math
import re
import struct

import numpy as np
import pytest

from roboloc.errors import ConfigError
from roboloc.io._ros1fast import decode_imu
from roboloc.sensing._checks import DropError, check_stamp
from roboloc.sensing.messages import NANOSEC_OUT_OF_RANGE, stamp_ns_from
from roboloc.sensing.stamps import StampSanity

NS = 1_000_000_000
T0 = 1_000 * NS


def _stream(sanity: StampSanity, offsets_s: list[float], *, topic: str = "/imu") -> list[str]:
    """Messages 20 ms apart, each stamped ``offset`` s from its arrival: the reasons (or the
    accepted stamp's offset from the arrival, as text)."""
    out = []
    for k, offset in enumerate(offsets_s):
        arrival = T0 + k * 20_000_000
        verdict = sanity.check(topic, arrival + round(offset * NS), arrival)
        out.append(verdict.reason or f"{(verdict.stamp_ns - arrival) / NS:+.3f}")
    return out


def test_stamps_near_their_arrival_pass_unchanged() -> None:
    sanity = StampSanity()
    assert _stream(sanity, [0.0, -0.036, 0.5, -59.0, 0.99]) == [
        "+0.000", "-0.036", "+0.500", "-59.000", "+0.990",
    ]  # fmt: skip
    assert sanity.reanchors == []


@pytest.mark.parametrize(
    ("offset_s", "match"),
    [
        (1e6, r"stamp 1001000\.020000000 s is \+1000000\.000 s from its log time 1000\.02"),
        (1.5, r"is \+1\.500 s from its log time .*allowed: 60 s before to 1 s after"),
        (-61.0, r"is -61\.000 s from its log time"),
    ],
)
def test_a_stamp_far_from_its_arrival_is_dropped_with_its_reason(
    offset_s: float, match: str
) -> None:
    sanity = StampSanity()
    verdict = sanity.check("/odom", T0 + 20_000_000 + round(offset_s * NS), T0 + 20_000_000)
    assert verdict.reason == "stamp far from log time"
    assert re.search(match, verdict.message), verdict.message


def test_live_names_the_receive_time() -> None:
    sanity = StampSanity(clock="receive time")
    verdict = sanity.check("/odom", T0 + 5 * NS, T0)
    assert verdict.reason == "stamp far from receive time"
    assert "from its receive time" in verdict.message


def test_nanosec_out_of_range_is_its_own_reason_and_zero_is_left_to_the_pipeline() -> None:
    sanity = StampSanity()
    assert sanity.check("/odom", NANOSEC_OUT_OF_RANGE, T0).reason == "nanosec out of range"
    assert sanity.check("/odom", 0, T0).reason == ""  # the pipeline counts "zero timestamp"


def test_one_message_from_the_future_does_not_move_the_topic() -> None:
    sanity = StampSanity()
    offsets = [0.0] * 3 + [1000.0] + [0.0] * 3
    assert _stream(sanity, offsets) == ["+0.000"] * 3 + ["stamp far from log time"] + ["+0.000"] * 3


def test_a_clock_that_really_jumps_is_re_anchored_after_five_messages() -> None:
    warnings: list[tuple[str, str, str]] = []
    sanity = StampSanity(warn=lambda *w: warnings.append(w))
    offsets = [-0.01] * 3 + [999.99] * 8
    got = _stream(sanity, offsets)
    # four dropped, the fifth completes the run: from it on the stamps are moved back by the jump
    assert got == ["-0.010"] * 3 + ["stamp far from log time"] * 4 + ["-0.010"] * 4
    [reanchor] = sanity.reanchors
    assert reanchor.topic == "/imu"
    assert reanchor.jump_s == pytest.approx(1000.0) and reanchor.shift_s == pytest.approx(1000.0)
    assert sanity.shift("/imu") == pytest.approx(1000.0)
    topic, kind, message = warnings[0]
    assert (topic, kind) == ("/imu", "re-anchored")
    assert "the sensor's clock jumped by +1000.000 s" in message
    # and when it jumps back, it is followed back at once
    back = _stream(sanity, [-0.01] * 3)
    assert back == ["-0.010"] * 3
    assert sanity.shift("/imu") == 0.0
    assert sanity.reanchors[-1].jump_s == pytest.approx(-1000.0)
    assert "the sensor's clock jumped back by -1000.000 s" in warnings[-1][2]


def test_far_stamps_that_disagree_or_are_interrupted_are_never_re_anchored() -> None:
    sanity = StampSanity()
    random = np.random.default_rng(5).uniform(-990.0, 1e5, size=20).tolist()
    assert set(_stream(sanity, random)) == {"stamp far from log time"}
    interrupted = ([500.0] * 4 + [0.0]) * 4
    assert _stream(sanity, interrupted, topic="/odom").count("+0.000") == 4
    assert sanity.reanchors == []


def test_infinite_tolerances_turn_the_check_off() -> None:
    sanity = StampSanity(max_ahead=math.inf, max_behind=math.inf)
    assert _stream(sanity, [1e6, -1e5]) == ["+1000000.000", "-100000.000"]


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"max_ahead": 0.0}, r"The 'max_stamp_ahead' parameter must be a number of seconds > 0\. "
                             r"Got 0\.0\."),
        ({"max_behind": math.nan}, r"The 'max_stamp_behind' parameter .* Got nan\."),
        ({"reanchor_after": 0}, r"The 'stamp_reanchor_messages' parameter must be an integer "
                                r">= 1\. Got 0\."),
    ],
)  # fmt: skip
def test_bad_limits_are_config_errors(kwargs: dict[str, float], match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        StampSanity(**kwargs)  # type: ignore[arg-type]


def test_stamp_ns_from_flags_nanosec_out_of_range() -> None:
    assert stamp_ns_from(12, 345) == 12 * NS + 345
    assert stamp_ns_from(12, 999_999_999) == 13 * NS - 1
    assert stamp_ns_from(12, 1_000_000_000) == NANOSEC_OUT_OF_RANGE
    assert stamp_ns_from(12, 4_294_967_295) == NANOSEC_OUT_OF_RANGE
    assert NANOSEC_OUT_OF_RANGE < 0


def test_the_ros1_decoder_flags_nanosec_out_of_range() -> None:
    frame = b"imu"
    raw = struct.pack("<IIII", 7, 12, 4_294_967_295, len(frame)) + frame + bytes(8 * 37)
    assert decode_imu(raw).stamp_ns == NANOSEC_OUT_OF_RANGE


def test_the_pipeline_check_drops_nanosec_out_of_range() -> None:
    last = {"odom0": 5}
    with pytest.raises(DropError, match="nanosec field is not below 1e9") as caught:
        check_stamp(last, "odom0", NANOSEC_OUT_OF_RANGE)
    assert caught.value.reason == "nanosec out of range"
    assert last == {"odom0": 5}
