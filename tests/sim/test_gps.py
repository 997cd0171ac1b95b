"""The simulated GPS receiver: NavSatFix around a datum, its errors, the log and the chain."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from roboloc.errors import ConfigError
from roboloc.geo import LocalTangentPlane
from roboloc.io import open_log
from roboloc.sensing.messages import NAVSAT_STATUS_NO_FIX, NavSatFixMsg, TransformMsg
from roboloc.sim import (
    GpsFix,
    PositionFix,
    arc,
    get_scenario,
    scripted_truth,
    simulate,
    straight,
    write_log,
)

START_NS = 1_000_000_000_000


def _fixes(items: list[tuple[str, int, object]]) -> list[NavSatFixMsg]:
    return [m for _, _, m in items if isinstance(m, NavSatFixMsg)]


def test_fix_is_the_antenna_position_around_the_datum() -> None:
    truth = scripted_truth([straight(5.0, 1.0), arc(10.0, 1.0, 0.3)])
    gps = GpsFix(
        sigma_xy_m=0.0, sigma_z_m=0.0, antenna_xyz_m=(-0.5, 0.2, 0.8),
        map_yaw_enu_rad=math.pi / 2, datum_lat_deg=-43.530955, datum_lon_deg=172.636645,
    )  # fmt: skip
    plane = LocalTangentPlane(-43.530955, 172.636645, gps.datum_altitude_m)
    fixes = _fixes(gps.simulate(truth, np.random.default_rng(0), START_NS))
    assert len(fixes) == 15 * 5 + 1
    for msg in fixes[::7]:
        k = round((msg.stamp_ns - START_NS) * 1e-9 / truth.dt_s)
        e, n, u = plane.enu_from_geodetic(msg.latitude_deg, msg.longitude_deg, msg.altitude_m)
        c, s = math.cos(truth.yaw[k]), math.sin(truth.yaw[k])
        ax, ay = truth.x[k] + c * -0.5 - s * 0.2, truth.y[k] + s * -0.5 + c * 0.2
        # map x points north (ENU heading pi/2): east = -map y, north = map x
        assert (e, n, u) == pytest.approx((-ay, ax, 0.8), abs=1e-6)
        assert msg.status == 0 and msg.frame_id == "gps" and msg.covariance_type == 2
    mount = gps.static_transform(START_NS)
    assert (mount.parent_frame, mount.child_frame) == ("base_link", "gps")
    np.testing.assert_allclose(mount.translation, [-0.5, 0.2, 0.8])


def test_errors_outage_and_multipath_follow_the_position_fix_model() -> None:
    truth = scripted_truth([straight(30.0, 1.0)])
    errors = dict(sigma_xy_m=1.0, sigma_z_m=2.0, outages=((10.0, 20.0),),
                  multipath=((2.0, 4.0),), multipath_offset_m=30.0)  # fmt: skip
    gps = GpsFix(**errors)  # type: ignore[arg-type]
    pose = PositionFix(**errors)  # type: ignore[arg-type]
    index, error, sent = gps.draw_errors(truth, np.random.default_rng(4))
    index2, error2, sent2 = pose.draw_errors(truth, np.random.default_rng(4))
    # the same draws as the pose source
    np.testing.assert_array_equal(index, index2)
    np.testing.assert_array_equal(error, error2)
    np.testing.assert_array_equal(sent, sent2)
    fixes = _fixes(gps.simulate(truth, np.random.default_rng(4), START_NS))
    assert len(fixes) == index.size  # NO_FIX messages fill the outage
    plane = gps.plane()
    t = truth.t[index]
    for k, msg in enumerate(fixes):
        if not sent[k]:
            assert msg.status == NAVSAT_STATUS_NO_FIX and math.isnan(msg.latitude_deg)
            continue
        e, n, u = plane.enu_from_geodetic(msg.latitude_deg, msg.longitude_deg, msg.altitude_m)
        np.testing.assert_allclose([e - truth.x[index[k]], n - truth.y[index[k]], u],
                                   error[k], atol=1e-6)  # fmt: skip
        np.testing.assert_allclose(msg.position_covariance, np.diag([1.0, 1.0, 4.0]))
    jump = np.hypot(error[:, 0], error[:, 1])
    inside = (t >= 2.0) & (t < 4.0)
    assert np.all(jump[inside] > 25.0) and np.all(jump[~inside] < 6.0)
    silent = GpsFix(**errors, no_fix_in_outages=False)  # type: ignore[arg-type]
    assert len(_fixes(silent.simulate(truth, np.random.default_rng(4), START_NS))) == sent.sum()


def test_bad_gps_parameters_are_named() -> None:
    truth = scripted_truth([straight(2.0, 1.0)])
    rng = np.random.default_rng(0)
    with pytest.raises(ConfigError, match="GPS datum is invalid"):
        GpsFix(datum_lat_deg=95.0).simulate(truth, rng, START_NS)
    with pytest.raises(ConfigError, match="antenna_xyz_m"):
        GpsFix(antenna_xyz_m=(0.0, math.nan, 0.0)).simulate(truth, rng, START_NS)
    with pytest.raises(ConfigError, match="sigma_xy_m"):
        GpsFix(sigma_xy_m=-1.0).simulate(truth, rng, START_NS)


@pytest.mark.parametrize("suffix", [".bag", ".mcap"])
def test_navsat_log_round_trip(tmp_path: Path, suffix: str) -> None:
    scenario = dataclasses.replace(get_scenario("gps_navsat"), motion=(straight(3.0, 1.0),))
    run = simulate(scenario, np.random.default_rng(1))
    path = tmp_path / f"gps{suffix}"
    write_log(path, run)
    with open_log(path) as log:
        assert log.topics["/gps/fix"].msgtype == "sensor_msgs/msg/NavSatFix"
        read = [r for t, _, r in log.messages(["/gps/fix"]) if t == "/gps/fix"]
        (static,) = [r for t, _, r in log.messages(["/gps/fix"]) if t == "/tf_static"]
    written = _fixes(list(run.items))
    assert len(read) == len(written) == 3 * 5 + 1
    for a, b in zip(read, written, strict=True):
        assert isinstance(a, NavSatFixMsg)
        assert (a.stamp_ns, a.status, a.frame_id) == (b.stamp_ns, b.status, b.frame_id)
        assert a.latitude_deg == pytest.approx(b.latitude_deg, abs=1e-12)
        np.testing.assert_allclose(a.position_covariance, b.position_covariance)
    assert isinstance(static, list) and all(isinstance(tf, TransformMsg) for tf in static)
    assert {tf.child_frame for tf in static} == {"imu_link", "gps"}
