"""Geodesy: the peer's reference conversions, round trips, zones, hemispheres, forced zones."""

from __future__ import annotations

import math

import numpy as np
import pytest

from roboloc.errors import DataError
from roboloc.geo import (
    UPS_ZONE,
    LocalTangentPlane,
    geodesic_distance_m,
    geodetic_from_utm,
    meridian_convergence_deg,
    utm_band,
    utm_from_geodetic,
    utm_xy_from_geodetic,
    utm_zone_of,
)

# (lat, lon) -> zone name, northing, easting, convergence (deg): the peer's test values
REFERENCE = [
    ((51.423964, 5.494271), "31U", 5699924.709, 673409.989, 1.950),
    ((-43.530955, 172.636645), "59G", 5178919.718, 632246.802, -1.127),
]


@pytest.mark.parametrize(("lat_lon", "zone", "northing", "easting", "gamma"), REFERENCE)
def test_reference_conversions(
    lat_lon: tuple[float, float], zone: str, northing: float, easting: float, gamma: float
) -> None:
    point = utm_from_geodetic(*lat_lon)
    assert point.zone_name == zone
    assert point.northing_m == pytest.approx(northing, abs=1e-2)
    assert point.easting_m == pytest.approx(easting, abs=1e-2)
    # the peer asserts the convergence to 1e-5 of its printed three decimals
    assert round(point.convergence_deg, 3) == pytest.approx(gamma, abs=1e-5)
    assert point.northern == (lat_lon[0] >= 0.0)


def test_convergence_sign_is_grid_north_clockwise_from_true_north() -> None:
    """A step due north, projected, must point grid_yaw = 90 deg + gamma."""
    for lat, lon in ((51.423964, 5.494271), (-43.530955, 172.636645), (42.37, -71.15)):
        a = utm_from_geodetic(lat, lon)
        b = utm_from_geodetic(lat + 1e-5, lon, zone=a.zone, northern=a.northern)
        grid_yaw = math.degrees(math.atan2(b.northing_m - a.northing_m, b.easting_m - a.easting_m))
        assert grid_yaw == pytest.approx(90.0 + a.convergence_deg, abs=1e-4)


@pytest.mark.parametrize(
    ("lat", "lon"),
    [
        (51.423964, 5.494271),
        (-43.530955, 172.636645),
        (0.0, 0.0),
        (-0.000001, -179.99),
        (83.9, 100.0),
        (-79.9, -60.0),
        (60.0, 5.0),
        (88.0, 45.0),
        (-85.0, -120.0),
    ],
)
def test_round_trip_to_a_millimetre(lat: float, lon: float) -> None:
    point = utm_from_geodetic(lat, lon)
    back_lat, back_lon = geodetic_from_utm(
        point.easting_m, point.northing_m, point.zone, point.northern
    )
    again = utm_from_geodetic(back_lat, back_lon, zone=point.zone, northern=point.northern)
    assert again.easting_m == pytest.approx(point.easting_m, abs=1e-3)
    assert again.northing_m == pytest.approx(point.northing_m, abs=1e-3)
    assert geodesic_distance_m(lat, lon, back_lat, back_lon) < 1e-3


@pytest.mark.parametrize(
    ("lat", "lon", "zone", "band"),
    [
        (0.0, -180.0, 1, "N"),
        (0.0, 179.999, 60, "N"),
        (0.0, 180.0, 1, "N"),  # 180 E is 180 W
        (10.0, 5.999999, 31, "P"),
        (10.0, 6.0, 32, "P"),
        (-0.000001, 3.0, 31, "M"),
        (59.0, 4.0, 32, "V"),  # south Norway
        (59.0, 2.9, 31, "V"),
        (65.0, 4.0, 31, "W"),
        (78.0, 8.0, 31, "X"),  # Svalbard
        (78.0, 10.0, 33, "X"),
        (78.0, 22.0, 35, "X"),
        (78.0, 40.0, 37, "X"),
        (78.0, 43.0, 38, "X"),
        (-80.0, 10.0, 32, "C"),
        (83.999, 10.0, 33, "X"),
        (84.0, 10.0, UPS_ZONE, "Z"),
        (84.0, -10.0, UPS_ZONE, "Y"),
        (-80.0001, 10.0, UPS_ZONE, "B"),
        (-80.0001, -10.0, UPS_ZONE, "A"),
    ],
)
def test_zone_boundaries(lat: float, lon: float, zone: int, band: str) -> None:
    assert utm_zone_of(lat, lon) == zone
    assert utm_band(lat, lon) == band
    point = utm_from_geodetic(lat, lon)
    assert point.zone == zone
    assert point.zone_name == (band if zone == UPS_ZONE else f"{zone}{band}")


