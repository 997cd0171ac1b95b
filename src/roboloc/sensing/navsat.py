"""The navsat transform: GPS fixes into pose measurements in a filter's world frame, and back.

This is robot_localization's ``navsat_transform_node`` as a plain class, driven by records
(offline by :mod:`roboloc.localize.chain`, live by a node): feed it the filter's estimate
(:meth:`NavSatTransform.add_odometry`), IMU messages (:meth:`~NavSatTransform.add_imu`) and fixes
(:meth:`~NavSatTransform.add_fix`, which returns the ``odometry/gps`` message for the filter).

How a fix becomes a measurement:

1. The fix is checked: a NO_FIX status, a NaN or out-of-range position, a bad covariance, an
   unknown (all-zero) covariance and a timestamp that is zero, repeated or goes back are dropped
   and counted with their reason.
2. It is projected into a Cartesian grid: the UTM/UPS zone of the datum (kept for every later fix,
   so a track crossing a zone boundary stays continuous; ``utm_zone`` forces one), or with
   ``use_local_cartesian`` an East-North-Up plane around the datum.
3. The grid is placed in the world frame by ``world_from_cartesian``, a rotation about the
   vertical and a translation, fixed once from the datum and a heading (below).
4. The antenna's lever arm (the translation of base_link -> the fix's frame; the antenna's own
   rotation is meaningless and ignored) is removed using the robot's current orientation.
5. The fix covariance (ENU at the fix) is rotated into the grid (by the meridian convergence) and
   into the world frame.

The heading of the datum, i.e. the rotation between grid and world, comes from one of:

* ``imu`` (the peer's default): the IMU's yaw in base_link + ``magnetic_declination_radians`` +
  ``yaw_offset``, plus the meridian convergence on a UTM grid;
* ``odometry`` (``use_odometry_yaw``): the filter's own yaw (it must be world-referenced) + the
  same corrections;
* ``datum`` (``wait_for_datum`` with ``datum: [lat, lon, yaw]``): the robot stood at the world
  origin facing ``yaw`` (+ the same corrections, as the peer adds them);
* ``gps_course`` (roboloc; ``use_gps_course``): no absolute heading sensor at all.  Once the GPS
  antenna has moved ``gps_course_min_distance`` metres, the fixes so far and the antenna positions
  the filter's dead reckoning gives at the same times are aligned by a least-squares rotation and
  translation (2D Procrustes).  A robot without a magnetometer, or with a bad one, can use GPS.

Differences from the peer, on purpose: frame ids are normalised (the peer's tf2 lookup of a ROS 1
``/gps`` frame fails); an antenna frame that cannot be looked up is assumed at the origin *and
counted*; an unknown covariance is dropped instead of fused as zero; the fix covariance is rotated
by the convergence as well; the robot's pose at a fix is the filter's estimate at the fix's stamp
(interpolated), not the latest one received, and with a :class:`FixHold` a fix that makes the
transform waits for it (see :class:`NavSatTransform`); the fix that completes a GPS-course fit
is used for the heading only.
"""

from __future__ import annotations

import math
from collections import Counter, deque
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from roboloc.config import Datum, NavSatConfig
from roboloc.core.state import Gaussian, wrap_angle
from roboloc.diagnostics import Diagnostics
from roboloc.errors import DataError, FrameError
from roboloc.frames import (
    EstimatedPose,
    Transform,
    TransformTree,
    estimate_pose,
    matrix_from_quaternion,
    matrix_from_rpy,
    normalize_frame_id,
    rpy_from_matrix,
)
from roboloc.geo import CartesianGrid
from roboloc.peer import (
    PEER_ANGULAR_VELOCITY,
    PEER_LINEAR_VELOCITY,
    PEER_ORIENTATION,
    PEER_POSE,
    PEER_POSITION,
    PEER_SIZE,
    PEER_TWIST,
)
from roboloc.sensing._checks import NANOSEC_REASON, NANOSEC_TEXT
from roboloc.sensing.messages import (
    NANOSEC_OUT_OF_RANGE,
    NAVSAT_STATUS_NO_FIX,
    ImuMsg,
    NavSatFixMsg,
    OdometryMsg,
    PoseWithCovariance,
    TransformMsg,
    TwistWithCovariance,
    add_transforms_to_tree,
)
from roboloc.sensing.odometry_history import FixHold, OdometryHistory

__all__ = [
    "COURSE_FIX_USED",
    "CourseOffsets",
    "FixHold",
    "GeoTransform",
    "NavSatTransform",
    "course_yaw_offsets",
    "estimate_from_odometry",
    "rotation_z",
]

