"""roboloc's own message types, for observations no standard ROS message carries.

The definitions are the ``.msg`` files next to this module (ROS 1 and ROS 2 read the same text):

* ``roboloc_msgs/msg/RangeObservation`` -- a range to a beacon of the map;
* ``roboloc_msgs/msg/LandmarkObservation`` -- a range and bearing to a landmark of the map;
* ``roboloc_msgs/msg/WheelSpeeds`` -- left and right wheel ground speeds.

:func:`register_types` adds them to a rosbags typestore, so that logs written with it carry the
definitions (ROS 1 connection headers, MCAP schemas) and logs read with it can be decoded.
"""

from __future__ import annotations

import functools
from importlib import resources
from typing import Any

__all__ = [
    "LANDMARK_OBSERVATION",
    "MESSAGE_TYPES",
    "RANGE_OBSERVATION",
    "WHEEL_SPEEDS",
    "definitions",
    "register_types",
]

RANGE_OBSERVATION = "roboloc_msgs/msg/RangeObservation"
LANDMARK_OBSERVATION = "roboloc_msgs/msg/LandmarkObservation"
WHEEL_SPEEDS = "roboloc_msgs/msg/WheelSpeeds"
#: Every roboloc message type (ROS 2 spelling).
MESSAGE_TYPES: tuple[str, ...] = (RANGE_OBSERVATION, LANDMARK_OBSERVATION, WHEEL_SPEEDS)


@functools.cache
def definitions() -> dict[str, str]:
    """Message type -> ``.msg`` text."""
    here = resources.files(__name__)
    return {
        name: here.joinpath(f"{name.rsplit('/', 1)[1]}.msg").read_text(encoding="utf-8")
        for name in MESSAGE_TYPES
    }


def register_types(store: Any) -> None:
    """Register roboloc's message types with a rosbags ``Typestore`` (idempotent)."""
    from rosbags.typesys import get_types_from_msg

    missing = {k: v for k, v in definitions().items() if k not in store.types}
    types: dict[str, Any] = {}
    for name, text in missing.items():
        types.update(get_types_from_msg(text, name))
    if types:
        store.register(types)
