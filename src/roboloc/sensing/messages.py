"""Plain records of the ROS messages roboloc consumes, independent of any ROS library.

The log reader (``roboloc.io``) and the live node translate their message objects into these
records; the sensor pipeline (``roboloc.sensing.sensors``) turns them into filter measurements.
Arrays are float64: vectors of shape (3,), quaternions (4,) in ROS order x, y, z, w, covariances as
square matrices (6, 6) or (3, 3) in the message's row-major layout.  Stamps are integer nanoseconds
(:func:`stamp_ns_from` builds them from a header's ``sec`` and ``nanosec``; a ``nanosec`` of 1e9
or more gives :data:`NANOSEC_OUT_OF_RANGE`).  Frame ids are stored as received; the pipeline
normalises them.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from types import MappingProxyType

import numpy as np
import numpy.typing as npt

from roboloc.frames import Transform, TransformTree

__all__ = [
    "NANOSEC_OUT_OF_RANGE",
    "NAVSAT_COVARIANCE_TYPES",
    "NAVSAT_STATUS_NO_FIX",
    "SENSOR_RECORD_TYPES",
    "ImuMsg",
    "LandmarkObservationMsg",
    "MagneticFieldMsg",
    "NavSatFixMsg",
    "OdometryMsg",
    "PoseMsg",
    "PoseWithCovariance",
    "RangeObservationMsg",
    "SensorMsg",
    "TransformMsg",
    "TwistMsg",
    "TwistWithCovariance",
    "VelocityCommandMsg",
    "WheelSpeedsMsg",
    "add_transforms_to_tree",
    "stamp_ns_from",
]

FloatArray = npt.NDArray[np.float64]

_NS_PER_S = 1_000_000_000
#: The ``stamp_ns`` of a record whose header had a ``nanosec`` (ROS 1: ``nsec``) outside 0 to
#: 999,999,999 (4294967295 is an uninitialised uint32): not a time.  It is negative, so nothing
#: takes it for one, and the checks drop it as "nanosec out of range" (ROS itself would carry
#: the excess into the seconds and put the message up to 4.3 s in the future).
NANOSEC_OUT_OF_RANGE = -(1 << 62)


def stamp_ns_from(sec: int, nanosec: int) -> int:
    """A header's stamp as integer nanoseconds, or :data:`NANOSEC_OUT_OF_RANGE`."""
    if not 0 <= nanosec < _NS_PER_S:
        return NANOSEC_OUT_OF_RANGE
    return sec * _NS_PER_S + nanosec


@dataclass(frozen=True, slots=True)
class PoseWithCovariance:
    """geometry_msgs/PoseWithCovariance: position (3,), q_xyzw (4,), covariance (6, 6)."""

    position: FloatArray
    q_xyzw: FloatArray
    covariance: FloatArray


@dataclass(frozen=True, slots=True)
class TwistWithCovariance:
    """geometry_msgs/TwistWithCovariance: linear (3,), angular (3,), covariance (6, 6)."""

    linear: FloatArray
    angular: FloatArray
    covariance: FloatArray


@dataclass(frozen=True, slots=True)
class OdometryMsg:
    """nav_msgs/Odometry: pose in ``frame_id``, twist in ``child_frame_id``."""

    stamp_ns: int
    frame_id: str
    child_frame_id: str
    pose: PoseWithCovariance
    twist: TwistWithCovariance


@dataclass(frozen=True, slots=True)
class ImuMsg:
    """sensor_msgs/Imu.  A covariance whose first element is -1 means "not provided"."""

    stamp_ns: int
    frame_id: str
    q_xyzw: FloatArray
    orientation_covariance: FloatArray
    angular_velocity: FloatArray
    angular_velocity_covariance: FloatArray
    linear_acceleration: FloatArray
    linear_acceleration_covariance: FloatArray


@dataclass(frozen=True, slots=True)
class MagneticFieldMsg:
    """sensor_msgs/MagneticField: the field (3,) in tesla in ``frame_id``, its covariance (3, 3).

    As in ROS, a covariance of zeros means "unknown"."""

    stamp_ns: int
    frame_id: str
    field_tesla: FloatArray
    covariance: FloatArray


@dataclass(frozen=True, slots=True)
class PoseMsg:
    """geometry_msgs/PoseWithCovarianceStamped."""

    stamp_ns: int
    frame_id: str
    pose: PoseWithCovariance


@dataclass(frozen=True, slots=True)
class TwistMsg:
    """geometry_msgs/TwistWithCovarianceStamped."""

    stamp_ns: int
    frame_id: str
    twist: TwistWithCovariance


