"""Rotations, rigid transforms and a small transform tree.

Conventions, spelled out in names:

* quaternions are ROS order ``q_xyzw`` unless a name says ``q_wxyz``;
* Euler angles are ROS/tf2 fixed-axis roll, pitch, yaw: ``R = Rz(yaw) @ Ry(pitch) @ Rx(roll)``;
* a :class:`Transform` named ``target_from_source`` maps coordinates given in ``source`` into
  ``target``: ``p_target = R @ p_source + t``.  In TF words it is the pose of ``source`` in
  ``target``, published with ``parent = target`` and ``child = source``.

Frame ids are normalised by :func:`normalize_frame_id`: ROS 1 bags often carry a leading ``/``
(``/gps``), which tf2 rejects; roboloc drops it everywhere.

A filter estimate becomes a pose in exactly one place, :func:`estimate_pose`: every output (TUM,
bags, ROS messages, TF, the navsat transform, summaries) reads position, orientation, twist and
their covariances through it, so it is the one function that knows the state layout.
"""

from __future__ import annotations

import bisect
import functools
import itertools
import math
from collections import deque
from collections.abc import Iterable
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from roboloc.core.state import Gaussian
from roboloc.errors import FrameError
from roboloc.peer import (
    PEER_ACCELERATION,
    PEER_ANGULAR_VELOCITY,
    PEER_LINEAR_VELOCITY,
    PEER_ORIENTATION,
    PEER_POSE,
    PEER_POSITION,
    PEER_TWIST,
    PEER_VARIABLES,
)

__all__ = [
    "EstimatedPose",
    "Transform",
    "TransformTree",
    "estimate_pose",
    "map_from_odom",
    "matrix_from_quaternion",
    "matrix_from_rpy",
    "normalize_frame_id",
    "parse_static_transform_args",
    "quaternion_from_matrix",
    "quaternion_from_rpy",
    "rpy_from_matrix",
    "rpy_from_quaternion",
    "world_from_base",
]

FloatArray = npt.NDArray[np.float64]


@functools.lru_cache(maxsize=1024)
def normalize_frame_id(frame_id: str) -> str:
    """``frame_id`` without leading slashes and surrounding blanks (``"/gps"`` -> ``"gps"``)."""
    return frame_id.strip().lstrip("/")


def matrix_from_rpy(roll: float, pitch: float, yaw: float) -> FloatArray:
    """Rotation matrix ``Rz(yaw) @ Ry(pitch) @ Rx(roll)`` (radians)."""
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


def rpy_from_matrix(R: FloatArray) -> tuple[float, float, float]:
    """Roll, pitch, yaw (radians) of a rotation matrix; pitch in [-pi/2, pi/2].

    At gimbal lock (pitch = +-pi/2) yaw is set to 0 and the whole rotation about z goes to roll.
    """
    sin_pitch = -float(R[2, 0])
    if sin_pitch >= 1.0 - 1e-12 or sin_pitch <= -1.0 + 1e-12:
        pitch = math.copysign(math.pi / 2.0, sin_pitch)
        roll = math.atan2(-float(R[1, 2]), float(R[1, 1]))
        return roll, pitch, 0.0
    pitch = math.asin(sin_pitch)
    roll = math.atan2(float(R[2, 1]), float(R[2, 2]))
    yaw = math.atan2(float(R[1, 0]), float(R[0, 0]))
    return roll, pitch, yaw


def matrix_from_quaternion(q_xyzw: npt.ArrayLike) -> FloatArray:
    """Rotation matrix of a quaternion in ROS order (x, y, z, w); it is normalised first.

    Raises:
        FrameError: if the quaternion is not finite or has zero length.
    """
    q = np.asarray(q_xyzw, dtype=np.float64)
    norm = float(np.linalg.norm(q))
    if not math.isfinite(norm) or norm < 1e-12:
        raise FrameError(f"The quaternion (x, y, z, w) = {tuple(q.tolist())} is not a rotation.")
    x, y, z, w = (q / norm).tolist()
    return np.array(
        [
            [1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - z * w), 2.0 * (x * z + y * w)],
            [2.0 * (x * y + z * w), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - x * w)],
            [2.0 * (x * z - y * w), 2.0 * (y * z + x * w), 1.0 - 2.0 * (x * x + y * y)],
        ]
    )


