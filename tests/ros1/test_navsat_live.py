"""The navsat node's pieces that need no ROS master: parameters, the datum hook, the command,
and (with rospy installed) its messages and the peer's service types."""

from __future__ import annotations

import io
import math
from pathlib import Path

import numpy as np
import pytest

from roboloc.cli import EXIT_CONFIG, main
from roboloc.commands.ros1 import split_mode
from roboloc.config import Datum, load_navsat_file, parse_live_navsat_params, parse_navsat_params
from roboloc.core.state import STATE_SIZE, Gaussian
from roboloc.errors import ConfigError, DataError
from roboloc.geo import LocalTangentPlane
from roboloc.io import to_record
from roboloc.ros1._navsat_params import navsat_config_from_params
from roboloc.sensing.messages import NavSatFixMsg, OdometryMsg
from roboloc.sensing.navsat import NavSatTransform

from ._ros import missing_ros

ROOT = Path(__file__).resolve().parents[2]
EXAMPLE = ROOT / "examples" / "gps" / "dual_ekf_navsat_test1.yaml"
DATUM = (42.3758, -71.1474)
PLANE = LocalTangentPlane(DATUM[0], DATUM[1], 0.0)
T0_NS = 1_000 * 1_000_000_000
_missing = missing_ros()
needs_ros = pytest.mark.skipif(_missing is not None, reason=_missing or "")


def _fix(seconds: float, east_m: float = 0.0, north_m: float = 0.0) -> NavSatFixMsg:
    lat, lon, alt = PLANE.geodetic_from_enu(east_m, north_m, 0.0)
    return NavSatFixMsg(
        stamp_ns=T0_NS + round(seconds * 1e9),
        frame_id="/gps",
        status=0,
        latitude_deg=lat,
        longitude_deg=lon,
        altitude_m=alt,
        position_covariance=np.diag([1.0, 1.0, 4.0]),
        covariance_type=2,
    )


def _estimate(seconds: float, x: float = 0.0, y: float = 0.0, yaw: float = 0.0) -> Gaussian:
    state = np.zeros(STATE_SIZE)
    state[0], state[1], state[5] = x, y, yaw
    return Gaussian(T0_NS * 1e-9 + seconds, state, np.eye(STATE_SIZE) * 0.1)


# -- parameters ---------------------------------------------------------------------------------
def test_misspelled_key_from_the_parameter_server_names_it_and_the_node() -> None:
    with pytest.raises(
        ConfigError, match=r"'yaw_ofset' in the ROS parameter server .*/navsat"
    ) as e:
        navsat_config_from_params({"yaw_ofset": 0.1}, node_name="/navsat")
    assert "Did you mean 'yaw_offset'?" in str(e.value)


def test_parameter_server_values_are_checked() -> None:
    with pytest.raises(ConfigError, match="frequency"):
        navsat_config_from_params({"frequency": -1.0}, node_name="/navsat")
    with pytest.raises(ConfigError, match="must hold parameters"):
        navsat_config_from_params([1, 2], node_name="/navsat")
    # an empty namespace is the peer's defaults
    assert navsat_config_from_params({}, node_name="/navsat").heading_source == "imu"


def test_wait_for_datum_without_a_datum_waits_for_the_service_live() -> None:
    with pytest.raises(ConfigError, match="no 'datum' is given"):
        parse_navsat_params({"wait_for_datum": True})  # offline: nothing to wait for
    config = parse_live_navsat_params({"wait_for_datum": True}, source="s", node_name="n")
    assert config.wait_for_datum and config.datum is None and config.heading_source == "datum"
    with pytest.raises(ConfigError, match="'use_gps_course' and 'wait_for_datum'"):
        parse_live_navsat_params(
            {"wait_for_datum": True, "use_gps_course": True}, source="s", node_name="n"
        )
    with pytest.raises(ConfigError, match="Unknown navsat_transform parameter 'dataum'"):
        parse_live_navsat_params({"wait_for_datum": True, "dataum": 1}, source="s", node_name="n")


def test_the_example_file_gives_its_navsat_node_and_static_transforms() -> None:
    config, statics = load_navsat_file(EXAMPLE)
    assert config.node_name == "navsat_transform" and config.gps_topic == "/fix"
    assert config.use_gps_course and config.publish_filtered_gps
    assert config.broadcast_cartesian_transform  # from the ROS 1 name broadcast_utm_transform
    assert {(s.parent, s.child) for s in statics} == {
        ("base_link", "imu_link"),
        ("base_link", "gps"),
    }
    assert load_navsat_file(EXAMPLE, node="navsat_transform")[0].node_name == "navsat_transform"
    with pytest.raises(ConfigError, match="no navsat_transform node 'gps'"):
        load_navsat_file(EXAMPLE, node="gps")


