"""The issue's checks on every shipped scenario, through the demo's code path (no plots).

Simulate -> roboloc run's code path with the shipped config -> evaluation from the written logs:

* the fused ATE is at most half the raw wheel odometry's;
* after the kidnap the estimate is back within 1 m within 10 s of the first absolute fix;
* with the filter's noise equal to the simulator's, the mean position NEES is inside its 95 %
  chi-square bounds;
* with the IMU's bias blocks (imu_bias, parked), the final gyro z bias is within 3 sigma of the
  simulator's.

One scenario per test, with the demo's default seed.
"""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from roboloc.cli import main
from roboloc.report.demo import ScenarioReport, evaluate_scenario
from roboloc.sim import SCENARIOS

CONFIGS = Path(__file__).resolve().parents[2] / "examples" / "sim"


@pytest.mark.parametrize("name", list(SCENARIOS))
def test_scenario_checks(name: str, tmp_path: Path) -> None:
    report = evaluate_scenario(name, tmp_path, seed=1, plots=False)
    checks = report.checks
    assert checks["fused_ate_at_most_half_odometry"], (
        report.fused.ate.rmse,
        report.odometry.ate.rmse,
    )
    if name == "kidnap":
        assert report.kidnap is not None
        assert checks["kidnap_recovered_within_10s"], report.kidnap
    if name == "consistency":
        test = report.fused.nees_position_test
        assert test is not None
        assert checks["nees_position_within_95_bounds"], test
    if name in ("imu_bias", "imu_bias_imu", "parked"):
        _check_gyro_bias(report)
    # issue 12: smoothing the same log lowers the ATE to at most 0.85x the filter's (a chain
    # of filters is not smoothed: roboloc smooth runs one filter)
    smoothing = report.smoothing
    imu_driven = name == "imu_bias_imu"  # process_model: imu, which roboloc smooth refuses
    if report.chain is not None or imu_driven:
        assert smoothing is None
    else:
        assert smoothing is not None
        limit = 0.85 * smoothing["filter"]["ate_rmse_m"]
        assert smoothing["rts"]["ate_rmse_m"] <= limit, smoothing
        assert smoothing["batch"]["ate_rmse_m"] <= limit, smoothing
    summary = report.to_dict()
    for key in ("name", "ate_rmse_fused_m", "ate_rmse_odometry_m", "final_error_m",
                "nees_position_mean"):  # fmt: skip
        assert summary[key] is not None
    # every measurement the runner counted reached the outcome hook exactly once, with the
    # same verdict: the rejected percentage is the runner's own count
    for topic, stats in report.result.topics.items():
        outcomes = report.outcomes[topic]
        lagged = outcomes.counts.get("lagged", 0)
        assert outcomes.total == stats.measurements, topic
        assert outcomes.counts.get("rejected", 0) == stats.rejected, topic
        assert outcomes.counts.get("fused", 0) + outcomes.counts.get("initialized", 0) == (
            stats.fused
        )
        assert lagged == sum(n for why, n in stats.dropped.items() if "history" in why or
                             "lagged" in why)  # fmt: skip
        entry = summary["measurements"][topic]
        expected = 100.0 * stats.rejected / stats.measurements if stats.measurements else 0.0
        assert entry["rejected_percent"] == pytest.approx(expected)
        # every topic fused something with a NIS (the driving IMU's samples are inputs)
        assert entry["nis"] or (imu_driven and topic == "/imu/data"), topic
    if name == "consistency":
        # the filter's noise is the simulator's: the innovations are consistent too
        for topic in ("/wheel/odom", "/gps/pose"):
            (group,) = report.outcomes[topic].nis
            assert group.dof == {"/wheel/odom": 3, "/gps/pose": 2}[topic]
            assert group.test is not None and group.test.within, (topic, group.test)


def test_the_imu_driven_model_beats_the_peer_on_imu_bias(tmp_path: Path) -> None:
    """issue 11: on imu_bias's messages the IMU-driven model with bias states has at most 0.7x
    the ATE and 0.5x the heading RMSE of the peer-equivalent 15-state EKF (seed 1: 0.597 m
    against 1.737 m, 1.95 deg against 7.64 deg)."""
    driven = evaluate_scenario("imu_bias_imu", tmp_path, seed=1, plots=False, smoothing=False)
    peer = evaluate_scenario("imu_bias_peer", tmp_path, seed=1, plots=False, smoothing=False)
    assert driven.fused.ate.rmse <= 0.7 * peer.fused.ate.rmse
    assert driven.fused.heading_rmse_deg <= 0.5 * peer.fused.heading_rmse_deg
    (wheel,) = driven.outcomes["/wheel/odom"].nis
    assert wheel.test is not None and wheel.test.mean < 10.0  # the start-up transient is gone


def _check_gyro_bias(report: ScenarioReport) -> None:
    """The bias blocks' final gyro z bias is within 3 sigma of what the simulator drew."""
    truth, final = report.run.imu_bias, report.result.final
    assert truth is not None and final is not None
    at = final.layout.index("imu0_gyro_bias_z")
    error = final.x[at] - truth.gyro_radps[-1, 2]
    assert abs(error) <= 3.0 * math.sqrt(final.P[at, at]), (final.x[at], truth.gyro_radps[-1])


def test_gps_navsat_through_the_chain(tmp_path: Path) -> None:
    """issue 4: map-frame ATE at most the GPS sigma; the 30 m multipath jumps rejected; the
    demo's estimate is what `roboloc run` writes for the same log and file."""
    report = evaluate_scenario("gps_navsat", tmp_path, seed=1, plots=False)
    gps = report.gps
    assert gps is not None and report.chain is not None
    assert report.fused.ate.rmse <= gps["sigma_xy_m"], report.fused.ate.rmse
    assert gps["multipath_offset_m"] == 30.0
    assert gps["multipath_fixes"] == 20  # two windows of 2 s at 5 Hz
    assert gps["multipath_fixes_fused"] == 0
    assert (gps["multipath_fixes_rejected_as_jumps"] + gps["multipath_fixes_rejected_by_gate"]
            == gps["multipath_fixes"])  # fmt: skip
    assert gps["dropped"]["no fix"] == 15 * 5  # the outage's NO_FIX messages
    assert gps["heading_source"] == "datum" and gps["grid"] == "UTM zone 31N"
    assert all(report.checks.values()), report.checks
    (group,) = report.outcomes["odometry/gps"].nis
    assert group.dof == 2
    estimate = tmp_path / "cli.tum"
    config = str(CONFIGS / "gps_navsat.yaml")
    log = str(tmp_path / "gps_navsat" / "gps_navsat.bag")
    assert main(["run", config, "--bag", log, "--output", str(estimate), "--quiet"]) == 0
    assert estimate.read_text() == (tmp_path / "gps_navsat" / "fused.tum").read_text()
