"""Drives a running roboloc ROS 2 node through its services: ``_client.py WORKDIR``.

The node is started with ``disabled_at_startup`` and one odometry sensor on ``/odom`` that
measures velocities only (so a set pose stays where it is put).  This client publishes that
odometry (at rest, stamped by the wall clock) at 50 Hz throughout and, in turn:

1. for 1 s with the node disabled: counts ``/odometry/filtered`` (none expected);
2. calls ``enable`` (std_srvs/Empty) and waits for estimates;
3. publishes ``set_pose`` (PoseWithCovarianceStamped at x=10, y=-5, z=1) and waits until an
   estimate is within 1 mm of it;
4. calls ``reset`` and waits until an estimate is back at the origin;
5. publishes ``odom -> site`` (x = 100 m) on ``/tf_static``, calls the ``set_pose`` service
   (robot_localization/srv/SetPose) with x=3, y=2 in ``site`` and waits for the estimate at
   x=103 (so the node read the frame from ``/tf_static``) and for the node's ``/tf``
   odom -> base_link there;
6. publishes an odometry message with a NaN velocity, then one in an unknown child frame, then
   one stamped 100 s ahead of the clock (a stamp jump), each until ``/diagnostics`` names
   ``/odom`` with its reason;
7. calls ``toggle`` (robot_localization/srv/ToggleFilterProcessing) off, off again and on,
   keeping each answer's ``status``;

then writes ``WORKDIR/client.json`` and exits (after 120 s at the latest).
"""

from __future__ import annotations

import json
import math
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseWithCovarianceStamped, TransformStamped
from nav_msgs.msg import Odometry
from rclpy.duration import Duration
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from robot_localization.srv import SetPose, ToggleFilterProcessing
from std_srvs.srv import Empty
from tf2_msgs.msg import TFMessage

DEADLINE_S = 120.0