@dataclass(frozen=True, slots=True)
class VelocityCommandMsg:
    """geometry_msgs/Twist (``stamped`` false) or TwistStamped: a commanded body velocity.

    ``linear`` (3,) in m/s and ``angular`` (3,) in rad/s, in the robot's body frame.  A plain
    Twist has no header: ``stamp_ns`` is 0 and ``frame_id`` empty until a reader sets the
    receive time (the offline runner uses the log time, the live node the clock).
    """

    stamp_ns: int
    frame_id: str
    linear: FloatArray
    angular: FloatArray
    stamped: bool


@dataclass(frozen=True, slots=True)
class TransformMsg:
    """One geometry_msgs/TransformStamped: the pose of ``child_frame`` in ``parent_frame``."""

    stamp_ns: int
    parent_frame: str
    child_frame: str
    translation: FloatArray
    q_xyzw: FloatArray
    static: bool


def add_transforms_to_tree(tree: TransformTree, transforms: Iterable[TransformMsg]) -> None:
    """Put TF records into a transform tree: static ones as static, the others at their stamp."""
    for tf in transforms:
        parent_from_child = Transform.from_xyz_quaternion(tf.translation, tf.q_xyzw)
        if tf.static:
            tree.add_static(tf.parent_frame, tf.child_frame, parent_from_child)
        else:
            tree.add_dynamic(tf.parent_frame, tf.child_frame, tf.stamp_ns * 1e-9, parent_from_child)


@dataclass(frozen=True, slots=True)
class RangeObservationMsg:
    """roboloc_msgs/RangeObservation: a distance (m) to the beacon ``id``, with its variance."""

    stamp_ns: int
    frame_id: str
    id: str
    range: float
    variance: float


@dataclass(frozen=True, slots=True)
class LandmarkObservationMsg:
    """roboloc_msgs/LandmarkObservation: range (m) and bearing (rad, counter-clockwise from the
    sensor's x axis) to the landmark ``id``, with their variances."""

    stamp_ns: int
    frame_id: str
    id: str
    range: float
    bearing: float
    range_variance: float
    bearing_variance: float


@dataclass(frozen=True, slots=True)
class WheelSpeedsMsg:
    """roboloc_msgs/WheelSpeeds: ground speeds (m/s) of the left and right wheels, variances."""

    stamp_ns: int
    frame_id: str
    left: float
    right: float
    left_variance: float
    right_variance: float


#: sensor_msgs/NavSatStatus: no fix (the fix fields are meaningless).
NAVSAT_STATUS_NO_FIX = -1
#: sensor_msgs/NavSatFix position_covariance_type: unknown, approximated, diagonal known, known.
NAVSAT_COVARIANCE_TYPES = (0, 1, 2, 3)


@dataclass(frozen=True, slots=True)
class NavSatFixMsg:
    """sensor_msgs/NavSatFix: a WGS 84 position (degrees, ellipsoidal altitude in metres).

    ``status`` is the NavSatStatus code (-1 no fix, 0 fix, 1 SBAS, 2 GBAS); the covariance
    (3, 3) is in the East-North-Up frame at the fix, in m^2; ``covariance_type`` is 0 unknown,
    1 approximated, 2 diagonal known, 3 known.
    """

    stamp_ns: int
    frame_id: str
    status: int
    latitude_deg: float
    longitude_deg: float
    altitude_m: float
    position_covariance: FloatArray
    covariance_type: int
    service: int = 1


SensorMsg = OdometryMsg | ImuMsg | PoseMsg | TwistMsg

#: The record of each ROS message type a sensor's topic may carry, by the type's ROS 2 name
#: (the names the sensor-kind table, :mod:`roboloc.config.sensor_kinds`, gives).
SENSOR_RECORD_TYPES: Mapping[str, type] = MappingProxyType(
    {
        "nav_msgs/msg/Odometry": OdometryMsg,
        "sensor_msgs/msg/Imu": ImuMsg,
        "sensor_msgs/msg/MagneticField": MagneticFieldMsg,
        "geometry_msgs/msg/PoseWithCovarianceStamped": PoseMsg,
        "geometry_msgs/msg/TwistWithCovarianceStamped": TwistMsg,
        "roboloc_msgs/msg/RangeObservation": RangeObservationMsg,
        "roboloc_msgs/msg/LandmarkObservation": LandmarkObservationMsg,
        "roboloc_msgs/msg/WheelSpeeds": WheelSpeedsMsg,
    }
)