def test_flat_yaml_and_launch_xml(tmp_path: Path) -> None:
    flat = tmp_path / "navsat.yaml"
    flat.write_text("frequency: 5\nwait_for_datum: true\nzero_altitude: true\n")
    config, statics = load_navsat_file(flat)
    assert config.frequency == 5.0 and config.heading_source == "datum" and not statics
    launch = tmp_path / "gps.launch"
    launch.write_text(
        '<launch><node pkg="robot_localization" type="navsat_transform_node" name="navsat">'
        '<param name="yaw_offset" value="1.5"/><param name="delay" value="2"/></node>'
        '<node pkg="tf2_ros" type="static_transform_publisher" name="gps_tf" '
        'args="0.1 0 0.5 0 0 0 base_link gps"/></launch>'
    )
    config, statics = load_navsat_file(launch)
    assert (config.node_name, config.yaw_offset, config.delay) == ("navsat", 1.5, 2.0)
    assert [(s.parent, s.child) for s in statics] == [("base_link", "gps")]
    bad = tmp_path / "bad.yaml"
    bad.write_text("frequency: 5\nuse_odometry_yaww: true\n")
    with pytest.raises(ConfigError, match="Did you mean 'use_odometry_yaw'"):
        load_navsat_file(bad)


# -- the datum hook (the datum service) ---------------------------------------------------------
def test_set_datum_equals_a_configured_datum() -> None:
    yaw = 0.3
    params = {"use_local_cartesian": True, "magnetic_declination_radians": 0.1}
    configured = NavSatTransform(
        parse_navsat_params({**params, "wait_for_datum": True, "datum": [*DATUM, yaw]}),
        world_frame="map",
        base_link_frame="base_link",
    )
    live = NavSatTransform(
        parse_live_navsat_params({**params, "wait_for_datum": True}, source="s", node_name="n"),
        world_frame="map",
        base_link_frame="base_link",
    )
    live.add_odometry(_estimate(0.0))
    assert live.add_fix(_fix(0.0, 3.0, 4.0)) is None  # waits for the service
    assert live.stats.waiting["waiting for a datum (the datum service)"] == 1
    transform = live.set_datum(Datum(DATUM[0], DATUM[1], yaw))
    assert transform.source == "datum"
    assert configured.transform is not None
    mine, theirs = transform.world_from_cartesian, configured.transform.world_from_cartesian
    np.testing.assert_allclose(mine.rotation, theirs.rotation, atol=1e-12)
    np.testing.assert_allclose(mine.translation, theirs.translation, atol=1e-9)
    # the robot stood at the world origin facing yaw (+ declination): a fix 10 m along that
    # heading is 10 m along the world's x axis
    heading = yaw + 0.1
    measurement = live.add_fix(_fix(1.0, 10 * math.cos(heading), 10 * math.sin(heading)))
    assert measurement is not None
    np.testing.assert_allclose(measurement.pose.position[:2], [10.0, 0.0], atol=1e-6)
    np.testing.assert_allclose(live.from_ll(*DATUM), [0.0, 0.0, 0.0], atol=1e-6)


def test_set_datum_replaces_an_earlier_transform_and_checks_its_input() -> None:
    navsat = NavSatTransform(
        parse_navsat_params({"use_local_cartesian": True, "use_odometry_yaw": True}),
        world_frame="map",
        base_link_frame="base_link",
    )
    navsat.add_odometry(_estimate(0.0, x=5.0, y=5.0))
    assert navsat.add_fix(_fix(0.0)) is not None
    np.testing.assert_allclose(navsat.from_ll(*DATUM)[:2], [5.0, 5.0], atol=1e-6)
    navsat.set_datum(Datum(DATUM[0], DATUM[1], 0.0), altitude_m=12.0)
    np.testing.assert_allclose(navsat.from_ll(DATUM[0], DATUM[1], 12.0), 0.0, atol=1e-6)
    for bad in (Datum(math.nan, 0.0, 0.0), Datum(0.0, 0.0, math.inf), Datum(91.0, 0.0, 0.0)):
        with pytest.raises(DataError, match="set_datum"):
            navsat.set_datum(bad)
    with pytest.raises(DataError, match="finite"):
        navsat.set_datum(Datum(0.0, 0.0, 0.0), altitude_m=math.nan)


# -- the command --------------------------------------------------------------------------------
def test_navsat_mode_is_the_first_argument() -> None:
    assert split_mode(["navsat", "gps.yaml", "__name:=n"]) == (True, ["gps.yaml", "__name:=n"])
    assert split_mode(["ekf.yaml"]) == (False, ["ekf.yaml"])
    assert split_mode(["./navsat"]) == (False, ["./navsat"])


