"""Frames of a live node from tf2: a :class:`~roboloc.frames.TransformTree` backed by a Buffer.

The node's single source of truth for frames is one ``tf2_ros.Buffer``, filled by a
``tf2_ros.TransformListener`` from ``/tf`` and ``/tf_static`` (static and dynamic transforms,
interpolated and pruned by tf2).  :class:`Tf2Frames` answers the sensor pipeline's lookups from it
and writes the configuration's static transforms into it.

A lookup at a message's stamp that tf2 cannot answer falls back, as the peer's
``lookupTransformSafe`` does, to the latest transform available, with a warning; only when there
is none does it fail with :class:`~roboloc.errors.FrameError`.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import rospy
import tf2_ros
import yaml

from roboloc.errors import FrameError
from roboloc.frames import Transform, TransformTree, normalize_frame_id

from ._messages import transform_message

__all__ = ["Tf2Frames"]

_AUTHORITY = "roboloc"


class Tf2Frames(TransformTree):
    """Lookups through a ``tf2_ros.Buffer``.

    Args:
        buffer: the node's tf2 buffer (a listener fills it).
        timeout: seconds to wait for a transform at a message's stamp (``transform_timeout``).
        warn: called with a message when a lookup falls back to the latest transform.
    """

    def __init__(
        self, buffer: Any, *, timeout: float = 0.0, warn: Callable[[str], None] | None = None
    ) -> None:
        super().__init__()
        self.buffer = buffer
        self.timeout = timeout
        self._warn = warn

    def frames(self) -> set[str]:
        """Every frame tf2 knows: each child frame of its YAML listing, and its parent."""
        text = self.buffer.all_frames_as_yaml()
        loaded = yaml.safe_load(text) if text else None
        if not isinstance(loaded, dict):
            return set()
        names = {str(child) for child in loaded}
        for info in loaded.values():
            if isinstance(info, dict) and info.get("parent"):
                names.add(str(info["parent"]))
        return names

    def add_static(self, parent: str, child: str, parent_from_child: Transform) -> None:
        msg = self._message(parent, child, 0.0, parent_from_child)
        self.buffer.set_transform_static(msg, _AUTHORITY)

    def add_dynamic(
        self, parent: str, child: str, stamp: float, parent_from_child: Transform
    ) -> None:
        msg = self._message(parent, child, stamp, parent_from_child)
        self.buffer.set_transform(msg, _AUTHORITY)

    def can_transform(self, target: str, source: str) -> bool:
        target, source = normalize_frame_id(target), normalize_frame_id(source)
        if target == source:
            return True
        return bool(self.buffer.can_transform_core(target, source, rospy.Time(0))[0])

    def lookup(self, target: str, source: str, stamp: float = 0.0) -> Transform:
        """``target_from_source`` at ``stamp`` seconds, or the latest one known (with a warning).

        Raises:
            FrameError: naming both frames and tf2's reason when tf2 has no such transform.
        """
        target, source = normalize_frame_id(target), normalize_frame_id(source)
        if target == source:
            return Transform.identity()
        try:
            msg = self._lookup(target, source, rospy.Time.from_sec(stamp) if stamp > 0 else None)
        except tf2_ros.TransformException as err:
            try:
                msg = self._lookup(target, source, None)
            except tf2_ros.TransformException as latest_err:
                raise FrameError(
                    f"No transform from frame {source!r} to frame {target!r}: {latest_err}"
                ) from latest_err
            if self._warn is not None:
                self._warn(
                    f"No transform from {source!r} to {target!r} at t = {stamp:.3f} s ({err}); "
                    "using the latest one."
                )
        t, r = msg.transform.translation, msg.transform.rotation
        return Transform.from_xyz_quaternion((t.x, t.y, t.z), (r.x, r.y, r.z, r.w))

    def _lookup(self, target: str, source: str, time: Any) -> Any:
        when = rospy.Time(0) if time is None else time
        if self.timeout > 0.0 and time is not None:
            return self.buffer.lookup_transform(
                target, source, when, rospy.Duration.from_sec(self.timeout)
            )
        return self.buffer.lookup_transform_core(target, source, when)

    @staticmethod
    def _message(parent: str, child: str, stamp: float, parent_from_child: Transform) -> Any:
        return transform_message(
            parent_from_child,
            parent=normalize_frame_id(parent),
            child=normalize_frame_id(child),
            stamp=stamp,
        )
