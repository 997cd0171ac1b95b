"""The peer's own service types, built at run time because Debian does not package them.

robot_localization's ``SetPose`` (request ``geometry_msgs/PoseWithCovarianceStamped pose``, empty
response) and ``ToggleFilterProcessing`` (``bool on`` -> ``bool status``) of the filter node, and
``SetDatum`` (``geographic_msgs/GeoPose geo_pose``, empty response), ``ToLL``
(``geometry_msgs/Point map_point`` -> ``geographic_msgs/GeoPoint ll_point``) and ``FromLL`` (the
reverse) of the navsat transform node are generated here with genpy from their definitions,
under the peer's type names and with the MD5 sums ROS computes for them, so existing clients
(``rosservice call``, C++ or Python code built against robot_localization) can call roboloc's
nodes unchanged.  Debian has no geographic_msgs either: ``GeoPoint`` and ``GeoPose`` are built
the same way (their MD5 sums depend only on their fields, which are the ROS ones).
"""

from __future__ import annotations

import functools
import hashlib
from typing import Any

import genpy.dynamic
from geometry_msgs.msg import Point, PoseWithCovarianceStamped, Quaternion

__all__ = [
    "from_ll_service_class",
    "geo_point_class",
    "geo_pose_class",
    "set_datum_service_class",
    "set_pose_service_class",
    "to_ll_service_class",
    "toggle_service_class",
]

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


_GEO_POINT = "float64 latitude\nfloat64 longitude\nfloat64 altitude\n"


@functools.lru_cache(maxsize=1)
def geo_point_class() -> Any:
    """geographic_msgs/GeoPoint (WGS 84 latitude and longitude in degrees, altitude in metres)."""
    return _message_class("geographic_msgs/GeoPoint", _GEO_POINT)


@functools.lru_cache(maxsize=1)
def geo_pose_class() -> Any:
    """geographic_msgs/GeoPose (a GeoPoint and an ENU orientation)."""
    definition = "GeoPoint position\ngeometry_msgs/Quaternion orientation\n"
    text = (
        f"{definition}\n{_SEPARATOR}\nMSG: geographic_msgs/GeoPoint\n{_GEO_POINT}"
        f"\n{_SEPARATOR}\nMSG: {Quaternion._type}\n{Quaternion._full_text}"
    )
    return genpy.dynamic.generate_dynamic("geographic_msgs/GeoPose", text)[
        "geographic_msgs/GeoPose"
    ]


@functools.lru_cache(maxsize=1)
def set_datum_service_class() -> Any:
    """robot_localization/SetDatum."""
    geo_pose = geo_pose_class()
    request = _message_class(
        "robot_localization/SetDatumRequest",
        "geographic_msgs/GeoPose geo_pose\n",
        (geo_pose, geo_point_class(), Quaternion),
    )
    response = _message_class("robot_localization/SetDatumResponse", "")
    md5_text = f"{geo_pose._md5sum} geo_pose"
    return _service_class("robot_localization/SetDatum", request, response, md5_text)


@functools.lru_cache(maxsize=1)
def to_ll_service_class() -> Any:
    """robot_localization/ToLL."""
    geo_point = geo_point_class()
    request = _message_class(
        "robot_localization/ToLLRequest", "geometry_msgs/Point map_point\n", (Point,)
    )
    response = _message_class(
        "robot_localization/ToLLResponse", "geographic_msgs/GeoPoint ll_point\n", (geo_point,)
    )
    md5_text = f"{Point._md5sum} map_point{geo_point._md5sum} ll_point"
    return _service_class("robot_localization/ToLL", request, response, md5_text)


@functools.lru_cache(maxsize=1)
def from_ll_service_class() -> Any:
    """robot_localization/FromLL."""
    geo_point = geo_point_class()
    request = _message_class(
        "robot_localization/FromLLRequest", "geographic_msgs/GeoPoint ll_point\n", (geo_point,)
    )
    response = _message_class(
        "robot_localization/FromLLResponse", "geometry_msgs/Point map_point\n", (Point,)
    )
    md5_text = f"{geo_point._md5sum} ll_point{Point._md5sum} map_point"
    return _service_class("robot_localization/FromLL", request, response, md5_text)
