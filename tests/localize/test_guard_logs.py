"""Issue 13's single-message faults on a simulated log with a GPS-like fix, end to end: one
odometry vx = 1e6, an infinite acceleration with a repeated stamp, a NaN static transform; the
first two also on the peer's test2.bag."""

from __future__ import annotations

import dataclasses
import math
from collections import Counter
from collections.abc import Callable
from pathlib import Path

import numpy as np
import numpy.typing as npt
import pytest

from roboloc.cli import main
from roboloc.commands.run import format_summary
from roboloc.config import FilterConfig, load_filter_config
from roboloc.core.fusion import FusionStats
from roboloc.diagnostics import TopicStats
from roboloc.io import write_records
from roboloc.localize.runner import RunResult, run_log
from roboloc.sensing.messages import ImuMsg, OdometryMsg, TransformMsg, TwistWithCovariance
from roboloc.sim import SimulatedRun, get_scenario, simulate
from tests.conftest import PEER
from tests.localize._time_faults import nth_of, read_items, write

SIM_CONFIGS = Path(__file__).resolve().parents[2] / "examples" / "sim"
SCENARIO = "gradual_turns"  # odometry, IMU and a 5 Hz position fix with a 4-sigma gate
Item = tuple[str, int, object]


@pytest.fixture(scope="module")
def run() -> SimulatedRun:
    return simulate(get_scenario(SCENARIO), np.random.default_rng(3))


@pytest.fixture(scope="module")
def sim_config() -> FilterConfig:
    return load_filter_config(SIM_CONFIGS / f"{SCENARIO}.yaml")


def _write(tmp_path: Path, run: SimulatedRun, edit: Callable[[list[Item]], None]) -> Path:
    items = list(run.items)
    edit(items)
    path = tmp_path / "sim.bag"
    write_records(path, items)
    return path


def _ate(result: RunResult, run: SimulatedRun) -> float:
    """Position RMSE of every estimate against the truth at its stamp (no alignment)."""
    t = np.array([run.stamp_s(float(s)) for s in run.truth.t])
    stamps = np.array([e.stamp for e in result.estimates])
    xy = np.array([e.x[:2] for e in result.estimates])
    dx = xy[:, 0] - np.interp(stamps, t, run.truth.x)
    dy = xy[:, 1] - np.interp(stamps, t, run.truth.y)
    return float(np.sqrt(np.mean(dx * dx + dy * dy)))