def test_bad_navsat_file_fails_before_ros_starts(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = tmp_path / "gps.yaml"
    path.write_text("frequency: 10\nzero_altitud: true\n")
    assert main(["ros1", "navsat", str(path), "__name:=navsat"]) == EXIT_CONFIG
    assert "Unknown navsat_transform parameter 'zero_altitud'" in capsys.readouterr().err


def test_reorder_window_is_a_filter_option(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["ros1", "--reorder-window", "0.1", "navsat"]) == EXIT_CONFIG
    assert "--reorder-window is an option of the filter node" in capsys.readouterr().err


# -- messages and service types (rospy) ---------------------------------------------------------
@needs_ros
def test_service_types_have_the_md5_sums_ros_generates() -> None:
    from roboloc.ros1._srv import (
        from_ll_service_class,
        set_datum_service_class,
        to_ll_service_class,
    )

    # the sums of robot_localization's services as ROS's generators compute them (from the
    # peer's generated code; geographic_msgs is not in Debian either, so these also check
    # GeoPoint and GeoPose)
    assert set_datum_service_class()._md5sum == "fe903ca95d0210defda73a1629604439"
    assert to_ll_service_class()._md5sum == "ad0cbea3b8423e9ccf1b2ebeefc50b92"
    assert from_ll_service_class()._md5sum == "a6cd7064e35acbe3e4c3ac3dc5fd8265"
    request = set_datum_service_class()._request_class()
    request.geo_pose.position.latitude = 42.0
    request.geo_pose.orientation.w = 1.0
    buffer = io.BytesIO()
    request.serialize(buffer)
    assert len(buffer.getvalue()) == 7 * 8  # three float64 of GeoPoint, four of the quaternion


@needs_ros
def test_gps_odometry_and_filtered_fix_round_trip() -> None:
    from roboloc.ros1.navsat_node import navsat_fix_message, odometry_record_message

    navsat = NavSatTransform(
        parse_navsat_params({"use_local_cartesian": True, "use_odometry_yaw": True}),
        world_frame="map",
        base_link_frame="base_link",
    )
    navsat.add_odometry(_estimate(0.0, x=1.0, y=2.0, yaw=0.4))
    measurement = navsat.add_fix(_fix(0.5, 3.0, -2.0))
    assert measurement is not None
    msg = odometry_record_message(measurement)
    back = to_record(msg, msg._type, topic="odometry/gps")
    assert isinstance(back, OdometryMsg)
    assert back.stamp_ns == measurement.stamp_ns
    assert (back.frame_id, back.child_frame_id) == ("map", "base_link")
    np.testing.assert_allclose(back.pose.position, measurement.pose.position)
    np.testing.assert_allclose(back.pose.covariance, measurement.pose.covariance)
    fix = navsat.filtered_gps()
    assert fix is not None
    fix_msg = navsat_fix_message(fix)
    fix_back = to_record(fix_msg, fix_msg._type, topic="gps/filtered")
    assert isinstance(fix_back, NavSatFixMsg)
    assert (fix_back.stamp_ns, fix_back.status, fix_back.covariance_type) == (
        fix.stamp_ns,
        fix.status,
        fix.covariance_type,
    )
    assert (fix_back.latitude_deg, fix_back.longitude_deg) == (fix.latitude_deg, fix.longitude_deg)
    np.testing.assert_allclose(fix_back.position_covariance, fix.position_covariance)


@needs_ros
def test_estimate_from_filtered_odometry() -> None:
    from roboloc.ros1._messages import odometry_message
    from roboloc.ros1.navsat_node import estimate_from_odometry

    rng = np.random.default_rng(3)
    x = rng.normal(size=STATE_SIZE)
    a = rng.normal(size=(STATE_SIZE, STATE_SIZE))
    estimate = Gaussian(1234.5, x, a @ a.T + np.eye(STATE_SIZE))
    msg = odometry_message(estimate, world_frame="map", child_frame="base_link")
    record = to_record(msg, msg._type, topic="odometry/filtered")
    assert isinstance(record, OdometryMsg)
    back = estimate_from_odometry(record)
    assert back.stamp == pytest.approx(1234.5, abs=1e-9)
    np.testing.assert_allclose(back.x[:3], x[:3])
    np.testing.assert_allclose(
        np.angle(np.exp(1j * (back.x[3:6] - x[3:6]))), 0.0, atol=1e-9
    )  # the same orientation (rpy may take the other branch)
    np.testing.assert_allclose(back.x[6:12], x[6:12])
    np.testing.assert_allclose(back.P[:12, :12][:6, :6], estimate.P[:6, :6])
    bad = to_record(msg, msg._type, topic="odometry/filtered")
    assert isinstance(bad, OdometryMsg)
    bad.pose.position[0] = math.nan
    with pytest.raises(DataError, match="NaN or infinite"):
        estimate_from_odometry(bad)
