"""The compiled fast path of the offline runner against the per-message path.

Each case runs the same log twice, with the fast path (``localize._fastpath``) and without it,
and checks that it was taken, that every estimate agrees to 1e-9 (stamps exactly), and that the
counts (per topic: read, measurements, fused, rejected, failed, every drop by reason, events;
the fusion loop's) are the same.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from roboloc.config import FilterConfig, load_filter_config
from roboloc.localize import _fastpath
from roboloc.localize.runner import Localizer, RunResult, run_log
from roboloc.sensing.messages import ImuMsg, OdometryMsg, TwistWithCovariance
from roboloc.sim import get_scenario, simulate
from tests._records import config, update_vector
from tests.conftest import PEER
from tests.localize._time_faults import Item, nth_of, read_items, shift_stamp, write

PEER_ODOM, PEER_IMU = "/jackal_velocity_controller/odom", "/imu/data"


def _both(
    cfg: FilterConfig, path: Path, monkeypatch: pytest.MonkeyPatch
) -> tuple[RunResult, RunResult]:
    """(fast, per-message) runs of ``path``; the fast path must be open to ``cfg``."""
    assert _fastpath.fast_path_problem(Localizer(cfg), plain=True) is None
    fast = run_log(cfg, path)
    monkeypatch.setattr(_fastpath, "ENABLED", False)
    assert _fastpath.fast_path_problem(Localizer(cfg), plain=True) == "switched off"
    slow = run_log(cfg, path)
    monkeypatch.setattr(_fastpath, "ENABLED", True)
    return fast, slow


def _assert_same(fast: RunResult, slow: RunResult) -> None:
    assert fast.estimate_count == slow.estimate_count > 0
    assert len(fast.estimates) == len(slow.estimates)
    for a, b in zip(fast.estimates, slow.estimates, strict=True):
        assert a.stamp == b.stamp
        np.testing.assert_allclose(a.x, b.x, rtol=0.0, atol=1e-9)
        np.testing.assert_allclose(a.P, b.P, rtol=0.0, atol=1e-9)
    assert fast.final is not None and slow.final is not None
    assert fast.final.stamp == slow.final.stamp
    np.testing.assert_allclose(fast.final.x, slow.final.x, rtol=0.0, atol=1e-9)
    assert fast.topics == slow.topics
    assert fast.fusion == slow.fusion
    assert fast.messages == slow.messages
    assert fast.extra.keys() == slow.extra.keys()


def _peer(name: str) -> tuple[FilterConfig, Path]:
    bag = PEER / ("test1.bag" if name.endswith("bag1.test") else "test2.bag")
    if not bag.exists():
        pytest.skip(f"robot_localization regression data not found at {PEER}")
    return load_filter_config(PEER / "config" / name), bag


@pytest.mark.integration
@pytest.mark.parametrize(
    "name",
    [
        "noetic_test_ekf_localization_node_bag1.test",
        "noetic_test_ekf_localization_node_bag2.test",
        "ros2_test_ekf_localization_node_bag2.yaml",
    ],
)
def test_the_peer_bags_give_the_same_estimates_on_both_paths(
    name: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    cfg, bag = _peer(name)
    fast, slow = _both(cfg, bag, monkeypatch)
    _assert_same(fast, slow)


def _faulty_test2(items: list[Item]) -> list[Item]:
    """test2 with a bad part of each kind the kernels check and one the Python side checks:
    an implausible speed, an infinite acceleration, a NaN twist covariance, a repeated stamp
    and odometry messages stamped early, after the filter has moved past them (lagged)."""
    items = list(items)
    k = nth_of(items, PEER_ODOM, 1000)
    topic, receive_ns, odom = items[k]
    assert isinstance(odom, OdometryMsg)
    fast = TwistWithCovariance(np.array([1e6, 0.0, 0.0]), odom.twist.angular, odom.twist.covariance)
    items[k] = (topic, receive_ns, dataclasses.replace(odom, twist=fast))
    k = nth_of(items, PEER_ODOM, 1200)
    topic, receive_ns, odom = items[k]
    assert isinstance(odom, OdometryMsg)
    covariance = odom.twist.covariance.copy()
    covariance[0, 0] = math.nan
    bad = TwistWithCovariance(odom.twist.linear, odom.twist.angular, covariance)
    items[k] = (topic, receive_ns, dataclasses.replace(odom, twist=bad))
    k = nth_of(items, PEER_IMU, 1000)
    topic, receive_ns, imu = items[k]
    assert isinstance(imu, ImuMsg)
    acc = imu.linear_acceleration.copy()
    acc[0] = math.inf
    items[k] = (topic, receive_ns, dataclasses.replace(imu, linear_acceleration=acc))
    j = nth_of(items, PEER_IMU, 1010)
    previous = items[nth_of(items, PEER_IMU, 1009)][2]
    topic, receive_ns, later = items[j]
    assert isinstance(later, ImuMsg) and isinstance(previous, ImuMsg)
    items[j] = (topic, receive_ns, dataclasses.replace(later, stamp_ns=previous.stamp_ns))
    for n in range(1500, 1520, 2):  # stamped 15 ms early: older than the filter's state
        items = shift_stamp(items, nth_of(items, PEER_ODOM, n), -15_000_000)
    return items


@pytest.mark.integration
@pytest.mark.parametrize("drop_late", [False, True])
def test_bad_input_is_counted_alike_on_both_paths(
    drop_late: bool, monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    cfg, bag = _peer("ros2_test_ekf_localization_node_bag2.yaml")
    cfg = dataclasses.replace(cfg, drop_late_measurements=drop_late)
    path = write(tmp_path / "faulty.bag", _faulty_test2(read_items(bag)))
    fast, slow = _both(cfg, path, monkeypatch)
    _assert_same(fast, slow)
    odom, imu = fast.topics[PEER_ODOM], fast.topics[PEER_IMU]
    assert odom.dropped["implausible value"] == 1
    assert odom.dropped["non-finite covariance"] == 1
    assert imu.dropped["non-finite value"] == 1
    assert imu.dropped["repeated timestamp"] == 1
    if drop_late:
        assert fast.fusion.lagged_dropped >= 1
    else:
        assert fast.fusion.late_corrected >= 1


def test_a_simulated_planar_log_with_gravity_removal_gives_the_same_estimates(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    """two_d_mode (the pinned variables), an IMU mounted off the body origin whose
    acceleration has gravity removed, odometry twists, a tight gate on the IMU (rejections)."""
    run = simulate(get_scenario("gradual_turns"), np.random.default_rng(5))
    items = [item for item in run.items if item[0] != "/gps/pose"]
    path = write(tmp_path / "sim.bag", items)
    cfg = config(
        {
            "frequency": 30.0,
            "two_d_mode": True,
            "odom0": "/wheel/odom",
            "odom0_config": update_vector("vx", "vy", "vyaw"),
            "imu0": "/imu/data",
            "imu0_config": update_vector("yaw", "vyaw", "ax"),
            "imu0_remove_gravitational_acceleration": True,
            "imu0_linear_acceleration_rejection_threshold": 0.5,
        }
    )
    fast, slow = _both(cfg, path, monkeypatch)
    _assert_same(fast, slow)
    assert fast.topics["/imu/data"].rejected > 0


@pytest.mark.parametrize(
    ("params", "plain", "problem"),
    [
        ({"pose0": "/p", "pose0_config": update_vector("x", "y")}, True, "the pose sensor pose0"),
        ({"odom0": "/o", "odom0_config": update_vector("x", "vx")}, True, "odom0: a pose part"),
        (
            {"odom0": "/o", "odom0_config": update_vector("vx"), "odom0_differential": True},
            True,
            "odom0: differential, relative, a covariance scale or gravity",
        ),
        ({"odom0": "/o", "odom0_config": update_vector("vx")}, False, "an outcome callback"),
        (
            {"odom0": "/o", "odom0_config": update_vector("vx"), "smooth_lagged_data": True},
            True,
            "lagged-data replay",
        ),
        (
            {"odom0": "/o", "odom0_config": update_vector("vx"), "filter_type": "ukf"},
            True,
            "not the EKF",
        ),
    ],
)
def test_what_the_fast_path_leaves_to_the_per_message_path(
    params: dict[str, object], plain: bool, problem: str
) -> None:
    found = _fastpath.fast_path_problem(Localizer(config(params)), plain=plain)
    assert found is not None and found.startswith(problem)


def test_a_plain_twist_configuration_takes_the_fast_path() -> None:
    cfg = config({"odom0": "/o", "odom0_config": update_vector("vx", "vyaw")})
    assert _fastpath.fast_path_problem(Localizer(cfg), plain=True) is None
