"""Issue 13's time faults, each on test2.bag and on a simulated log: a stamp +1e6 s ahead, moved
messages, nanosec >= 1e9, a +1000 s stamp on one odometry / IMU message, a sensor clock that
really jumps, and late measurements (corrected without prediction, or dropped on request)."""

from __future__ import annotations

import dataclasses
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import roboloc
from roboloc.config import FilterConfig, load_filter_config, parse_filter_params
from roboloc.errors import ConfigError
from roboloc.localize.live import LiveLocalizer
from roboloc.localize.runner import MAX_TICKS_PER_MESSAGE, RunResult, bounded_ticks, run_log
from roboloc.sensing.messages import ImuMsg
from roboloc.sensing.stamps import Reanchor
from roboloc.sim import get_scenario, simulate
from roboloc.sim.scenarios import SimulatedRun
from tests.conftest import PEER
from tests.localize._time_faults import (
    NS,
    Item,
    break_nanosec,
    move_messages,
    nth_of,
    read_items,
    shift_from,
    shift_stamp,
    write,
)

PEER_CONFIG = "ros2_test_ekf_localization_node_bag2.yaml"
ODOM, IMU = "/jackal_velocity_controller/odom", "/imu/data"
SIM_CONFIG = Path(__file__).resolve().parents[2] / "examples" / "sim" / "gradual_turns.yaml"
SIM_ODOM, SIM_IMU, SIM_GPS = "/wheel/odom", "/imu/data", "/gps/pose"
FAR = "stamp far from log time"


def _position(result: RunResult) -> np.ndarray:
    assert result.final is not None
    return np.asarray(result.final.x[:3])


def _moved_by(result: RunResult, clean: RunResult) -> float:
    return float(np.linalg.norm(_position(result) - _position(clean)))


def _drops(result: RunResult) -> dict[str, dict[str, int]]:
    return {t: dict(s.dropped) for t, s in result.topics.items() if s.dropped}


def _peak_rss_mb(config: Path, log: Path) -> float:
    """Peak resident memory (MiB) of ``roboloc run``'s library call on ``log`` in a fresh
    interpreter: a coarse bound, not a measurement.  The child reads its own ``VmHWM``: its
    ``ru_maxrss`` would not do, as Linux carries the parent's high-water mark over fork and exec
    (inside a long pytest session that is the session's memory, 800+ MiB, not the run's)."""
    code = (
        "import re, sys\n"
        "from roboloc.config import load_filter_config\n"
        "from roboloc.localize.runner import run_log\n"
        "run_log(load_filter_config(sys.argv[1]), sys.argv[2])\n"
        "status = open('/proc/self/status', encoding='ascii').read()\n"
        "print(re.search(r'VmHWM:\\s+(\\d+) kB', status).group(1))\n"
    )
    # without pytest-cov's subprocess tracing (its COV_CORE_* variables): coverage of the child
    # more than doubles its peak, which is the harness's, not roboloc's
    env = {k: v for k, v in os.environ.items() if not k.startswith(("COV_CORE_", "COVERAGE_"))}
    env["PYTHONPATH"] = str(Path(roboloc.__file__).resolve().parents[1])
    done = subprocess.run(
        [sys.executable, "-c", code, str(config), str(log)],
        capture_output=True, text=True, env=env, check=True, timeout=600,
    )  # fmt: skip
    return int(done.stdout.split()[-1]) / 1024


def _check_nanosec_case(
    tmp: Path, config: FilterConfig, items: list[Item], topic: str, clean: RunResult
) -> None:
    """Three messages of ``topic`` with nanosec 4294967295: counted, and the run barely moves."""
    log = write(tmp / "nanosec.bag", items)
    break_nanosec(log, topic, [300, 1100, 1900])
    result = run_log(config, log)
    assert _drops(result) == {topic: {"nanosec out of range": 3}}
    assert _moved_by(result, clean) < 0.05


