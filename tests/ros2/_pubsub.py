"""Feasibility probe: ``_pubsub.py pub WORKDIR`` publishes nav_msgs/Odometry at 20 Hz until
``WORKDIR/stop`` exists; ``_pubsub.py sub WORKDIR`` writes the first 5 it receives to
``WORKDIR/received.json`` and exits.  ``_pubsub.py drive WORKDIR`` publishes, as ``pub`` does,
odometry for a filter: stamped by the clock, 1 m/s forward, with a twist covariance.  All stop
by themselves after 60 s."""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path
from typing import Any

import rclpy
from nav_msgs.msg import Odometry


def main(mode: str, workdir: Path) -> int:
    rclpy.init()
    node = rclpy.create_node(f"roboloc_test_{mode}")
    received: list[dict[str, Any]] = []
    deadline = time.monotonic() + 60.0
    if mode in ("pub", "drive"):
        pub = node.create_publisher(Odometry, "odom", 10)
        k = 0
        while time.monotonic() < deadline and not (workdir / "stop").exists():
            msg = Odometry()
            msg.header.frame_id = "odom"
            msg.header.stamp.sec = 1000 + k
            msg.child_frame_id = "base_link"
            msg.pose.pose.position.x = float(k)
            msg.pose.covariance[0] = 0.5
            if mode == "drive":
                msg.header.stamp = node.get_clock().now().to_msg()
                msg.pose.pose.orientation.w = 1.0
                msg.twist.twist.linear.x = 1.0
                for i in range(6):
                    msg.twist.covariance[7 * i] = 0.01
            pub.publish(msg)
            k += 1
            time.sleep(0.05)
    else:

        def on_message(msg: Any) -> None:
            received.append(
                {
                    "sec": msg.header.stamp.sec,
                    "frame_id": msg.header.frame_id,
                    "child_frame_id": msg.child_frame_id,
                    "x": msg.pose.pose.position.x,
                    "cov0": float(msg.pose.covariance[0]),
                }
            )

        node.create_subscription(Odometry, "odom", on_message, 10)
        while time.monotonic() < deadline and len(received) < 5:
            rclpy.spin_once(node, timeout_sec=0.1)
        (workdir / "received.json").write_text(json.dumps(received))
    node.destroy_node()
    rclpy.shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1], Path(sys.argv[2])))
