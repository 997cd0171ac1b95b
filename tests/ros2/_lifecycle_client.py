"""Drives a managed roboloc ROS 2 node through its lifecycle: ``_lifecycle_client.py WORKDIR``.

The node (``--lifecycle``, named ``ekf``) has one odometry sensor on ``/odom``; this client
publishes that odometry at 50 Hz throughout and counts ``/odometry/filtered`` for 1.5 s in each
state: unconfigured, after ``configure``, after ``activate``, after ``deactivate``; then writes
``WORKDIR/lifecycle.json`` (the counts and the transitions' answers) and exits.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path
from typing import Any

import rclpy
from lifecycle_msgs.msg import Transition
from lifecycle_msgs.srv import ChangeState
from nav_msgs.msg import Odometry

DEADLINE_S = 120.0


def main(workdir: Path) -> int:
    rclpy.init()
    node = rclpy.create_node("roboloc_test_lifecycle_client")
    odom = node.create_publisher(Odometry, "/odom", 10)
    counts: list[int] = [0]

    def publish() -> None:
        msg = Odometry()
        msg.header.stamp = node.get_clock().now().to_msg()
        msg.header.frame_id, msg.child_frame_id = "odom", "base_link"
        msg.pose.pose.orientation.w = 1.0
        for i in range(6):
            msg.pose.covariance[7 * i] = 1.0
            msg.twist.covariance[7 * i] = 0.01
        odom.publish(msg)

    def on_estimate(msg: Any) -> None:
        counts[-1] += 1

    node.create_timer(0.02, publish)
    node.create_subscription(Odometry, "/odometry/filtered", on_estimate, 100)
    change = node.create_client(ChangeState, "/ekf/change_state")
    deadline = time.monotonic() + DEADLINE_S

    def spin_until(ready: Any) -> None:
        while not ready():
            if time.monotonic() > deadline:
                raise SystemExit("timed out")
            rclpy.spin_once(node, timeout_sec=0.02)

    def settle() -> None:
        end = time.monotonic() + 1.5
        spin_until(lambda: time.monotonic() > end)
        counts.append(0)

    spin_until(change.service_is_ready)
    settle()  # unconfigured
    answers = []
    for transition in (Transition.TRANSITION_CONFIGURE, Transition.TRANSITION_ACTIVATE,
                       Transition.TRANSITION_DEACTIVATE):  # fmt: skip
        future = change.call_async(ChangeState.Request(transition=Transition(id=transition)))
        spin_until(future.done)
        answers.append(bool(future.result().success))
        settle()
    (workdir / "lifecycle.json").write_text(json.dumps({"counts": counts[:-1], "ok": answers}))
    node.destroy_node()
    rclpy.shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main(Path(sys.argv[1])))
