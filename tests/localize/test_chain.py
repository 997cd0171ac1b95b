"""Chained filters with GPS: a synthetic drive with faults, the CLI, and test1.bag."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from roboloc.cli import EXIT_CONFIG, main
from roboloc.config import ChainConfig, load_chain_config
from roboloc.core.state import wrap_angle
from roboloc.errors import ConfigError, DataError
from roboloc.frames import matrix_from_quaternion, rpy_from_matrix
from roboloc.geo import LocalTangentPlane, geodesic_distance_m, utm_from_geodetic
from roboloc.io import open_log, write_records
from roboloc.localize.chain import ChainResult, format_navsat_summary, gps_residuals, run_chain
from roboloc.sensing.messages import ImuMsg, NavSatFixMsg
from roboloc.sensing.navsat import course_yaw_offsets

from .._records import NS_PER_S, T0_NS, odom_msg
from ..conftest import PEER
from ._time_faults import shift_stamp

ROOT = Path(__file__).resolve().parents[2]
EXAMPLE = ROOT / "examples" / "gps" / "dual_ekf_navsat_test1.yaml"
DATUM = (-33.86, 151.21, 20.0)  # southern hemisphere, UTM 56H
HEADING = 0.6  # the robot drives this ENU heading; its odom frame starts at yaw 0
OUTAGE = (30.0, 50.0)
JUMP_AT = 70.0

FILTER = """
  frequency: 10
  sensor_timeout: 0.2
  two_d_mode: true
  world_frame: {world}
  odom0: /wheel/odom
  odom0_config: [false, false, false, false, false, false,
                 true, true, false, false, false, true,
                 false, false, false]
"""
CONFIG = (
    "ekf_odom:"
    + FILTER.format(world="odom")
    + "ekf_map:"
    + FILTER.format(world="map")
    + """  odom1: odometry/gps
  odom1_config: [true, true, false, false, false, false,
                 false, false, false, false, false, false,
                 false, false, false]
  odom1_pose_rejection_threshold: {gate}
  process_noise_covariance: [0.05, 0.05, 0.06, 0.03, 0.03, 0.001, 0.025, 0.025, 0.04,
                             0.01, 0.01, 0.02, 0.01, 0.01, 0.015]
navsat_transform:
  frequency: 10
  delay: 1.0
  gps_topic: /gps/fix
  use_gps_course: true
  gps_course_min_distance: 8.0
  publish_filtered_gps: true
  gps_jump_rejection_radius: {radius}
static_transforms:
  antenna: "0.2 0 1.0 0 0 0 base_link gps"
