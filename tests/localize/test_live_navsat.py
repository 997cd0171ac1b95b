"""LiveNavSat: the navsat node logic the ROS 1 and ROS 2 nodes share, without a client library."""

from __future__ import annotations

import math

import numpy as np
import pytest

from roboloc.config import parse_live_navsat_params
from roboloc.errors import ConfigError, DataError
from roboloc.geo import LocalTangentPlane
from roboloc.localize.live_navsat import LiveNavSat

DATUM = (42.3758, -71.1474)
PLANE = LocalTangentPlane(DATUM[0], DATUM[1], 0.0)


def _live(**extra: object) -> LiveNavSat:
    params: dict[str, object] = {
        "wait_for_datum": True,
        "datum": [*DATUM, 0.0],
        "use_local_cartesian": True,
        "broadcast_cartesian_transform": True,
        **extra,
    }
    return LiveNavSat(parse_live_navsat_params(params, source="test", node_name="/navsat"))


def test_an_unreadable_message_is_read_and_dropped_with_its_reason() -> None:
    live = _live()
    assert live.read(object(), "nav_msgs/msg/Odometry", "odometry/filtered") is None
    stats = live.navsat.diagnostics.topics["odometry/filtered"]
    assert (stats.read, stats.dropped["unreadable message"]) == (1, 1)
    live.handle_odometry(None, topic="odometry/filtered")  # nothing to handle: no new count
    assert stats.read == 1
    assert live.handle_fix(None) == []  # nothing to publish


def test_the_cartesian_transform_goes_out_once_per_transform() -> None:
    live = _live()
    assert not live.waits_for_datum
    first = live.broadcast()
    assert first is not None
    assert (first.parent, first.child) == ("odom", "local_enu")
    assert live.broadcast() is None  # the same transform again: nothing new
    live.set_datum(*PLANE.geodetic_from_enu(100.0, 0.0, 0.0)[:2], math.nan, (0, 0, 0, 1))
    moved = live.broadcast()
    assert moved is not None and moved.parent_from_child is not first.parent_from_child
    reversed_ = _live(broadcast_cartesian_transform_as_parent_frame=True).broadcast()
    assert reversed_ is not None and (reversed_.parent, reversed_.child) == ("local_enu", "odom")
    assert _live(broadcast_cartesian_transform=False).broadcast() is None


def test_from_ll_to_ll_and_their_checks() -> None:
    live = _live()
    north = PLANE.geodetic_from_enu(0.0, 10.0, 0.0)
    xyz = live.from_ll(north[0], north[1], math.nan)  # unknown altitude: taken as 0
    np.testing.assert_allclose(xyz, [0.0, 10.0, 0.0], atol=1e-3)
    lat, lon, _ = live.to_ll(xyz)
    assert (lat, lon) == pytest.approx(north[:2], abs=1e-9)
    with pytest.raises(DataError, match=r"fromLL: latitude/longitude .* is not finite"):
        live.from_ll(math.nan, DATUM[1], 0.0)
    with pytest.raises(DataError, match="the datum's orientation is invalid"):
        live.set_datum(*DATUM, 0.0, (0.0, 0.0, 0.0, 0.0))


def test_waiting_for_a_datum_and_the_reports() -> None:
    live = LiveNavSat(
        parse_live_navsat_params({"wait_for_datum": True}, source="test", node_name="/navsat")
    )
    assert live.waits_for_datum and live.transform_text() is None and live.broadcast() is None
    state = live.diagnostics_state()
    assert state["transform"] == "not known yet" and state["odometry/gps published"] == 0
    live.set_datum(*DATUM, 0.0, (0.0, 0.0, 0.0, 1.0))
    text = live.transform_text()
    assert text is not None and text.startswith("transform from datum")
    assert "transform from datum" in live.summary("/navsat")
    assert live.summary("/navsat").startswith("/navsat: per-topic counts")


def test_set_utm_zone_forces_the_zone_of_the_next_grid() -> None:
    live = LiveNavSat(
        parse_live_navsat_params({"wait_for_datum": True}, source="test", node_name="/navsat")
    )
    assert live.set_utm_zone("18T") is True  # no transform yet: applies at once
    live.set_datum(*DATUM, 0.0, (0.0, 0.0, 0.0, 1.0))  # the datum lies in zone 19
    assert live.navsat.grid is not None and live.navsat.grid.zone == 18
    assert live.set_utm_zone("19T") is False  # from the next transform on
    with pytest.raises(ConfigError, match="'utm_zone' parameter must be a zone number"):
        live.set_utm_zone("99Z")
