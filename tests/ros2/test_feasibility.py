"""rclpy from Jazzy's wheels: nav_msgs/Odometry between two processes on loopback."""

from __future__ import annotations

import json
from pathlib import Path

from ..ros1._ros import Processes
from ._ros2 import await_output, ros2_env

PUBSUB = Path(__file__).with_name("_pubsub.py")


def test_odometry_between_two_processes(ros2: str, tmp_path: Path) -> None:
    procs = Processes(ros2_env(0, tmp_path), tmp_path)
    try:
        listener = procs.start("sub", [ros2, str(PUBSUB), "sub", str(tmp_path)])
        procs.start("pub", [ros2, str(PUBSUB), "pub", str(tmp_path)])
        await_output(procs, listener, tmp_path / "received.json", timeout=60.0)
    finally:
        procs.stop_all()
    received = json.loads((tmp_path / "received.json").read_text())
    assert len(received) == 5, procs.log("sub")
    first = received[0]
    assert (first["frame_id"], first["child_frame_id"]) == ("odom", "base_link")
    assert first["x"] == first["sec"] - 1000  # the publisher's own count, field by field
    assert first["cov0"] == 0.5
    xs = [r["x"] for r in received]
    assert xs == sorted(xs) and len(set(xs)) == 5