"""
)


def _drive(tmp_path: Path) -> Path:
    """100 s at 1 m/s along HEADING, turning gently after 60 s; fixes at 2 Hz with faults."""
    rng = np.random.default_rng(11)
    plane = LocalTangentPlane(*DATUM)
    messages: list[tuple[str, int, object]] = []
    yaw_rate = 0.05
    for k in range(1001):
        s = 0.1 * k
        stamp = T0_NS + k * NS_PER_S // 10
        omega = yaw_rate if s >= 60.0 else 0.0
        messages.append(("/wheel/odom", stamp, odom_msg(
            stamp, linear=(1.0, 0.0, 0.0), angular=(0.0, 0.0, omega), twist_covariance=1e-4
        )))  # fmt: skip
        if k % 5 or k == 0:
            continue
        # true antenna position (0.2 m ahead of base_link), integrated in closed form
        if s < 60.0:
            yaw, e, n = HEADING, s * math.cos(HEADING), s * math.sin(HEADING)
        else:
            yaw = HEADING + yaw_rate * (s - 60.0)
            e0, n0 = 60.0 * math.cos(HEADING), 60.0 * math.sin(HEADING)
            e = e0 + (math.sin(yaw) - math.sin(HEADING)) / yaw_rate
            n = n0 - (math.cos(yaw) - math.cos(HEADING)) / yaw_rate
        e, n = e + 0.2 * math.cos(yaw), n + 0.2 * math.sin(yaw)
        if OUTAGE[0] <= s < OUTAGE[1]:
            continue
        noise = rng.normal(0.0, 0.3, 2)
        if math.isclose(s, JUMP_AT):
            noise += (30.0, 0.0)  # multipath
        lat, lon, alt = plane.geodetic_from_enu(e + noise[0], n + noise[1], 1.0)
        status = -1 if math.isclose(s, 20.0) else 1
        messages.append(("/gps/fix", stamp, NavSatFixMsg(
            stamp_ns=stamp, frame_id="/gps", status=status, latitude_deg=lat,
            longitude_deg=lon, altitude_m=alt, position_covariance=np.diag([0.09, 0.09, 0.5]),
            covariance_type=2,
        )))  # fmt: skip
    path = tmp_path / "drive.bag"
    write_records(path, messages)
    return path


def _config(tmp_path: Path, *, gate: float = 5.0, radius: float = 10.0) -> Path:
    path = tmp_path / "dual.yaml"
    path.write_text(CONFIG.format(gate=gate, radius=".inf" if math.isinf(radius) else radius))
    return path


@pytest.fixture(scope="module")
def drive(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return _drive(tmp_path_factory.mktemp("drive"))


def test_synthetic_drive_with_faults(tmp_path: Path, drive: Path) -> None:
    chain = load_chain_config(_config(tmp_path))
    result = run_chain(chain, drive)
    nav = result.navsat
    assert nav is not None and nav.transform is not None
    assert nav.transform.source == "gps_course" and nav.transform.zone == 56
    assert nav.transform.northern is False
    # the odom frame starts at yaw 0, the robot drives ENU heading 0.6, which is 0.6 + gamma on
    # the grid: the grid turns by -(0.6 + gamma) into the world
    gamma = math.radians(utm_from_geodetic(DATUM[0], DATUM[1]).convergence_deg)
    assert gamma == pytest.approx(0.0174, abs=1e-3)
    # 17 fixes over 8 m with 0.3 m noise: the fitted angle has a standard deviation of about
    # 0.3 / (sqrt(17) * 8 / sqrt(12)) = 0.032 rad; allow 3 of them
    assert nav.transform.fixes_used == 17
    assert nav.transform.yaw_rad == pytest.approx(-HEADING - gamma, abs=0.1)
    assert nav.stats.jumps_rejected == 1
    assert nav.topics["/gps/fix"].dropped["no fix"] == 1
    assert nav.gps_frame == "gps" and nav.lever_arm_m == pytest.approx((0.2, 0.0, 1.0))
    res = gps_residuals(result)
    assert res.rejected == 0 and res.fused == nav.stats.converted
    assert res.within_3_sigma >= 0.98
    # the map estimate follows the true path: the last filtered fix is near the last fix
    last, fix = nav.filtered_gps[-1], nav.last_good_fix
    assert fix is not None
    gap = geodesic_distance_m(last.latitude_deg, last.longitude_deg, fix.latitude_deg,
                              fix.longitude_deg)  # fmt: skip
    assert gap < 1.0
    # during the outage the map filter dead-reckons: its position variance only grows
    estimates = result.filters["ekf_map"].estimates
    t0 = T0_NS * 1e-9
    during = [
        e.P[0, 0] + e.P[1, 1]
        for e in estimates
        if OUTAGE[0] + 0.6 < e.stamp - t0 < OUTAGE[1] - 0.05
    ]
    assert len(during) > 150
    assert np.all(np.diff(during) >= -1e-12) and during[-1] > 3.0 * during[0]
    after = [e.P[0, 0] + e.P[1, 1] for e in estimates if OUTAGE[1] + 2.0 < e.stamp - t0 < 60.0]
    assert max(after) < 0.5 * during[-1]
    # map -> odom is published and undoes the odom frame's initial heading
    assert result.map_from_odom
    assert wrap_angle(result.map_from_odom[-1][1].rpy[2]) == pytest.approx(0.0, abs=0.1)
    summary = format_navsat_summary(result)
    assert "rejected as jumps" in summary and "'/gps' -> 'gps'" in summary


def test_the_innovation_gate_catches_a_jump_without_the_radius(tmp_path: Path, drive: Path) -> None:
    chain = load_chain_config(_config(tmp_path, gate=5.0, radius=math.inf))
    result = run_chain(chain, drive)
    assert result.navsat is not None
    assert result.navsat.stats.jumps_rejected == 0
    res = gps_residuals(result)
    assert res.rejected == 1
    assert result.filters["ekf_map"].topics["odometry/gps"].rejected == 1


def test_cli_runs_a_chain_file(
    tmp_path: Path, drive: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "map.tum"
    assert main(["run", str(_config(tmp_path)), "--bag", str(drive), "-o", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "== ekf_odom" in printed and "== ekf_map" in printed
    assert "heading from gps_course" in printed and "1 rejected as jumps" in printed
    assert "wrote" in printed and out.exists()
    # --node still picks one filter of the same file, on the single-filter path
    assert main(["run", str(_config(tmp_path)), "--bag", str(drive), "--node", "ekf_odom"]) == 0
    assert "navsat" not in capsys.readouterr().out


@pytest.mark.parametrize(
    ("edit", "match"),
    [
        ("odom1: odometry/gps", "odom1: odometry/other"),
        ("odom1_config: [true, true, false, false, false, false,",
         "odom1_config: [true, true, false, false, false, true,"),
        ("odom1_pose_rejection_threshold: 5.0", "odom1_differential: true"),
    ],
)  # fmt: skip
def test_chain_configuration_errors(
    tmp_path: Path, drive: Path, edit: tuple[str, str] | str, match: str
) -> None:
    text = CONFIG.format(gate=5.0, radius=10.0).replace(str(edit), match)
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    expected = {
        "odom1: odometry/other": "no filter .* fuses the navsat output",
        "odom1_config: [true, true, false, false, false, true,": "only a position",
        "odom1_differential: true": "differential must be false",
    }[match]
    with pytest.raises(ConfigError, match=expected):
        run_chain(load_chain_config(path), drive)
    assert main(["run", str(path), "--bag", str(drive)]) == EXIT_CONFIG


def test_chain_file_errors(tmp_path: Path) -> None:
    path = tmp_path / "chain.yaml"
    path.write_text(CONFIG.format(gate=5.0, radius=10.0).replace("  delay: 1.0", "  dealy: 1.0"))
    with pytest.raises(
        ConfigError, match=r"'dealy' in .*\(node navsat_transform\)\. Did you mean 'delay'"
    ):
        load_chain_config(path)
    path.write_text("static_transforms:\n  a: 'not a transform'\nnavsat:\n  gps_topic: x\n")
    with pytest.raises(ConfigError, match="static transform 'a'"):
        load_chain_config(path)
    path.write_text("navsat_transform:\n  yaw_offset: 0.0\n")
    with pytest.raises(ConfigError, match="no state-estimation"):
        load_chain_config(path)


# -- test1.bag -----------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def test1() -> tuple[ChainConfig, ChainResult]:
    if not (PEER / "test1.bag").exists():
        pytest.skip(f"robot_localization regression data not found at {PEER}")
    chain = load_chain_config(EXAMPLE)
    return chain, run_chain(chain, PEER / "test1.bag")


def _heading_vs_track_deg(result: ChainResult) -> float:
    """Median |map-frame yaw - direction of travel of the map-frame estimate| (degrees)."""
    assert result.navsat is not None
    x = np.array([e.x for e in result.filters[result.navsat.target_filter].estimates])
    errors = []
    for i in range(0, len(x) - 30, 15):
        d = x[i + 30, :2] - x[i, :2]
        if np.hypot(d[0], d[1]) >= 1.0:
            errors.append(abs(wrap_angle(math.atan2(d[1], d[0]) - x[i + 15, 5])))
    return math.degrees(float(np.median(errors)))


@pytest.mark.integration
def test_test1_dual_ekf_with_gps(test1: tuple[ChainConfig, ChainResult]) -> None:
    _, result = test1
    nav = result.navsat
    assert nav is not None and nav.transform is not None
    # trap 1: every fix says '/gps'; it resolves to the configured antenna frame
    assert {f.frame_id for f in nav.fixes} == {"/gps"}
    assert nav.gps_frame == "gps" and nav.lever_arm_m == (0.0, 0.0, 0.0)
    assert nav.stats.lever_arm_assumed_zero == 0
    assert nav.stats.converted > 900
    positions = np.array([m.pose.position for m in nav.gps_odometry])
    assert np.ptp(positions[:, 0]) > 100.0  # real positions, not the peer's all-zero poses
    # trap 2: no hand-set yaw_offset; the heading comes from the GPS course
    assert nav.transform.source == "gps_course"
    assert nav.transform.imu_yaw_offset_rad is not None
    assert abs(wrap_angle(nav.transform.imu_yaw_offset_rad)) > 1.0
    res = gps_residuals(result)
    assert res.fused == nav.stats.converted
    assert res.within_3_sigma == 1.0
    last, fix = nav.filtered_gps[-1], nav.last_good_fix
    assert fix is not None
    gap = geodesic_distance_m(last.latitude_deg, last.longitude_deg, fix.latitude_deg,
                              fix.longitude_deg)  # fmt: skip
    assert gap < 5.0
    assert _heading_vs_track_deg(result) < 25.0
    assert result.map_from_odom


@pytest.mark.integration
def test_test1_imu_yaw_is_far_from_the_gps_course(test1: tuple[ChainConfig, ChainResult]) -> None:
    """Course over ground vs the IMU's yaw in base_link: median about 1.9 rad, heading-dependent."""
    chain, result = test1
    nav = result.navsat
    assert nav is not None
    spec = next(s for s in chain.static_transforms if s.child == "imu_link")
    yaw_t, yaw = [], []
    with open_log(PEER / "test1.bag") as log:
        for _, _, record in log.messages(["/imu/data"]):
            assert isinstance(record, ImuMsg)
            base = matrix_from_quaternion(record.q_xyzw) @ spec.transform.rotation.T
            yaw_t.append(record.stamp_ns * 1e-9)
            yaw.append(rpy_from_matrix(base)[2])
    plane = LocalTangentPlane(nav.fixes[0].latitude_deg, nav.fixes[0].longitude_deg)
    enu = np.array(
        [plane.enu_from_geodetic(f.latitude_deg, f.longitude_deg)[:2] for f in nav.fixes]
    )
    t = [f.stamp_ns * 1e-9 for f in nav.fixes]
    offsets = course_yaw_offsets(t, enu, yaw_t, yaw)
    assert offsets.offset_rad.size > 150
    assert 1.7 < offsets.median_rad < 2.1
    low, high = offsets.spread_rad()
    assert high - low > 0.5  # it varies with heading: no single yaw_offset fits