FloatArray = npt.NDArray[np.float64]

_STATUS_GBAS_FIX = 2
#: the reason the fix that completes the GPS-course fit is counted under (not converted)
COURSE_FIX_USED = "used for the GPS course heading"
_COVARIANCE_KNOWN = 3


def rotation_z(angle_rad: float) -> FloatArray:
    """The 3x3 rotation by ``angle_rad`` about the z axis."""
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


@dataclass(frozen=True)
class GeoTransform:
    """How the grid sits in the world frame, and how it was found.

    ``world_from_cartesian`` maps grid coordinates into the world frame; ``yaw_rad`` is its
    rotation about z.  ``imu_yaw_offset_rad`` (gps_course only, when an IMU orientation was
    seen) is the ``yaw_offset`` the IMU heading would have needed to give the same rotation.
    ``zone`` and ``northern`` name the UTM/UPS grid (``zone`` is None for a local ENU plane).
    """

    source: str
    stamp: float
    world_from_cartesian: Transform
    yaw_rad: float
    datum_lat_deg: float
    datum_lon_deg: float
    datum_altitude_m: float
    grid: str
    zone: int | None = None
    northern: bool = True
    fixes_used: int = 1
    imu_yaw_offset_rad: float | None = None
    fit_rms_m: float | None = None


@dataclass
class NavSatStats:
    """What happened to the fixes, besides the per-topic tallies of the diagnostics."""

    fixes: int = 0
    converted: int = 0
    jumps_rejected: int = 0
    lever_arm_assumed_zero: int = 0
    filtered_published: int = 0
    waiting: Counter[str] = field(default_factory=Counter)
    #: fixes held for an estimate at or after their stamp, before the transform was known
    held: int = 0
    #: held fixes given up on (past the hold's bound): converted with the latest estimate
    hold_expired: int = 0
    #: fixes paired, before the transform was known, with an estimate after their stamp
    #: because the estimates kept began after it (the filter's first ones were not received)
    before_first_estimate: int = 0


