"""Two processes over the generated interfaces: ``_interfaces.py serve|call WORKDIR``.

``serve`` publishes tf2_msgs/TFMessage on ``/tf`` and offers robot_localization's ``set_pose``
(SetPose) and ``fromLL`` (FromLL) until ``WORKDIR/stop`` appears; ``call`` receives one
``/tf``, calls both services, and writes ``WORKDIR/called.json``: what it received, the answers,
and the type names and RIHS01 hashes that the server's endpoints advertise.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path
from typing import Any

import rclpy
from geographic_msgs.msg import GeoPoint
from geometry_msgs.msg import TransformStamped
from robot_localization.srv import FromLL, SetPose
from tf2_msgs.msg import TFMessage


def serve(workdir: Path) -> int:
    rclpy.init()
    node = rclpy.create_node("interfaces_server")
    tf = node.create_publisher(TFMessage, "/tf", 10)
    poses: list[float] = []

    def on_set_pose(request: Any, response: Any) -> Any:
        poses.append(request.pose.pose.pose.position.x)
        return response

    def on_from_ll(request: Any, response: Any) -> Any:
        p = request.ll_point
        response.map_point.x = p.longitude * 10.0
        response.map_point.y = p.latitude * 10.0
        response.map_point.z = p.altitude + len(poses)
        return response

    node.create_service(SetPose, "set_pose", on_set_pose)
    node.create_service(FromLL, "fromLL", on_from_ll)

    def publish() -> None:
        t = TransformStamped()
        t.header.frame_id, t.child_frame_id = "odom", "base_link"
        t.transform.translation.x = 1.5
        tf.publish(TFMessage(transforms=[t]))

    node.create_timer(0.1, publish)
    deadline = time.monotonic() + 120.0
    while time.monotonic() < deadline and not (workdir / "stop").exists():
        rclpy.spin_once(node, timeout_sec=0.05)
    node.destroy_node()
    rclpy.shutdown()
    return 0


def _endpoints(node: Any, topic: str, *, publishers: bool) -> list[list[str]]:
    infos = (
        node.get_publishers_info_by_topic(topic, no_mangle=True)
        if publishers
        else node.get_subscriptions_info_by_topic(topic, no_mangle=True)
    )
    return [[i.topic_type, str(i.topic_type_hash)] for i in infos]


def call(workdir: Path) -> int:
    rclpy.init()
    node = rclpy.create_node("interfaces_client")
    got: list[Any] = []
    node.create_subscription(TFMessage, "/tf", got.append, 10)
    deadline = time.monotonic() + 60.0
    while not got and time.monotonic() < deadline:
        rclpy.spin_once(node, timeout_sec=0.1)
    out: dict[str, Any] = {"tf": None}
    if got:
        t = got[0].transforms[0]
        out["tf"] = [t.header.frame_id, t.child_frame_id, t.transform.translation.x]
    set_pose = node.create_client(SetPose, "set_pose")
    from_ll = node.create_client(FromLL, "fromLL")
    for client in (set_pose, from_ll):
        client.wait_for_service(timeout_sec=30.0)
    request = SetPose.Request()
    request.pose.pose.pose.position.x = 4.0
    future = set_pose.call_async(request)
    rclpy.spin_until_future_complete(node, future, timeout_sec=30.0)
    out["set_pose"] = future.result() is not None
    future = from_ll.call_async(
        FromLL.Request(ll_point=GeoPoint(latitude=1.25, longitude=2.5, altitude=3.0))
    )
    rclpy.spin_until_future_complete(node, future, timeout_sec=30.0)
    answer = future.result()
    out["from_ll"] = (
        None if answer is None else [answer.map_point.x, answer.map_point.y, answer.map_point.z]
    )
    out["advertised"] = {
        "/tf": _endpoints(node, "rt/tf", publishers=True),
        "set_pose request": _endpoints(node, "rq/set_poseRequest", publishers=False),
        "set_pose reply": _endpoints(node, "rr/set_poseReply", publishers=True),
        "fromLL request": _endpoints(node, "rq/fromLLRequest", publishers=False),
        "fromLL reply": _endpoints(node, "rr/fromLLReply", publishers=True),
    }
    (workdir / "called.json").write_text(json.dumps(out))
    node.destroy_node()
    rclpy.shutdown()
    return 0


if __name__ == "__main__":
    sys.exit({"serve": serve, "call": call}[sys.argv[1]](Path(sys.argv[2])))