@pytest.mark.integration
def test_test1_imu_heading_without_offset_misplaces_the_map(
    test1: tuple[ChainConfig, ChainResult],
) -> None:
    """The peer's way (IMU heading + declination, no fitted offset) rotates the map frame."""
    chain, good = test1
    assert chain.navsat is not None
    imu_chain = dataclasses.replace(
        chain, navsat=dataclasses.replace(chain.navsat, use_gps_course=False)
    )
    bad = run_chain(imu_chain, PEER / "test1.bag")
    assert bad.navsat is not None and bad.navsat.transform is not None
    assert bad.navsat.transform.source == "imu"
    assert good.navsat is not None and good.navsat.transform is not None
    assert abs(wrap_angle(bad.navsat.transform.yaw_rad - good.navsat.transform.yaw_rad)) > 1.5
    assert _heading_vs_track_deg(bad) > 90.0 > 25.0 > _heading_vs_track_deg(good)


def test_plot_of_the_track(tmp_path: Path, drive: Path) -> None:
    pytest.importorskip("matplotlib")
    from roboloc.navsat_plot import plot_gps_track

    result = run_chain(load_chain_config(_config(tmp_path)), drive)
    png = plot_gps_track(result, tmp_path / "track.png")
    data = png.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 20_000
    with pytest.raises(DataError, match="Cannot write the plot"):
        plot_gps_track(result, tmp_path / "missing" / "track.png")
    result.navsat = None
    with pytest.raises(DataError, match="no navsat transform"):
        plot_gps_track(result, tmp_path / "none.png")


