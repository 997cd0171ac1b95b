"""Scenarios written as real logs, read back by the runner's reader, and their shipped configs."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from roboloc.cli import EXIT_CONFIG, EXIT_DATA, main
from roboloc.config import load_chain_config, load_filter_config
from roboloc.config.navsat import is_chain_file
from roboloc.errors import ConfigError, DataError
from roboloc.io import open_log
from roboloc.sensing.messages import ImuMsg, TransformMsg
from roboloc.sim import SCENARIOS, GpsFix, get_scenario, simulate, stop, straight, write_log
from roboloc.sim.scenarios import CONSISTENCY_Q_VX, CONSISTENCY_Q_WZ

CONFIGS = Path(__file__).resolve().parents[2] / "examples" / "sim"
SHORT = dataclasses.replace(
    get_scenario("straight_sharp_turns"),
    name="short",
    motion=(straight(4.0, 1.0), stop(1.0)),
)


def test_every_scenario_of_the_issue_is_shipped_with_a_config() -> None:
    wanted = {"straight_sharp_turns", "gradual_turns", "kidnap", "figure_eight", "gps_outage",
              "wheel_slip", "gps_navsat"}  # fmt: skip
    assert wanted <= set(SCENARIOS)
    for name in SCENARIOS:
        path = CONFIGS / f"{name}.yaml"
        fix = SCENARIOS[name].fix
        if isinstance(fix, GpsFix):
            # the dual-filter setup: odom filter, map filter, navsat transform
            assert is_chain_file(path)
            chain = load_chain_config(path)
            assert chain.navsat is not None
            assert {c.world_frame for c in chain.filters} == {"odom", "map"}
            assert chain.navsat.gps_topic == fix.topic
            continue
        config = load_filter_config(path)
        assert config.two_d_mode and config.world_frame == "map"


def test_unknown_scenario_names_the_known_ones() -> None:
    with pytest.raises(ConfigError, match=r"Unknown scenario 'kidnapp'.*kidnap"):
        get_scenario("kidnapp")


@pytest.mark.parametrize("suffix", [".bag", ".mcap"])
def test_log_round_trip(tmp_path: Path, suffix: str) -> None:
    run = simulate(SHORT, np.random.default_rng(2))
    path = tmp_path / f"short{suffix}"
    write_log(path, run)
    with open_log(path) as log:
        types = {name: info.msgtype for name, info in log.topics.items()}
        assert types == {
            "/tf_static": "tf2_msgs/msg/TFMessage",
            "/ground_truth/odom": "nav_msgs/msg/Odometry",
            "/wheel/odom": "nav_msgs/msg/Odometry",
            "/imu/data": "sensor_msgs/msg/Imu",
            "/gps/pose": "geometry_msgs/msg/PoseWithCovarianceStamped",
        }
        assert log.topics["/wheel/odom"].count == 5 * 50 + 1
        (static,) = [r for t, _, r in log.messages(["/wheel/odom"]) if t == "/tf_static"]
        assert isinstance(static, list) and isinstance(static[0], TransformMsg)
        assert static[0].static and static[0].child_frame == "imu_link"
        times = [t for _, t, _ in log.messages(list(log.topics))]
        assert times == sorted(times)


def test_same_seed_same_log() -> None:
    a = simulate(SHORT, np.random.default_rng(9))
    b = simulate(SHORT, np.random.default_rng(9))
    c = simulate(SHORT, np.random.default_rng(10))

    def positions(run: object) -> list[float]:
        return [float(r.pose.position[0]) for t, _, r in run.items if t == "/gps/pose"]  # type: ignore[attr-defined]

    assert positions(a) == positions(b) != positions(c)


def test_start_time_must_be_positive() -> None:
    with pytest.raises(ConfigError, match=r"start time must be > 0"):
        simulate(SHORT, np.random.default_rng(0), start_ns=0)


def test_bad_output_extension(tmp_path: Path) -> None:
    run = simulate(SHORT, np.random.default_rng(0))
    with pytest.raises(DataError, match=r"unsupported extension '.txt'"):
        write_log(tmp_path / "x.txt", run)


def test_simulate_then_run_through_the_cli(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    log = tmp_path / "sim.bag"
    # a shipped scenario, as a user would type it; the shortest one keeps this test quick
    assert main(["simulate", "kidnap", "--output", str(log), "--seed", "3"]) == 0
    assert "kidnap" in capsys.readouterr().out
    out = tmp_path / "fused.tum"
    cfg = CONFIGS / "kidnap.yaml"
    assert main(["run", str(cfg), "--bag", str(log), "--output", str(out), "--quiet"]) == 0
    lines = out.read_text().splitlines()
    assert len(lines) > 2000


def test_simulate_cli_errors(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["simulate", "nope", "--output", str(tmp_path / "x.bag")]) == EXIT_CONFIG
    assert "Unknown scenario" in capsys.readouterr().err
    assert main(["simulate", "kidnap"]) == EXIT_CONFIG
    assert "--output is required" in capsys.readouterr().err
    missing = tmp_path / "no" / "x.bag"
    assert main(["simulate", "kidnap", "--output", str(missing)]) == EXIT_DATA
    assert "does not exist" in capsys.readouterr().err
    assert main(["simulate", "x", "--list"]) == 0
    assert "figure_eight" in capsys.readouterr().out


def test_consistency_config_uses_the_simulators_true_noise() -> None:
    """The NEES check is only meaningful if the filter's noise is the simulator's."""
    scenario = get_scenario("consistency")
    config = load_filter_config(CONFIGS / "consistency.yaml")
    assert scenario.noise_matches_filter
    expected_q = np.zeros((15, 15))
    expected_q[6, 6] = CONSISTENCY_Q_VX
    expected_q[11, 11] = CONSISTENCY_Q_WZ
    np.testing.assert_array_equal(config.process_noise_covariance, expected_q)
    assert not config.dynamic_process_noise_covariance
    walk = scenario.motion
    assert not isinstance(walk, tuple)
    assert (walk.q_vx, walk.q_wz) == (CONSISTENCY_Q_VX, CONSISTENCY_Q_WZ)
    # the sensors' errors are white and their covariances tell the truth
    odometry, fix = scenario.odometry, scenario.fix
    assert fix is not None and scenario.imu is None
    assert (odometry.scale_vx, odometry.scale_vy, odometry.scale_wz, odometry.slip) == (
        1.0, 1.0, 1.0, ())  # fmt: skip
    assert odometry.reported_sigma_vx_mps is None and fix.reported_sigma_xy_m is None
    assert fix.outages == () and fix.multipath == () and fix.multipath_rate_hz == 0.0
    sensors = {s.topic: s for s in config.sensors}
    assert set(sensors) == {odometry.topic, fix.topic}
    assert all(s.pose_rejection_threshold == float("inf") for s in config.sensors)
    # the robot starts at the initial state, heading +x, so a tiny initial covariance is true
    np.testing.assert_array_equal(config.initial_state, np.zeros(15))


# -- the biased IMU of imu_bias and parked --------------------------------------------------------


def test_the_biased_scenarios_and_their_peer_rows_share_their_messages() -> None:
    for name in ("imu_bias", "parked"):
        ours = simulate(get_scenario(name), np.random.default_rng(4))
        peer = simulate(get_scenario(f"{name}_peer"), np.random.default_rng(4))
        assert [(t, s) for t, s, _ in ours.items] == [(t, s) for t, s, _ in peer.items]
        imu = [r for _, _, r in ours.items if isinstance(r, ImuMsg)]
        imu_peer = [r for _, _, r in peer.items if isinstance(r, ImuMsg)]
        np.testing.assert_array_equal(imu[-1].angular_velocity, imu_peer[-1].angular_velocity)
        assert get_scenario(f"{name}_peer").description.endswith(
            "Fused by the peer's 15 variables (no bias states, no zero-velocity updates)."
        )


def test_the_imu_reports_the_biases_it_drew() -> None:
    scenario = get_scenario("parked")
    run = simulate(scenario, np.random.default_rng(5))
    bias = run.imu_bias
    assert bias is not None and scenario.imu is not None
    np.testing.assert_allclose(bias.gyro_radps[0], np.radians([0.3, -0.3, 0.3]))
    np.testing.assert_allclose(bias.accel_mps2[0], [0.05, -0.05, 0.05])
    assert bias.gyro_radps.shape == (bias.t_s.shape[0], 3)
    # parked (the first stop is 10 s to 40 s): the gyro reads its bias plus white noise only
    imu = [r for _, _, r in run.items if isinstance(r, ImuMsg)]
    still = (bias.t_s > 11.0) & (bias.t_s < 39.0)
    gyro = np.array([m.angular_velocity for m in imu])[still]
    error = gyro - bias.gyro_radps[still]
    assert np.all(np.abs(error.mean(axis=0)) < 3.0 * scenario.imu.sigma_gyro_radps / 30.0)
    # the messages are those of the plain simulate (the same draws)
    again = scenario.imu.simulate(run.truth, np.random.default_rng(0), run.start_ns)
    also, _ = scenario.imu.simulate_with_biases(run.truth, np.random.default_rng(0), run.start_ns)

    def rates(items: list[tuple[str, int, object]]) -> list[list[float]]:
        return [r.angular_velocity.tolist() for _, _, r in items if isinstance(r, ImuMsg)]

    assert rates(again) == rates(also) != []


def test_parked_wheels_read_exactly_zero_while_still() -> None:
    run = simulate(get_scenario("parked"), np.random.default_rng(6))
    odom = [(s, r) for t, s, r in run.items if t == "/wheel/odom"]
    t = np.array([s for s, _ in odom]) * 1e-9 - run.start_ns * 1e-9
    speeds = np.array([r.twist.linear[0] for _, r in odom])  # type: ignore[attr-defined]
    parked = (t > 11.0) & (t < 39.0)
    assert np.all(speeds[parked] == 0.0)
    driving = (t > 1.0) & (t < 9.0)  # the first straight: the usual noise
    assert np.all(speeds[driving] != 0.0)
