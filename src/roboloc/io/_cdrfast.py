"""Direct decoders of the fixed-layout ROS 2 messages (CDR, little endian), as in ROS 1.

rosbags' generic deserialiser builds a tree of message objects per message, which the converter
then walks.  sensor_msgs/Imu, nav_msgs/Odometry, geometry_msgs/PoseWithCovarianceStamped and
geometry_msgs/TwistWithCovarianceStamped are a header, at most one more string, and a fixed run
of float64, so reading the serialized bytes once gives the same record several times faster.

CDR (ROS 2's serialization, also in MCAP): a 4-byte encapsulation header (``00 01`` for little
endian), then each primitive aligned to its own size, counted from the end of that header;
``std_msgs/Header`` is ``int32 sec``, ``uint32 nanosec``, ``string frame_id``; a string is a
``uint32`` length that counts its terminating NUL, then the bytes and the NUL.

A decoder returns None for a message it does not parse (big endian, a length that does not add
up); the reader then takes rosbags' path for it, so a damaged message is reported exactly as
before.  Tests check that both paths give equal records on every message of simulated logs.
"""

from __future__ import annotations

import struct
from collections.abc import Callable

import numpy as np

from roboloc.io import _layouts as layouts
from roboloc.sensing.messages import stamp_ns_from

__all__ = ["CDR_DECODERS"]

_LITTLE_ENDIAN = b"\x00\x01"
_ORIGIN = 4  # alignment counts from the end of the encapsulation header
_STAMP = struct.Struct("<iI")  # sec, nanosec
_LENGTH = struct.Struct("<I")
_FLOAT64_LE = np.dtype("<f8")


def _aligned(offset: int, size: int) -> int:
    """``offset`` (in ``raw``) moved up to the next multiple of ``size`` after the origin."""
    return offset + (-(offset - _ORIGIN) % size)


def _string(raw: bytes, offset: int) -> tuple[str, int] | None:
    """The CDR string at ``offset`` (aligned to 4 first) and the offset after it."""
    offset = _aligned(offset, 4)
    if len(raw) < offset + 4:
        return None
    (length,) = _LENGTH.unpack_from(raw, offset)
    start = offset + 4
    end = start + length
    if length == 0 or len(raw) < end or raw[end - 1] != 0:
        return None
    try:
        return bytes(raw[start : end - 1]).decode(), end
    except UnicodeDecodeError:
        return None


def _header(raw: bytes) -> tuple[int, str, int] | None:
    """Stamp (ns), frame id and the offset after a serialized ``std_msgs/Header``."""
    if len(raw) < _ORIGIN + _STAMP.size or bytes(raw[:2]) != _LITTLE_ENDIAN:
        return None
    sec, nanosec = _STAMP.unpack_from(raw, _ORIGIN)
    text = _string(raw, _ORIGIN + _STAMP.size)
    if text is None:
        return None
    frame_id, end = text
    return stamp_ns_from(sec, nanosec), frame_id, end


def _doubles(raw: bytes, offset: int, count: int) -> np.ndarray | None:
    """The ``count`` float64 that end the message, from ``offset`` aligned to 8; None when the
    message's length is not theirs (rosbags allows up to 3 bytes of padding at the end)."""
    offset = _aligned(offset, 8)
    if not 0 <= len(raw) - offset - 8 * count <= 3:
        return None
    # astype copies into a native float64 array that owns its memory
    return np.frombuffer(raw, dtype=_FLOAT64_LE, count=count, offset=offset).astype(np.float64)


def _fixed(
    count: int, build: Callable[[int, str, np.ndarray], object]
) -> Callable[[bytes], object | None]:
    """The decoder of a message that is a header and ``count`` float64 (None: rosbags' path)."""

    def decode(raw: bytes) -> object | None:
        header = _header(raw)
        if header is None:
            return None
        stamp_ns, frame_id, offset = header
        d = _doubles(raw, offset, count)
        return None if d is None else build(stamp_ns, frame_id, d)

    return decode


#: sensor_msgs/Imu, geometry_msgs/PoseWithCovarianceStamped, TwistWithCovarianceStamped
decode_imu = _fixed(layouts.IMU_DOUBLES, layouts.imu_record)
decode_pose = _fixed(layouts.POSE_DOUBLES, layouts.pose_record)
decode_twist = _fixed(layouts.TWIST_DOUBLES, layouts.twist_record)


def decode_odometry(raw: bytes) -> object | None:
    """A serialized CDR ``nav_msgs/Odometry`` as a record (None: take rosbags' path)."""
    header = _header(raw)
    if header is None:
        return None
    stamp_ns, frame_id, offset = header
    child = _string(raw, offset)
    if child is None:
        return None
    child_frame_id, offset = child
    d = _doubles(raw, offset, layouts.ODOMETRY_DOUBLES)
    return None if d is None else layouts.odometry_record(stamp_ns, frame_id, child_frame_id, d)


#: Decoder by ROS 2 message type.  ROS 2 logs carry no MD5 sum; these four types are fixed by
#: their packages, and a message of another layout fails the length check and goes to rosbags.
CDR_DECODERS: dict[str, Callable[[bytes], object | None]] = {
    "sensor_msgs/msg/Imu": decode_imu,
    "nav_msgs/msg/Odometry": decode_odometry,
    "geometry_msgs/msg/PoseWithCovarianceStamped": decode_pose,
    "geometry_msgs/msg/TwistWithCovarianceStamped": decode_twist,
}