# -- test2.bag -------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def peer(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, FilterConfig, list[Item]]:
    if not (PEER / "test2.bag").exists():
        pytest.skip(f"robot_localization regression data not found at {PEER}")
    config = load_filter_config(PEER / "config" / PEER_CONFIG)
    return tmp_path_factory.mktemp("peer"), config, read_items(PEER / "test2.bag")


@pytest.fixture(scope="module")
def peer_clean(peer: tuple[Path, FilterConfig, list[Item]]) -> RunResult:
    tmp, config, items = peer
    return run_log(config, write(tmp / "clean.bag", items))


@pytest.mark.integration
def test_test2_one_stamp_far_in_the_future(
    peer: tuple[Path, FilterConfig, list[Item]], peer_clean: RunResult
) -> None:
    tmp, config, items = peer
    log = write(tmp / "future.bag", shift_stamp(items, nth_of(items, ODOM, 1000), 10**6 * NS))
    result = run_log(config, log)
    assert _drops(result) == {ODOM: {FAR: 1}}
    assert len(result.estimates) == len(peer_clean.estimates)  # no tick up to the future stamp
    assert _moved_by(result, peer_clean) < 0.05
    assert _peak_rss_mb(PEER / "config" / PEER_CONFIG, log) < 500


@pytest.mark.integration
@pytest.mark.parametrize("seed", [1, 2])
def test_test2_moved_messages(
    peer: tuple[Path, FilterConfig, list[Item]], peer_clean: RunResult, seed: int
) -> None:
    tmp, config, items = peer
    moved = move_messages(items, 100, np.random.default_rng(seed))
    result = run_log(config, write(tmp / f"moved{seed}.bag", moved))
    assert _moved_by(result, peer_clean) < 0.05
    for topic, stats in result.topics.items():
        assert stats.read == peer_clean.topics[topic].read
        assert set(stats.dropped) <= {FAR, "timestamp went back"}
        # no cascade: a few drops per moved message, not thousands
        assert 0 < stats.dropped_total < 100


@pytest.mark.integration
def test_test2_nanosec_out_of_range(
    peer: tuple[Path, FilterConfig, list[Item]], peer_clean: RunResult
) -> None:
    tmp, config, items = peer
    _check_nanosec_case(tmp, config, items, ODOM, peer_clean)


@pytest.mark.integration
@pytest.mark.parametrize("topic", [ODOM, IMU])
def test_test2_one_message_stamped_1000_s_ahead(
    peer: tuple[Path, FilterConfig, list[Item]], peer_clean: RunResult, topic: str
) -> None:
    tmp, config, items = peer
    jumped = shift_stamp(items, nth_of(items, topic, 1000), 1000 * NS)
    result = run_log(config, write(tmp / "jump.bag", jumped))
    assert _drops(result) == {topic: {FAR: 1}}
    assert _moved_by(result, peer_clean) < 0.05


# -- a simulated log -------------------------------------------------------------------------
@pytest.fixture(scope="module")
def sim(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, SimulatedRun, list[Item]]:
    run = simulate(get_scenario("gradual_turns"), np.random.default_rng(3))
    return tmp_path_factory.mktemp("sim"), run, list(run.items[:6000])


def _peer_style(config: FilterConfig) -> FilterConfig:
    """The shipped simulation config as the peer's templates run: no lagged-data smoothing."""
    return dataclasses.replace(config, smooth_lagged_data=False, history_length=0.0)


@pytest.fixture(scope="module")
def sim_clean(sim: tuple[Path, SimulatedRun, list[Item]]) -> RunResult:
    tmp, _, items = sim
    return run_log(load_filter_config(SIM_CONFIG), write(tmp / "clean.bag", items))


def _ate(result: RunResult, run: SimulatedRun) -> float:
    t = np.array([e.stamp for e in result.estimates])
    xy = np.array([e.x[:2] for e in result.estimates])
    truth_t = np.array([run.stamp_s(s) for s in run.truth.t])
    dx = xy[:, 0] - np.interp(t, truth_t, run.truth.x)
    dy = xy[:, 1] - np.interp(t, truth_t, run.truth.y)
    return float(np.sqrt(np.mean(dx**2 + dy**2)))


