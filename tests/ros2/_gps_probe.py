"""Records every message of odometry topics: ``_gps_probe.py WORKDIR TOPIC...``.

Subscribes each TOPIC (nav_msgs/Odometry, a deep reliable queue), writes ``WORKDIR/ready`` once
subscribed, and when ``WORKDIR/stop`` appears writes ``WORKDIR/gps_probe.json`` (per topic every
message: its stamp in nanoseconds, frames, position and pose covariance) and exits (after 600 s
at the latest).
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path
from typing import Any

import rclpy
from nav_msgs.msg import Odometry


def _record(msg: Any) -> dict[str, Any]:
    p = msg.pose.pose.position
    return {
        "stamp_ns": msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec,
        "frame_id": msg.header.frame_id,
        "child_frame_id": msg.child_frame_id,
        "position": [p.x, p.y, p.z],
        "covariance": [float(v) for v in msg.pose.covariance],
    }


def main(workdir: Path, topics: list[str]) -> int:
    rclpy.init()
    node = rclpy.create_node("roboloc_test_gps_probe")
    seen: dict[str, list[dict[str, Any]]] = {t: [] for t in topics}
    for topic in topics:
        node.create_subscription(
            Odometry, topic, lambda msg, t=topic: seen[t].append(_record(msg)), 10_000
        )
    (workdir / "ready").write_text("")
    deadline = time.monotonic() + 600.0
    while time.monotonic() < deadline and not (workdir / "stop").exists():
        rclpy.spin_once(node, timeout_sec=0.05)
    (workdir / "gps_probe.json").write_text(json.dumps(seen))
    node.destroy_node()
    rclpy.shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main(Path(sys.argv[1]), sys.argv[2:]))
