"""Records what a roboloc ROS 2 node publishes: ``_probe.py WORKDIR``.

Subscribes ``/odometry/filtered`` and ``/diagnostics``, writes ``WORKDIR/ready`` once
subscribed, and when ``WORKDIR/stop`` appears writes ``WORKDIR/probe.json`` (count and last
odometry, diagnostics seen, the diagnostics messages naming a topic) and exits (after 300 s at
the latest).
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path
from typing import Any

import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from nav_msgs.msg import Odometry


def _odometry(msg: Any) -> dict[str, Any]:
    p, q = msg.pose.pose.position, msg.pose.pose.orientation
    return {
        "stamp": msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9,
        "frame_id": msg.header.frame_id,
        "child_frame_id": msg.child_frame_id,
        "position": [p.x, p.y, p.z],
        "orientation": [q.x, q.y, q.z, q.w],
        "pose_covariance": [float(v) for v in msg.pose.covariance],
        "twist_covariance": [float(v) for v in msg.twist.covariance],
    }


def main(workdir: Path) -> int:
    rclpy.init()
    node = rclpy.create_node("roboloc_test_probe")
    seen: dict[str, Any] = {"odometry_count": 0, "last_odometry": None, "diagnostics": 0}
    warnings: list[str] = []

    def on_odometry(msg: Any) -> None:
        seen["odometry_count"] += 1
        if seen["last_odometry"] is None:
            seen["first_odometry"] = _odometry(msg)
        seen["last_odometry"] = _odometry(msg)

    def on_diagnostics(msg: Any) -> None:
        seen["diagnostics"] += 1
        for status in msg.status:
            if status.level != b"\x00" and status.message != "OK":
                warnings.append(f"{status.name}: {status.message}")

    node.create_subscription(Odometry, "/odometry/filtered", on_odometry, 1000)
    node.create_subscription(DiagnosticArray, "/diagnostics", on_diagnostics, 100)
    (workdir / "ready").write_text("")
    deadline = time.monotonic() + 300.0
    while time.monotonic() < deadline and not (workdir / "stop").exists():
        rclpy.spin_once(node, timeout_sec=0.05)
    seen["warnings"] = warnings
    (workdir / "probe.json").write_text(json.dumps(seen))
    node.destroy_node()
    rclpy.shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main(Path(sys.argv[1])))
