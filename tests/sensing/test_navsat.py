"""The navsat transform on synthetic fixes: parameters, headings, lever arm, covariance, faults."""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np
import pytest

from roboloc.config import NavSatConfig, parse_navsat_params
from roboloc.core.state import STATE_SIZE, Gaussian
from roboloc.errors import ConfigError, DataError
from roboloc.frames import Transform, TransformTree, quaternion_from_rpy
from roboloc.geo import LocalTangentPlane
from roboloc.sensing.messages import NavSatFixMsg, TransformMsg
from roboloc.sensing.navsat import NavSatTransform, course_yaw_offsets

from .._records import NS_PER_S, T0_NS, imu_msg

DATUM = (42.3758, -71.1474, 10.0)
PLANE = LocalTangentPlane(*DATUM)


def navsat_config(**params: object) -> NavSatConfig:
    return parse_navsat_params(dict(params), source="test", node_name="navsat")


def fix_at(
    stamp_ns: int,
    east_m: float = 0.0,
    north_m: float = 0.0,
    up_m: float = 0.0,
    *,
    covariance: object = (4.0, 1.0, 9.0),
    status: int = 1,
    frame_id: str = "/gps",
    covariance_type: int = 2,
) -> NavSatFixMsg:
    """A fix at an ENU offset from DATUM (exact, through the tangent plane)."""
    lat, lon, alt = PLANE.geodetic_from_enu(east_m, north_m, up_m)
    cov = np.asarray(covariance, dtype=np.float64)
    return NavSatFixMsg(
        stamp_ns=stamp_ns,
        frame_id=frame_id,
        status=status,
        latitude_deg=lat,
        longitude_deg=lon,
        altitude_m=alt,
        position_covariance=np.diag(cov) if cov.ndim == 1 else cov,
        covariance_type=covariance_type,
    )


def estimate(stamp_s: float, x: float = 0.0, y: float = 0.0, yaw: float = 0.0) -> Gaussian:
    state = np.zeros(STATE_SIZE)
    state[0], state[1], state[5] = x, y, yaw
    return Gaussian(stamp_s, state, np.eye(STATE_SIZE) * 0.1)


def make(
    params: Mapping[str, object] | None = None, tree: TransformTree | None = None
) -> NavSatTransform:
    config = navsat_config(**{"use_local_cartesian": True, **(params or {})})
    return NavSatTransform(config, world_frame="map", base_link_frame="base_link", tree=tree)


def t_ns(seconds: float) -> int:
    return T0_NS + round(seconds * NS_PER_S)


# -- parameters -------------------------------------------------------------------------------
def test_peer_template_keys_are_accepted() -> None:
    config = navsat_config(
        frequency=30,
        delay=3.0,
        magnetic_declination_radians=0.0429351,
        yaw_offset=1.570796327,
        zero_altitude=False,
        broadcast_utm_transform=True,
        broadcast_utm_transform_as_parent_frame=False,
        publish_filtered_gps=True,
        use_odometry_yaw=False,
        wait_for_datum=False,
        datum=[55.944904, -3.186693, 0.0],
        print_diagnostics=True,
    )
    assert config.frequency == 30.0 and config.delay == 3.0
    assert config.broadcast_cartesian_transform is True
    assert config.heading_source == "imu"
    assert config.datum is None and "datum" in config.inactive  # read only with wait_for_datum
    assert config.live_only["print_diagnostics"] is True


