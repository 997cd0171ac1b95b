"""The live ROS 2 node against the peer's bag2 tests, as the peer runs them on ROS 2.

test2.bag is converted to a ROS 2 bag with rosbags (Jazzy's message definitions); an rclpy
player (``_player.py``) publishes it with ``/clock`` at 2x real time into two nodes at once,
``roboloc ros2 --ros-args --params-file ros2_test_{ekf,ukf}_localization_node_bag2.yaml -r
__node:=...`` (use_sim_time from the files), each with its ``odometry/filtered`` remapped under
its filter's name; a probe (``_probe.py``) records both and ``/diagnostics``.  Each last
estimate must be within the peer's tolerance of its expected position and within 1 mm of
``roboloc run`` (the offline runner) on the same bag.
"""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import numpy as np
import pytest

from roboloc.config import FilterConfig, load_filter_config
from roboloc.localize.runner import run_log

from ..conftest import PEER
from ..ros1._ros import Processes, wait_for
from ._ros2 import convert_to_ros2, ros2_env

pytestmark = pytest.mark.integration

PLAYER = Path(__file__).with_name("_player.py")
PROBE = Path(__file__).with_name("_probe.py")
RATE = 2.0
QUEUE = 10_000  # messages a subscription may hold (more than the bag has)
CASES = {
    "ekf": ("ros2_test_ekf_localization_node_bag2.yaml", "test_ekf_localization_node_bag2_ekf"),
    "ukf": ("ros2_test_ukf_localization_node_bag2.yaml", "test_ukf_localization_node_bag2_ukf"),
}
# the peer's expected final position and tolerance (its _pose nodes, the same for both)
EXPECTED = (1.0206, 3.4292, 0.7419)
TOLERANCE = 0.1383


@pytest.fixture(scope="module")
def bag2_ros2(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """test2.bag as a ROS 2 bag (sqlite3) with Jazzy's message definitions."""
    if not (PEER / "test2.bag").exists():
        pytest.skip(f"robot_localization regression data not found at {PEER}")
    return convert_to_ros2(PEER / "test2.bag", tmp_path_factory.mktemp("bag2") / "test2")


def _node_command(ros2: str, params: Path, config: FilterConfig, output: str) -> list[str]:
    """``roboloc ros2`` for one filter, its output remapped to ``output``.

    The subscriptions' queues are made deep enough for the whole bag (``-p NAME_queue_size``),
    so that a node slowed down by a loaded machine falls behind instead of losing messages:
    what is compared here is the estimate, not the machine's speed (benchmarks/bench_ros2.py
    measures that).
    """
    deep = [a for s in config.sensors for a in ("-p", f"{s.name}_queue_size:={QUEUE}")]
    node = config.node_name.rsplit("/", 1)[-1]
    return [ros2, "-m", "roboloc.cli", "ros2", "--ros-args", "--params-file", str(params),
            "-r", f"__node:={node}", "-r", f"odometry/filtered:={output}", *deep]  # fmt: skip


def test_live_nodes_play_bag2(ros2: str, peer_data: Path, bag2_ros2: Path, tmp_path: Path) -> None:
    configs = {}
    for kind, (file_name, node) in CASES.items():
        configs[kind] = load_filter_config(peer_data / "config" / file_name, node=node)
        assert configs[kind].filter_type == kind
    outputs = {kind: f"/{kind}/odometry/filtered" for kind in CASES}
    topics = sorted({s.topic for c in configs.values() for s in c.sensors})
    procs = Processes(ros2_env(0, tmp_path), tmp_path)
    try:
        for kind, config in configs.items():
            params = peer_data / "config" / CASES[kind][0]
            procs.start(kind, _node_command(ros2, params, config, outputs[kind]))
        procs.start("probe", [ros2, str(PROBE), str(tmp_path), *outputs.values()])
        wait_for("the probe", (tmp_path / "ready").exists, timeout=60.0)
        player = procs.start("player", [ros2, str(PLAYER), str(bag2_ros2), str(RATE),
                                        str(tmp_path), str(len(configs)), *topics])  # fmt: skip
        player.wait(timeout=600.0)
        assert player.returncode == 0, procs.log("player")
        (tmp_path / "stop").write_text("")
        wait_for("the probe's record", (tmp_path / "probe.json").exists, timeout=30.0)
        for kind in CASES:
            assert procs.stop(kind) == 0, procs.log(kind)
    except (TimeoutError, subprocess.TimeoutExpired, AssertionError) as err:
        logs = "".join(f"\n--- {name} ---\n{procs.log(name)}" for name in [*CASES, "player"])
        raise AssertionError(f"{err}{logs}") from err
    finally:
        procs.stop_all()
    result = json.loads((tmp_path / "probe.json").read_text())
    assert result["diagnostics"] > 0
    for kind, config in configs.items():
        log = procs.log(kind)
        recorded = result["odometry"][outputs[kind]]
        last = recorded["last"]
        assert last is not None, f"no {outputs[kind]} arrived\n{log}"
        assert recorded["count"] > 100
        assert (last["frame_id"], last["child_frame_id"]) == ("odom", "base_link")
        position = np.array(last["position"])
        distance = float(np.linalg.norm(position - np.array(EXPECTED)))
        assert distance < TOLERANCE, f"{kind}: final position {position} is {distance:.4f} m away"
        pose_cov = np.array(last["pose_covariance"]).reshape(6, 6)
        assert np.allclose(pose_cov, pose_cov.T) and np.all(np.diag(pose_cov) > 0.0)

        offline = run_log(config, peer_data / "test2.bag")
        assert offline.final is not None
        live_vs_offline = float(np.linalg.norm(position - offline.final.x[:3]))
        assert live_vs_offline < 1e-3, f"{kind}: live {position} vs offline {offline.final.x[:3]}"
        # the closing summary: every message of both topics read and fused
        assert "/imu/data: read 3061, fused 9183" in log, log
        assert "/jackal_velocity_controller/odom: read 3060, fused 3060" in log, log
