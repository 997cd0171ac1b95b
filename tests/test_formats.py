"""The same data in every log format gives the same estimates, end to end."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from roboloc.cli import main
from roboloc.config import load_filter_config
from roboloc.frames import quaternion_from_rpy
from roboloc.io import open_log, read_tum, write_records
from roboloc.localize.runner import RunResult, run_log
from roboloc.sensing.messages import TransformMsg
from tests._records import (
    T0_NS,
    config,
    imu_msg,
    odom_msg,
    pose_msg,
    stamps,
    twist_msg,
    update_vector,
)

MS = 1_000_000
PARAMS: dict[str, object] = {
    "frequency": 30,
    "odom0": "/odom",
    "odom0_config": update_vector("vx", "vy", "vyaw"),
    "imu0": "/imu",
    "imu0_config": update_vector("yaw", "vyaw", "ax"),
    "imu0_remove_gravitational_acceleration": True,
    "pose0": "/pose",
    "pose0_config": update_vector("x", "y"),
    "twist0": "/twist",
    "twist0_config": update_vector("vx"),
}
FORMATS = (".bag", ".mcap", ".db3")


def _synthetic_log() -> list[tuple[str, int, object]]:
    """A robot turning at 0.2 rad/s and 1 m/s, with an IMU mounted yawed 90 degrees."""
    mount = TransformMsg(
        T0_NS,
        "base_link",
        "imu_link",
        np.array([0.1, 0.0, 0.2]),
        quaternion_from_rpy(0.0, 0.0, math.pi / 2),
        True,
    )
    items: list[tuple[str, int, object]] = [("/tf_static", T0_NS, [mount])]
    rng = np.random.default_rng(11)
    for k, t in enumerate(stamps(60)):
        yaw = 0.2 * k * 0.02
        # the IMU's x axis is the body's y axis: a body yaw rate is the IMU's z rate
        imu_yaw = yaw + math.pi / 2 + rng.normal(0.0, 0.01)
        odom = odom_msg(
            t,
            linear=(1.0 + rng.normal(0.0, 0.02), 0.0, 0.0),
            angular=(0.0, 0.0, 0.2 + rng.normal(0.0, 0.01)),
            twist_covariance=0.01,
        )
        imu = imu_msg(
            t + 3 * MS,
            q_xyzw=quaternion_from_rpy(0.0, 0.0, imu_yaw),
            angular_velocity=(0.0, 0.0, 0.2),
            linear_acceleration=(0.0, -0.2, 9.80665),
            frame_id="imu_link",
        )
        items += [("/odom", t + MS, odom), ("/imu", t + 4 * MS, imu)]
        if k % 5 == 0:
            radius = 5.0
            position = (radius * math.sin(yaw), radius * (1 - math.cos(yaw)), 0.0)
            items.append(("/pose", t + 6 * MS, pose_msg(t + 2 * MS, position, covariance=0.25)))
        if k % 3 == 0:
            items.append(("/twist", t + 7 * MS, twist_msg(t + 5 * MS, (1.0, 0.0, 0.0))))
    return items


def _assert_same_run(a: RunResult, b: RunResult) -> None:
    assert len(a.estimates) == len(b.estimates)
    for ea, eb in zip(a.estimates, b.estimates, strict=True):
        assert ea.stamp == eb.stamp
        np.testing.assert_array_equal(ea.x, eb.x)
        np.testing.assert_array_equal(ea.P, eb.P)
    assert {t: (s.read, s.fused, s.dropped_total) for t, s in a.topics.items()} == {
        t: (s.read, s.fused, s.dropped_total) for t, s in b.topics.items()
    }


def test_bag_mcap_and_db3_give_identical_estimates(tmp_path: Path) -> None:
    items = _synthetic_log()
    cfg = config(PARAMS)
    results = {}
    for suffix in FORMATS:
        path = tmp_path / f"synthetic{suffix}"
        write_records(path, items)
        results[suffix] = run_log(cfg, path)
    reference = results[".bag"]
    assert reference.final is not None and len(reference.estimates) > 30
    for topic in ("/odom", "/imu", "/pose", "/twist"):
        stats = reference.topics[topic]
        assert stats.read > 0 and stats.fused == stats.measurements
        assert stats.dropped_total == 0
    assert reference.messages == len(items) - 1  # every message but the one on /tf_static
    for suffix in (".mcap", ".db3"):
        _assert_same_run(reference, results[suffix])


def test_cli_output_identical_across_formats(tmp_path: Path) -> None:
    items = _synthetic_log()
    cfg = tmp_path / "ekf.yaml"
    cfg.write_text(yaml.safe_dump(PARAMS))
    outputs = []
    for suffix in FORMATS:
        log = tmp_path / f"synthetic{suffix}"
        write_records(log, items)
        out = tmp_path / f"out{suffix}.tum"
        assert main(["run", str(cfg), "--bag", str(log), "--output", str(out), "--quiet"]) == 0
        outputs.append(out.read_text())
    assert outputs[0] == outputs[1] == outputs[2]
    times, poses = read_tum(tmp_path / "out.bag.tum")
    assert len(times) > 30 and np.all(np.isfinite(poses))


@pytest.mark.integration
def test_peer_bag2_converted_to_mcap_runs_the_same(peer_data: Path, tmp_path: Path) -> None:
    bag = peer_data / "test2.bag"
    cfg = load_filter_config(peer_data / "config" / "noetic_test_ekf_localization_node_bag2.test")
    mcap = tmp_path / "test2.mcap"
    with open_log(bag) as log:
        write_records(mcap, list(log.messages(list(log.topics))))
        counts = {t: info.count for t, info in log.topics.items()}
    with open_log(mcap) as converted:
        assert {t: info.count for t, info in converted.topics.items()} == counts
    from_bag = run_log(cfg, bag)
    from_mcap = run_log(cfg, mcap)
    assert from_bag.final is not None and from_mcap.final is not None
    assert from_mcap.final.stamp == pytest.approx(from_bag.final.stamp, abs=1e-9)
    np.testing.assert_allclose(from_mcap.final.x, from_bag.final.x, rtol=0, atol=1e-9)
    np.testing.assert_allclose(from_mcap.final.P, from_bag.final.P, rtol=0, atol=1e-9)
    assert len(from_mcap.estimates) == len(from_bag.estimates)
