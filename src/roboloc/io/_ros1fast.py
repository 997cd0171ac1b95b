"""Direct decoders of the fixed-layout ROS 1 messages: sensor_msgs/Imu, nav_msgs/Odometry and
geometry_msgs/PoseWithCovarianceStamped and TwistWithCovarianceStamped.

Deserializing through rosbags builds a tree of message objects that the converter then walks;
for the fixed layouts of these types it is several times faster to read the serialized bytes
once.  A decoder is used only for a connection whose MD5 sum is the standard one, so the layout is
known; every other message goes through rosbags.  Tests check that both paths give equal records.

ROS 1 serialization is little endian without padding: ``Header`` is ``uint32 seq``, ``uint32 sec``,
``uint32 nsec``, ``string frame_id``; a string is a ``uint32`` length and its UTF-8 bytes; the rest
of each message is a fixed run of float64.
"""

from __future__ import annotations

import struct
from collections.abc import Callable

import numpy as np

from roboloc.io import _layouts as layouts
from roboloc.sensing.messages import ImuMsg, OdometryMsg, PoseMsg, TwistMsg, stamp_ns_from

__all__ = ["ROS1_DECODERS", "decode_imu", "decode_odometry", "decode_pose", "decode_twist"]

_HEADER = struct.Struct("<IIII")  # seq, sec, nsec, frame_id length
_LENGTH = struct.Struct("<I")
_FLOAT64_LE = np.dtype("<f8")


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
    return layouts.imu_record(stamp_ns, frame_id, _doubles(raw, offset, layouts.IMU_DOUBLES))


def decode_odometry(raw: bytes) -> OdometryMsg:
    """A serialized ROS 1 ``nav_msgs/Odometry`` as a record."""
    stamp_ns, frame_id, offset = _header(raw)
    (length,) = _LENGTH.unpack_from(raw, offset)
    start = offset + _LENGTH.size
    child_frame_id = raw[start : start + length].decode()
    d = _doubles(raw, start + length, layouts.ODOMETRY_DOUBLES)
    return layouts.odometry_record(stamp_ns, frame_id, child_frame_id, d)


def decode_pose(raw: bytes) -> PoseMsg:
    """A serialized ROS 1 ``geometry_msgs/PoseWithCovarianceStamped`` as a record."""
    stamp_ns, frame_id, offset = _header(raw)
    return layouts.pose_record(stamp_ns, frame_id, _doubles(raw, offset, layouts.POSE_DOUBLES))


def decode_twist(raw: bytes) -> TwistMsg:
    """A serialized ROS 1 ``geometry_msgs/TwistWithCovarianceStamped`` as a record."""
    stamp_ns, frame_id, offset = _header(raw)
    return layouts.twist_record(stamp_ns, frame_id, _doubles(raw, offset, layouts.TWIST_DOUBLES))


#: Decoder by (message type, MD5 sum of its standard ROS 1 definition).
ROS1_DECODERS: dict[tuple[str, str], Callable[[bytes], object]] = {
    ("sensor_msgs/msg/Imu", "6a62c6daae103f4ff57a132d6f95cec2"): decode_imu,
    ("nav_msgs/msg/Odometry", "cd5e73d190d741a2f92e81eda573aca7"): decode_odometry,
    ("geometry_msgs/msg/PoseWithCovarianceStamped", "953b798c0f514ff060a53a3498ce6246"): (
        decode_pose
    ),
    ("geometry_msgs/msg/TwistWithCovarianceStamped", "8927a1a12fb2607ceea095b2dc440a96"): (
        decode_twist
    ),
}
