"""The live navsat node's logic, for the ROS 1 and the ROS 2 nodes alike.

:class:`LiveNavSat` wraps :class:`~roboloc.sensing.navsat.NavSatTransform` (the offline chain's
class) with what a live navsat_transform node does around it: reading the client library's
messages (unreadable ones dropped and counted), the filter's odometry as an estimate, the
datum service's request, ``toLL`` / ``fromLL`` with their checks, the world -> ``utm`` (or
``local_enu``) transform to broadcast once per transform, the diagnostics and the closing
summary.  The nodes (:mod:`roboloc.ros1.navsat_node`, :mod:`roboloc.ros2.navsat_node`) only
move messages in and out.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from roboloc.config import Datum, NavSatConfig, parse_navsat_params
from roboloc.errors import DataError, FrameError
from roboloc.frames import Transform, TransformTree
from roboloc.io import to_record
from roboloc.localize.runner import StaticTf
from roboloc.sensing.messages import ImuMsg, NavSatFixMsg, OdometryMsg, TransformMsg
from roboloc.sensing.navsat import NavSatTransform, estimate_from_odometry
from roboloc.sensing.odometry_history import FixHold

__all__ = ["CartesianBroadcast", "LiveNavSat"]


@dataclass(frozen=True)
class CartesianBroadcast:
    """The world <-> cartesian-grid transform to put on ``/tf_static``."""

    parent: str
    child: str
    parent_from_child: Transform
    stamp: float


class LiveNavSat:
    """The navsat transform of a live node.

    Args:
        config: the validated navsat parameters.
        static_transforms: fixed transforms (``base_link -> gps`` ...), added to ``tree``.
        tree: where frames are looked up (a ROS 1 node passes one backed by tf2); default a
            plain :class:`~roboloc.frames.TransformTree` fed by :meth:`add_transforms`.
    """

    def __init__(
        self,
        config: NavSatConfig,
        *,
        static_transforms: Iterable[StaticTf] = (),
        tree: TransformTree | None = None,
    ) -> None:
        self.config = config
        # the world and base_link frames are the odometry's, as the peer takes them; until the
        # first odometry message arrives these are the peer's defaults
        # a fix that makes the transform waits for the filter's estimate at its stamp, as in
        # the offline chain (the peer pairs it with the latest estimate received)
        self.navsat = NavSatTransform(
            config, world_frame="odom", base_link_frame="base_link", tree=tree, hold=FixHold()
        )
        for parent, child, transform in static_transforms:
            self.navsat.tree.add_static(parent, child, transform)
        self.cartesian_frame = "local_enu" if config.use_local_cartesian else "utm"
        self._broadcast_for: object = None
        self.published_odometry = 0
        self.published_filtered = 0

    @property
    def waits_for_datum(self) -> bool:
        return self.config.heading_source == "datum" and self.navsat.transform is None

    # -- inputs ---------------------------------------------------------------------------------
    def read(self, msg: object, msgtype: str, topic: str) -> object | None:
        """The record of a client library's message; None (counted as dropped) if unreadable."""
        try:
            return to_record(msg, msgtype, topic=topic)
        except DataError as err:
            self.navsat.count_read(topic)
            self.navsat.count_dropped(topic, "unreadable message", str(err))
            return None

    def add_transforms(self, records: object) -> None:
        """The records of a TFMessage (``/tf``, ``/tf_static``) into the transform tree."""
        if isinstance(records, list):
            self.navsat.add_transforms(r for r in records if isinstance(r, TransformMsg))

    def handle_odometry(self, record: object, *, topic: str) -> list[OdometryMsg]:
        """The GPS-fed filter's estimate (``odometry/filtered``); the measurements of the
        held fixes it released, for ``odometry/gps``."""
        if not isinstance(record, OdometryMsg):
            return []
        self.navsat.count_read(topic)
        try:
            estimate = estimate_from_odometry(record)
        except DataError as err:
            self.navsat.count_dropped(topic, "non-finite value", f"navsat: {err}")
            return []
        if record.stamp_ns <= 0:
            self.navsat.count_dropped(topic, "zero timestamp", "navsat: odometry stamp 0")
            return []
        self.navsat.add_odometry(
            estimate,
            world_frame=record.frame_id,
            base_link_frame=record.child_frame_id,
            topic=topic,
        )
        return self._published(self.navsat.take_released())

    def handle_imu(self, record: object) -> None:
        if isinstance(record, ImuMsg):
            self.navsat.count_read(self.navsat.imu_topic)
            self.navsat.add_imu(record)

    def handle_fix(self, record: object) -> list[OdometryMsg]:
        """A fix: the measurements for ``odometry/gps``, oldest first.  Usually the fix's own,
        converted at once, or nothing (dropped, or held for the filter's estimate at its
        stamp); a fix may also release older held fixes, given up on."""
        if not isinstance(record, NavSatFixMsg):
            return []
        self.navsat.count_read(self.navsat.gps_topic)
        measurement = self.navsat.add_fix(record)
        out = self.navsat.take_released()
        if measurement is not None:
            out.append(measurement)
        return self._published(out)

    def _published(self, measurements: list[OdometryMsg]) -> list[OdometryMsg]:
        self.published_odometry += len(measurements)
        return measurements

    def filtered_gps(self) -> NavSatFixMsg | None:
        """The filter's position as a fix (``gps/filtered``), once the transform is known."""
        fix = self.navsat.filtered_gps()
        if fix is not None:
            self.published_filtered += 1
        return fix

    # -- the transform --------------------------------------------------------------------------
    def transform_text(self) -> str | None:
        """A line about the transform (for the log), None while it is not known."""
        t = self.navsat.transform
        if t is None:
            return None
        return (
            f"transform from {t.source} at t={t.stamp:.3f} s, {t.grid}, datum "
            f"({t.datum_lat_deg:.7f}, {t.datum_lon_deg:.7f}), grid->{self.navsat.world_frame} "
            f"yaw {t.yaw_rad:.4f} rad"
        )

    def broadcast(self) -> CartesianBroadcast | None:
        """The transform for ``/tf_static``, once per transform (None: nothing new to send)."""
        t = self.navsat.transform
        if not self.config.broadcast_cartesian_transform or t is None or t is self._broadcast_for:
            return None
        self._broadcast_for = t
        world = self.navsat.world_frame
        if self.config.broadcast_cartesian_transform_as_parent_frame:
            return CartesianBroadcast(
                self.cartesian_frame, world, t.world_from_cartesian.inverse(), t.stamp
            )
        return CartesianBroadcast(world, self.cartesian_frame, t.world_from_cartesian, t.stamp)

    # -- services -------------------------------------------------------------------------------
    def set_datum(self, lat_deg: float, lon_deg: float, altitude_m: float, q_xyzw: Any) -> None:
        """The datum service: the robot is at the world origin with the given ENU orientation.

        Raises:
            DataError: the position is not finite or out of range, or the quaternion is invalid.
        """
        try:
            yaw = Transform.from_xyz_quaternion(np.zeros(3), q_xyzw).rpy[2]
        except FrameError as err:
            raise DataError(f"the datum's orientation is invalid: {err}") from err
        altitude = 0.0 if not math.isfinite(altitude_m) else altitude_m  # GeoPoint: NaN = unknown
        self.navsat.set_datum(Datum(lat_deg, lon_deg, float(yaw)), altitude_m=altitude)

    def set_utm_zone(self, text: str, *, node_name: str = "") -> bool:
        """The setUTMZone service: project in UTM zone ``text`` (e.g. ``31U``) from now on.

        Like the ``utm_zone`` parameter, the zone is taken when the grid is made: at once when
        no transform is known yet, else from the next one (a datum).  Returns whether it
        applies at once.

        Raises:
            ConfigError: ``text`` is not a zone number 1-60 with its latitude band letter.
        """
        zone = parse_navsat_params(
            {"utm_zone": text}, source="the setUTMZone service", node_name=node_name
        ).utm_zone
        self.config = dataclasses.replace(self.config, utm_zone=zone)
        self.navsat.config = self.config
        return self.navsat.transform is None

    def to_ll(self, xyz: npt.ArrayLike) -> tuple[float, float, float]:
        """``toLL``: a world-frame point as latitude, longitude, altitude.

        Raises:
            DataError: the transform is not known yet, or the point is not finite.
        """
        return self.navsat.to_ll(xyz)

    def from_ll(self, lat_deg: float, lon_deg: float, altitude_m: float) -> npt.NDArray[Any]:
        """``fromLL``: latitude, longitude, altitude (NaN: unknown, taken as 0) in the world frame.

        Raises:
            DataError: the latitude or longitude is not finite, or the transform is not known.
        """
        altitude = altitude_m if math.isfinite(altitude_m) else 0.0
        values = (lat_deg, lon_deg)
        if not all(math.isfinite(v) for v in values):
            raise DataError(f"fromLL: latitude/longitude {values} is not finite.")
        return self.navsat.from_ll(lat_deg, lon_deg, altitude)

    # -- reports --------------------------------------------------------------------------------
    def diagnostics_state(self) -> dict[str, object]:
        t = self.navsat.transform
        s = self.navsat.stats
        return {
            "transform": "not known yet" if t is None else f"from {t.source}, {t.grid}",
            "fixes": s.fixes,
            "converted": s.converted,
            "rejected as jumps": s.jumps_rejected,
            "held for the estimate at their stamp": s.held,
            "held too long (paired with the latest estimate)": s.hold_expired,
            "odometry/gps published": self.published_odometry,
            "gps/filtered published": self.published_filtered,
        }

    def summary(self, name: str) -> str:
        """What became of the inputs, per topic, and of the fixes."""
        lines = [f"{name}: per-topic counts"]
        for topic, st in sorted(self.navsat.diagnostics.topics.items()):
            why = ", ".join(f"{reason}: {n}" for reason, n in st.dropped.most_common())
            lines.append(
                f"  {topic}: read {st.read}, rejected {st.rejected}, dropped "
                f"{st.dropped_total}" + (f" ({why})" if why else "")
            )
        s = self.navsat.stats
        t = self.navsat.transform
        lines.append(
            f"  {s.fixes} fixes, {s.converted} converted, {s.jumps_rejected} rejected as "
            f"jumps; {self.published_odometry} odometry/gps and {self.published_filtered} "
            "gps/filtered published; transform "
            + ("not known" if t is None else f"from {t.source} ({t.grid})")
        )
        lines.append(
            f"  {s.held} fixes held for the filter's estimate at their stamp, "
            f"{s.hold_expired} of them too long (paired with the latest estimate), "
            f"{s.before_first_estimate} before the first estimate received"
        )
        return "\n".join(lines)