class Client:
    def __init__(self, node: Any) -> None:
        self.node = node
        self.odom = node.create_publisher(Odometry, "/odom", 10)
        self.set_pose = node.create_publisher(PoseWithCovarianceStamped, "/set_pose", 10)
        self.estimates: list[tuple[float, float, float]] = []
        self.dropped: dict[str, int] = {}
        self.tf: list[list[Any]] = []
        node.create_subscription(TFMessage, "/tf", self._on_tf, 100)
        node.create_subscription(Odometry, "/odometry/filtered", self._on_estimate, 100)
        node.create_subscription(DiagnosticArray, "/diagnostics", self._on_diagnostics, 100)
        node.create_timer(0.02, lambda: self.odom.publish(self.odometry()))
        self.deadline = time.monotonic() + DEADLINE_S

    def odometry(self, *, vx: float = 0.0, child: str = "base_link", ahead_s: float = 0.0) -> Any:
        msg = Odometry()
        now = self.node.get_clock().now()
        msg.header.stamp = (now + Duration(nanoseconds=round(ahead_s * 1e9))).to_msg()
        msg.header.frame_id = "odom"
        msg.child_frame_id = child
        msg.pose.pose.orientation.w = 1.0
        msg.twist.twist.linear.x = vx
        for i in range(6):
            msg.pose.covariance[7 * i] = 1.0
            msg.twist.covariance[7 * i] = 0.01
        return msg

    def _on_estimate(self, msg: Any) -> None:
        p = msg.pose.pose.position
        self.estimates.append((p.x, p.y, p.z))

    def _on_tf(self, msg: Any) -> None:
        for t in msg.transforms:
            v = t.transform.translation
            self.tf.append([t.header.frame_id, t.child_frame_id, v.x, v.y, v.z])

    def _on_diagnostics(self, msg: Any) -> None:
        for status in msg.status:
            if status.name.endswith(": /odom"):
                for kv in status.values:
                    if kv.key.startswith("dropped: "):
                        self.dropped[kv.key.removeprefix("dropped: ")] = int(kv.value)

    def spin_for(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < min(end, self.deadline):
            rclpy.spin_once(self.node, timeout_sec=0.02)

    def wait(self, what: str, ready: Callable[[], bool]) -> None:
        while not ready():
            if time.monotonic() > self.deadline:
                raise SystemExit(f"timed out waiting for {what}")
            rclpy.spin_once(self.node, timeout_sec=0.02)

    def call(self, name: str, service: Any = Empty, request: Any = None) -> Any:
        client = self.node.create_client(service, name)
        self.wait(f"the service {name}", lambda: client.service_is_ready())
        future = client.call_async(service.Request() if request is None else request)
        self.wait(f"the answer of {name}", future.done)
        return future.result()

    def tf_near(self, target: tuple[float, float, float]) -> bool:
        return bool(self.tf) and math.dist(self.tf[-1][2:], target) < 1e-3

    def near(self, target: tuple[float, float, float]) -> bool:
        return bool(self.estimates) and math.dist(self.estimates[-1], target) < 1e-3


def main(workdir: Path) -> int:
    rclpy.init()
    node = rclpy.create_node("roboloc_test_client")
    c = Client(node)
    result: dict[str, Any] = {}
    c.wait("the node's subscription", lambda: c.odom.get_subscription_count() > 0)
    c.spin_for(1.0)
    result["estimates_while_disabled"] = len(c.estimates)
    c.call("/ekf/enable")
    c.wait("estimates after enable", lambda: len(c.estimates) > 5)
    result["estimates_after_enable"] = len(c.estimates)
    pose = PoseWithCovarianceStamped()
    pose.header.frame_id = "odom"
    pose.header.stamp = node.get_clock().now().to_msg()
    pose.pose.pose.position.x, pose.pose.pose.position.y, pose.pose.pose.position.z = (
        10.0,
        -5.0,
        1.0,
    )
    pose.pose.pose.orientation.w = 1.0
    for i in range(6):
        pose.pose.covariance[7 * i] = 0.01
    c.set_pose.publish(pose)
    c.wait("the set pose", lambda: c.near((10.0, -5.0, 1.0)))
    result["set_pose"] = c.estimates[-1]
    c.call("/ekf/reset")
    c.wait("the origin after reset", lambda: c.near((0.0, 0.0, 0.0)))
    result["after_reset"] = c.estimates[-1]
    latched = QoSProfile(
        depth=1,
        reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL,
    )
    site = TransformStamped()
    site.header.frame_id, site.child_frame_id = "odom", "site"
    site.transform.translation.x = 100.0
    site.transform.rotation.w = 1.0
    node.create_publisher(TFMessage, "/tf_static", latched).publish(TFMessage(transforms=[site]))
    request = SetPose.Request()
    request.pose = pose
    request.pose.header.frame_id = "site"
    request.pose.header.stamp = node.get_clock().now().to_msg()
    p = request.pose.pose.pose.position
    p.x, p.y, p.z = 3.0, 2.0, 0.0
    c.call("/set_pose", SetPose, request)
    c.wait("the pose set in frame site", lambda: c.near((103.0, 2.0, 0.0)))
    result["set_pose_service"] = c.estimates[-1]
    c.wait("/tf at the set pose", lambda: c.tf_near((103.0, 2.0, 0.0)))
    result["tf"] = c.tf[-1]
    # the subscription keeps one message (odom0_queue_size 1): send each until it is counted
    bad_messages: list[tuple[dict[str, Any], str]] = [
        ({"vx": math.nan}, "non-finite value"),
        ({"child": "no_such_frame"}, "unknown frame"),
        ({"ahead_s": 100.0}, "stamp far from receive time"),
    ]
    for fields, reason in bad_messages:
        while reason not in c.dropped:
            c.odom.publish(c.odometry(**fields))  # newer than the last
            c.spin_for(0.2)
            if time.monotonic() > c.deadline:
                raise SystemExit(f"/diagnostics never named {reason!r}: {c.dropped}")
    result["dropped"] = c.dropped
    result["toggle"] = [
        c.call("/toggle", ToggleFilterProcessing, ToggleFilterProcessing.Request(on=on)).status
        for on in (False, False, True)
    ]
    c.spin_for(0.5)
    result["estimates_at_end"] = len(c.estimates)
    (workdir / "client.json").write_text(json.dumps(result))
    node.destroy_node()
    rclpy.shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main(Path(sys.argv[1])))