@pytest.mark.parametrize(
    ("params", "match"),
    [
        ({"magnetic_declination": 0.1}, "Did you mean 'magnetic_declination_radians'"),
        ({"yaw_ofset": 0.1}, "Did you mean 'yaw_offset'"),
        ({"frequency": 0}, "'frequency' parameter must be greater than 0"),
        ({"delay": -1.0}, "'delay' parameter must be at least 0"),
        ({"zero_altitude": 1}, "'zero_altitude' parameter must be a boolean"),
        ({"yaw_offset": "1.57"}, "'yaw_offset' parameter must be a number"),
        ({"wait_for_datum": True}, "no 'datum' is given"),
        ({"wait_for_datum": True, "datum": [1.0, 2.0]}, "Got 2 values"),
        ({"wait_for_datum": True, "datum": [95.0, 2.0, 0.0]}, "latitude must be in"),
        ({"wait_for_datum": True, "datum": [1.0, "x", 0.0]}, "entry 1 is the str 'x'"),
        ({"use_gps_course": True, "use_odometry_yaw": True}, "only one of them"),
        ({"utm_zone": "61U"}, "'utm_zone' parameter must be a zone number"),
        ({"utm_zone": "19I"}, "'utm_zone' parameter must be a zone number"),
        ({"broadcast_utm_transform": True, "broadcast_cartesian_transform": False}, "disagree"),
        ({"gps_jump_rejection_radius": 0}, "must be greater than 0"),
        ({"gps_topic": 5}, "'gps_topic' parameter must be a topic name"),
    ],
)
def test_bad_parameters(params: dict[str, object], match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        navsat_config(**params)


def test_roboloc_keys() -> None:
    config = navsat_config(utm_zone="59G", use_gps_course=True, gps_topic="/fix")
    assert config.utm_zone == (59, False)
    assert navsat_config(utm_zone="19t").utm_zone == (19, True)
    assert config.heading_source == "gps_course" and config.gps_topic == "/fix"
    datum = navsat_config(wait_for_datum=True, datum=[1.0, 2.0, 0.5, "map", "base_link"])
    assert datum.heading_source == "datum" and datum.datum is not None


# -- the transform and its heading ----------------------------------------------------------------
def test_imu_heading_aligns_enu_with_the_world() -> None:
    """The robot faces north (IMU yaw 90 deg) while its world yaw is 0: north is world +x."""
    nav = make()
    nav.add_odometry(estimate(1000.0, x=5.0, y=-2.0, yaw=0.0))
    nav.add_imu(imu_msg(t_ns(0.0), q_xyzw=quaternion_from_rpy(0.0, 0.0, math.pi / 2)))
    first = nav.add_fix(fix_at(t_ns(0.1)))
    assert first is not None and nav.transform is not None
    assert nav.transform.source == "imu"
    assert first.pose.position[:2] == pytest.approx([5.0, -2.0], abs=1e-9)
    ahead = nav.add_fix(fix_at(t_ns(0.2), north_m=10.0))
    assert ahead is not None
    assert ahead.pose.position[:2] == pytest.approx([15.0, -2.0], abs=1e-6)
    assert ahead.frame_id == "map" and ahead.child_frame_id == "base_link"
    # the ENU covariance diag(4, 1) becomes diag(1, 4) in the world (east is world -y)
    assert np.diag(ahead.pose.covariance)[:3] == pytest.approx([1.0, 4.0, 9.0], abs=1e-9)


def test_declination_and_yaw_offset_add_to_the_imu_yaw() -> None:
    nav = make({"magnetic_declination_radians": 0.25, "yaw_offset": math.pi / 2 - 0.25})
    nav.add_odometry(estimate(1000.0))
    nav.add_imu(imu_msg(t_ns(0.0)))  # IMU yaw 0: with the corrections the robot faces north
    nav.add_fix(fix_at(t_ns(0.1)))
    ahead = nav.add_fix(fix_at(t_ns(0.2), north_m=10.0))
    assert ahead is not None
    assert ahead.pose.position[:2] == pytest.approx([10.0, 0.0], abs=1e-6)


def test_utm_heading_includes_the_meridian_convergence() -> None:
    """On a UTM grid the IMU heading gets the convergence added (about -0.8 deg here)."""
    nav = make({"use_local_cartesian": False})
    nav.add_odometry(estimate(1000.0))
    nav.add_imu(imu_msg(t_ns(0.0), q_xyzw=quaternion_from_rpy(0.0, 0.0, math.pi / 2)))
    nav.add_fix(fix_at(t_ns(0.1)))
    assert nav.transform is not None and nav.transform.zone == 19
    ahead = nav.add_fix(fix_at(t_ns(0.2), north_m=100.0))
    assert ahead is not None
    # true north must come out as world +x, whatever the grid's own north is
    assert ahead.pose.position[:2] == pytest.approx([100.0, 0.0], abs=0.02)


def test_odometry_yaw_and_datum_headings() -> None:
    nav = make({"use_odometry_yaw": True})
    nav.add_odometry(estimate(1000.0, yaw=math.pi / 2))  # world-referenced: facing north
    nav.add_fix(fix_at(t_ns(0.1)))
    ahead = nav.add_fix(fix_at(t_ns(0.2), north_m=10.0))
    assert ahead is not None and nav.transform is not None
    assert nav.transform.source == "odometry"
    assert ahead.pose.position[:2] == pytest.approx([0.0, 10.0], abs=1e-6)

    lat, lon, _ = PLANE.geodetic_from_enu(0.0, 0.0, -DATUM[2])
    nav = make({"wait_for_datum": True, "datum": [lat, lon, 0.0]})
    assert nav.transform is not None and nav.transform.source == "datum"
    east = nav.add_fix(fix_at(t_ns(0.1), east_m=20.0))
    assert east is not None  # no odometry needed: the robot stood at the origin facing east
    assert east.pose.position[:2] == pytest.approx([20.0, 0.0], abs=1e-6)


def test_the_first_good_fix_after_the_delay_is_the_datum() -> None:
    nav = make({"delay": 1.0})
    nav.add_odometry(estimate(1000.0))
    nav.add_imu(imu_msg(t_ns(0.0)))
    assert nav.add_fix(fix_at(t_ns(0.5), east_m=3.0)) is None
    assert nav.stats.waiting["waiting for the delay"] == 1
    assert nav.add_fix(fix_at(t_ns(1.5), status=-1)) is None
    assert nav.add_fix(fix_at(t_ns(2.0), east_m=7.0)) is not None
    assert nav.transform is not None
    assert nav.transform.datum_lat_deg == pytest.approx(PLANE.geodetic_from_enu(7.0, 0, 0)[0])


def test_waits_for_odometry_and_imu() -> None:
    nav = make()
    assert nav.add_fix(fix_at(t_ns(0.1))) is None
    nav.add_odometry(estimate(1000.0))
    assert nav.add_fix(fix_at(t_ns(0.2))) is None
    assert set(nav.stats.waiting) == {
        "waiting for the filter's odometry",
        "waiting for an IMU orientation",
    }
    nav.add_imu(imu_msg(t_ns(0.25), orientation_covariance=-1.0))  # no orientation: ignored
    assert nav.add_fix(fix_at(t_ns(0.3))) is None
    nav.add_imu(imu_msg(t_ns(0.35)))
    assert nav.add_fix(fix_at(t_ns(0.4))) is not None


def test_gps_course_heading_needs_no_magnetometer() -> None:
    """The robot drives 20 m along world +x; GPS sees it go north-east.  A bad IMU (yaw 2 rad off)
    is only used to report the yaw_offset it would have needed."""
    nav = make({"use_gps_course": True, "gps_course_min_distance": 10.0})
    course = math.radians(45.0)
    nav.add_imu(imu_msg(t_ns(0.0), q_xyzw=quaternion_from_rpy(0.0, 0.0, course - 2.0)))
    outputs = []
    rng = np.random.default_rng(4)
    for k in range(41):
        s = 0.5 * k
        nav.add_odometry(estimate(1000.0 + s, x=s, yaw=0.0))
        e, n = s * math.cos(course), s * math.sin(course)
        noise = rng.normal(0.0, 0.05, 2)
        outputs.append(nav.add_fix(fix_at(t_ns(s), e + noise[0], n + noise[1])))
    assert nav.transform is not None and nav.transform.source == "gps_course"
    assert nav.transform.yaw_rad == pytest.approx(-course, abs=0.02)
    assert nav.transform.fixes_used == 21  # fixes up to 10 m of travel
    assert nav.transform.imu_yaw_offset_rad == pytest.approx(2.0, abs=0.02)
    assert all(o is None for o in outputs[:20])
    last = outputs[-1]
    assert last is not None
    assert last.pose.position[:2] == pytest.approx([20.0, 0.0], abs=0.2)


def test_lever_arm_is_removed_with_the_robot_orientation_and_frame_slash() -> None:
    """Antenna 1 m ahead of base_link, mounted rotated (ignored); the fix says frame '/gps'."""
    tree = TransformTree()
    tree.add_static("base_link", "gps", Transform.from_xyz_rpy(1.0, 0.0, 0.5, 0.3, 0.2, 1.0))
    nav = make(tree=tree)
    nav.add_odometry(estimate(1000.0, yaw=math.pi / 2))
    nav.add_imu(imu_msg(t_ns(0.0), q_xyzw=quaternion_from_rpy(0.0, 0.0, math.pi / 2)))
    first = nav.add_fix(fix_at(t_ns(0.1), frame_id="/gps"))
    assert first is not None
    assert first.pose.position == pytest.approx([0.0, 0.0, 0.0], abs=1e-9)
    # the antenna moves 5 m north: the robot origin is 1 m behind it (south)
    ahead = nav.add_fix(fix_at(t_ns(0.2), north_m=5.0, frame_id="/gps"))
    assert ahead is not None
    assert ahead.pose.position[:2] == pytest.approx([0.0, 5.0 - 0.0], abs=1e-6)
    assert nav.stats.lever_arm_assumed_zero == 0 and nav.gps_frame == "gps"
    # turned to face east, the same antenna position means the origin is 1 m to its west
    nav.add_odometry(estimate(1000.3, yaw=0.0))
    turned = nav.add_fix(fix_at(t_ns(0.3), north_m=5.0, frame_id="/gps"))
    assert turned is not None
    assert turned.pose.position[:2] == pytest.approx([-1.0, 6.0], abs=1e-6)


def test_unknown_antenna_frame_is_assumed_at_the_origin_and_counted() -> None:
    nav = make()
    nav.add_odometry(estimate(1000.0))
    nav.add_imu(imu_msg(t_ns(0.0)))
    out = nav.add_fix(fix_at(t_ns(0.1), frame_id="/antenna"))
    assert out is not None
    assert nav.stats.lever_arm_assumed_zero >= 1


def test_lever_arm_from_tf_records_and_unknown_is_none() -> None:
    nav = make()
    assert nav.lever_arm_m() is None
    nav.add_transforms(
        [
            TransformMsg(
                t_ns(0.0),
                "base_link",
                "gps",
                np.array([0.4, -0.1, 1.2]),
                quaternion_from_rpy(0.0, 0.0, 0.5),
                static=True,
            )
        ]
    )
    assert nav.lever_arm_m() == pytest.approx((0.4, -0.1, 1.2), abs=1e-12)


def test_zero_altitude() -> None:
    nav = make({"zero_altitude": True})
    nav.add_odometry(estimate(1000.0))
    nav.add_imu(imu_msg(t_ns(0.0)))
    nav.add_fix(fix_at(t_ns(0.1)))
    up = nav.add_fix(fix_at(t_ns(0.2), up_m=30.0))
    assert up is not None and up.pose.position[2] == 0.0


# -- bad fixes --------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("changes", "reason"),
    [
        ({"status": -1}, "no fix"),
        ({"latitude_deg": math.nan}, "non-finite value"),
        ({"altitude_m": math.nan}, "non-finite value"),
        ({"latitude_deg": 95.0}, "invalid position"),
        ({"position_covariance": np.full((3, 3), math.nan)}, "non-finite covariance"),
        ({"position_covariance": np.diag([-1.0, 1.0, 1.0])}, "negative variance"),
        ({"position_covariance": np.array([[1, 0.5, 0], [0, 1, 0], [0, 0, 1.0]])}, "non-symmetric"),
        ({"position_covariance": np.zeros((3, 3)), "covariance_type": 0}, "unknown covariance"),
        ({"stamp_ns": 0}, "zero timestamp"),
    ],
)
def test_bad_fixes_are_dropped_and_counted(changes: dict[str, object], reason: str) -> None:
    nav = make()
    nav.add_odometry(estimate(1000.0))
    nav.add_imu(imu_msg(t_ns(0.0)))
    assert nav.add_fix(fix_at(t_ns(0.1))) is not None
    good = fix_at(t_ns(0.2), east_m=1.0)
    fields = {name: getattr(good, name) for name in NavSatFixMsg.__dataclass_fields__}
    fields.update(changes)
    assert nav.add_fix(NavSatFixMsg(**fields)) is None
    dropped = nav.diagnostics.stats(nav.gps_topic).dropped
    assert any(key.startswith(reason) for key in dropped), dropped