def test_sim_one_stamp_far_in_the_future(
    sim: tuple[Path, SimulatedRun, list[Item]], sim_clean: RunResult
) -> None:
    tmp, _, items = sim
    log = write(tmp / "future.bag", shift_stamp(items, nth_of(items, SIM_ODOM, 700), 10**6 * NS))
    result = run_log(load_filter_config(SIM_CONFIG), log)
    assert _drops(result) == {SIM_ODOM: {FAR: 1}}
    assert len(result.estimates) == len(sim_clean.estimates)
    assert _moved_by(result, sim_clean) < 0.05
    assert _peak_rss_mb(SIM_CONFIG, log) < 500


def test_sim_moved_messages(
    sim: tuple[Path, SimulatedRun, list[Item]], sim_clean: RunResult
) -> None:
    tmp, _, items = sim
    moved = move_messages(items, 100, np.random.default_rng(4))
    result = run_log(load_filter_config(SIM_CONFIG), write(tmp / "moved.bag", moved))
    assert _moved_by(result, sim_clean) < 0.05
    drops = _drops(result)
    assert drops and all(set(d) <= {FAR, "timestamp went back"} for d in drops.values())
    assert sum(sum(d.values()) for d in drops.values()) < 200


def test_sim_nanosec_out_of_range(
    sim: tuple[Path, SimulatedRun, list[Item]], sim_clean: RunResult
) -> None:
    tmp, _, items = sim
    _check_nanosec_case(tmp, load_filter_config(SIM_CONFIG), items, SIM_IMU, sim_clean)


@pytest.mark.parametrize("topic", [SIM_ODOM, SIM_IMU])
def test_sim_one_message_stamped_1000_s_ahead_keeps_the_ate(
    sim: tuple[Path, SimulatedRun, list[Item]], topic: str
) -> None:
    tmp, run, items = sim
    config = _peer_style(load_filter_config(SIM_CONFIG))
    clean = run_log(config, write(tmp / "peer_clean.bag", items))
    jumped = shift_stamp(items, nth_of(items, topic, 700), 1000 * NS)
    result = run_log(config, write(tmp / "jump.bag", jumped))
    assert _drops(result) == {topic: {FAR: 1}}
    assert _ate(result, run) <= 1.01 * _ate(clean, run)


def test_sim_a_sensor_clock_that_jumps_is_re_anchored(
    sim: tuple[Path, SimulatedRun, list[Item]],
    sim_clean: RunResult,
    caplog: pytest.LogCaptureFixture,
) -> None:
    tmp, _, items = sim
    jumped = shift_from(items, SIM_IMU, 1000, 1000 * NS)
    result = run_log(load_filter_config(SIM_CONFIG), write(tmp / "clock.bag", jumped))
    assert _drops(result) == {SIM_IMU: {FAR: 4}}  # the fifth re-anchors it
    reanchors = result.extra["stamp_reanchors"]
    assert isinstance(reanchors, list) and len(reanchors) == 1
    reanchor = reanchors[0]
    assert isinstance(reanchor, Reanchor)
    assert reanchor.topic == SIM_IMU and reanchor.jump_s == pytest.approx(1000.0, abs=0.01)
    assert f"{SIM_IMU}: 5 consecutive messages are stamped" in caplog.text
    assert "the sensor's clock jumped by +1000.000 s" in caplog.text
    assert _moved_by(result, sim_clean) < 0.05


def test_late_measurements_are_corrected_without_prediction_or_dropped_on_request(
    sim: tuple[Path, SimulatedRun, list[Item]],
) -> None:
    """The simulated GPS arrives 100 ms late: without smoothing every fix is late."""
    tmp, run, items = sim
    log = write(tmp / "late.bag", items)
    config = _peer_style(load_filter_config(SIM_CONFIG))
    corrected = run_log(config, log)
    dropped = run_log(dataclasses.replace(config, drop_late_measurements=True), log)
    fixes = corrected.topics[SIM_GPS].read
    assert corrected.fusion.late_corrected == fixes and corrected.fusion.lagged_dropped == 0
    assert dropped.fusion.lagged_dropped == fixes and dropped.fusion.late_corrected == 0
    assert _drops(dropped) == {SIM_GPS: {"lagged (smooth_lagged_data off)": fixes}}
    assert _ate(corrected, run) < _ate(dropped, run)