def test_stamps_far_from_the_log_time_are_dropped_in_every_consumer(
    tmp_path: Path, drive: Path
) -> None:
    """One odometry message and one fix stamped 1e6 s ahead (their log time kept): counted by
    both filters reading the odometry and by the navsat transform, and no timer ticks up to
    them."""
    with open_log(drive) as log:
        items = list(log.messages(list(log.topics)))
    for topic in ("/wheel/odom", "/gps/fix"):
        index = [i for i, item in enumerate(items) if item[0] == topic][40]
        items = shift_stamp(items, index, 10**6 * NS_PER_S)
    faulty = tmp_path / "far.bag"
    write_records(faulty, items)
    chain = load_chain_config(_config(tmp_path))
    clean, result = run_chain(chain, drive), run_chain(chain, faulty)
    for node in ("ekf_odom", "ekf_map"):
        assert result.filters[node].topics["/wheel/odom"].dropped == {"stamp far from log time": 1}
        # no tick up to the far stamps; ekf_odom, odometry only, has no new estimate at the
        # tick of the dropped message (it neither fuses nor, within sensor_timeout, predicts)
        count, clean_count = len(result.filters[node].estimates), len(clean.filters[node].estimates)
        assert clean_count - 1 <= count <= clean_count
    assert result.navsat is not None
    assert result.navsat.topics["/gps/fix"].dropped["stamp far from log time"] == 1
