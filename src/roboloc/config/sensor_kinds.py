"""The sensor kinds roboloc reads: one table, read by every layer that handles a sensor.

Each :class:`SensorKindSpec` says, in names and strings only, what a kind is: the prefix of its
parameters (``odom`` for ``odom0``, ``odom0_config``, ...), the suffixes it accepts, the ROS
message type its topic carries (ROS 2 spelling, ``nav_msgs/msg/Odometry``), whether it is fused
through a measurement model, and which of its rejection thresholds gates which part.  The
parser (:mod:`roboloc.config._parse`) reads keys and settings from it; the sensor pipeline,
the localizer, the live warm-up and the ROS 1 node map the message type to their own record
and message classes through their existing converters (see docs/architecture.md, "A sensor
kind").
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from types import MappingProxyType

from roboloc.errors import ConfigError

__all__ = [
    "ADAPTIVE_NOISE_SUFFIXES",
    "COVARIANCE_SCALE_SUFFIX",
    "IMU_BIAS_SUFFIXES",
    "IMU_GRAVITY_SUFFIXES",
    "MAGNETOMETER_SUFFIXES",
    "MODEL_SENSOR_KINDS",
    "SENSOR_KINDS",
    "SENSOR_SUFFIXES",
    "SENSOR_TABLE",
    "SPEED_SCALE_SUFFIXES",
    "YAW_RATE_BIAS_SUFFIXES",
    "SensorKindSpec",
]


@dataclass(frozen=True, kw_only=True)
class SensorKindSpec:
    """One sensor kind of the table.

    The three ``*_threshold`` fields name the suffix whose value becomes the
    :class:`~roboloc.config.SensorConfig` field of that name (``pose_rejection_threshold``,
    ``twist_rejection_threshold``, ``linear_acceleration_rejection_threshold``); ``None``
    leaves the field at infinity (no gate).  A model sensor is gated by the one it has.
    """

    #: the parameter prefix: ``odom`` for the sensors ``odom0``, ``odom1``, ...
    kind: str
    #: the ROS message type of its topic, ROS 2 spelling (``nav_msgs/msg/Odometry``)
    message_type: str
    #: every suffix ``<kind><N>_<suffix>`` the kind accepts
    suffixes: frozenset[str]
    #: True for roboloc's sensors fused through a :mod:`roboloc.core.models` model
    model: bool = False
    #: suffixes a sensor of this kind must give
    required: frozenset[str] = frozenset()
    pose_threshold: str | None = None
    twist_threshold: str | None = None
    acceleration_threshold: str | None = None

    def __post_init__(self) -> None:
        named = {self.pose_threshold, self.twist_threshold, self.acceleration_threshold}
        for suffix in (named - {None}) | self.required:
            if suffix not in self.suffixes:
                raise ConfigError(
                    f"The sensor kind {self.kind!r} names the suffix {suffix!r}, which is not "
                    f"among its suffixes."
                )


YAW_RATE_BIAS_SUFFIXES = (
    "estimate_yaw_rate_bias",
    "yaw_rate_bias",
    "yaw_rate_bias_variance",
    "yaw_rate_bias_noise",
)
"""roboloc's suffixes (not the peer's) of odom and twist sensors for a yaw-rate bias state."""

SPEED_SCALE_SUFFIXES = ("estimate_scale", "scale", "scale_variance", "scale_noise")
"""roboloc's suffixes of odom and twist sensors for a scale error state of their speeds (a wrong
wheel radius)."""

IMU_BIAS_SUFFIXES: tuple[str, ...] = tuple(
    f"{block}{suffix}"
    for block in ("gyro_bias", "accel_bias")
    for suffix in ("", "_initial", "_initial_variance", "_noise")
)
"""roboloc's suffixes of an IMU for its gyro and accelerometer bias blocks (three states each)."""

IMU_GRAVITY_SUFFIXES = (
    "gravity",
    "gravity_variance",
    "gravity_norm_tolerance",
    "gravity_time_constant",
)
"""roboloc's suffixes of an IMU whose accelerometer is fused as the direction of gravity."""

#: roboloc's suffixes (not the peer's) of a sensor whose measurement noise is scaled from its
#: innovations (docs/adaptive.md).
ADAPTIVE_NOISE_SUFFIXES = frozenset(
    {"adaptive_noise", "adaptive_noise_window", "adaptive_noise_bounds", "adaptive_noise_estimator"}
)
#: Suffixes every kind accepts (the subscriber's settings, live only, and the adaptive noise).
_SUBSCRIBER = frozenset({"queue_size", "nodelay"}) | ADAPTIVE_NOISE_SUFFIXES
#: roboloc's suffix (not the peer's) of the peer's four kinds: a constant factor on the
#: covariance the sensor's messages report (docs/config.md).
COVARIANCE_SCALE_SUFFIX = "covariance_scale"
#: Suffixes of the peer's pose-measuring kinds.
_POSE_MODES = frozenset({"config", "differential", "relative"})
#: Suffixes of the model sensors that see a mapped landmark or beacon.
_MAPPED = frozenset({"map", "rejection_threshold", "robust_threshold", "lever_arm"})