def quaternion_from_matrix(R: FloatArray) -> FloatArray:
    """Unit quaternion (x, y, z, w) with w >= 0 of a rotation matrix."""
    trace = float(R[0, 0] + R[1, 1] + R[2, 2])
    if trace > 0.0:
        s = 2.0 * math.sqrt(trace + 1.0)
        w = 0.25 * s
        x = (R[2, 1] - R[1, 2]) / s
        y = (R[0, 2] - R[2, 0]) / s
        z = (R[1, 0] - R[0, 1]) / s
    elif R[0, 0] > R[1, 1] and R[0, 0] > R[2, 2]:
        s = 2.0 * math.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2])
        w = (R[2, 1] - R[1, 2]) / s
        x = 0.25 * s
        y = (R[0, 1] + R[1, 0]) / s
        z = (R[0, 2] + R[2, 0]) / s
    elif R[1, 1] > R[2, 2]:
        s = 2.0 * math.sqrt(1.0 + R[1, 1] - R[0, 0] - R[2, 2])
        w = (R[0, 2] - R[2, 0]) / s
        x = (R[0, 1] + R[1, 0]) / s
        y = 0.25 * s
        z = (R[1, 2] + R[2, 1]) / s
    else:
        s = 2.0 * math.sqrt(1.0 + R[2, 2] - R[0, 0] - R[1, 1])
        w = (R[1, 0] - R[0, 1]) / s
        x = (R[0, 2] + R[2, 0]) / s
        y = (R[1, 2] + R[2, 1]) / s
        z = 0.25 * s
    q = np.array([x, y, z, w], dtype=np.float64)
    q /= np.linalg.norm(q)
    return -q if q[3] < 0.0 else q


def quaternion_from_rpy(roll: float, pitch: float, yaw: float) -> FloatArray:
    """Unit quaternion (x, y, z, w) of fixed-axis roll, pitch, yaw (radians)."""
    hr, hp, hy = 0.5 * roll, 0.5 * pitch, 0.5 * yaw
    cr, sr = math.cos(hr), math.sin(hr)
    cp, sp = math.cos(hp), math.sin(hp)
    cy, sy = math.cos(hy), math.sin(hy)
    return np.array(
        [
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
            cr * cp * cy + sr * sp * sy,
        ]
    )


def rpy_from_quaternion(q_xyzw: npt.ArrayLike) -> tuple[float, float, float]:
    """Roll, pitch, yaw (radians) of a quaternion in ROS order."""
    return rpy_from_matrix(matrix_from_quaternion(q_xyzw))


@dataclass(frozen=True)
class Transform:
    """A rigid transform ``target_from_source``: ``p_target = rotation @ p_source + t``."""

    rotation: FloatArray = field(default_factory=lambda: np.eye(3))
    translation: FloatArray = field(default_factory=lambda: np.zeros(3))

    @staticmethod
    def identity() -> Transform:
        return _IDENTITY

    @staticmethod
    def from_xyz_rpy(
        x: float, y: float, z: float, roll: float, pitch: float, yaw: float
    ) -> Transform:
        return Transform(matrix_from_rpy(roll, pitch, yaw), np.array([x, y, z], dtype=np.float64))

    @staticmethod
    def from_xyz_quaternion(xyz: npt.ArrayLike, q_xyzw: npt.ArrayLike) -> Transform:
        return Transform(matrix_from_quaternion(q_xyzw), np.asarray(xyz, dtype=np.float64).copy())

    def inverse(self) -> Transform:
        Rt = self.rotation.T
        return Transform(Rt, -(Rt @ self.translation))

    def __matmul__(self, other: Transform) -> Transform:
        """Compose: ``(a_from_b @ b_from_c)`` is ``a_from_c``."""
        return Transform(
            self.rotation @ other.rotation, self.rotation @ other.translation + self.translation
        )

    def apply(self, p: npt.ArrayLike) -> FloatArray:
        return np.asarray(self.rotation @ np.asarray(p, dtype=np.float64) + self.translation)

    @property
    def q_xyzw(self) -> FloatArray:
        return quaternion_from_matrix(self.rotation)

    @property
    def rpy(self) -> tuple[float, float, float]:
        return rpy_from_matrix(self.rotation)

    def is_identity(self, tol: float = 1e-12) -> bool:
        return bool(
            np.allclose(self.rotation, np.eye(3), atol=tol, rtol=0.0)
            and np.allclose(self.translation, 0.0, atol=tol, rtol=0.0)
        )