class NavSatTransform:
    """robot_localization's navsat transform over records (see the module documentation).

    Args:
        config: the validated navsat parameters.
        world_frame, base_link_frame: the frames of the filter it feeds.
        tree: static transforms (base_link -> antenna, base_link -> IMU).
        diagnostics: where drops are counted (by the gps and imu topics).
        hold: with it (the offline chain and the live nodes), a fix that needs the robot's
            pose to make the transform and is newer than the latest estimate is held until an
            estimate at or after its stamp arrives (bounded by ``hold``); its measurement, if
            any, then comes from :meth:`take_released`.  Without it a fix newer than every
            estimate is paired with the latest at once, the peer's way.

    The pose of a fix is the filter's estimate *at the fix's stamp*: interpolated between the
    two estimates around it (:class:`~roboloc.sensing.odometry_history.OdometryHistory`), the
    latest one for a fix newer than all.  The peer takes the latest estimate whatever its time,
    which live pairs a fix with a state one network hop and timer tick older than offline.
    """

    def __init__(
        self,
        config: NavSatConfig,
        *,
        world_frame: str,
        base_link_frame: str,
        tree: TransformTree | None = None,
        diagnostics: Diagnostics | None = None,
        hold: FixHold | None = None,
    ) -> None:
        self.config = config
        self.hold = hold
        self.world_frame = normalize_frame_id(world_frame)
        self.base_link_frame = normalize_frame_id(base_link_frame)
        self.tree = tree if tree is not None else TransformTree()
        self.diagnostics = diagnostics if diagnostics is not None else Diagnostics()
        self.stats = NavSatStats()
        self.gps_topic = config.gps_topic
        self.imu_topic = config.imu_topic
        self.transform: GeoTransform | None = None
        self.grid: CartesianGrid | None = None
        self.gps_frame = "gps"
        self._first_stamp: float | None = None
        self._last_fix_ns: int | None = None
        self._odometry: Gaussian | None = None
        self._odometry_new = False
        span = 10.0 if hold is None else max(10.0, 2.0 * hold.max_s)
        self._history = OdometryHistory(span)
        self._held: deque[NavSatFixMsg] = deque()
        self._released: list[OdometryMsg] = []
        self._newest_stamp = -math.inf
        self._imu_world_from_base: FloatArray | None = None
        self._imu_last_ns: int | None = None
        self._pairs: list[tuple[FloatArray, FloatArray]] = []
        self._course_datum: tuple[float, float, float] | None = None
        self._last_accepted: FloatArray | None = None
        if config.wait_for_datum and config.datum is not None:
            self._set_datum_transform()

    # -- inputs -------------------------------------------------------------------------------
    def _seen(self, stamp: float) -> None:
        if self._first_stamp is None:
            self._first_stamp = stamp

    def add_odometry(
        self,
        estimate: Gaussian,
        *,
        world_frame: str = "",
        base_link_frame: str = "",
        topic: str = "",
    ) -> None:
        """The latest estimate of the filter the GPS feeds (the peer's ``odometry/filtered``).

        ``world_frame`` and ``base_link_frame``, when not empty, are the frames of the odometry
        message the estimate came in: the peer takes the filter's frames from that message, so
        they replace the ones given so far.  ``topic``, when not empty, is the topic it came on;
        the estimate is counted there as used.
        """
        if world_frame:
            self.world_frame = normalize_frame_id(world_frame)
        if base_link_frame:
            self.base_link_frame = normalize_frame_id(base_link_frame)
        self._seen(estimate.stamp)
        self._odometry = estimate
        self._odometry_new = True
        self._history.add(estimate)
        self._newest_stamp = max(self._newest_stamp, estimate.stamp)
        if topic:
            self.diagnostics.stats(topic).fused += 1
        if self._held:
            self._expire_held()
            self._release_held()

    def count_read(self, topic: str) -> None:
        """Count a message received on ``topic`` before it is handled (by a node or the chain;
        ``add_imu`` and ``add_fix`` count only what becomes of it)."""
        self.diagnostics.stats(topic).read += 1

    def count_dropped(self, topic: str, reason: str, message: str) -> None:
        """Count a received message of ``topic`` as dropped for ``reason``, with a warning."""
        self.diagnostics.drop(topic, reason, message)

    def add_transforms(self, transforms: Iterable[TransformMsg]) -> None:
        """TF records (base_link -> antenna and -> IMU), static or at their stamp."""
        add_transforms_to_tree(self.tree, transforms)

    def add_imu(self, msg: ImuMsg) -> None:
        """An IMU message; only its orientation is used, and only until the heading is known."""
        topic = self.imu_topic
        self._seen(msg.stamp_ns * 1e-9)
        if self.transform is not None or self.config.heading_source not in ("imu", "gps_course"):
            return
        if msg.stamp_ns <= 0 or (
            self._imu_last_ns is not None and msg.stamp_ns <= self._imu_last_ns
        ):
            self.diagnostics.drop(topic, "timestamp", "navsat: IMU stamp is zero or not increasing")
            return
        self._imu_last_ns = msg.stamp_ns
        if abs(float(msg.orientation_covariance.item(0)) + 1.0) < 1e-9:
            return  # no orientation in this message
        try:
            world_from_imu = matrix_from_quaternion(msg.q_xyzw)
            frame = normalize_frame_id(msg.frame_id) or self.base_link_frame
            imu_from_base = self.tree.lookup(frame, self.base_link_frame, msg.stamp_ns * 1e-9)
        except FrameError as err:
            self.diagnostics.drop(topic, "unknown frame", f"navsat: IMU orientation: {err}")
            return
        self._imu_world_from_base = world_from_imu @ imu_from_base.rotation

    def add_fix(self, msg: NavSatFixMsg) -> OdometryMsg | None:
        """A fix; returns the pose measurement for the filter, or None (counted, with why)."""
        topic = self.gps_topic
        self.stats.fixes += 1
        reason = self._check_fix(msg)
        if reason is not None:
            self.diagnostics.drop(topic, reason[0], f"navsat: {reason[1]}")
            return None
        stamp = msg.stamp_ns * 1e-9
        self._seen(stamp)
        self._newest_stamp = max(self._newest_stamp, stamp)
        self.gps_frame = normalize_frame_id(msg.frame_id) or self.gps_frame
        if self._held and self.transform is not None:  # a datum came while fixes were held
            self._release_held()
        if self.transform is None and self._must_hold(stamp):
            self._held.append(msg)
            self.stats.held += 1
            self._expire_held()
            self._release_held()
            return None
        return self._convert(msg, stamp)

    def take_released(self) -> list[OdometryMsg]:
        """The measurements of held fixes converted since the last call, oldest first (after
        :meth:`add_odometry` and :meth:`add_fix`, with a ``hold``)."""
        out, self._released = self._released, []
        return out

    @property
    def held_fixes(self) -> int:
        """How many fixes wait for an estimate at or after their stamp."""
        return len(self._held)

    def _convert(self, msg: NavSatFixMsg, stamp: float) -> OdometryMsg | None:
        if self.transform is None:
            waiting = self._try_transform(msg, stamp)
            if waiting is not None:
                self.stats.waiting[waiting] += 1
                text = f"navsat: fix at {stamp:.3f} s: {waiting}"
                self.diagnostics.drop(self.gps_topic, waiting, text)
                return None
        return self._measurement(msg, stamp)

    # -- holding fixes for the estimate at their stamp -------------------------------------------
    def _must_hold(self, stamp: float) -> bool:
        """Whether a fix that is not dropped would make the transform (or a course pair) from
        an estimate older than itself: then it waits for a newer one."""
        if self.hold is None:
            return False
        if self._held:
            return True  # in stamp order behind the others
        first = self._first_stamp if self._first_stamp is not None else stamp
        if stamp < first + self.config.delay or self.config.heading_source == "datum":
            return False  # dropped without looking at the pose
        return not self._history.covers(stamp)

    def _expire_held(self) -> None:
        """Convert the held fixes past the hold's bound with what is there (counted)."""
        assert self.hold is not None
        while self._held and (
            len(self._held) > self.hold.max_fixes
            or self._newest_stamp - self._held[0].stamp_ns * 1e-9 > self.hold.max_s
        ):
            msg = self._held.popleft()
            stamp = msg.stamp_ns * 1e-9
            latest = self._history.latest_stamp
            if latest is not None:
                self.stats.hold_expired += 1
                self.diagnostics.warn(
                    self.gps_topic,
                    "held too long",
                    f"navsat: fix at {stamp:.3f} s: no estimate at or after it within "
                    f"{self.hold.max_s:g} s / {self.hold.max_fixes} fixes; paired with the "
                    f"latest, at {latest:.3f} s",
                )
            out = self._convert(msg, stamp)
            if out is not None:
                self._released.append(out)

    def _release_held(self) -> None:
        """Convert the held fixes an estimate at or after their stamp has come for (all of
        them once the transform is known: then the pose is needed for the lever arm only)."""
        while self._held:
            msg = self._held[0]
            stamp = msg.stamp_ns * 1e-9
            if self.transform is None and not self._history.covers(stamp):
                return
            self._held.popleft()
            out = self._convert(msg, stamp)
            if out is not None:
                self._released.append(out)

    # -- checks -------------------------------------------------------------------------------
    def _check_fix(self, msg: NavSatFixMsg) -> tuple[str, str] | None:
        if msg.stamp_ns == NANOSEC_OUT_OF_RANGE:
            return NANOSEC_REASON, f"the fix: {NANOSEC_TEXT}"
        if msg.stamp_ns <= 0:
            return "zero timestamp", "the fix has a zero or negative timestamp"
        if self._last_fix_ns is not None and msg.stamp_ns <= self._last_fix_ns:
            kind = (
                "repeated timestamp" if msg.stamp_ns == self._last_fix_ns else "timestamp went back"
            )
            return kind, f"fix stamp {msg.stamp_ns * 1e-9:.9f} s is not after the previous one"
        self._last_fix_ns = msg.stamp_ns
        if msg.status <= NAVSAT_STATUS_NO_FIX:
            return "no fix", f"status {msg.status} (NO_FIX)"
        values = (msg.latitude_deg, msg.longitude_deg, msg.altitude_m)
        if not all(math.isfinite(x) for x in values):
            return "non-finite value", f"latitude/longitude/altitude {values} is not finite"
        if not (-90.0 <= msg.latitude_deg <= 90.0 and -180.0 <= msg.longitude_deg <= 360.0):
            return "invalid position", f"latitude/longitude {values[:2]} out of range"
        cov = np.asarray(msg.position_covariance, dtype=np.float64)
        if cov.shape != (3, 3) or not np.all(np.isfinite(cov)):
            return "non-finite covariance", "position covariance has a NaN or infinite entry"
        if np.any(np.diag(cov) < 0.0):
            return "negative variance", "position covariance has a negative variance"
        if not np.allclose(cov, cov.T, rtol=1e-9, atol=1e-12):
            return "non-symmetric covariance", "position covariance is not symmetric"
        if not np.any(cov):
            return "unknown covariance", (
                f"position covariance is all zero (type {msg.covariance_type}); a fix without "
                "a covariance cannot be weighed"
            )
        return None

    # -- the transform --------------------------------------------------------------------------
    def _heading_corrections(self, lat_deg: float, lon_deg: float) -> float:
        assert self.grid is not None
        c = self.config
        return (
            c.magnetic_declination_radians
            + c.yaw_offset
            + self.grid.convergence_rad(lat_deg, lon_deg)
        )

    def _make_grid(self, lat: float, lon: float, alt: float) -> CartesianGrid:
        c = self.config
        return CartesianGrid(lat, lon, alt, local=c.use_local_cartesian, zone=c.utm_zone)

    def _set_datum_transform(self, datum: Datum | None = None, altitude_m: float = 0.0) -> None:
        datum = self.config.datum if datum is None else datum
        assert datum is not None
        self.grid = self._make_grid(datum.lat_deg, datum.lon_deg, altitude_m)
        cart, _ = self.grid.from_geodetic(datum.lat_deg, datum.lon_deg, altitude_m)
        heading = datum.yaw_rad + self._heading_corrections(datum.lat_deg, datum.lon_deg)
        where = (datum.lat_deg, datum.lon_deg, altitude_m)
        self._fix_transform("datum", 0.0, cart, heading, np.zeros(3), 0.0, where)

    def set_datum(self, datum: Datum, *, altitude_m: float = 0.0) -> GeoTransform:
        """Fix the transform from a datum now (the peer's SetDatum service): the robot stood at
        the world origin with ENU heading ``datum.yaw_rad`` (plus the configured declination,
        yaw offset and, on UTM, convergence), as with ``wait_for_datum`` and ``datum``.

        Raises:
            DataError: the latitude, longitude, yaw or altitude is not finite or out of range.
        """
        values = (datum.lat_deg, datum.lon_deg, datum.yaw_rad, altitude_m)
        if not all(math.isfinite(x) for x in values):
            raise DataError(
                f"set_datum: latitude, longitude, yaw and altitude {values} must be finite."
            )
        if not (-90.0 <= datum.lat_deg <= 90.0 and -180.0 <= datum.lon_deg <= 360.0):
            raise DataError(
                f"set_datum: latitude/longitude ({datum.lat_deg}, {datum.lon_deg}) out of range."
            )
        self._pairs.clear()
        self._course_datum = None
        self._last_accepted = None
        self._set_datum_transform(datum, altitude_m)
        self._release_held()
        assert self.transform is not None
        return self.transform

    def _fix_transform(
        self,
        source: str,
        stamp: float,
        robot_cart: FloatArray,
        heading_cart: float,
        robot_world: FloatArray,
        yaw_world: float,
        datum: tuple[float, float, float],
        *,
        fixes_used: int = 1,
        imu_offset: float | None = None,
        rms: float | None = None,
    ) -> None:
        yaw = wrap_angle(yaw_world - heading_cart)
        R = rotation_z(yaw)
        t = robot_world - R @ robot_cart
        grid = self.grid.name if self.grid is not None else ""
        local = self.grid is None or self.grid.local
        lat, lon, alt = datum
        self.transform = GeoTransform(
            source=source,
            stamp=stamp,
            world_from_cartesian=Transform(R, t),
            yaw_rad=yaw,
            datum_lat_deg=float(lat),
            datum_lon_deg=float(lon),
            datum_altitude_m=float(alt),
            grid=grid,
            zone=None if local or self.grid is None else self.grid.zone,
            northern=True if self.grid is None else self.grid.northern,
            fixes_used=fixes_used,
            imu_yaw_offset_rad=imu_offset,
            fit_rms_m=rms,
        )

    def _lever_arm(self, stamp: float) -> FloatArray:
        """base_link -> antenna translation, or zeros (counted) when it cannot be looked up."""
        try:
            return self.tree.lookup(self.base_link_frame, self.gps_frame, stamp).translation
        except FrameError as err:
            self.stats.lever_arm_assumed_zero += 1
            self.diagnostics.warn(
                self.gps_topic,
                "lever arm",
                f"navsat: {err} Assuming the GPS antenna is at the origin of "
                f"{self.base_link_frame!r}.",
            )
            return np.zeros(3)

    def lever_arm_m(self) -> tuple[float, float, float] | None:
        """The base_link -> antenna translation (metres) at the latest time, or None when the
        transform is not known."""
        try:
            arm = self.tree.lookup(self.base_link_frame, self.gps_frame).translation
        except FrameError:
            return None
        return float(arm[0]), float(arm[1]), float(arm[2])

    def _robot_pose(self, stamp: float) -> EstimatedPose | None:
        """The filter's pose at ``stamp`` (see the class documentation)."""
        return self._history.pose_at(stamp)

    @staticmethod
    def _rotation(pose: EstimatedPose | None) -> FloatArray:
        return np.eye(3) if pose is None else pose.rotation

    def _try_transform(self, msg: NavSatFixMsg, stamp: float) -> str | None:
        """Fix the transform from this fix if possible; else say what is still missing."""
        c = self.config
        first = self._first_stamp if self._first_stamp is not None else stamp
        if stamp < first + c.delay:
            return "waiting for the delay"
        pose = self._robot_pose(stamp)
        if pose is None:
            return "waiting for the filter's odometry"
        if self._history.before_first(stamp):
            self.stats.before_first_estimate += 1
        source = c.heading_source
        if source == "datum":  # wait_for_datum without a datum: only set_datum fixes it
            return "waiting for a datum (the datum service)"
        lat, lon, alt = msg.latitude_deg, msg.longitude_deg, msg.altitude_m
        robot_world = pose.position
        yaw_world = pose.rpy[2]
        lever = self._lever_arm(stamp)
        if source == "gps_course":
            return self._course(msg, stamp, lever, pose)
        if source == "imu":
            if self._imu_world_from_base is None:
                return "waiting for an IMU orientation"
            roll, pitch, imu_yaw = rpy_from_matrix(self._imu_world_from_base)
        else:  # odometry
            roll, pitch, imu_yaw = pose.rpy
        self.grid = self._make_grid(lat, lon, alt)
        cart, _ = self.grid.from_geodetic(lat, lon, alt)
        heading = imu_yaw + self._heading_corrections(lat, lon)
        cart_from_base = matrix_from_rpy(roll, pitch, heading)
        robot_cart = cart - cart_from_base @ lever
        self._fix_transform(
            source, stamp, robot_cart, heading, robot_world, yaw_world, (lat, lon, alt)
        )
        return None

    def _course(
        self, msg: NavSatFixMsg, stamp: float, lever: FloatArray, pose: EstimatedPose
    ) -> str | None:
        """Collect (grid, world) antenna positions; align them once the antenna has moved."""
        lat, lon, alt = msg.latitude_deg, msg.longitude_deg, msg.altitude_m
        if self.grid is None:
            self.grid = self._make_grid(lat, lon, alt)
            self._course_datum = (lat, lon, alt)
        antenna_world = pose.position + pose.rotation @ lever
        cart, _ = self.grid.from_geodetic(lat, lon, alt)
        self._pairs.append((cart, antenna_world))
        first_cart = self._pairs[0][0]
        moved = float(np.hypot(cart[0] - first_cart[0], cart[1] - first_cart[1]))
        if moved < self.config.gps_course_min_distance:
            return "waiting for the robot to move (GPS course heading)"
        A = np.array([p[0] for p in self._pairs])
        B = np.array([p[1] for p in self._pairs])
        a0, b0 = A.mean(axis=0), B.mean(axis=0)
        Ac, Bc = A[:, :2] - a0[:2], B[:, :2] - b0[:2]
        yaw = math.atan2(
            float(np.sum(Ac[:, 0] * Bc[:, 1] - Ac[:, 1] * Bc[:, 0])),
            float(np.sum(Ac[:, 0] * Bc[:, 0] + Ac[:, 1] * Bc[:, 1])),
        )
        R = rotation_z(yaw)
        residual = (B - b0)[:, :2] - (Ac @ R[:2, :2].T)
        rms = float(np.sqrt(np.mean(np.sum(residual**2, axis=1))))
        imu_offset = None
        if self._imu_world_from_base is not None:
            # the heading the IMU (with the configured corrections) gives for the robot now,
            # against the heading the fit gives: what yaw_offset would have had to be
            imu_heading = rpy_from_matrix(self._imu_world_from_base)[2] + self._heading_corrections(
                lat, lon
            )
            fit_heading = pose.rpy[2] - yaw
            imu_offset = wrap_angle(fit_heading - imu_heading) + self.config.yaw_offset
        datum = self._course_datum if self._course_datum is not None else (lat, lon, alt)
        self._fix_transform(
            "gps_course",
            stamp,
            a0,
            -yaw,
            b0,
            0.0,
            datum,
            fixes_used=len(self._pairs),
            imu_offset=imu_offset,
            rms=rms,
        )
        self._pairs.clear()
        # like the fixes before it, this one went into the heading; it is not sent to the filter
        # either: its stamp is older than the estimate the fit waited for, so the filter would
        # take it as a late measurement at a tick that depends on the network, live
        return COURSE_FIX_USED

    # -- measurements -----------------------------------------------------------------------------
    def _measurement(self, msg: NavSatFixMsg, stamp: float) -> OdometryMsg | None:
        assert self.transform is not None and self.grid is not None
        T = self.transform.world_from_cartesian
        cart, gamma = self.grid.from_geodetic(msg.latitude_deg, msg.longitude_deg, msg.altitude_m)
        antenna_world = T.apply(cart)
        pose = self._robot_pose(stamp)
        robot = antenna_world - self._rotation(pose) @ self._lever_arm(stamp)
        if self.config.zero_altitude:
            robot[2] = 0.0
        radius = self.config.gps_jump_rejection_radius
        if math.isfinite(radius):
            reference = pose.position if pose is not None else self._last_accepted
            if reference is not None:
                jump = float(np.hypot(robot[0] - reference[0], robot[1] - reference[1]))
                if jump > radius:
                    self.stats.jumps_rejected += 1
                    stats = self.diagnostics.stats(self.gps_topic)
                    stats.rejected += 1
                    self.diagnostics.warn(
                        self.gps_topic,
                        "jump",
                        f"navsat: fix at {stamp:.3f} s is {jump:.1f} m from the estimate, more "
                        f"than gps_jump_rejection_radius {radius:g} m; rejected",
                    )
                    return None
        self._last_accepted = robot
        R = T.rotation @ rotation_z(gamma)
        position_cov = R @ np.asarray(msg.position_covariance, dtype=np.float64) @ R.T
        covariance = np.zeros((6, 6))
        covariance[:3, :3] = 0.5 * (position_cov + position_cov.T)
        self.stats.converted += 1
        self.diagnostics.stats(self.gps_topic).measurements += 1
        return OdometryMsg(
            stamp_ns=msg.stamp_ns,
            frame_id=self.world_frame,
            child_frame_id=self.base_link_frame,
            pose=PoseWithCovariance(
                position=robot, q_xyzw=np.array([0.0, 0.0, 0.0, 1.0]), covariance=covariance
            ),
            twist=TwistWithCovariance(
                linear=np.zeros(3), angular=np.zeros(3), covariance=np.zeros((6, 6))
            ),
        )

    # -- outputs ----------------------------------------------------------------------------------
    def filtered_gps(self) -> NavSatFixMsg | None:
        """The latest filter estimate as a fix (the peer's ``gps/filtered``), once per estimate."""
        if self.transform is None or self.grid is None or self._odometry is None:
            return None
        if not self._odometry_new:
            return None
        self._odometry_new = False
        pose = estimate_pose(self._odometry)
        T = self.transform.world_from_cartesian
        cart = T.inverse().apply(pose.position)
        lat, lon, alt = self.grid.to_geodetic(cart)
        gamma = self.grid.convergence_rad(lat, lon)
        R = rotation_z(-gamma) @ T.rotation.T
        cov = R @ pose.pose_covariance[0:3, 0:3] @ R.T
        self.stats.filtered_published += 1
        return NavSatFixMsg(
            stamp_ns=round(pose.stamp * 1e9),
            frame_id=self.gps_frame,
            status=_STATUS_GBAS_FIX,
            latitude_deg=lat,
            longitude_deg=lon,
            altitude_m=0.0 if self.config.zero_altitude else alt,
            position_covariance=0.5 * (cov + cov.T),
            covariance_type=_COVARIANCE_KNOWN,
        )

    def from_ll(self, lat_deg: float, lon_deg: float, altitude_m: float = 0.0) -> FloatArray:
        """World-frame position (metres) of a latitude, longitude and altitude (the peer's
        FromLL service).

        Raises:
            DataError: before the transform is known, or for an invalid position.
        """
        if self.transform is None or self.grid is None:
            raise DataError("from_ll: the navsat transform is not known yet (no datum/heading).")
        cart, _ = self.grid.from_geodetic(lat_deg, lon_deg, altitude_m)
        return self.transform.world_from_cartesian.apply(cart)

    def to_ll(self, xyz: npt.ArrayLike) -> tuple[float, float, float]:
        """Latitude, longitude (degrees) and altitude (metres) of a world-frame position (the
        peer's ToLL service).

        Raises:
            DataError: before the transform is known, or for a position that is not finite.
        """
        if self.transform is None or self.grid is None:
            raise DataError("to_ll: the navsat transform is not known yet (no datum/heading).")
        p = np.asarray(xyz, dtype=np.float64).reshape(3)
        if not np.all(np.isfinite(p)):
            raise DataError(f"to_ll: the position {p.tolist()} is not finite.")
        return self.grid.to_geodetic(self.transform.world_from_cartesian.inverse().apply(p))


