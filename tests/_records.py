"""Test helpers: message records, update vectors, configurations, and driving a Localizer.

The tests of the sensor pipeline, of bad input and of the log formats share these builders so
that every test states only what it varies.  Stamps are integer nanoseconds, as in the records.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence

import numpy as np
import numpy.typing as npt

from roboloc.config import FilterConfig, parse_filter_params
from roboloc.core.state import STATE_NAMES, Gaussian
from roboloc.frames import quaternion_from_rpy
from roboloc.localize.runner import Localizer
from roboloc.sensing.messages import (
    ImuMsg,
    OdometryMsg,
    PoseMsg,
    PoseWithCovariance,
    TwistMsg,
    TwistWithCovariance,
)

__all__ = [
    "NS_PER_S",
    "T0_NS",
    "Item",
    "config",
    "drive",
    "imu_msg",
    "odom_msg",
    "pose_msg",
    "stamps",
    "twist_msg",
    "update_vector",
]

FloatArray = npt.NDArray[np.float64]
Item = tuple[str, object]
"""One message of a stream: ``(topic, record)``."""

NS_PER_S = 1_000_000_000
#: A plausible ROS time (1000 s) for the first message of a stream.
T0_NS = 1_000 * NS_PER_S


def update_vector(*names: str) -> list[bool]:
    """A 15-bool ``_config`` vector fusing the named state variables (``"x"``, ``"vyaw"``...)."""
    unknown = set(names) - set(STATE_NAMES)
    if unknown:
        raise ValueError(f"unknown state variables {sorted(unknown)}")
    return [name in names for name in STATE_NAMES]


def config(params: Mapping[str, object]) -> FilterConfig:
    """A validated configuration from robot_localization parameters."""
    return parse_filter_params(dict(params), source="test")


def _matrix(value: float | npt.ArrayLike, n: int) -> FloatArray:
    """``value`` times the identity when it is a number, else the given (n, n) matrix."""
    if isinstance(value, int | float):
        return np.eye(n) * float(value)
    out = np.array(value, dtype=np.float64)
    if out.shape != (n, n):
        raise ValueError(f"expected a ({n}, {n}) covariance, got {out.shape}")
    return out


def _vec(values: npt.ArrayLike, n: int) -> FloatArray:
    out = np.array(values, dtype=np.float64)
    if out.shape != (n,):
        raise ValueError(f"expected {n} values, got shape {out.shape}")
    return out


def pose_msg(
    stamp_ns: int,
    position: npt.ArrayLike = (0.0, 0.0, 0.0),
    *,
    rpy: tuple[float, float, float] = (0.0, 0.0, 0.0),
    q_xyzw: npt.ArrayLike | None = None,
    covariance: float | npt.ArrayLike = 2.0,
    frame_id: str = "odom",
) -> PoseMsg:
    """A PoseWithCovarianceStamped; orientation from ``rpy`` unless ``q_xyzw`` is given."""
    q = quaternion_from_rpy(*rpy) if q_xyzw is None else _vec(q_xyzw, 4)
    pose = PoseWithCovariance(_vec(position, 3), q, _matrix(covariance, 6))
    return PoseMsg(stamp_ns, frame_id, pose)


def twist_msg(
    stamp_ns: int,
    linear: npt.ArrayLike = (0.0, 0.0, 0.0),
    angular: npt.ArrayLike = (0.0, 0.0, 0.0),
    *,
    covariance: float | npt.ArrayLike = 0.1,
    frame_id: str = "base_link",
) -> TwistMsg:
    """A TwistWithCovarianceStamped."""
    twist = TwistWithCovariance(_vec(linear, 3), _vec(angular, 3), _matrix(covariance, 6))
    return TwistMsg(stamp_ns, frame_id, twist)


def odom_msg(
    stamp_ns: int,
    position: npt.ArrayLike = (0.0, 0.0, 0.0),
    *,
    rpy: tuple[float, float, float] = (0.0, 0.0, 0.0),
    linear: npt.ArrayLike = (0.0, 0.0, 0.0),
    angular: npt.ArrayLike = (0.0, 0.0, 0.0),
    pose_covariance: float | npt.ArrayLike = 0.5,
    twist_covariance: float | npt.ArrayLike = 0.1,
    frame_id: str = "odom",
    child_frame_id: str = "base_link",
) -> OdometryMsg:
    """A nav_msgs/Odometry: pose in ``frame_id``, twist in ``child_frame_id``."""
    pose = PoseWithCovariance(
        _vec(position, 3), quaternion_from_rpy(*rpy), _matrix(pose_covariance, 6)
    )
    twist = TwistWithCovariance(_vec(linear, 3), _vec(angular, 3), _matrix(twist_covariance, 6))
    return OdometryMsg(stamp_ns, frame_id, child_frame_id, pose, twist)


def imu_msg(
    stamp_ns: int,
    *,
    q_xyzw: npt.ArrayLike = (0.0, 0.0, 0.0, 1.0),
    angular_velocity: npt.ArrayLike = (0.0, 0.0, 0.0),
    linear_acceleration: npt.ArrayLike = (0.0, 0.0, 0.0),
    orientation_covariance: float | npt.ArrayLike = 0.01,
    angular_velocity_covariance: float | npt.ArrayLike = 0.02,
    linear_acceleration_covariance: float | npt.ArrayLike = 0.03,
    frame_id: str = "base_link",
) -> ImuMsg:
    """A sensor_msgs/Imu; a covariance with -1 first means that part is not provided."""
    return ImuMsg(
        stamp_ns,
        frame_id,
        _vec(q_xyzw, 4),
        _matrix(orientation_covariance, 3),
        _vec(angular_velocity, 3),
        _matrix(angular_velocity_covariance, 3),
        _vec(linear_acceleration, 3),
        _matrix(linear_acceleration_covariance, 3),
    )


def drive(localizer: Localizer, stream: Iterable[Item]) -> Gaussian | None:
    """Feed a stream to a Localizer with the clock logic of :func:`roboloc.localize.runner.run_log`.

    The clock is the newest message stamp seen; the loop ticks at ``frequency`` Hz of that
    clock starting at the first stamp, every tick due before a message is handled; the queue
    is drained at the end.  Returns the final estimate.
    """
    period = 1.0 / localizer.config.frequency
    clock = -np.inf
    next_tick: float | None = None
    for topic, record in stream:
        stamp_ns = getattr(record, "stamp_ns", 0)
        stamp = stamp_ns * 1e-9
        if stamp_ns > 0 and stamp > clock:
            clock = stamp
            if next_tick is None:
                next_tick = stamp
            while next_tick <= clock:
                localizer.tick(next_tick)
                next_tick += period
        localizer.handle(topic, record)
    return localizer.finish()


def stamps(n: int, *, rate_hz: float = 50.0, start_ns: int = T0_NS) -> Sequence[int]:
    """``n`` stamps (ns) at ``rate_hz`` from ``start_ns``."""
    step = round(NS_PER_S / rate_hz)
    return [start_ns + k * step for k in range(n)]