_IDENTITY = Transform(np.eye(3), np.zeros(3))
_IDENTITY.rotation.setflags(write=False)
_IDENTITY.translation.setflags(write=False)


@dataclass(frozen=True)
class EstimatedPose:
    """A filter estimate read as a pose, a twist and an acceleration, with covariance blocks.

    ``position`` (metres) and ``rpy`` (roll, pitch, yaw in radians) are the pose of base_link in
    the world frame; ``linear_velocity`` (m/s), ``angular_velocity`` (rad/s) and
    ``linear_acceleration`` (m/s^2) are in base_link.  ``pose_covariance`` (6, 6) is over
    x, y, z, roll, pitch, yaw, ``twist_covariance`` (6, 6) over the six velocities and
    ``acceleration_covariance`` (3, 3) over ax, ay, az.  The arrays are the caller's own copies.
    """

    stamp: float
    position: FloatArray
    rpy: tuple[float, float, float]
    linear_velocity: FloatArray
    angular_velocity: FloatArray
    linear_acceleration: FloatArray
    pose_covariance: FloatArray
    twist_covariance: FloatArray
    acceleration_covariance: FloatArray

    @property
    def rotation(self) -> FloatArray:
        """The 3x3 rotation ``world_from_base``."""
        return matrix_from_rpy(*self.rpy)

    @property
    def q_xyzw(self) -> FloatArray:
        """The orientation as a unit quaternion in ROS order (x, y, z, w)."""
        return quaternion_from_rpy(*self.rpy)

    @property
    def world_from_base(self) -> Transform:
        """The pose as the transform ``world_from_base`` (world_frame -> base_link)."""
        return Transform(self.rotation, self.position.copy())


#: The variables an :class:`EstimatedPose` is read from (the peer's 15, in its order).
_POSE_VARIABLES = PEER_VARIABLES


def estimate_pose(estimate: Gaussian) -> EstimatedPose:
    """The pose, twist and acceleration of a filter estimate (see :class:`EstimatedPose`).

    This is the one function that reads the state layout for a pose: the estimate's
    :class:`~roboloc.core.layout.StateLayout` says where each variable is; one it lacks (z, roll
    and pitch of a planar state, say) reads as 0 with zero variance, bias states are ignored.
    """
    x, P = estimate.select(_POSE_VARIABLES)
    roll, pitch, yaw = (float(v) for v in x[PEER_ORIENTATION])
    return EstimatedPose(
        stamp=estimate.stamp,
        position=np.array(x[PEER_POSITION], dtype=np.float64),
        rpy=(roll, pitch, yaw),
        linear_velocity=np.array(x[PEER_LINEAR_VELOCITY], dtype=np.float64),
        angular_velocity=np.array(x[PEER_ANGULAR_VELOCITY], dtype=np.float64),
        linear_acceleration=np.array(x[PEER_ACCELERATION], dtype=np.float64),
        pose_covariance=np.array(P[PEER_POSE, PEER_POSE], dtype=np.float64),
        twist_covariance=np.array(P[PEER_TWIST, PEER_TWIST], dtype=np.float64),
        acceleration_covariance=np.array(P[PEER_ACCELERATION, PEER_ACCELERATION], dtype=np.float64),
    )


def world_from_base(estimate: Gaussian) -> Transform:
    """The estimated pose as the transform ``world_from_base`` (world_frame -> base_link)."""
    return estimate_pose(estimate).world_from_base