def _middle(items: list[Item], topic: str) -> int:
    at = [k for k, item in enumerate(items) if item[0] == topic]
    return at[len(at) // 2]


def _vx_1e6(items: list[Item]) -> None:
    k = _middle(items, "/wheel/odom")
    topic, receive_ns, record = items[k]
    assert isinstance(record, OdometryMsg)
    twist = record.twist
    fast = TwistWithCovariance(np.array([1e6, 0.0, 0.0]), twist.angular, twist.covariance)
    items[k] = (topic, receive_ns, dataclasses.replace(record, twist=fast))


@pytest.fixture(scope="module")
def clean(
    run: SimulatedRun, sim_config: FilterConfig, tmp_path_factory: pytest.TempPathFactory
) -> RunResult:
    return run_log(sim_config, _write(tmp_path_factory.mktemp("clean"), run, lambda _: None))


def test_one_odometry_vx_of_1e6_ends_within_1_percent_of_the_clean_ate(
    run: SimulatedRun, sim_config: FilterConfig, clean: RunResult, tmp_path: Path
) -> None:
    result = run_log(sim_config, _write(tmp_path, run, _vx_1e6))
    odom = result.topics["/wheel/odom"]
    assert odom.dropped["implausible value"] == 1
    clean_ate = _ate(clean, run)
    assert abs(_ate(result, run) - clean_ate) <= 0.01 * clean_ate
    # the GPS is not rejected for ever after it: it is fused as often as in the clean run
    gps, clean_gps = result.topics["/gps/pose"], clean.topics["/gps/pose"]
    assert gps.fused == clean_gps.fused and gps.rejected == clean_gps.rejected


def test_without_the_protections_the_outlier_throws_the_estimate_away_for_good(
    run: SimulatedRun, sim_config: FilterConfig, clean: RunResult, tmp_path: Path
) -> None:
    """What the peer does (issue 13): the estimate jumps km away and the GPS gate then rejects
    every fix; the jump is reported when a speed limit is set but not applied."""
    limits = dict(sim_config.plausibility_limits, linear_speed=math.inf)
    unprotected = dataclasses.replace(sim_config, plausibility_limits=limits)
    result = run_log(unprotected, _write(tmp_path, run, _vx_1e6))
    assert _ate(result, run) > 100.0 * _ate(clean, run)
    gps = result.topics["/gps/pose"]
    assert gps.rejected > 0.4 * clean.topics["/gps/pose"].fused


def test_an_infinite_acceleration_and_a_repeated_stamp_leave_a_sane_state(
    run: SimulatedRun, sim_config: FilterConfig, clean: RunResult, tmp_path: Path
) -> None:
    """The "mixed" row of issue 13 (its final position was 4e35 m away)."""

    def mixed(items: list[Item]) -> None:
        imu = [k for k, item in enumerate(items) if item[0] == "/imu/data"]
        k = imu[len(imu) // 2]
        topic, receive_ns, record = items[k]
        assert isinstance(record, ImuMsg)
        acc = record.linear_acceleration.copy()
        acc[2] = math.inf  # unused in this planar config (two_d_mode): it must not matter
        acc[0] = math.inf  # fused
        items[k] = (topic, receive_ns, dataclasses.replace(record, linear_acceleration=acc))
        j = imu[len(imu) // 2 + 10]
        topic, receive_ns, later = items[j]
        assert isinstance(later, ImuMsg)
        previous = items[imu[len(imu) // 2 + 9]][2]
        assert isinstance(previous, ImuMsg)
        items[j] = (topic, receive_ns, dataclasses.replace(later, stamp_ns=previous.stamp_ns))

    result = run_log(sim_config, _write(tmp_path, run, mixed))
    imu = result.topics["/imu/data"]
    assert imu.dropped["non-finite value"] == 1
    assert imu.dropped["repeated timestamp"] == 1
    assert result.final is not None and clean.final is not None
    assert np.all(np.isfinite(result.final.x)) and np.all(np.isfinite(result.final.P))
    assert np.linalg.norm(result.final.x[:2] - clean.final.x[:2]) < 0.05


def test_a_nan_translation_in_tf_static_is_dropped_and_counted(
    run: SimulatedRun, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Issue 13: exit 3, "filter state became non-finite; this is a bug"."""

    def nan_mount(items: list[Item]) -> None:
        k = next(k for k, item in enumerate(items) if item[0] == "/tf_static")
        topic, receive_ns, mounts = items[k]
        assert isinstance(mounts, list)
        bad = [
            dataclasses.replace(tf, translation=np.array([math.nan, 0.0, 0.0]))
            if isinstance(tf, TransformMsg)
            else tf
            for tf in mounts
        ]
        items[k] = (topic, receive_ns, bad)

    log = _write(tmp_path, run, nan_mount)
    config = str(SIM_CONFIGS / f"{SCENARIO}.yaml")
    assert main(["run", config, "--bag", str(log)]) == 0
    out = capsys.readouterr().out
    assert "bad transform: 1" in out
    result = run_log(load_filter_config(config), log)
    assert result.topics["/tf_static"].dropped["bad transform"] == 1
    assert result.final is not None and np.all(np.isfinite(result.final.x))


def test_the_run_summary_lists_what_the_protections_did() -> None:
    topics = {
        "/gps/pose": TopicStats(events=Counter({"readmitted": 2, "estimate jump": 1})),
        "/wheel/odom": TopicStats(dropped=Counter({"implausible value": 1})),
    }
    result = RunResult([], None, topics, FusionStats(), 1.0, 1.0, 1.0, 3)
    text = format_summary(result)
    assert "protections: /gps/pose: readmitted 2, estimate jump 1" in text
    assert "implausible value: 1" in text
    quiet = RunResult([], None, {"/a": TopicStats()}, FusionStats(), 1.0, 1.0, 1.0, 0)
    assert "protections" not in format_summary(quiet)


# -- the same single-message faults on the peer's test2.bag ------------------------------------
PEER_ODOM, PEER_IMU = "/jackal_velocity_controller/odom", "/imu/data"


@pytest.fixture(scope="module")
def peer_bag(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, FilterConfig, list[Item]]:
    if not (PEER / "test2.bag").exists():
        pytest.skip(f"robot_localization regression data not found at {PEER}")
    config = load_filter_config(PEER / "config" / "ros2_test_ekf_localization_node_bag2.yaml")
    return tmp_path_factory.mktemp("peer"), config, read_items(PEER / "test2.bag")


@pytest.fixture(scope="module")
def peer_clean(peer_bag: tuple[Path, FilterConfig, list[Item]]) -> RunResult:
    tmp, config, items = peer_bag
    return run_log(config, write(tmp / "clean.bag", items))


def _final_xy(result: RunResult) -> npt.NDArray[np.float64]:
    assert result.final is not None
    assert np.all(np.isfinite(result.final.x)) and np.all(np.isfinite(result.final.P))
    return np.asarray(result.final.x[:2])


@pytest.mark.integration
def test_test2_one_odometry_vx_of_1e6_is_dropped_and_the_run_ends_where_the_clean_one_does(
    peer_bag: tuple[Path, FilterConfig, list[Item]], peer_clean: RunResult
) -> None:
    tmp, config, items = peer_bag
    items = list(items)
    k = nth_of(items, PEER_ODOM, 1000)
    topic, receive_ns, record = items[k]
    assert isinstance(record, OdometryMsg)
    twist = record.twist
    fast = TwistWithCovariance(np.array([1e6, 0.0, 0.0]), twist.angular, twist.covariance)
    items[k] = (topic, receive_ns, dataclasses.replace(record, twist=fast))
    result = run_log(config, write(tmp / "vx.bag", items))
    assert result.topics[PEER_ODOM].dropped["implausible value"] == 1
    assert np.linalg.norm(_final_xy(result) - _final_xy(peer_clean)) < 0.05


@pytest.mark.integration
def test_test2_an_infinite_acceleration_and_a_repeated_stamp_leave_a_sane_state(
    peer_bag: tuple[Path, FilterConfig, list[Item]], peer_clean: RunResult
) -> None:
    """The "mixed" row of issue 13 on the peer's bag (there: final position 4e35 m away)."""
    tmp, config, items = peer_bag
    items = list(items)
    k = nth_of(items, PEER_IMU, 1000)
    topic, receive_ns, record = items[k]
    assert isinstance(record, ImuMsg)
    acc = record.linear_acceleration.copy()
    acc[2] = math.inf
    items[k] = (topic, receive_ns, dataclasses.replace(record, linear_acceleration=acc))
    j = nth_of(items, PEER_IMU, 1010)
    previous = items[nth_of(items, PEER_IMU, 1009)][2]
    topic, receive_ns, later = items[j]
    assert isinstance(later, ImuMsg) and isinstance(previous, ImuMsg)
    items[j] = (topic, receive_ns, dataclasses.replace(later, stamp_ns=previous.stamp_ns))
    result = run_log(config, write(tmp / "mixed.bag", items))
    imu = result.topics[PEER_IMU]
    assert imu.dropped["repeated timestamp"] == 1
    assert sum(imu.dropped.values()) == 2, imu.dropped
    assert np.linalg.norm(_final_xy(result) - _final_xy(peer_clean)) < 0.05
