"""The live node against a real ROS master: the peer's bag2 test, played with ``rosbag play``.

A private ``rosmaster --core`` on a free loopback port; the peer's bag2 parameters loaded onto
the parameter server under the node's name (read from the peer's own ``.test`` file);
``roboloc ros1 __name:=...`` started with nothing but the parameter server; ``rosbag play
--clock`` plays test2.bag faster than real time; a probe process (``_probe.py``) records
``/odometry/filtered`` and ``/tf`` and then exercises set_pose, toggle and reset.  Every process
is started and stopped by its PID and everything is stopped when a step fails.
"""

from __future__ import annotations

import json
import math
import subprocess
from pathlib import Path

import numpy as np
import pytest

from roboloc.config import load_filter_config
from roboloc.config._xml import read_launch_file
from roboloc.localize.runner import run_log

from ._ros import master_call, missing_ros, python, ros_master, wait_for

pytestmark = pytest.mark.integration

BAG2_TEST = "noetic_test_ekf_localization_node_bag2.test"
NODE = "test_ekf_localization_node_bag2_ekf"
EXPECTED = (1.0206, 3.4292, 0.7419)
TOLERANCE = 0.1383
RATE = 2.0  # playback speed (x real time)
PROBE = Path(__file__).with_name("_probe.py")


@pytest.fixture
def ros() -> None:
    reason = missing_ros()
    if reason is not None:
        pytest.skip(reason)


def _load_params(uri: str, launch_file: Path) -> None:
    """The filter node's parameters from the peer's .test file onto the parameter server."""
    contents = read_launch_file(launch_file)
    node = next(n for n in contents.nodes if n.name == NODE)
    for key, value in contents.params(node).items():
        master_call(uri, "setParam", f"/{NODE}/{key}", value)
    master_call(uri, "setParam", "/use_sim_time", True)


def _subscribed(uri: str, topics: list[str]) -> bool:
    _, subscribers, _ = master_call(uri, "getSystemState")
    by_topic = {topic: nodes for topic, nodes in subscribers}
    return all(f"/{NODE}" in by_topic.get(topic, []) for topic in topics)


def test_live_node_plays_bag2(ros: None, peer_data: Path, tmp_path: Path) -> None:
    launch_file = peer_data / "config" / BAG2_TEST
    bag = peer_data / "test2.bag"
    roboloc = Path(python()).with_name("roboloc")
    with ros_master(tmp_path) as (procs, uri):
        _load_params(uri, launch_file)
        node = procs.start("node", [str(roboloc), "ros1", f"__name:={NODE}"])
        config = load_filter_config(launch_file)
        topics = [s.topic for s in config.sensors]
        try:
            wait_for("the node's subscriptions", lambda: _subscribed(uri, topics), timeout=60.0)
            probe = procs.start("probe", [python(), str(PROBE), NODE, str(tmp_path)])
            wait_for("the probe", (tmp_path / "ready").exists, timeout=60.0)
            player = procs.start(
                "rosbag", ["rosbag", "play", "--clock", "-r", str(RATE), "-d", "1", "-q", str(bag)]
            )
            player.wait(timeout=120.0)
            assert player.returncode == 0, procs.log("rosbag")
            (tmp_path / "bag_done").write_text("done")
            probe.wait(timeout=120.0)
            assert probe.returncode == 0, procs.log("probe")
            assert node.poll() is None, procs.log("node")
        except (TimeoutError, subprocess.TimeoutExpired, AssertionError) as err:
            raise AssertionError(
                f"{err}\n--- node ---\n{procs.log('node')}\n--- probe ---\n{procs.log('probe')}"
            ) from err
        assert procs.stop("node") is not None
    result = json.loads((tmp_path / "probe.json").read_text())

    # the peer's own pass criterion: the last /odometry/filtered of the bag
    last = result["bag_last_odometry"]
    assert last is not None, "no /odometry/filtered message arrived"
    assert result["bag_odometry_count"] > 100
    assert (last["frame_id"], last["child_frame_id"]) == ("odom", "base_link")
    position = np.array(last["position"])
    distance = float(np.linalg.norm(position - np.array(EXPECTED)))
    assert distance < TOLERANCE, f"final position {position} is {distance:.4f} m away"
    # full covariance: a symmetric 6x6 pose block with positive variances
    pose_cov = np.array(last["pose_covariance"]).reshape(6, 6)
    assert np.allclose(pose_cov, pose_cov.T)
    assert np.all(np.diag(pose_cov) > 0.0)
    assert np.all(np.diag(np.array(last["twist_covariance"]).reshape(6, 6)) > 0.0)

    # the same as the offline runner on the same bag (within 1 cm)
    offline = run_log(config, bag)
    assert offline.final is not None
    live_vs_offline = float(np.linalg.norm(position - offline.final.x[:3]))
    assert live_vs_offline < 0.01, f"live {position} vs offline {offline.final.x[:3]}"

    # REP-105 with world_frame = odom: odom->base_link on /tf, equal to the last estimate
    tf = result["tf"].get("odom->base_link")
    assert tf is not None and tf["count"] > 100, result["tf"]
    assert math.isclose(tf["stamp"], last["stamp"], abs_tol=1e-6)
    assert np.allclose(tf["last"], position, atol=1e-9)
    assert result["diagnostics"] > 0

    # set_pose moves the estimate (the probe waited until it was within 1 mm of each target)
    assert np.allclose(result["set_pose_topic"], (10.0, -5.0, 1.0), atol=1e-3)
    assert np.allclose(result["set_pose_service"], (-3.0, 4.0, 0.5), atol=1e-3)
    # toggle off (changed), off again (already off), on (changed)
    assert result["toggle"] == [True, False, True]
    assert result["odometry_after_reset"] == 0


def test_misspelled_parameter_stops_the_node(ros: None, tmp_path: Path) -> None:
    roboloc = Path(python()).with_name("roboloc")
    with ros_master(tmp_path) as (procs, uri):
        for key, value in (("frequency", 30.0), ("odom0", "/odom"), ("odom0_confg", [True] * 15)):
            master_call(uri, "setParam", f"/ekf/{key}", value)
        node = procs.start("node", [str(roboloc), "ros1", "__name:=ekf"])
        try:
            code = node.wait(timeout=60.0)
        finally:
            procs.stop("node")
        log = procs.log("node")
    assert code == 2, log
    assert "Unknown parameter 'odom0_confg'" in log
    assert "odom0_config" in log  # the suggestion
    assert "/ekf" in log
