"""Direct decoders of the two high-rate ROS 1 messages, sensor_msgs/Imu and nav_msgs/Odometry.

Deserializing through rosbags builds a tree of message objects that the converter then walks;
for the fixed layouts of these two types it is several times faster to read the serialized bytes
once.  A decoder is used only for a connection whose MD5 sum is the standard one, so the layout is
known; every other message goes through rosbags.  Tests check that both paths give equal records.

ROS 1 serialization is little endian without padding: ``Header`` is ``uint32 seq``, ``uint32 sec``,
``uint32 nsec``, ``string frame_id``; a string is a ``uint32`` length and its UTF-8 bytes; the rest
of both messages is a fixed run of float64.
"""

from __future__ import annotations

import struct
from collections.abc import Callable

import numpy as np

from roboloc.sensing.messages import (
    ImuMsg,
    OdometryMsg,
    PoseWithCovariance,
    TwistWithCovariance,
    stamp_ns_from,
)

__all__ = ["ROS1_DECODERS", "decode_imu", "decode_odometry"]

_HEADER = struct.Struct("<IIII")  # seq, sec, nsec, frame_id length
_LENGTH = struct.Struct("<I")
_FLOAT64_LE = np.dtype("<f8")

_IMU_DOUBLES = 4 + 9 + 3 + 9 + 3 + 9
_ODOMETRY_DOUBLES = 3 + 4 + 36 + 3 + 3 + 36


def _header(raw: bytes) -> tuple[int, str, int]:
    """Stamp (ns), frame id and the offset after a serialized ``std_msgs/Header``."""
    _seq, sec, nsec, length = _HEADER.unpack_from(raw, 0)
    end = _HEADER.size + length
    return stamp_ns_from(sec, nsec), raw[_HEADER.size : end].decode(), end


def _doubles(raw: bytes, offset: int, count: int) -> np.ndarray:
    if len(raw) - offset != 8 * count:
        raise ValueError(
            f"expected {8 * count} bytes of float64 after offset {offset}, got {len(raw) - offset}"
        )
    # astype copies into a native float64 array that owns its memory
    return np.frombuffer(raw, dtype=_FLOAT64_LE, count=count, offset=offset).astype(np.float64)


def decode_imu(raw: bytes) -> ImuMsg:
    """A serialized ROS 1 ``sensor_msgs/Imu`` as a record."""
    stamp_ns, frame_id, offset = _header(raw)
    d = _doubles(raw, offset, _IMU_DOUBLES)
    return ImuMsg(
        stamp_ns=stamp_ns,
        frame_id=frame_id,
        q_xyzw=d[0:4],
        orientation_covariance=d[4:13].reshape(3, 3),
        angular_velocity=d[13:16],
        angular_velocity_covariance=d[16:25].reshape(3, 3),
        linear_acceleration=d[25:28],
        linear_acceleration_covariance=d[28:37].reshape(3, 3),
    )


def decode_odometry(raw: bytes) -> OdometryMsg:
    """A serialized ROS 1 ``nav_msgs/Odometry`` as a record."""
    stamp_ns, frame_id, offset = _header(raw)
    (length,) = _LENGTH.unpack_from(raw, offset)
    start = offset + _LENGTH.size
    child_frame_id = raw[start : start + length].decode()
    d = _doubles(raw, start + length, _ODOMETRY_DOUBLES)
    return OdometryMsg(
        stamp_ns=stamp_ns,
        frame_id=frame_id,
        child_frame_id=child_frame_id,
        pose=PoseWithCovariance(position=d[0:3], q_xyzw=d[3:7], covariance=d[7:43].reshape(6, 6)),
        twist=TwistWithCovariance(
            linear=d[43:46], angular=d[46:49], covariance=d[49:85].reshape(6, 6)
        ),
    )


#: Decoder by (message type, MD5 sum of its standard ROS 1 definition).
ROS1_DECODERS: dict[tuple[str, str], Callable[[bytes], object]] = {
    ("sensor_msgs/msg/Imu", "6a62c6daae103f4ff57a132d6f95cec2"): decode_imu,
    ("nav_msgs/msg/Odometry", "cd5e73d190d741a2f92e81eda573aca7"): decode_odometry,
}
