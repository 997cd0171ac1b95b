"""The live ROS 2 node against the peer's bag2 test, as the peer runs it on ROS 2.

test2.bag is converted to a ROS 2 bag with rosbags (Jazzy's message definitions); an rclpy
player (``_player.py``) publishes it with ``/clock`` at 2x real time into ``roboloc ros2 --ros-args
--params-file ros2_test_ekf_localization_node_bag2.yaml -r __node:=...`` (use_sim_time from the
file); a probe (``_probe.py``) records ``/odometry/filtered`` and ``/diagnostics``.  The last
estimate must be within the peer's tolerance of its expected position and within 1 mm of
``roboloc run`` (the offline runner) on the same bag.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from roboloc.config import FilterConfig, load_filter_config
from roboloc.localize.runner import run_log

from ..conftest import PEER
from ..ros1._ros import Processes, wait_for
from ._ros2 import ros2_env

pytestmark = pytest.mark.integration

PLAYER = Path(__file__).with_name("_player.py")
PROBE = Path(__file__).with_name("_probe.py")
RATE = 2.0
QUEUE = 10_000  # messages a subscription may hold (more than the bag has)
CASES = {
    # file, node, the peer's expected final position and tolerance (its _pose node)
    "ekf": ("ros2_test_ekf_localization_node_bag2.yaml", "test_ekf_localization_node_bag2_ekf"),
    "ukf": ("ros2_test_ukf_localization_node_bag2.yaml", "test_ukf_localization_node_bag2_ukf"),
}
EXPECTED = (1.0206, 3.4292, 0.7419)
TOLERANCE = 0.1383


@pytest.fixture(scope="module")
def bag2_ros2(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """test2.bag as a ROS 2 bag (sqlite3) with Jazzy's message definitions."""
    if not (PEER / "test2.bag").exists():
        pytest.skip(f"robot_localization regression data not found at {PEER}")
    out = tmp_path_factory.mktemp("bag2") / "test2"
    convert = Path(sys.executable).with_name("rosbags-convert")
    subprocess.run(
        [str(convert), "--src", str(PEER / "test2.bag"), "--dst", str(out),
         "--dst-typestore", "ros2_jazzy"],
        check=True, capture_output=True, timeout=300,
    )  # fmt: skip
    return out


def play_into_node(
    ros2: str, *, params: Path, config: FilterConfig, bag: Path, workdir: Path
) -> dict[str, object]:
    """Start the node, the probe and the player; stop everything; the probe's record.

    The subscriptions' queues are made deep enough for the whole bag (``-p NAME_queue_size``),
    so that a node slowed down by a loaded machine falls behind instead of losing messages:
    what is compared here is the estimate, not the machine's speed (benchmarks/bench_ros2.py
    measures that).
    """
    procs = Processes(ros2_env(0, workdir), workdir)
    deep = [a for s in config.sensors for a in ("-p", f"{s.name}_queue_size:={QUEUE}")]
    node = config.node_name.rsplit("/", 1)[-1]
    topics = [s.topic for s in config.sensors]
    node_cmd = [ros2, "-m", "roboloc.cli", "ros2", "--ros-args", "--params-file", str(params),
                "-r", f"__node:={node}", *deep]  # fmt: skip
    try:
        running = procs.start("node", node_cmd)
        procs.start("probe", [ros2, str(PROBE), str(workdir)])
        wait_for("the probe", (workdir / "ready").exists, timeout=60.0)
        player = procs.start("player", [ros2, str(PLAYER), str(bag), str(RATE), str(workdir),
                                        *topics])  # fmt: skip
        player.wait(timeout=600.0)
        assert player.returncode == 0, procs.log("player")
        assert running.poll() is None, procs.log("node")
        (workdir / "stop").write_text("")
        wait_for("the probe's record", (workdir / "probe.json").exists, timeout=30.0)
        assert procs.stop("node") == 0, procs.log("node")
    except (TimeoutError, subprocess.TimeoutExpired, AssertionError) as err:
        raise AssertionError(
            f"{err}\n--- node ---\n{procs.log('node')}\n--- player ---\n{procs.log('player')}"
            f"\n--- probe ---\n{procs.log('probe')}"
        ) from err
    finally:
        procs.stop_all()
    result: dict[str, object] = json.loads((workdir / "probe.json").read_text())
    result["node_log"] = procs.log("node")
    return result


@pytest.mark.parametrize("kind", sorted(CASES))
def test_live_node_plays_bag2(
    kind: str, ros2: str, peer_data: Path, bag2_ros2: Path, tmp_path: Path
) -> None:
    file_name, node = CASES[kind]
    params = peer_data / "config" / file_name
    config = load_filter_config(params, node=node)
    assert config.filter_type == kind
    result = play_into_node(ros2, params=params, config=config, bag=bag2_ros2, workdir=tmp_path)
    last = result["last_odometry"]
    assert isinstance(last, dict), f"no /odometry/filtered arrived\n{result['node_log']}"
    count = result["odometry_count"]
    assert isinstance(count, int) and count > 100
    assert (last["frame_id"], last["child_frame_id"]) == ("odom", "base_link")
    position = np.array(last["position"])
    distance = float(np.linalg.norm(position - np.array(EXPECTED)))
    assert distance < TOLERANCE, f"final position {position} is {distance:.4f} m away"
    pose_cov = np.array(last["pose_covariance"]).reshape(6, 6)
    assert np.allclose(pose_cov, pose_cov.T) and np.all(np.diag(pose_cov) > 0.0)

    offline = run_log(config, peer_data / "test2.bag")
    assert offline.final is not None
    live_vs_offline = float(np.linalg.norm(position - offline.final.x[:3]))
    assert live_vs_offline < 1e-3, f"live {position} vs offline {offline.final.x[:3]}"
    diagnostics = result["diagnostics"]
    assert isinstance(diagnostics, int) and diagnostics > 0
    # the node's closing summary: every message of both topics was read
    assert "per-topic counts" in str(result["node_log"])
