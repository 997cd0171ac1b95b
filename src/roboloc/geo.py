"""Geodesy for GPS fusion: WGS 84 latitude/longitude to and from UTM/UPS and a local ENU plane.

Conventions, spelled out in names:

* angles of position are degrees (``lat_deg``, ``lon_deg``, ``convergence_deg``); distances and
  heights are metres (``easting_m``, ``altitude_m``); altitudes are ellipsoidal (WGS 84), as
  sensor_msgs/NavSatFix gives them;
* a grid is the UTM (or, near the poles, UPS) projection, with ``x`` east-ish (easting) and ``y``
  north-ish (northing) along the grid axes;
* the **meridian convergence** ``gamma`` is the angle of grid north measured clockwise from
  true north (GeographicLib's and PROJ's sign), so a direction with heading ``yaw_enu``
  (counter-clockwise from true east) has the grid heading ``yaw_grid = yaw_enu + gamma``.  East
  of a zone's central meridian in the northern hemisphere gamma is positive;
* a local tangent plane is East-North-Up around a datum (latitude, longitude, altitude).

Zones follow the UTM standard, including the Norway (32V) and Svalbard (31X-37X) exceptions; UTM
covers latitudes from -80 up to (not including) 84 degrees, UPS the rest (zone 0, bands A/B in the
south and Y/Z in the north).  A zone and hemisphere can be forced (``zone=``, ``northern=``), so
that a track crossing a zone boundary stays in one continuous grid.

The projections are PROJ's (through pyproj): its extended transverse Mercator is accurate to a few
millimetres within a zone and well beyond it.  PROJ errors are translated into
:class:`~roboloc.errors.DataError`.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from pyproj import CRS, Geod, Proj, Transformer
from pyproj.exceptions import ProjError

from roboloc.errors import DataError

__all__ = [
    "UPS_ZONE",
    "CartesianGrid",
    "LocalTangentPlane",
    "UtmPoint",
    "geodesic_distance_m",
    "geodetic_from_utm",
    "meridian_convergence_deg",
    "utm_band",
    "utm_from_geodetic",
    "utm_xy_from_geodetic",
    "utm_zone_of",
]

FloatArray = npt.NDArray[np.float64]

#: The zone number of the polar stereographic grids (UPS).
UPS_ZONE = 0
_UTM_SOUTH_LIMIT_DEG = -80.0
_UTM_NORTH_LIMIT_DEG = 84.0
_BANDS = "CDEFGHJKLMNPQRSTUVWX"


def _check_lat_lon(lat_deg: float, lon_deg: float) -> tuple[float, float]:
    lat, lon = float(lat_deg), float(lon_deg)
    if not (math.isfinite(lat) and -90.0 <= lat <= 90.0):
        raise DataError(f"A latitude must be a finite number of degrees in [-90, 90]. Got {lat}.")
    if not (math.isfinite(lon) and -180.0 <= lon <= 360.0):
        raise DataError(
            f"A longitude must be a finite number of degrees in [-180, 360]. Got {lon}."
        )
    if lon >= 180.0:
        lon -= 360.0  # [180, 360] is the same as [-180, 0]
    return lat, lon


def utm_zone_of(lat_deg: float, lon_deg: float) -> int:
    """The standard UTM zone (1-60) of a position, or :data:`UPS_ZONE` (0) near the poles.

    Includes the exceptions of the standard: zone 32 covers 3-12 E between 56 and 64 N (south
    Norway), and between 72 and 84 N the zones are 31 (0-9 E), 33 (9-21 E), 35 (21-33 E) and 37
    (33-42 E) (Svalbard).
    """
    lat, lon = _check_lat_lon(lat_deg, lon_deg)
    if lat < _UTM_SOUTH_LIMIT_DEG or lat >= _UTM_NORTH_LIMIT_DEG:
        return UPS_ZONE
    zone = math.floor((lon + 180.0) / 6.0) % 60 + 1
    if 56.0 <= lat < 64.0 and 3.0 <= lon < 12.0:
        return 32
    if 72.0 <= lat < 84.0 and 0.0 <= lon < 42.0:
        if lon < 9.0:
            return 31
        if lon < 21.0:
            return 33
        if lon < 33.0:
            return 35
        return 37
    return zone


def utm_band(lat_deg: float, lon_deg: float) -> str:
    """The latitude band letter: C-X for UTM (8 degrees each, X is 12), A/B/Y/Z for UPS."""
    lat, lon = _check_lat_lon(lat_deg, lon_deg)
    if lat < _UTM_SOUTH_LIMIT_DEG:
        return "A" if lon < 0.0 else "B"
    if lat >= _UTM_NORTH_LIMIT_DEG:
        return "Y" if lon < 0.0 else "Z"
    return _BANDS[min(math.floor((lat + 80.0) / 8.0), len(_BANDS) - 1)]


@dataclass(frozen=True, slots=True)
class UtmPoint:
    """A position on a UTM or UPS grid.

    ``zone`` is 1-60 for UTM and :data:`UPS_ZONE` (0) for UPS; ``northern`` tells the hemisphere
    (the grid's false northing); ``band`` is the latitude band letter of the position itself
    (informative: a forced zone keeps the position's own band).
    """

    easting_m: float
    northing_m: float
    zone: int
    northern: bool
    band: str
    convergence_deg: float

    @property
    def zone_name(self) -> str:
        """``"31U"``, ``"59G"``; for UPS just the band (``"Z"``)."""
        return self.band if self.zone == UPS_ZONE else f"{self.zone}{self.band}"


def _check_zone(zone: int, northern: bool) -> None:
    if isinstance(zone, bool) or not isinstance(zone, int) or not 0 <= zone <= 60:
        raise DataError(f"A UTM zone must be an integer from 1 to 60 (0 for UPS). Got {zone!r}.")
    if not isinstance(northern, bool):
        raise DataError(f"The hemisphere flag 'northern' must be a boolean. Got {northern!r}.")


@functools.lru_cache(maxsize=64)
def _grid(zone: int, northern: bool) -> tuple[Transformer, Transformer, Proj]:
    """(geodetic -> grid, grid -> geodetic, projection) of a zone, longitude-first."""
    if zone == UPS_ZONE:
        code = 32661 if northern else 32761
    else:
        code = (32600 if northern else 32700) + zone
    crs = CRS.from_epsg(code)
    geodetic = CRS.from_epsg(4326)
    forward = Transformer.from_crs(geodetic, crs, always_xy=True)
    inverse = Transformer.from_crs(crs, geodetic, always_xy=True)
    return forward, inverse, Proj(crs)


def meridian_convergence_deg(lat_deg: float, lon_deg: float, zone: int, northern: bool) -> float:
    """Meridian convergence (degrees, grid north clockwise from true north) in a given zone."""
    lat, lon = _check_lat_lon(lat_deg, lon_deg)
    _check_zone(zone, northern)
    _, _, projection = _grid(zone, northern)
    try:
        factors = projection.get_factors(lon, lat)
    except ProjError as err:
        raise DataError(
            f"Cannot compute the meridian convergence at ({lat}, {lon}): {err}"
        ) from err
    value = float(factors.meridian_convergence)
    if not math.isfinite(value):
        raise DataError(f"No meridian convergence at ({lat}, {lon}) in zone {zone}.")
    return value


def utm_xy_from_geodetic(
    lat_deg: float, lon_deg: float, zone: int, northern: bool
) -> tuple[float, float]:
    """Easting and northing (metres) of a position in a given zone, without the convergence.

    The fast path of :func:`utm_from_geodetic` for many positions in one known zone.

    Raises:
        DataError: as :func:`utm_from_geodetic`.
    """
    lat, lon = _check_lat_lon(lat_deg, lon_deg)
    _check_zone(zone, northern)
    forward, _, _ = _grid(zone, northern)
    try:
        easting, northing = forward.transform(lon, lat, errcheck=True)
    except ProjError as err:
        raise DataError(f"Cannot project ({lat}, {lon}) into UTM zone {zone}: {err}") from err
    if not (math.isfinite(easting) and math.isfinite(northing)):
        raise DataError(f"Cannot project ({lat}, {lon}) into UTM zone {zone}.")
    return float(easting), float(northing)


def utm_from_geodetic(
    lat_deg: float,
    lon_deg: float,
    *,
    zone: int | None = None,
    northern: bool | None = None,
) -> UtmPoint:
    """The UTM (or UPS) grid position of a latitude and longitude.

    Args:
        lat_deg, lon_deg: WGS 84 position in degrees.
        zone: force this zone (1-60, or 0 for UPS) instead of the standard one; far outside its
            own six degrees a zone's grid distorts, but stays continuous.
        northern: force the hemisphere (false northing); by default the position's own.

    Raises:
        DataError: for a latitude or longitude out of range or not finite, an invalid zone, or
            a position the projection cannot represent.
    """
    lat, lon = _check_lat_lon(lat_deg, lon_deg)
    chosen_zone = utm_zone_of(lat, lon) if zone is None else zone
    chosen_north = (lat >= 0.0) if northern is None else northern
    easting, northing = utm_xy_from_geodetic(lat, lon, chosen_zone, chosen_north)
    return UtmPoint(
        easting_m=easting,
        northing_m=northing,
        zone=chosen_zone,
        northern=chosen_north,
        band=utm_band(lat, lon),
        convergence_deg=meridian_convergence_deg(lat, lon, chosen_zone, chosen_north),
    )


def geodetic_from_utm(
    easting_m: float, northing_m: float, zone: int, northern: bool
) -> tuple[float, float]:
    """Latitude and longitude (degrees) of a grid position in ``zone`` and hemisphere.

    Raises:
        DataError: for a value that is not finite, an invalid zone, or a grid position that the
            inverse projection cannot map back.
    """
    _check_zone(zone, northern)
    e, n = float(easting_m), float(northing_m)
    if not (math.isfinite(e) and math.isfinite(n)):
        raise DataError(f"A grid position must be finite. Got easting {e}, northing {n}.")
    _, inverse, _ = _grid(zone, northern)
    try:
        lon, lat = inverse.transform(e, n, errcheck=True)
    except ProjError as err:
        raise DataError(
            f"Cannot invert the grid position ({e}, {n}) of zone {zone}: {err}"
        ) from err
    if not (math.isfinite(lat) and math.isfinite(lon)):
        raise DataError(f"The grid position ({e}, {n}) of zone {zone} has no latitude/longitude.")
    return float(lat), float(lon)


@functools.lru_cache(maxsize=16)
def _tangent_plane(lat: float, lon: float, alt: float) -> Transformer:
    pipeline = (
        "+proj=pipeline +step +proj=axisswap +order=2,1 +step +proj=unitconvert "
        "+xy_in=deg +xy_out=rad +step +proj=cart +ellps=WGS84 "
        f"+step +proj=topocentric +ellps=WGS84 +lat_0={lat!r} +lon_0={lon!r} +h_0={alt!r}"
    )
    return Transformer.from_pipeline(pipeline)


class LocalTangentPlane:
    """East-North-Up coordinates (metres) around a datum, on the WGS 84 ellipsoid.

    Exact (no flat-earth approximation): positions go through Earth-centred coordinates and are
    rotated into the datum's tangent plane, so a round trip is exact to well below a millimetre
    at any distance.
    """

    def __init__(self, lat_deg: float, lon_deg: float, altitude_m: float = 0.0) -> None:
        lat, lon = _check_lat_lon(lat_deg, lon_deg)
        alt = float(altitude_m)
        if not math.isfinite(alt):
            raise DataError(f"The datum altitude must be finite. Got {alt}.")
        self.lat_deg = lat
        self.lon_deg = lon
        self.altitude_m = alt
        self._transformer = _tangent_plane(lat, lon, alt)

    def __repr__(self) -> str:
        return f"LocalTangentPlane({self.lat_deg!r}, {self.lon_deg!r}, {self.altitude_m!r})"

    def enu_from_geodetic(
        self, lat_deg: float, lon_deg: float, altitude_m: float = 0.0
    ) -> FloatArray:
        """East, north, up (metres) of a geodetic position, as an array of shape (3,)."""
        lat, lon = _check_lat_lon(lat_deg, lon_deg)
        alt = float(altitude_m)
        if not math.isfinite(alt):
            raise DataError(f"An altitude must be finite. Got {alt}.")
        try:
            e, n, u = self._transformer.transform(lat, lon, alt, errcheck=True)
        except ProjError as err:
            raise DataError(f"Cannot convert ({lat}, {lon}, {alt}) to ENU: {err}") from err
        return np.array([e, n, u], dtype=np.float64)

    def geodetic_from_enu(
        self, east_m: float, north_m: float, up_m: float = 0.0
    ) -> tuple[float, float, float]:
        """Latitude, longitude (degrees) and altitude (metres) of an ENU position."""
        e, n, u = float(east_m), float(north_m), float(up_m)
        if not (math.isfinite(e) and math.isfinite(n) and math.isfinite(u)):
            raise DataError(f"An ENU position must be finite. Got ({e}, {n}, {u}).")
        try:
            lat, lon, alt = self._transformer.transform(e, n, u, direction="INVERSE", errcheck=True)
        except ProjError as err:
            raise DataError(f"Cannot convert the ENU position ({e}, {n}, {u}): {err}") from err
        return float(lat), float(lon), float(alt)


_WGS84 = Geod(ellps="WGS84")


def geodesic_distance_m(
    lat1_deg: float, lon1_deg: float, lat2_deg: float, lon2_deg: float
) -> float:
    """The shortest distance (metres) between two positions on the WGS 84 ellipsoid."""
    lat1, lon1 = _check_lat_lon(lat1_deg, lon1_deg)
    lat2, lon2 = _check_lat_lon(lat2_deg, lon2_deg)
    _, _, distance = _WGS84.inv(lon1, lat1, lon2, lat2)
    return float(distance)


class CartesianGrid:
    """A UTM/UPS zone or a local ENU plane, chosen once around a datum.

    Args:
        lat_deg, lon_deg, altitude_m: the datum.
        local: use an East-North-Up plane around the datum instead of UTM.
        zone: force this (zone, northern) instead of the datum's own.
    """

    def __init__(
        self,
        lat_deg: float,
        lon_deg: float,
        altitude_m: float,
        *,
        local: bool = False,
        zone: tuple[int, bool] | None = None,
    ) -> None:
        self.local = local
        self._convergence: dict[tuple[int, int], float] = {}
        if local:
            self._plane: LocalTangentPlane | None = LocalTangentPlane(lat_deg, lon_deg, altitude_m)
            self.zone, self.northern = -1, lat_deg >= 0.0
            self.name = f"local ENU at ({lat_deg:.7f}, {lon_deg:.7f})"
        else:
            self._plane = None
            point = utm_from_geodetic(
                lat_deg,
                lon_deg,
                zone=None if zone is None else zone[0],
                northern=None if zone is None else zone[1],
            )
            self.zone, self.northern = point.zone, point.northern
            self.name = f"UTM zone {point.zone}{'N' if point.northern else 'S'}"

    def from_geodetic(
        self, lat_deg: float, lon_deg: float, altitude_m: float
    ) -> tuple[FloatArray, float]:
        """Grid position (x, y, z) in metres and the convergence (radians) at the position."""
        if self._plane is not None:
            return self._plane.enu_from_geodetic(lat_deg, lon_deg, altitude_m), 0.0
        easting, northing = utm_xy_from_geodetic(lat_deg, lon_deg, self.zone, self.northern)
        xyz = np.array([easting, northing, float(altitude_m)])
        return xyz, self.convergence_rad(lat_deg, lon_deg)

    def to_geodetic(self, xyz: npt.ArrayLike) -> tuple[float, float, float]:
        """Latitude, longitude (degrees) and altitude (metres) of a grid position."""
        p = np.asarray(xyz, dtype=np.float64)
        if self._plane is not None:
            return self._plane.geodetic_from_enu(float(p[0]), float(p[1]), float(p[2]))
        lat, lon = geodetic_from_utm(float(p[0]), float(p[1]), self.zone, self.northern)
        return lat, lon, float(p[2])

    def convergence_rad(self, lat_deg: float, lon_deg: float) -> float:
        """Rotation from ENU to grid axes at a position (0 on a local plane).

        Computed once per cell of 0.001 degrees (about 100 m), over which it changes by less
        than 1e-5 rad: it only rotates covariances.
        """
        if self._plane is not None:
            return 0.0
        cell = (round(lat_deg * 1000.0), round(lon_deg * 1000.0))
        cached = self._convergence.get(cell)
        if cached is None:
            gamma = meridian_convergence_deg(lat_deg, lon_deg, self.zone, self.northern)
            cached = self._convergence[cell] = math.radians(gamma)
        return cached