def test_southern_hemisphere_has_the_false_northing() -> None:
    north = utm_from_geodetic(0.000001, 9.0)
    south = utm_from_geodetic(-0.000001, 9.0)
    assert (north.northern, south.northern) == (True, False)
    assert north.northing_m == pytest.approx(0.11, abs=0.01)
    assert south.northing_m == pytest.approx(10_000_000.0 - 0.11, abs=0.01)
    # forced into the northern grid, a southern point gets a negative northing, continuous
    forced = utm_from_geodetic(-0.000001, 9.0, northern=True)
    assert forced.northing_m == pytest.approx(-0.11, abs=0.01)


def test_forced_zone_is_continuous_across_a_boundary() -> None:
    lat = 42.0
    lons = np.linspace(5.99, 6.01, 21)  # crosses the 31/32 boundary at 6 E
    standard = {utm_zone_of(lat, lon) for lon in lons}
    assert standard == {31, 32}
    eastings = [utm_from_geodetic(lat, lon, zone=31).easting_m for lon in lons]
    steps = np.diff(eastings)
    assert np.all(steps > 0) and np.ptp(steps) < 1e-3  # even steps, no jump
    own = utm_from_geodetic(lat, 6.01)
    forced = utm_from_geodetic(lat, 6.01, zone=31)
    assert (own.zone, forced.zone) == (32, 31)
    assert own.band == forced.band == "T"
    back = geodetic_from_utm(forced.easting_m, forced.northing_m, 31, True)
    assert back == pytest.approx((lat, 6.01), abs=1e-9)
    assert utm_xy_from_geodetic(lat, 6.01, 31, True) == (forced.easting_m, forced.northing_m)
    assert meridian_convergence_deg(lat, 6.01, 31, True) == forced.convergence_deg


def test_ups_convergence_is_the_longitude_in_the_north() -> None:
    assert utm_from_geodetic(86.0, 30.0).convergence_deg == pytest.approx(30.0, abs=1e-9)


def test_local_tangent_plane() -> None:
    plane = LocalTangentPlane(42.3758, -71.1474, 7.0)
    assert plane.enu_from_geodetic(42.3758, -71.1474, 7.0) == pytest.approx([0, 0, 0], abs=1e-6)
    north = plane.enu_from_geodetic(42.3768, -71.1474, 7.0)
    assert north[0] == pytest.approx(0.0, abs=1e-6)
    assert north[1] == pytest.approx(111.08, abs=0.01)  # 0.001 deg of latitude at 42 N
    assert north[2] < 0.0  # the ellipsoid curves away below the tangent plane
    up = plane.enu_from_geodetic(42.3758, -71.1474, 17.0)
    assert up == pytest.approx([0, 0, 10], abs=1e-6)
    for enu in ([1000.0, -2000.0, 30.0], [0.001, 0.0, 0.0], [-50_000.0, 20_000.0, -100.0]):
        lat, lon, alt = plane.geodetic_from_enu(*enu)
        assert plane.enu_from_geodetic(lat, lon, alt) == pytest.approx(enu, abs=1e-3)


@pytest.mark.parametrize(
    ("lat", "lon", "match"),
    [
        (math.nan, 0.0, "latitude"),
        (91.0, 0.0, "latitude"),
        (0.0, math.inf, "longitude"),
        (0.0, -181.0, "longitude"),
    ],
)
def test_bad_positions(lat: float, lon: float, match: str) -> None:
    with pytest.raises(DataError, match=match):
        utm_from_geodetic(lat, lon)
    with pytest.raises(DataError, match=match):
        LocalTangentPlane(lat, lon)


def test_bad_zones_and_values() -> None:
    with pytest.raises(DataError, match="zone must be an integer from 1 to 60"):
        utm_from_geodetic(10.0, 10.0, zone=61)
    with pytest.raises(DataError, match="zone must be an integer"):
        geodetic_from_utm(500000.0, 0.0, True, True)
    with pytest.raises(DataError, match="must be finite"):
        geodetic_from_utm(math.nan, 0.0, 31, True)
    with pytest.raises(DataError, match="ENU position must be finite"):
        LocalTangentPlane(0.0, 0.0).geodetic_from_enu(math.nan, 0.0)
    with pytest.raises(DataError, match="altitude must be finite"):
        LocalTangentPlane(0.0, 0.0).enu_from_geodetic(0.0, 0.0, math.inf)
