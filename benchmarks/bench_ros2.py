"""Latency of the live ROS 2 node: subscription callback to the published estimate that has it.

Runs, in this process (the interpreter with rclpy: ``.venv-ros2/bin/python``, which make test
builds), the node (:class:`roboloc.ros2.node.FilterNode` on an rclpy node, the peer's bag2
configuration) and a subscriber to ``/odometry/filtered`` on loopback (own ROS_DOMAIN_ID).
test2.bag's IMU and wheel-odometry messages are turned into rclpy messages (rosbags to CDR,
then rclpy's deserialiser); each is handed to the node's subscription callback and a filter tick
runs at once; the time from the callback's start to the end of publishing the estimate
(nav_msgs/Odometry, serialised and sent by the middleware) that includes it.  This is the node's
own work per message; over ROS the wait for the next timer tick (0 to 1/frequency, the peer's
design too) comes on top.

Prints a table; nothing is asserted.  Run: ``.venv-ros2/bin/python benchmarks/bench_ros2.py``.
"""

from __future__ import annotations

import os
import statistics
import sys
import time
from pathlib import Path
from typing import Any

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "robot_localization"
BAG = DATA / "test2.bag"
CONFIG = DATA / "config" / "ros2_test_ekf_localization_node_bag2.yaml"
TOPICS = ("/imu/data", "/jackal_velocity_controller/odom")
WARM_UP = 300


def _messages(classes: dict[str, Any]) -> list[tuple[str, str, Any]]:
    """(topic, type, rclpy message) of the bag, in log order."""
    from rclpy.serialization import deserialize_message
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    jazzy = get_typestore(Stores.ROS2_JAZZY)
    out = []
    with AnyReader([BAG]) as reader:
        connections = [c for c in reader.connections if c.topic in TOPICS]
        for connection, _, raw in reader.messages(connections=connections):
            plain = reader.deserialize(raw, connection.msgtype)
            cdr = jazzy.serialize_cdr(plain, connection.msgtype)
            msg = deserialize_message(bytes(cdr), classes[connection.msgtype])
            out.append((connection.topic, connection.msgtype, msg))
    return out


def _percentiles(values_s: list[float]) -> tuple[float, float, float]:
    ordered = sorted(values_s)

    def at(q: float) -> float:
        return ordered[min(len(ordered) - 1, round(q * (len(ordered) - 1)))] * 1e3

    return statistics.median(ordered) * 1e3, at(0.9), at(0.99)


def main() -> int:
    if not BAG.exists():
        print(f"skipped: the peer's data is not at {DATA}")
        return 0
    try:
        import rclpy
    except ImportError:
        print("skipped: rclpy is not installed (make setup-ros2; docs/ros2.md)")
        return 0
    from roboloc.config import load_filter_config
    from roboloc.ros2.node import SENSOR_CLASSES, FilterNode

    os.environ.setdefault("ROS_DOMAIN_ID", str(1 + os.getpid() % 100))
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    rclpy.init()
    from rclpy.parameter import Parameter
    from rclpy.time import Time

    # simulated time, set to each message's stamp by hand (as /clock would under use_sim_time)
    ros_node = rclpy.create_node(
        "roboloc_bench", parameter_overrides=[Parameter("use_sim_time", value=True)]
    )
    clock = ros_node.get_clock()
    try:
        config = load_filter_config(CONFIG)
        messages = _messages(dict(SENSOR_CLASSES))
        node = FilterNode(ros_node, config, start_timer=False)
        listener = rclpy.create_node("roboloc_bench_listener")
        from nav_msgs.msg import Odometry

        received: list[Any] = []
        listener.create_subscription(Odometry, "/odometry/filtered", received.append, 1000)
        deadline = time.monotonic() + 10.0
        while node.odometry_pub.get_subscription_count() == 0 and time.monotonic() < deadline:
            time.sleep(0.05)
        latencies = []
        now_ns = 0
        for k, (topic, msgtype, msg) in enumerate(messages):
            # the clock never goes back: the two topics' stamps interleave out of order
            now_ns = max(now_ns, msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec)
            clock.set_ros_time_override(Time(nanoseconds=now_ns))
            stamp = now_ns * 1e-9
            t0 = time.perf_counter()
            node._handle(topic, msg, msgtype)
            node.step(stamp)
            if k >= WARM_UP:
                latencies.append(time.perf_counter() - t0)
        for _ in range(20):
            rclpy.spin_once(listener, timeout_sec=0.05)
        listener.destroy_node()
    finally:
        ros_node.destroy_node()
        rclpy.try_shutdown()

    median, p90, p99 = _percentiles(latencies)
    rows = [
        ("case", "messages", "median ms", "p90 ms", "p99 ms", "target"),
        ("callback -> estimate published", str(len(latencies)), f"{median:.3f}", f"{p90:.3f}",
         f"{p99:.3f}", "median < 1 ms"),
    ]  # fmt: skip
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    for row in rows:
        print("  ".join(cell.ljust(widths[i]) for i, cell in enumerate(row)))
    print(
        f"(test2.bag, bag2 configuration, {config.filter_type}; {node.published} estimates "
        f"published to a subscriber on loopback, {len(received)} of them taken at the end)"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
