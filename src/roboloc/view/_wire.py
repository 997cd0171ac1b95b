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
    "line_loop_update",
    "path_pose",
    "point_rows",
    "pose",
    "pose_in_frame",
    "pose_rows",
    "pose_transform",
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
    if 0x10000000 <= value < 0x800000000:  # five bytes: most nanoseconds of a timestamp
        return bytes(
            (
                (value & 0x7F) | 0x80,
                ((value >> 7) & 0x7F) | 0x80,
                ((value >> 14) & 0x7F) | 0x80,
                ((value >> 21) & 0x7F) | 0x80,
                value >> 28,
            )
        )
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
    size = len(payload)
    if size < 0x80:
        return bytes((tag, size)) + payload
    return bytes((tag,)) + varint(size) + payload


#: The last timestamp encoded, and its time (an estimate's pose, transform and ellipse share it).
_last_timestamp: list[tuple[int, bytes]] = [(-1, b"")]


def timestamp(log_time: int) -> bytes:
    """A google.protobuf.Timestamp of ``log_time`` nanoseconds (its fields, no key)."""
    last_time, last = _last_timestamp[0]
    if log_time == last_time:
        return last
    seconds, nanos = divmod(log_time, 1_000_000_000)
    head = _seconds.get(seconds)
    if head is None:
        if len(_seconds) > 64:
            _seconds.clear()
        head = _seconds[seconds] = b"\x08" + varint(seconds) + b"\x10"
    encoded = head + varint(nanos)
    _last_timestamp[0] = (log_time, encoded)
    return encoded


def pose(position: Sequence[float], q_xyzw: Sequence[float]) -> bytes:
    """A foxglove.Pose (its fields, no key) from a position and an (x, y, z, w) quaternion."""
    px, py, pz = position
    qx, qy, qz, qw = q_xyzw
    return _POSE.pack(
        0x0A, 27, 0x09, px, 0x11, py, 0x19, pz, 0x12, 36, 0x09, qx, 0x11, qy, 0x19, qz, 0x21, qw
    )


def pose_rows(positions: np.ndarray, q_xyzw: np.ndarray) -> bytes:
    """The poses (:func:`pose`) of N positions (N, 3) and quaternions (N, 4), one after the
    other: pose ``i`` is bytes ``67 i`` to ``67 (i + 1)``."""
    pack = _POSE.pack
    return b"".join(
        pack(
            0x0A, 27, 0x09, px, 0x11, py, 0x19, pz, 0x12, 36, 0x09, qx, 0x11, qy, 0x19, qz, 0x21, qw
        )
        for (px, py, pz), (qx, qy, qz, qw) in zip(positions.tolist(), q_xyzw.tolist(), strict=True)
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


def pose_transform(log_time: int, parent: bytes, child: bytes, pose_bytes: bytes) -> bytes:
    """A foxglove.FrameTransforms of one transform, ``parent`` -> ``child``, whose translation
    and rotation are the position and orientation of a pose (:func:`pose`: the same fields)."""
    body = (
        _field(0x0A, timestamp(log_time))
        + _field(0x12, parent)
        + _field(0x1A, child)
        + b"\x22"
        + pose_bytes[1:29]
        + b"\x2a"
        + pose_bytes[30:]
    )
    return _field(0x0A, body)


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
#: Encoded points with their keys, by points per line: only x, y and z change between uses.
_point_templates: dict[int, np.ndarray] = {}


def point_rows(xs: np.ndarray, ys: np.ndarray, zs: np.ndarray) -> bytes:
    """The Point3s (with their keys: the points field of a LinePrimitive) of N lines of K
    points each: ``xs`` and ``ys`` (N, K), ``zs`` (N,); line ``i`` is bytes ``29 K i`` to
    ``29 K (i + 1)``."""
    count, size = xs.shape
    template = _point_templates.get(size)
    if template is None or len(template) < count:
        template = np.zeros((max(count, 64), size), dtype=_POINT)
        template["key"], template["size"] = 0x2A, 27
        template["kx"], template["ky"], template["kz"] = 0x09, 0x11, 0x19
        _point_templates[size] = template
    rows = template[:count]
    rows["x"], rows["y"] = xs, ys
    rows["z"] = np.asarray(zs, dtype=np.float64).reshape(-1, 1)
    return rows.tobytes()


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
    points = point_rows(np.reshape(xs, (1, -1)), np.reshape(ys, (1, -1)), np.array([z]))
    return line_loop_update(log_time, frame_id, entity_id, points, thickness=thickness, rgba=rgba)


def line_loop_update(
    log_time: int,
    frame_id: bytes,
    entity_id: bytes,
    points: bytes,
    *,
    thickness: float,
    rgba: tuple[float, float, float, float],
) -> bytes:
    """:func:`ellipse_update` of points already encoded (:func:`point_rows`)."""
    r, g, b, a = rgba
    line = (
        b"\x08\x01\x19"
        + struct.pack("<d", thickness)
        + b"\x20\x01"
        + points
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
