"""The ROS client side of the integration test, run as its own process (rospy wants a process).

``python _probe.py NODE_NAME WORKDIR``: subscribes to ``/odometry/filtered``, ``/tf`` and
``/diagnostics``, writes ``WORKDIR/ready`` once connected to the node, records everything while
the test plays the bag, and when ``WORKDIR/bag_done`` appears drives the clock itself and checks
the services: ``set_pose`` (topic and service), ``~toggle`` and ``~reset``.  The observations go
to ``WORKDIR/probe.json``; the test asserts on them.
"""

from __future__ import annotations

import json
import math
import sys
import threading
import time
from pathlib import Path
from typing import Any

import rospy
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseWithCovarianceStamped
from nav_msgs.msg import Odometry
from rosgraph_msgs.msg import Clock
from std_srvs.srv import Empty
from tf2_msgs.msg import TFMessage

from roboloc.frames import quaternion_from_rpy
from roboloc.ros1._srv import set_pose_service_class, toggle_service_class

TIMEOUT_S = 20.0


class Recorder:
    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.odometry: list[dict[str, Any]] = []
        self.tf: dict[str, dict[str, Any]] = {}
        self.diagnostics = 0

    def on_odometry(self, msg: Any) -> None:
        p = msg.pose.pose.position
        record = {
            "stamp": msg.header.stamp.to_sec(),
            "frame_id": msg.header.frame_id,
            "child_frame_id": msg.child_frame_id,
            "position": [p.x, p.y, p.z],
            "pose_covariance": list(msg.pose.covariance),
            "twist_covariance": list(msg.twist.covariance),
        }
        with self.lock:
            self.odometry.append(record)

    def on_tf(self, msg: Any) -> None:
        with self.lock:
            for t in msg.transforms:
                key = f"{t.header.frame_id}->{t.child_frame_id}"
                entry = self.tf.setdefault(key, {"count": 0})
                entry["count"] += 1
                tr = t.transform.translation
                entry["last"] = [tr.x, tr.y, tr.z]
                entry["stamp"] = t.header.stamp.to_sec()

    def on_diagnostics(self, msg: Any) -> None:
        with self.lock:
            self.diagnostics += 1

    def count(self) -> int:
        with self.lock:
            return len(self.odometry)

    def received(self) -> int:
        """Odometry messages and transforms received so far (grows while the node publishes)."""
        with self.lock:
            return len(self.odometry) + sum(int(e["count"]) for e in self.tf.values())

    def last_position(self) -> list[float] | None:
        with self.lock:
            return list(self.odometry[-1]["position"]) if self.odometry else None


def _wait(what: str, ready: Any, timeout: float = TIMEOUT_S) -> None:
    deadline = time.monotonic() + timeout
    while not ready():
        if time.monotonic() > deadline:
            raise TimeoutError(f"probe: timed out waiting for {what}")
        time.sleep(0.01)


class ClockDriver(threading.Thread):
    """Publishes /clock from ``start`` on, 10 ms of ROS time every 10 ms of wall time."""

    def __init__(self, start: float) -> None:
        super().__init__(daemon=True)
        self.pub = rospy.Publisher("/clock", Clock, queue_size=10)
        self.now = start
        self.stop = threading.Event()

    def run(self) -> None:
        while not self.stop.is_set():
            self.now += 0.01
            self.pub.publish(Clock(clock=rospy.Time.from_sec(self.now)))
            time.sleep(0.01)


def _settle(rec: Recorder, quiet_s: float = 1.0, timeout: float = 60.0) -> None:
    """Waits until nothing new has arrived for ``quiet_s``: a loaded node may still be working
    through its queue after the player has finished, and its last odometry and last transform
    (which can share a stamp but not a position, after a late measurement) must both be in."""
    deadline = time.monotonic() + timeout
    seen, since = rec.received(), time.monotonic()
    while time.monotonic() - since < quiet_s:
        if time.monotonic() > deadline:
            raise TimeoutError(f"probe: the node kept publishing for {timeout} s after the bag")
        time.sleep(0.05)
        now = rec.received()
        if now != seen:
            seen, since = now, time.monotonic()


