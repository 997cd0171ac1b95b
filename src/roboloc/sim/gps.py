"""A simulated GPS receiver: sensor_msgs/NavSatFix around a configurable datum.

:class:`GpsFix` has the error model of :class:`~roboloc.sim.sensors.PositionFix` (white noise,
outages, multipath jumps, all drawn in the same order from the same generator) and publishes what
a receiver does: latitude, longitude and ellipsoidal altitude of the *antenna*, with an
East-North-Up covariance, in the frame of the antenna (``gps``, mounted at ``antenna_xyz_m`` in
``base_link``; the mount is published on ``/tf_static``).  Inside an outage it sends NO_FIX
messages (status -1, NaN position) as a receiver without satellites does, or nothing with
``no_fix_in_outages=False``.

The simulated ``map`` frame is placed on the Earth by the datum: its origin is at
(``datum_lat_deg``, ``datum_lon_deg``, ``datum_altitude_m``) and its x axis points at the ENU
heading ``map_yaw_enu_rad`` (0: x east, y north, as REP 105 has it).  Positions go through
:class:`roboloc.geo.LocalTangentPlane`, which is exact on the WGS 84 ellipsoid.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from roboloc.errors import ConfigError, DataError
from roboloc.frames import quaternion_from_rpy
from roboloc.geo import LocalTangentPlane
from roboloc.sensing.messages import NAVSAT_STATUS_NO_FIX, NavSatFixMsg, TransformMsg
from roboloc.sim.sensors import Item, PositionFix, stamp_ns
from roboloc.sim.trajectory import Truth

__all__ = ["NAVSAT_STATUS_FIX", "GpsFix"]

#: NavSatStatus.STATUS_FIX: an unaugmented fix.
NAVSAT_STATUS_FIX = 0
_COVARIANCE_DIAGONAL_KNOWN = 2
_SERVICE_GPS = 1
_NS_PER_S = 1_000_000_000


@dataclass(frozen=True, kw_only=True)
class GpsFix(PositionFix):
    """A GPS receiver publishing sensor_msgs/NavSatFix (see the module documentation).

    The inherited ``sigma_xy_m`` / ``sigma_z_m`` are the east/north and up noise; the
    multipath offset is horizontal in a random direction.
    """

    topic: str = "/gps/fix"
    frame_id: str = "gps"
    base_frame_id: str = "base_link"
    datum_lat_deg: float = 51.423964
    datum_lon_deg: float = 5.494271
    datum_altitude_m: float = 40.0
    map_yaw_enu_rad: float = 0.0
    antenna_xyz_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    no_fix_in_outages: bool = True

    def plane(self) -> LocalTangentPlane:
        """The ENU plane around the datum.

        Raises:
            ConfigError: for a datum that is not a valid latitude, longitude and altitude.
        """
        try:
            return LocalTangentPlane(self.datum_lat_deg, self.datum_lon_deg, self.datum_altitude_m)
        except DataError as err:
            raise ConfigError(f"The GPS datum is invalid: {err}") from err

    def enu_from_map(self, xyz_m: np.ndarray) -> np.ndarray:
        """East, north, up (metres) of map-frame positions (N, 3)."""
        c, s = math.cos(self.map_yaw_enu_rad), math.sin(self.map_yaw_enu_rad)
        p = np.asarray(xyz_m, dtype=np.float64)
        return np.stack([c * p[:, 0] - s * p[:, 1], s * p[:, 0] + c * p[:, 1], p[:, 2]], axis=1)

    def static_transform(self, stamp: int) -> TransformMsg:
        """``base_link -> gps``: the antenna's position on the robot."""
        return TransformMsg(
            stamp_ns=stamp,
            parent_frame=self.base_frame_id,
            child_frame=self.frame_id,
            translation=np.array(self.antenna_xyz_m, dtype=np.float64),
            q_xyzw=quaternion_from_rpy(0.0, 0.0, 0.0),
            static=True,
        )

    def antenna_positions(self, truth: Truth, index: np.ndarray) -> np.ndarray:
        """True map-frame positions (N, 3) of the antenna at the truth samples ``index``."""
        yaw = truth.yaw[index]
        c, s = np.cos(yaw), np.sin(yaw)
        ax, ay, az = self.antenna_xyz_m
        return np.stack(
            [truth.x[index] + c * ax - s * ay, truth.y[index] + s * ax + c * ay,
             np.full(index.shape[0], float(az))],
            axis=1,
        )  # fmt: skip

    def simulate(self, truth: Truth, rng: np.random.Generator, start_ns: int) -> list[Item]:
        if not all(math.isfinite(v) for v in (*self.antenna_xyz_m, self.map_yaw_enu_rad)):
            raise ConfigError(
                "The GPS antenna_xyz_m and map_yaw_enu_rad must be finite. "
                f"Got {self.antenna_xyz_m} and {self.map_yaw_enu_rad}."
            )
        plane = self.plane()
        index, error, sent = self.draw_errors(truth, rng)
        enu = self.enu_from_map(self.antenna_positions(truth, index)) + error
        covariance = self.covariance()[:3, :3].copy()
        covariance.setflags(write=False)
        unknown = np.zeros((3, 3))
        unknown.setflags(write=False)
        latency_ns = round(self.latency_s * _NS_PER_S)
        items: list[Item] = []
        for k in range(index.shape[0]):
            stamp = stamp_ns(start_ns, float(truth.t[index[k]]))
            if sent[k]:
                lat, lon, alt = plane.geodetic_from_enu(*(float(v) for v in enu[k]))
                msg = NavSatFixMsg(
                    stamp_ns=stamp,
                    frame_id=self.frame_id,
                    status=NAVSAT_STATUS_FIX,
                    latitude_deg=lat,
                    longitude_deg=lon,
                    altitude_m=alt,
                    position_covariance=covariance,
                    covariance_type=_COVARIANCE_DIAGONAL_KNOWN,
                    service=_SERVICE_GPS,
                )
            elif self.no_fix_in_outages:
                msg = NavSatFixMsg(
                    stamp_ns=stamp,
                    frame_id=self.frame_id,
                    status=NAVSAT_STATUS_NO_FIX,
                    latitude_deg=math.nan,
                    longitude_deg=math.nan,
                    altitude_m=math.nan,
                    position_covariance=unknown,
                    covariance_type=0,
                    service=_SERVICE_GPS,
                )
            else:
                continue
            items.append((self.topic, stamp + latency_ns, msg))
        return items