def map_from_odom(estimate: Gaussian, odom_from_base: Transform) -> Transform:
    """REP-105's map->odom: ``map_from_base @ base_from_odom`` for a filter in the map frame.

    Args:
        estimate: the filter's estimate, its pose in the map frame.
        odom_from_base: the odom->base_link transform at the estimate's time (from the
            odometry source, e.g. another filter with world_frame = odom).
    """
    return world_from_base(estimate) @ odom_from_base.inverse()


def parse_static_transform_args(text: str) -> tuple[str, str, Transform]:
    """Parse static_transform_publisher arguments into ``(parent, child, parent_from_child)``.

    Accepts ``"x y z yaw pitch roll parent child"`` (note: yaw first, as ROS's tool takes it) or
    ``"x y z qx qy qz qw parent child"``; a trailing period in milliseconds (tf v1) is ignored.

    Raises:
        FrameError: naming the text when it has neither form or a number is invalid.
    """
    parts = text.split()
    if len(parts) in (9, 10) and _all_numbers(parts[:7]) and not _is_number(parts[7]):
        values = [float(v) for v in parts[:7]]
        parent, child = parts[7], parts[8]
        transform = Transform.from_xyz_quaternion(values[:3], values[3:7])
    elif len(parts) in (8, 9) and _all_numbers(parts[:6]):
        x, y, z, yaw, pitch, roll = (float(v) for v in parts[:6])
        parent, child = parts[6], parts[7]
        transform = Transform.from_xyz_rpy(x, y, z, roll, pitch, yaw)
    else:
        raise FrameError(
            "A static transform must be 'x y z yaw pitch roll parent child' or "
            f"'x y z qx qy qz qw parent child'. Got {text!r}."
        )
    for value in np.concatenate([transform.rotation.ravel(), transform.translation]):
        if not math.isfinite(float(value)):
            raise FrameError(f"The static transform {text!r} has a value that is not finite.")
    parent, child = normalize_frame_id(parent), normalize_frame_id(child)
    if not parent or not child or parent == child:
        raise FrameError(f"The static transform {text!r} needs two different, non-empty frame ids.")
    return parent, child, transform


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def _all_numbers(parts: Iterable[str]) -> bool:
    return all(_is_number(p) for p in parts)