def _pose(stamp: float, xyz: tuple[float, float, float], yaw: float) -> Any:
    msg = PoseWithCovarianceStamped()
    msg.header.stamp = rospy.Time.from_sec(stamp)
    msg.header.frame_id = "odom"
    msg.pose.pose.position.x, msg.pose.pose.position.y, msg.pose.pose.position.z = xyz
    q = quaternion_from_rpy(0.0, 0.0, yaw)
    o = msg.pose.pose.orientation
    o.x, o.y, o.z, o.w = (float(v) for v in q)
    msg.pose.covariance = [0.01 if i % 7 == 0 else 0.0 for i in range(36)]
    return msg


def _near(rec: Recorder, target: tuple[float, float, float]) -> bool:
    last = rec.last_position()
    return last is not None and math.dist(last, target) < 1e-3


def main(node_name: str, workdir: Path) -> int:
    rospy.init_node("roboloc_probe", disable_signals=True)
    rec = Recorder()
    subs = [
        rospy.Subscriber("/odometry/filtered", Odometry, rec.on_odometry, queue_size=1000),
        rospy.Subscriber("/tf", TFMessage, rec.on_tf, queue_size=1000),
        rospy.Subscriber("/diagnostics", DiagnosticArray, rec.on_diagnostics, queue_size=100),
    ]
    _wait("the node's publishers", lambda: all(s.get_num_connections() > 0 for s in subs))
    (workdir / "ready").write_text("ready")
    _wait("the end of the bag", (workdir / "bag_done").exists, timeout=600.0)
    _settle(rec)
    result: dict[str, Any] = {}
    with rec.lock:
        result["bag_odometry_count"] = len(rec.odometry)
        result["bag_last_odometry"] = rec.odometry[-1] if rec.odometry else None
        result["tf"] = json.loads(json.dumps(rec.tf))
        result["diagnostics"] = rec.diagnostics

    clock = ClockDriver(rospy.Time.now().to_sec())
    clock.start()
    try:
        # set_pose, the topic
        target = (10.0, -5.0, 1.0)
        pub = rospy.Publisher("/set_pose", PoseWithCovarianceStamped, queue_size=1, latch=True)
        _wait("the set_pose subscriber", lambda: pub.get_num_connections() > 0)
        pub.publish(_pose(clock.now, target, 0.5))
        _wait("the estimate at the pose set by the topic", lambda: _near(rec, target))
        result["set_pose_topic"] = rec.last_position()
        # set_pose, the service (the peer's robot_localization/SetPose)
        rospy.wait_for_service("/set_pose", timeout=TIMEOUT_S)
        service = rospy.ServiceProxy("/set_pose", set_pose_service_class())
        target2 = (-3.0, 4.0, 0.5)
        service(pose=_pose(clock.now, target2, -1.0))
        _wait("the estimate at the pose set by the service", lambda: _near(rec, target2))
        result["set_pose_service"] = rec.last_position()
        # toggle (robot_localization/ToggleFilterProcessing)
        toggle = rospy.ServiceProxy(f"/{node_name}/toggle", toggle_service_class())
        rospy.wait_for_service(f"/{node_name}/toggle", timeout=TIMEOUT_S)
        result["toggle"] = [
            toggle(on=False).status,
            toggle(on=False).status,
            toggle(on=True).status,
        ]
        # reset: the filter is uninitialised again and publishes nothing
        rospy.wait_for_service(f"/{node_name}/reset", timeout=TIMEOUT_S)
        rospy.ServiceProxy(f"/{node_name}/reset", Empty)()
        time.sleep(0.1)
        before = rec.count()
        time.sleep(0.5)
        result["odometry_after_reset"] = rec.count() - before
    finally:
        clock.stop.set()
        clock.join()
    (workdir / "probe.json").write_text(json.dumps(result))
    rospy.signal_shutdown("probe done")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1], Path(sys.argv[2])))
