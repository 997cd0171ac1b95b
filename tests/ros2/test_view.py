"""``roboloc ros2 --foxglove``: the live filter's estimates on the Foxglove view ``roboloc run``
serves, read by the view tests' WebSocket client."""

from __future__ import annotations

import math
import subprocess
from pathlib import Path

import pytest

from ..ros1._ros import Processes, read_view
from ..view._client import free_port
from ._ros2 import ros2_env
from .test_services import PARAMS as SERVICES_PARAMS

PUBSUB = Path(__file__).with_name("_pubsub.py")
#: the services test's filter (velocities from /odom), enabled at startup
PARAMS = SERVICES_PARAMS.replace("    disabled_at_startup: true\n", "")


def _has_foxglove(python: str) -> bool:
    done = subprocess.run([python, "-c", "import foxglove"], capture_output=True, check=False)
    return done.returncode == 0


def test_foxglove_view_of_the_live_filter(ros2: str, tmp_path: Path) -> None:
    if not _has_foxglove(ros2):
        pytest.skip(f"foxglove-sdk is not installed for {ros2} (make setup-ros2: roboloc[view])")
    params = tmp_path / "ekf.yaml"
    params.write_text(PARAMS)
    port = free_port()
    procs = Processes(ros2_env(0, tmp_path), tmp_path)
    try:
        node = procs.start("node", [ros2, "-m", "roboloc.cli", "ros2", str(params), "--foxglove",
                                    f"127.0.0.1:{port}"])  # fmt: skip
        procs.start("drive", [ros2, str(PUBSUB), "drive", str(tmp_path)])
        received = read_view(port, frames=150, timeout_s=120.0)
        assert node.poll() is None, procs.log("node")
        assert procs.stop("node") == 0, procs.log("node")
    finally:
        procs.stop_all()
    log = procs.log("node")
    assert f"Foxglove server at ws://127.0.0.1:{port}" in log
    channels = received.channels
    assert channels["/roboloc/pose"].schema_name == "foxglove.PoseInFrame"
    assert "/roboloc/measurements/odom" in channels, sorted(channels)
    poses = received.messages["/roboloc/pose"]
    assert len(poses) > 10, log
    xs = [float(m["pose"]["position"]["x"]) for _, m in poses]
    assert all(math.isfinite(x) for x in xs)
    assert poses[-1][1]["frame_id"] == "odom"
    # the robot drives forward at 1 m/s: the pose moves on along x
    assert xs[-1] > xs[0] + 0.1, xs
    # the measurements' outcomes reach the view too
    assert received.messages["/roboloc/measurements/odom"], sorted(received.messages)