def test_the_timer_ticks_a_bounded_number_of_times_per_message(
    sim: tuple[Path, SimulatedRun, list[Item]], sim_clean: RunResult
) -> None:
    """With the stamp check off, a stamp 1e6 s ahead leaps the clock: the timer runs at most
    MAX_TICKS_PER_MESSAGE ticks for it and counts the rest as skipped."""
    tmp, _, items = sim
    config = dataclasses.replace(load_filter_config(SIM_CONFIG), max_stamp_ahead=float("inf"))
    future = shift_stamp(items, nth_of(items, SIM_ODOM, 700), 10**6 * NS)
    result = run_log(config, write(tmp / "leap.bag", future))
    skipped = result.extra["ticks_skipped"]
    assert isinstance(skipped, int) and skipped > 29_000_000
    assert len(result.estimates) <= len(sim_clean.estimates) + MAX_TICKS_PER_MESSAGE
    assert result.final is not None and np.all(np.isfinite(result.final.x))


def test_bounded_ticks() -> None:
    assert bounded_ticks(10.0, 10.5, 0.1) == (10.0, 0)
    start, skipped = bounded_ticks(0.0, 1e6, 0.5)
    assert skipped == 2_000_001 - MAX_TICKS_PER_MESSAGE
    assert start == pytest.approx(1e6 - (MAX_TICKS_PER_MESSAGE - 1) * 0.5)


# -- configuration and the live path -----------------------------------------------------------
_BASE = {"frequency": 30.0, "imu0": "/imu", "imu0_config": [False] * 11 + [True] + [False] * 3}


def test_the_time_keys_have_their_defaults_and_are_checked() -> None:
    config = parse_filter_params(_BASE)
    assert (config.max_stamp_ahead, config.max_stamp_behind) == (1.0, 60.0)
    assert config.stamp_reanchor_messages == 5 and config.drop_late_measurements is False
    custom = parse_filter_params(
        {**_BASE, "max_stamp_ahead": float("inf"), "stamp_reanchor_messages": 2,
         "drop_late_measurements": True}
    )  # fmt: skip
    assert custom.max_stamp_ahead == float("inf") and custom.stamp_reanchor_messages == 2
    assert custom.drop_late_measurements is True
    with pytest.raises(ConfigError, match=r"The 'max_stamp_behind' parameter must be greater"):
        parse_filter_params({**_BASE, "max_stamp_behind": 0})
    with pytest.raises(ConfigError, match=r"The 'stamp_reanchor_messages' parameter must be at"):
        parse_filter_params({**_BASE, "stamp_reanchor_messages": 0})
    with pytest.raises(ConfigError, match=r"The 'drop_late_measurements' parameter must be a"):
        parse_filter_params({**_BASE, "drop_late_measurements": "no"})


def test_live_checks_stamps_against_the_receive_time() -> None:
    live = LiveLocalizer(parse_filter_params(_BASE))
    q, eye = np.array([0.0, 0.0, 0.0, 1.0]), np.eye(3) * 0.01
    now = 500 * NS

    def imu(stamp_ns: int) -> ImuMsg:
        return ImuMsg(stamp_ns, "base_link", q, eye, np.zeros(3), eye, np.zeros(3), eye)

    assert live.handle("/imu", imu(now - 10_000_000), received_ns=now) == 1
    assert live.handle("/imu", imu(now + 10**6 * NS), received_ns=now + 20_000_000) == 0
    assert live.handle("/imu", imu(now + 30_000_000), received_ns=now + 40_000_000) == 1
    stats = live.topic_stats["/imu"]
    assert stats.read == 3 and dict(stats.dropped) == {"stamp far from receive time": 1}