#: Suffixes of a sensor measuring a range with an offset, constant or estimated (range and
#: landmark sensors).
_RANGE_OFFSET = frozenset({"bias", "estimate_bias", "bias_variance", "bias_noise"})

#: Suffixes of a magnetometer (docs/config.md, "Magnetometers").
MAGNETOMETER_SUFFIXES = frozenset(
    {
        "magnetic_declination_radians",
        "heading_variance",
        "norm_tolerance",
        "dip_tolerance",
        "reference_time_constant",
        "disturbance_timeout",
    }
)

_SPECS = (
    SensorKindSpec(
        kind="odom",
        message_type="nav_msgs/msg/Odometry",
        suffixes=_SUBSCRIBER
        | _POSE_MODES
        | {"pose_rejection_threshold", "twist_rejection_threshold", "pose_use_child_frame"}
        | {COVARIANCE_SCALE_SUFFIX}
        | set(YAW_RATE_BIAS_SUFFIXES)
        | set(SPEED_SCALE_SUFFIXES),
        pose_threshold="pose_rejection_threshold",
        twist_threshold="twist_rejection_threshold",
    ),
    SensorKindSpec(
        kind="imu",
        message_type="sensor_msgs/msg/Imu",
        suffixes=_SUBSCRIBER
        | _POSE_MODES
        | {
            "pose_rejection_threshold",
            "twist_rejection_threshold",
            "linear_acceleration_rejection_threshold",
            "remove_gravitational_acceleration",
            COVARIANCE_SCALE_SUFFIX,
            *IMU_BIAS_SUFFIXES,
            *IMU_GRAVITY_SUFFIXES,
        },
        pose_threshold="pose_rejection_threshold",
        twist_threshold="twist_rejection_threshold",
        acceleration_threshold="linear_acceleration_rejection_threshold",
    ),
    SensorKindSpec(
        kind="pose",
        message_type="geometry_msgs/msg/PoseWithCovarianceStamped",
        suffixes=_SUBSCRIBER
        | _POSE_MODES
        | {"rejection_threshold", "pose_use_child_frame", COVARIANCE_SCALE_SUFFIX},
        pose_threshold="rejection_threshold",
    ),
    SensorKindSpec(
        kind="twist",
        message_type="geometry_msgs/msg/TwistWithCovarianceStamped",
        suffixes=_SUBSCRIBER
        | {"config", "rejection_threshold", COVARIANCE_SCALE_SUFFIX}
        | set(YAW_RATE_BIAS_SUFFIXES)
        | set(SPEED_SCALE_SUFFIXES),
        twist_threshold="rejection_threshold",
    ),
    SensorKindSpec(
        kind="range",
        message_type="roboloc_msgs/msg/RangeObservation",
        suffixes=_SUBSCRIBER
        | _MAPPED
        | _RANGE_OFFSET
        | {
            "bias_per_beacon",
            "estimate_scale",
            "scale",
            "scale_variance",
            "scale_noise",
            "planar",
        },
        model=True,
        required=frozenset({"map"}),
        pose_threshold="rejection_threshold",
    ),
    SensorKindSpec(
        kind="landmark",
        message_type="roboloc_msgs/msg/LandmarkObservation",
        suffixes=_SUBSCRIBER | _MAPPED | _RANGE_OFFSET,
        model=True,
        required=frozenset({"map"}),
        pose_threshold="rejection_threshold",
    ),
    SensorKindSpec(
        kind="wheels",
        message_type="roboloc_msgs/msg/WheelSpeeds",
        suffixes=_SUBSCRIBER | {"track", "rejection_threshold", "robust_threshold"},
        model=True,
        required=frozenset({"track"}),
        twist_threshold="rejection_threshold",
    ),
    SensorKindSpec(
        kind="mag",
        message_type="sensor_msgs/msg/MagneticField",
        suffixes=_SUBSCRIBER | MAGNETOMETER_SUFFIXES | {"rejection_threshold"},
        model=True,
        pose_threshold="rejection_threshold",
    ),
)

SENSOR_TABLE: Mapping[str, SensorKindSpec] = MappingProxyType({s.kind: s for s in _SPECS})
"""Every sensor kind by its name, in the order :attr:`FilterConfig.sensors` lists them."""

SENSOR_KINDS: tuple[str, ...] = tuple(SENSOR_TABLE)
"""The kinds' names in table order."""

MODEL_SENSOR_KINDS: frozenset[str] = frozenset(s.kind for s in _SPECS if s.model)
"""roboloc's extensions (the peer has none of them): sensors fused through a measurement model
of :mod:`roboloc.core.models` -- ranges to beacons, range and bearing to landmarks, wheel speeds,
the heading of a magnetometer.
"""

SENSOR_SUFFIXES: Mapping[str, frozenset[str]] = MappingProxyType(
    {s.kind: s.suffixes for s in _SPECS}
)
"""For each sensor kind, the suffixes ``<kind><N>_<suffix>`` it accepts."""
