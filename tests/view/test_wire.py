"""The protobuf bytes the view writes itself decode as the SDK's own encoding of the same
message (decoded with the schema each channel advertises)."""

from __future__ import annotations

import functools
from typing import Any

import numpy as np
import pytest

from roboloc.view import _wire

from ._client import message_class

fm = pytest.importorskip("foxglove.messages")


@functools.cache
def _class(schema: str) -> Any:
    described = getattr(fm, schema).get_schema()
    return message_class(described.name, described.data)


def _decoded(schema: str, payload: bytes) -> Any:
    return _class(schema).FromString(payload)


def _same(schema: str, ours: bytes, sdk: Any) -> None:
    assert _decoded(schema, ours) == _decoded(schema, sdk.encode())


@pytest.mark.parametrize(
    ("value", "encoded"),
    [
        (0, b"\x00"),
        (1, b"\x01"),
        (300, b"\xac\x02"),
        (2**14, b"\x80\x80\x01"),
        (2**35, b"\x80" * 5 + b"\x01"),
        (2**28, b"\x80" * 4 + b"\x01"),
        (2**35 - 1, b"\xff" * 4 + b"\x7f"),
        (999_999_999, b"\xff\x93\xeb\xdc\x03"),
    ],
)
def test_varint(value: int, encoded: bytes) -> None:
    assert _wire.varint(value) == encoded


LOG_TIME = 1_700_000_123_456_789_012
POSITION = (1.5, -2.25, 0.125)
Q_XYZW = (0.1, -0.2, 0.3, 0.927361849549570)


def _sdk_pose() -> Any:
    px, py, pz = POSITION
    qx, qy, qz, qw = Q_XYZW
    return fm.Pose(
        position=fm.Vector3(x=px, y=py, z=pz), orientation=fm.Quaternion(x=qx, y=qy, z=qz, w=qw)
    )


def _stamp(log_time: int) -> Any:
    return fm.Timestamp(log_time // 1_000_000_000, log_time % 1_000_000_000)


def test_pose_in_frame_decodes_as_the_sdks() -> None:
    ours = _wire.pose_in_frame(LOG_TIME, b"odom", _wire.pose(POSITION, Q_XYZW))
    sdk = fm.PoseInFrame(timestamp=_stamp(LOG_TIME), frame_id="odom", pose=_sdk_pose())
    _same("PoseInFrame", ours, sdk)
    assert _decoded("PoseInFrame", ours).pose.position.y == -2.25


def test_poses_in_frame_decodes_as_the_sdks() -> None:
    ours = _wire.poses_in_frame(7, b"map", [_wire.path_pose(_wire.pose(POSITION, Q_XYZW))] * 3)
    sdk = fm.PosesInFrame(timestamp=_stamp(7), frame_id="map", poses=[_sdk_pose()] * 3)
    _same("PosesInFrame", ours, sdk)
    assert len(_decoded("PosesInFrame", ours).poses) == 3


def test_frame_transforms_decode_as_the_sdks() -> None:
    items = [
        (LOG_TIME, b"odom", b"base_link", POSITION, Q_XYZW),
        (0, b"base_link", b"imu", (0.0, 0.0, 0.5), (0.0, 0.0, 0.0, 1.0)),
    ]
    ours = _wire.frame_transforms(items)
    sdk = fm.FrameTransforms(
        transforms=[
            fm.FrameTransform(
                timestamp=_stamp(t),
                parent_frame_id=parent.decode(),
                child_frame_id=child.decode(),
                translation=fm.Vector3(x=p[0], y=p[1], z=p[2]),
                rotation=fm.Quaternion(x=q[0], y=q[1], z=q[2], w=q[3]),
            )
            for t, parent, child, p, q in items
        ]
    )
    _same("FrameTransforms", ours, sdk)


def test_ellipse_update_decodes_as_the_sdks() -> None:
    rng = np.random.default_rng(5)
    xs, ys = rng.normal(size=36), rng.normal(size=36)
    ours = _wire.ellipse_update(
        LOG_TIME, b"odom", b"position_covariance", xs, ys, 0.5, thickness=2.0, rgba=(1, 0.6, 0, 1)
    )
    line = fm.LinePrimitive(
        type=fm.LinePrimitiveLineType.LineLoop,
        thickness=2.0,
        scale_invariant=True,
        points=[fm.Point3(x=x, y=y, z=0.5) for x, y in zip(xs.tolist(), ys.tolist(), strict=True)],
        color=fm.Color(r=1.0, g=0.6, b=0.0, a=1.0),
    )
    entity = fm.SceneEntity(
        timestamp=_stamp(LOG_TIME), frame_id="odom", id="position_covariance", lines=[line]
    )
    _same("SceneUpdate", ours, fm.SceneUpdate(entities=[entity]))
    decoded = _decoded("SceneUpdate", ours).entities[0].lines[0]
    assert [p.x for p in decoded.points] == xs.tolist()


def test_pose_rows_are_the_poses_one_after_another() -> None:
    rng = np.random.default_rng(11)
    positions, quaternions = rng.normal(size=(4, 3)), rng.normal(size=(4, 4))
    rows = _wire.pose_rows(positions, quaternions)
    assert rows == b"".join(
        _wire.pose(tuple(p), tuple(q)) for p, q in zip(positions, quaternions, strict=True)
    )


def test_pose_transform_decodes_as_the_sdks() -> None:
    ours = _wire.pose_transform(LOG_TIME, b"odom", b"base_link", _wire.pose(POSITION, Q_XYZW))
    px, py, pz = POSITION
    qx, qy, qz, qw = Q_XYZW
    transform = fm.FrameTransform(
        timestamp=_stamp(LOG_TIME),
        parent_frame_id="odom",
        child_frame_id="base_link",
        translation=fm.Vector3(x=px, y=py, z=pz),
        rotation=fm.Quaternion(x=qx, y=qy, z=qz, w=qw),
    )
    _same("FrameTransforms", ours, fm.FrameTransforms(transforms=[transform]))
    assert ours == _wire.frame_transforms([(LOG_TIME, b"odom", b"base_link", POSITION, Q_XYZW)])


def test_point_rows_of_several_lines_are_each_lines_points() -> None:
    rng = np.random.default_rng(12)
    xs, ys, zs = rng.normal(size=(3, 5)), rng.normal(size=(3, 5)), rng.normal(size=3)
    rows = _wire.point_rows(xs, ys, zs)
    size = 29 * 5
    for i in range(3):
        one = _wire.point_rows(xs[i : i + 1], ys[i : i + 1], zs[i : i + 1])
        assert rows[size * i : size * (i + 1)] == one
    update = _wire.line_loop_update(
        7, b"odom", b"e", rows[size : 2 * size], thickness=1.0, rgba=(1, 1, 1, 1)
    )
    points = _decoded("SceneUpdate", update).entities[0].lines[0].points
    assert [(p.x, p.y, p.z) for p in points] == [(x, ys[1][k], zs[1]) for k, x in enumerate(xs[1])]
