"""Records what roboloc ROS 2 nodes publish: ``_probe.py WORKDIR [TOPIC...]``.

Subscribes each odometry TOPIC (default ``/odometry/filtered``) and ``/diagnostics``, writes
``WORKDIR/ready`` once subscribed, and when ``WORKDIR/stop`` appears writes
``WORKDIR/probe.json`` (per topic the count and the last odometry; the diagnostics seen and
their warnings) and exits (after 300 s at the latest).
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


def main(workdir: Path, topics: list[str]) -> int:
    rclpy.init()
    node = rclpy.create_node("roboloc_test_probe")
    odometry: dict[str, dict[str, Any]] = {t: {"count": 0, "last": None} for t in topics}
    seen: dict[str, Any] = {"odometry": odometry, "diagnostics": 0}
    warnings: list[str] = []

    def on_odometry(topic: str, msg: Any) -> None:
        odometry[topic]["count"] += 1
        odometry[topic]["last"] = _odometry(msg)

    def on_diagnostics(msg: Any) -> None:
        seen["diagnostics"] += 1
        for status in msg.status:
            if status.level != b"\x00" and status.message != "OK":
                warnings.append(f"{status.name}: {status.message}")

    for topic in topics:
        node.create_subscription(Odometry, topic, lambda msg, t=topic: on_odometry(t, msg), 1000)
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
    sys.exit(main(Path(sys.argv[1]), sys.argv[2:] or ["/odometry/filtered"]))