def test_repeated_and_backward_stamps() -> None:
    nav = make()
    nav.add_odometry(estimate(1000.0))
    nav.add_imu(imu_msg(t_ns(0.0)))
    assert nav.add_fix(fix_at(t_ns(0.2))) is not None
    assert nav.add_fix(fix_at(t_ns(0.2))) is None
    assert nav.add_fix(fix_at(t_ns(0.1))) is None
    dropped = nav.diagnostics.stats(nav.gps_topic).dropped
    assert dropped["repeated timestamp"] == 1 and dropped["timestamp went back"] == 1


def test_odometry_frames_replace_the_given_ones_and_empty_keeps_them() -> None:
    nav = make()
    nav.add_odometry(estimate(1000.0), world_frame="/odom", base_link_frame="robot/base")
    assert (nav.world_frame, nav.base_link_frame) == ("odom", "robot/base")
    nav.add_odometry(estimate(1000.1), world_frame="", base_link_frame="")
    assert (nav.world_frame, nav.base_link_frame) == ("odom", "robot/base")
    assert nav.diagnostics.topics == {}  # no topic given: nothing counted


def test_inputs_are_counted_through_the_transform() -> None:
    nav = make()
    nav.count_read("odometry/filtered")
    nav.add_odometry(estimate(1000.0), topic="odometry/filtered")
    nav.count_read(nav.gps_topic)
    nav.count_dropped(nav.gps_topic, "unreadable message", "navsat: bad")
    odometry, gps = nav.diagnostics.stats("odometry/filtered"), nav.diagnostics.stats(nav.gps_topic)
    assert (odometry.read, odometry.fused, odometry.dropped_total) == (1, 1, 0)
    assert (gps.read, gps.fused, dict(gps.dropped)) == (1, 0, {"unreadable message": 1})