class TransformTree:
    """Static and time-stamped transforms between named frames, looked up along any chain.

    Edges are stored as ``parent_from_child``.  Static edges hold for all time; dynamic edges
    (from a log's ``/tf``) are kept as time series and interpolated (linearly in translation, by
    the nearer sample in rotation), and held constant up to ``max_extrapolation`` seconds beyond
    their first and last sample.
    """

    def __init__(self, *, max_extrapolation: float = 0.5) -> None:
        self._static: dict[tuple[str, str], Transform] = {}
        self._dynamic: dict[tuple[str, str], tuple[list[float], list[Transform]]] = {}
        self._neighbours: dict[str, set[str]] = {}
        self._cache: dict[tuple[str, str], list[tuple[str, str, bool]] | None] = {}
        self._static_results: dict[tuple[str, str], Transform] = {}
        self.max_extrapolation = max_extrapolation

    def frames(self) -> set[str]:
        return set(self._neighbours)

    def _link(self, parent: str, child: str) -> None:
        self._neighbours.setdefault(parent, set()).add(child)
        self._neighbours.setdefault(child, set()).add(parent)
        self._cache.clear()
        self._static_results.clear()

    def add_static(self, parent: str, child: str, parent_from_child: Transform) -> None:
        parent, child = normalize_frame_id(parent), normalize_frame_id(child)
        if parent == child:
            raise FrameError(f"A transform from frame {parent!r} to itself is not allowed.")
        if (child, parent) in self._static:
            # the same edge given the other way round replaces the old one
            del self._static[(child, parent)]
        self._static[(parent, child)] = parent_from_child
        self._link(parent, child)

    def add_dynamic(
        self, parent: str, child: str, stamp: float, parent_from_child: Transform
    ) -> None:
        parent, child = normalize_frame_id(parent), normalize_frame_id(child)
        if parent == child:
            raise FrameError(f"A transform from frame {parent!r} to itself is not allowed.")
        if (parent, child) in self._static:
            return
        times, values = self._dynamic.setdefault((parent, child), ([], []))
        if times and stamp < times[-1]:
            index = bisect.bisect_right(times, stamp)
            times.insert(index, stamp)
            values.insert(index, parent_from_child)
        else:
            times.append(stamp)
            values.append(parent_from_child)
        self._link(parent, child)

    def forget_before(self, stamp: float) -> None:
        """Drop the dynamic samples older than ``stamp``, keeping each edge's latest one.

        A live node calls it with its history length (tf2's cache time), so that a tree fed by
        ``/tf`` for hours stays small.
        """
        for times, values in self._dynamic.values():
            keep = min(bisect.bisect_left(times, stamp), len(times) - 1)
            if keep > 0:
                del times[:keep]
                del values[:keep]

    def _path(self, target: str, source: str) -> list[tuple[str, str, bool]] | None:
        """Edges from ``target`` down to ``source``: (parent, child, forward)."""
        key = (target, source)
        if key in self._cache:
            return self._cache[key]
        previous: dict[str, str] = {target: target}
        queue = deque([target])
        while queue:
            frame = queue.popleft()
            if frame == source:
                break
            for nxt in self._neighbours.get(frame, ()):
                if nxt not in previous:
                    previous[nxt] = frame
                    queue.append(nxt)
        if source not in previous:
            self._cache[key] = None
            return None
        chain: list[str] = [source]
        while chain[-1] != target:
            chain.append(previous[chain[-1]])
        chain.reverse()  # target ... source
        edges: list[tuple[str, str, bool]] = []
        for a, b in itertools.pairwise(chain):
            if (a, b) in self._static or (a, b) in self._dynamic:
                edges.append((a, b, True))
            else:
                edges.append((b, a, False))
        self._cache[key] = edges
        return edges

    def _edge(self, parent: str, child: str, stamp: float) -> Transform:
        static = self._static.get((parent, child))
        if static is not None:
            return static
        times, values = self._dynamic[(parent, child)]
        index = bisect.bisect_left(times, stamp)
        if index == 0:
            if times[0] - stamp > self.max_extrapolation:
                raise FrameError(
                    f"The transform {parent} -> {child} is not known at t = {stamp:.3f} s "
                    f"(its first sample is at {times[0]:.3f} s)."
                )
            return values[0]
        if index == len(times):
            if stamp - times[-1] > self.max_extrapolation:
                raise FrameError(
                    f"The transform {parent} -> {child} is not known at t = {stamp:.3f} s "
                    f"(its last sample is at {times[-1]:.3f} s)."
                )
            return values[-1]
        t0, t1 = times[index - 1], times[index]
        a, b = values[index - 1], values[index]
        w = 0.0 if t1 <= t0 else (stamp - t0) / (t1 - t0)
        rotation = a.rotation if w < 0.5 else b.rotation
        return Transform(rotation, (1.0 - w) * a.translation + w * b.translation)

    def can_transform(self, target: str, source: str) -> bool:
        target, source = normalize_frame_id(target), normalize_frame_id(source)
        return target == source or self._path(target, source) is not None

    def lookup(self, target: str, source: str, stamp: float = 0.0) -> Transform:
        """Return ``target_from_source`` at time ``stamp`` (seconds).

        Raises:
            FrameError: naming both frames when no chain of transforms connects them.
        """
        target, source = normalize_frame_id(target), normalize_frame_id(source)
        if target == source:
            return _IDENTITY
        cached = self._static_results.get((target, source))
        if cached is not None:
            return cached
        edges = self._path(target, source)
        if edges is None:
            known = ", ".join(sorted(self._neighbours)) or "none"
            raise FrameError(
                f"No transform from frame {source!r} to frame {target!r} (known frames: {known})."
            )
        result = _IDENTITY
        for parent, child, forward in edges:
            edge = self._edge(parent, child, stamp)
            result = result @ (edge if forward else edge.inverse())
        if all((p, c) in self._static for p, c, _ in edges):
            self._static_results[(target, source)] = result
        return result