# -- analysis ----------------------------------------------------------------------------------
@dataclass(frozen=True)
class CourseOffsets:
    """Course over ground against a yaw, per GPS step that moved far enough (radians)."""

    stamps: FloatArray
    course_rad: FloatArray
    offset_rad: FloatArray

    @property
    def median_rad(self) -> float:
        return float(np.median(self.offset_rad)) if self.offset_rad.size else math.nan

    def spread_rad(self) -> tuple[float, float]:
        """10th and 90th percentile of the offset."""
        if not self.offset_rad.size:
            return math.nan, math.nan
        low, high = np.percentile(self.offset_rad, [10, 90])
        return float(low), float(high)


def course_yaw_offsets(
    stamps: Sequence[float] | FloatArray,
    east_north_m: FloatArray,
    yaw_stamps: Sequence[float] | FloatArray,
    yaw_rad: Sequence[float] | FloatArray,
    *,
    min_step_m: float = 1.0,
    span: int = 2,
) -> CourseOffsets:
    """Course over ground minus a heading (e.g. an IMU's yaw) along a GPS track.

    For every fix ``i`` whose displacement to fix ``i + span`` is at least ``min_step_m``, the
    course ``atan2(dn, de)`` is compared with the yaw nearest in time to the middle of the step.
    The difference is wrapped to [-pi, pi).  Driving backwards shows up as offsets near pi.
    """
    t = np.asarray(stamps, dtype=np.float64)
    en = np.asarray(east_north_m, dtype=np.float64)
    ty = np.asarray(yaw_stamps, dtype=np.float64)
    yaw = np.asarray(yaw_rad, dtype=np.float64)
    if en.ndim != 2 or en.shape[0] != t.shape[0] or en.shape[1] < 2:
        raise DataError(f"east_north_m must have shape ({t.shape[0]}, 2). Got {en.shape}.")
    if ty.shape != yaw.shape or ty.size == 0:
        raise DataError("yaw_stamps and yaw_rad must be non-empty and of equal length.")
    out_t, out_c, out_o = [], [], []
    for i in range(max(0, t.size - span)):
        d = en[i + span, :2] - en[i, :2]
        if float(np.hypot(d[0], d[1])) < min_step_m:
            continue
        middle = 0.5 * (t[i] + t[i + span])
        k = int(np.clip(np.searchsorted(ty, middle), 0, ty.size - 1))
        if k > 0 and abs(ty[k - 1] - middle) < abs(ty[k] - middle):
            k -= 1
        course = math.atan2(float(d[1]), float(d[0]))
        out_t.append(middle)
        out_c.append(course)
        out_o.append(wrap_angle(course - float(yaw[k])))
    return CourseOffsets(np.array(out_t), np.array(out_c), np.array(out_o))