def test_a_jump_beyond_the_radius_is_rejected_and_counted() -> None:
    nav = make({"gps_jump_rejection_radius": 10.0})
    nav.add_imu(imu_msg(t_ns(0.0)))
    nav.add_odometry(estimate(1000.0))
    assert nav.add_fix(fix_at(t_ns(0.1))) is not None
    nav.add_odometry(estimate(1000.2, x=1.0))
    assert nav.add_fix(fix_at(t_ns(0.2), east_m=31.0)) is None  # 30 m multipath jump
    assert nav.stats.jumps_rejected == 1
    assert nav.diagnostics.stats(nav.gps_topic).rejected == 1
    assert nav.add_fix(fix_at(t_ns(0.3), east_m=1.5)) is not None


# -- outputs ---------------------------------------------------------------------------------
def test_filtered_gps_and_from_to_ll() -> None:
    nav = make({"publish_filtered_gps": True})
    with pytest.raises(DataError, match="not known yet"):
        nav.from_ll(*DATUM)
    with pytest.raises(DataError, match="not known yet"):
        nav.to_ll([0.0, 0.0, 0.0])
    nav.add_odometry(estimate(1000.0, x=2.0, y=3.0, yaw=0.3))
    nav.add_imu(imu_msg(t_ns(0.0), q_xyzw=quaternion_from_rpy(0.0, 0.0, 1.1)))
    start = fix_at(t_ns(0.1), east_m=4.0, north_m=-6.0)
    assert nav.add_fix(start) is not None
    target = fix_at(t_ns(0.2), east_m=40.0, north_m=25.0, up_m=3.0)
    out = nav.add_fix(target)
    assert out is not None
    world = nav.from_ll(target.latitude_deg, target.longitude_deg, target.altitude_m)
    assert world == pytest.approx(out.pose.position, abs=1e-9)
    back = nav.to_ll(world)
    assert back == pytest.approx(
        (target.latitude_deg, target.longitude_deg, target.altitude_m), abs=1e-9
    )
    # the filter says it is exactly where the fix was: the filtered fix is the fix
    x = np.zeros(STATE_SIZE)
    x[0:3] = out.pose.position
    P = np.zeros((STATE_SIZE, STATE_SIZE))
    P[0:3, 0:3] = out.pose.covariance[0:3, 0:3]
    nav.add_odometry(Gaussian(1000.2, x, P))
    filtered = nav.filtered_gps()
    assert filtered is not None and nav.filtered_gps() is None  # once per estimate
    assert (filtered.latitude_deg, filtered.longitude_deg) == pytest.approx(
        (target.latitude_deg, target.longitude_deg), abs=1e-10
    )
    assert filtered.position_covariance == pytest.approx(np.diag([4.0, 1.0, 9.0]), abs=1e-9)
    assert filtered.frame_id == "gps" and filtered.status == 2 and filtered.covariance_type == 3
    with pytest.raises(DataError, match="not finite"):
        nav.to_ll([math.nan, 0.0, 0.0])


def test_course_yaw_offsets() -> None:
    t = np.arange(0.0, 20.0, 0.5)
    heading = np.where(t < 10.0, 0.0, math.pi / 2)
    positions = np.cumsum(np.c_[np.cos(heading), np.sin(heading)] * 0.5, axis=0)
    imu_t = np.arange(0.0, 20.0, 0.1)
    imu_yaw = np.where(imu_t < 10.0, 0.0, math.pi / 2) - 1.9
    offsets = course_yaw_offsets(t, positions, imu_t, imu_yaw, min_step_m=0.9)
    assert offsets.offset_rad.size > 30
    assert offsets.median_rad == pytest.approx(1.9, abs=1e-6)
    with pytest.raises(DataError, match="shape"):
        course_yaw_offsets(t, positions[:5], imu_t, imu_yaw)
