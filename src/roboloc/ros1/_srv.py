"""The peer's own service types, built at run time because Debian does not package them.

robot_localization's ``SetPose`` (request ``geometry_msgs/PoseWithCovarianceStamped pose``, empty
response) and ``ToggleFilterProcessing`` (``bool on`` -> ``bool status``) are generated here with
genpy from their definitions, under the peer's type names and with the MD5 sums ROS computes for
them, so existing clients (``rosservice call``, C++ or Python code built against
robot_localization) can call roboloc's node unchanged.
"""

from __future__ import annotations

import functools
import hashlib
from typing import Any

import genpy.dynamic
from geometry_msgs.msg import PoseWithCovarianceStamped

__all__ = ["set_pose_service_class", "toggle_service_class"]

_SEPARATOR = "=" * 80


def _message_class(type_name: str, definition: str, depends: tuple[Any, ...] = ()) -> Any:
    """A genpy message class of ``definition``; ``depends`` are the classes of its field types."""
    text = definition
    for dependency in depends:
        text += f"\n{_SEPARATOR}\nMSG: {dependency._type}\n{dependency._full_text}"
    return genpy.dynamic.generate_dynamic(type_name, text)[type_name]


def _service_class(type_name: str, request: Any, response: Any, md5_text: str) -> Any:
    """A rospy service class: a type, its request and response classes and its MD5 sum.

    ROS's service MD5 is that of the request's MD5 text followed by the response's.
    """
    name = type_name.rsplit("/", 1)[-1]
    return type(
        name,
        (),
        {
            "_type": type_name,
            "_md5sum": hashlib.md5(md5_text.encode()).hexdigest(),
            "_request_class": request,
            "_response_class": response,
        },
    )


@functools.lru_cache(maxsize=1)
def set_pose_service_class() -> Any:
    """robot_localization/SetPose."""
    request = _message_class(
        "robot_localization/SetPoseRequest",
        "geometry_msgs/PoseWithCovarianceStamped pose\n",
        (PoseWithCovarianceStamped,),
    )
    response = _message_class("robot_localization/SetPoseResponse", "")
    md5_text = f"{PoseWithCovarianceStamped._md5sum} pose"
    return _service_class("robot_localization/SetPose", request, response, md5_text)


@functools.lru_cache(maxsize=1)
def toggle_service_class() -> Any:
    """robot_localization/ToggleFilterProcessing."""
    request = _message_class("robot_localization/ToggleFilterProcessingRequest", "bool on\n")
    response = _message_class("robot_localization/ToggleFilterProcessingResponse", "bool status\n")
    return _service_class(
        "robot_localization/ToggleFilterProcessing", request, response, "bool onbool status"
    )
