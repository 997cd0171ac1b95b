"""The view's busiest Foxglove messages written straight as protobuf bytes.

A run shows every estimate as a pose, a transform and a covariance ellipse: some 30,000
messages for a few minutes of data.  Built as foxglove-sdk objects they cost about ten
microseconds each; written here with :mod:`struct` (and numpy for the ellipse's points and the
path's poses) a few.  The layouts are those of foxglove's ``.proto`` files (the schemas the
channels advertise, ``foxglove.messages.X.get_schema()``): every scalar field is written, zeros
included, which any protobuf reader accepts; ``tests/view/test_wire.py`` decodes each against
the SDK's own encoding.
"""

from __future__ import annotations

import struct
from collections.abc import Sequence

import numpy as np

__all__ = [
    "ellipse_update",
    "frame_transforms",
    "path_pose",
    "pose",
    "pose_in_frame",
    "poses_in_frame",
    "timestamp",
    "varint",
]

#: Vector3 / Point3 (x, y, z: fields 1-3, doubles) and Quaternion / Color (4 doubles).
_VECTOR = struct.Struct("<BdBdBd")
_FOUR = struct.Struct("<BdBdBdBd")
#: A Pose: position (field 1, a Vector3 of 27 bytes) and orientation (field 2, 36 bytes).
_POSE = struct.Struct("<BBBdBdBdBBBdBdBdBd")
_POSE_SIZE = _POSE.size  # 67


_SMALL = tuple(bytes((i,)) for i in range(0x80))


def varint(value: int) -> bytes:
    """A non-negative integer as a protobuf varint."""
    if value < 0x80:
        return _SMALL[value]
    if value < 0x4000:
        return bytes(((value & 0x7F) | 0x80, value >> 7))
    out = bytearray()
    while value > 0x7F:
        out.append((value & 0x7F) | 0x80)
        value >>= 7
    out.append(value)
    return bytes(out)


#: The seconds of the latest timestamps, encoded (a run's messages share few seconds).
_seconds: dict[int, bytes] = {}


def _field(tag: int, payload: bytes) -> bytes:
    """A length-delimited field (``tag`` is the key byte: field number << 3 | 2)."""
    return bytes((tag,)) + varint(len(payload)) + payload


def timestamp(log_time: int) -> bytes:
    """A google.protobuf.Timestamp of ``log_time`` nanoseconds (its fields, no key)."""
    seconds, nanos = divmod(log_time, 1_000_000_000)
    head = _seconds.get(seconds)
    if head is None:
        if len(_seconds) > 64:
            _seconds.clear()
        head = _seconds[seconds] = b"\x08" + varint(seconds) + b"\x10"
    return head + varint(nanos)


def pose(position: Sequence[float], q_xyzw: Sequence[float]) -> bytes:
    """A foxglove.Pose (its fields, no key) from a position and an (x, y, z, w) quaternion."""
    px, py, pz = position
    qx, qy, qz, qw = q_xyzw
    return _POSE.pack(
        0x0A, 27, 0x09, px, 0x11, py, 0x19, pz, 0x12, 36, 0x09, qx, 0x11, qy, 0x19, qz, 0x21, qw
    )


def pose_in_frame(log_time: int, frame_id: bytes, pose_bytes: bytes) -> bytes:
    """A foxglove.PoseInFrame: timestamp (1), frame_id (2), pose (3)."""
    return _field(0x0A, timestamp(log_time)) + _field(0x12, frame_id) + _field(0x1A, pose_bytes)


def path_pose(pose_bytes: bytes) -> bytes:
    """A pose (:func:`pose`) as one of the poses of :func:`poses_in_frame` (with its key)."""
    return _field(0x1A, pose_bytes)


def poses_in_frame(log_time: int, frame_id: bytes, poses: Sequence[bytes]) -> bytes:
    """A foxglove.PosesInFrame: timestamp (1), frame_id (2), poses (3, repeated: each from
    :func:`path_pose`)."""
    return _field(0x0A, timestamp(log_time)) + _field(0x12, frame_id) + b"".join(poses)


def frame_transforms(
    transforms: Sequence[tuple[int, bytes, bytes, Sequence[float], Sequence[float]]],
) -> bytes:
    """A foxglove.FrameTransforms of ``(log_time, parent, child, translation, q_xyzw)``: each a
    FrameTransform of timestamp (1), parent_frame_id (2), child_frame_id (3), translation (4),
    rotation (5)."""
    out = []
    for log_time, parent, child, (tx, ty, tz), (qx, qy, qz, qw) in transforms:
        body = (
            _field(0x0A, timestamp(log_time))
            + _field(0x12, parent)
            + _field(0x1A, child)
            + b"\x22\x1b"
            + _VECTOR.pack(0x09, tx, 0x11, ty, 0x19, tz)
            + b"\x2a\x24"
            + _FOUR.pack(0x09, qx, 0x11, qy, 0x19, qz, 0x21, qw)
        )
        out.append(_field(0x0A, body))
    return b"".join(out)


#: One Point3 of a LinePrimitive's points (field 5): key, length, then x, y, z.
_POINT = np.dtype(
    [
        ("key", "u1"),
        ("size", "u1"),
        ("kx", "u1"),
        ("x", "<f8"),
        ("ky", "u1"),
        ("y", "<f8"),
        ("kz", "u1"),
        ("z", "<f8"),
    ]
)


class _Points:
    """A reusable array of encoded Point3s: only x, y and z change between messages."""

    def __init__(self, count: int) -> None:
        self.array = np.zeros(count, dtype=_POINT)
        self.array["key"], self.array["size"] = 0x2A, 27
        self.array["kx"], self.array["ky"], self.array["kz"] = 0x09, 0x11, 0x19

    def encode(self, xs: np.ndarray, ys: np.ndarray, z: float) -> bytes:
        array = self.array
        array["x"], array["y"], array["z"] = xs, ys, z
        return array.tobytes()


_points: dict[int, _Points] = {}


def ellipse_update(
    log_time: int,
    frame_id: bytes,
    entity_id: bytes,
    xs: np.ndarray,
    ys: np.ndarray,
    z: float,
    *,
    thickness: float,
    rgba: tuple[float, float, float, float],
) -> bytes:
    """A foxglove.SceneUpdate of one entity (1: timestamp, 2: frame_id, 3: id) with one line
    loop (field 11: LinePrimitive of type LINE_LOOP, thickness, scale invariant, the points,
    the colour) through the points ``(xs[i], ys[i], z)``."""
    points = _points.get(len(xs))
    if points is None:
        points = _points[len(xs)] = _Points(len(xs))
    r, g, b, a = rgba
    line = (
        b"\x08\x01\x19"
        + struct.pack("<d", thickness)
        + b"\x20\x01"
        + points.encode(xs, ys, z)
        + b"\x32\x24"
        + _FOUR.pack(0x09, r, 0x11, g, 0x19, b, 0x21, a)
    )
    entity = (
        _field(0x0A, timestamp(log_time))
        + _field(0x12, frame_id)
        + _field(0x1A, entity_id)
        + _field(0x5A, line)
    )
    return _field(0x12, entity)