def estimate_from_odometry(record: OdometryMsg) -> Gaussian:
    """The filter's estimate carried by an ``odometry/filtered`` message, as a Gaussian.

    Pose and twist with their 6x6 covariance blocks; the acceleration is not in the message (its
    entries are 0).  Raises :class:`~roboloc.errors.DataError` for non-finite values or an
    invalid quaternion.
    """
    pose, twist = record.pose, record.twist
    parts = (pose.position, pose.q_xyzw, pose.covariance, twist.linear, twist.angular)
    if not all(np.all(np.isfinite(np.asarray(p))) for p in parts):
        raise DataError("the odometry has a NaN or infinite pose or covariance")
    try:
        world_from_base = Transform.from_xyz_quaternion(pose.position, pose.q_xyzw)
    except FrameError as err:
        raise DataError(f"the odometry has an invalid orientation: {err}") from err
    x = np.zeros(PEER_SIZE)
    x[PEER_POSITION] = pose.position
    x[PEER_ORIENTATION] = world_from_base.rpy
    x[PEER_LINEAR_VELOCITY] = twist.linear
    x[PEER_ANGULAR_VELOCITY] = twist.angular
    P = np.zeros((PEER_SIZE, PEER_SIZE))
    P[PEER_POSE, PEER_POSE] = pose.covariance
    P[PEER_TWIST, PEER_TWIST] = np.nan_to_num(twist.covariance)
    return Gaussian(record.stamp_ns * 1e-9, x, P)
