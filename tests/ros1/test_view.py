"""``roboloc ros1 --foxglove``: the live filter's estimates on the Foxglove view ``roboloc run``
serves, read by the view tests' WebSocket client while rosbag plays the peer's test2.bag."""

from __future__ import annotations

import math
import subprocess
from pathlib import Path

import pytest

from ..view._client import free_port
from ._ros import master_call, missing_ros, python, read_view, ros_master, wait_for

pytestmark = pytest.mark.integration

BAG2_TEST = "noetic_test_ekf_localization_node_bag2.test"
NODE = "test_ekf_localization_node_bag2_ekf"


@pytest.fixture
def ros() -> None:
    reason = missing_ros()
    if reason is not None:
        pytest.skip(reason)


def _subscribed(uri: str, topic: str) -> bool:
    _, subscribers, _ = master_call(uri, "getSystemState")
    return f"/{NODE}" in dict((t, n) for t, n in subscribers).get(topic, [])


def test_foxglove_view_of_the_live_filter(ros: None, peer_data: Path, tmp_path: Path) -> None:
    roboloc = Path(python()).with_name("roboloc")
    port = free_port()
    with ros_master(tmp_path) as (procs, uri):
        master_call(uri, "setParam", "/use_sim_time", True)
        node = procs.start("node", [str(roboloc), "ros1", "--node", NODE, "--foxglove",
                                    f"127.0.0.1:{port}", str(peer_data / "config" / BAG2_TEST),
                                    f"__name:={NODE}"])  # fmt: skip
        try:
            wait_for("the node", lambda: _subscribed(uri, "/imu/data"), timeout=90.0)
            procs.start("rosbag", ["rosbag", "play", "--clock", "-r", "2",
                                   "--wait-for-subscribers", "-u", "30", "-q",
                                   str(peer_data / "test2.bag")])  # fmt: skip
            received = read_view(port, frames=800)
            assert node.poll() is None, procs.log("node")
        except (TimeoutError, subprocess.TimeoutExpired, AssertionError) as err:
            raise AssertionError(f"{err}\n--- node ---\n{procs.log('node')}") from err
        assert procs.stop("node") is not None
        log = procs.log("node")
    assert f"Foxglove server at ws://127.0.0.1:{port}" in log
    assert received.channels["/roboloc/pose"].schema_name == "foxglove.PoseInFrame"
    poses = received.messages["/roboloc/pose"]
    assert len(poses) > 10, log
    assert poses[-1][1]["frame_id"] == "odom"
    stamps = [int(t) for t, _ in poses]
    assert stamps == sorted(stamps)  # the bag's time, in order
    xs = [float(m["pose"]["position"]["x"]) for _, m in poses]
    assert all(math.isfinite(x) for x in xs)
    assert received.messages["/roboloc/measurements/imu/data"], sorted(received.messages)
