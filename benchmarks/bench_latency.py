"""Latency of the live ROS 1 node, from a message's arrival to the filtered output that has it.

Starts a private ``rosmaster --core`` on a free loopback port and runs, in this process, the
node (:class:`roboloc.ros1.node.LocalizationNode`, the peer's bag2 configuration), a publisher
feeding it test2.bag's IMU and wheel-odometry messages and a subscriber to
``/odometry/filtered``.  Two cases:

1. *processing*: each message is handed to the node's subscriber callback and a filter tick runs
   at once; the time from the callback's start to the end of publishing the estimate (Odometry
   and TF) that includes it.  This is the node's own work per message.
2. *end to end*: messages are published over ROS (loopback TCP) at their recorded 50 Hz pace,
   stamped with the current time; the node's rospy.Timer ticks at ``frequency`` (50 Hz); the
   time from publishing a message to receiving the first ``/odometry/filtered`` whose stamp is
   at or after the message's.  This adds the wait for the next tick (up to 1/frequency, the
   peer's design too) and two TCP hops, all on one Python interpreter.  Sensors and timer
   both run at 50 Hz here, so that wait is nearly the same for every message (their phase).

Prints a table; nothing is asserted.  Run: ``.venv/bin/python benchmarks/bench_latency.py``.
"""

from __future__ import annotations

import os
import shutil
import signal
import socket
import statistics
import subprocess
import sys
import tempfile
import threading
import time
import xmlrpc.client
from pathlib import Path
from typing import Any

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "robot_localization"
CONFIG = DATA / "config" / "noetic_test_ekf_localization_node_bag2.test"
BAG = DATA / "test2.bag"
TOPICS = ("/imu/data", "/jackal_velocity_controller/odom")
END_TO_END_S = 10.0


def _percentiles(values_s: list[float]) -> tuple[float, float]:
    ordered = sorted(values_s)
    p99 = ordered[min(len(ordered) - 1, round(0.99 * (len(ordered) - 1)))]
    return statistics.median(ordered) * 1e3, p99 * 1e3


def _start_master(home: Path) -> tuple[subprocess.Popen[bytes], str]:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    uri = f"http://127.0.0.1:{port}"
    os.environ.update(
        ROS_MASTER_URI=uri, ROS_IP="127.0.0.1", ROS_HOME=str(home), ROS_LOG_DIR=str(home)
    )
    os.environ.pop("ROS_HOSTNAME", None)
    proc = subprocess.Popen(
        ["rosmaster", "--core", "-p", str(port)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,
    )
    master = xmlrpc.client.ServerProxy(uri)
    deadline = time.monotonic() + 20.0
    while time.monotonic() < deadline:
        try:
            master.getPid("/bench")
            return proc, uri
        except OSError:
            time.sleep(0.05)
    proc.kill()
    raise SystemExit("the ROS master did not start")


def _messages() -> list[tuple[str, Any]]:
    import rosbag

    with rosbag.Bag(str(BAG)) as bag:
        return [(topic, msg) for topic, msg, _ in bag.read_messages(topics=list(TOPICS))]


def bench_processing(node: Any, messages: list[tuple[str, Any]]) -> list[float]:
    """Callback start to estimate published, with the tick right after the message."""
    latencies = []
    for topic, msg in messages:
        t0 = time.perf_counter()
        node.on_message(msg, (topic, msg._type))
        node.step(msg.header.stamp.to_sec())
        latencies.append(time.perf_counter() - t0)
    return latencies


def bench_end_to_end(node_factory: Any, messages: list[tuple[str, Any]]) -> list[float]:
    import rospy
    from nav_msgs.msg import Odometry
    from sensor_msgs.msg import Imu

    outputs: list[tuple[float, float]] = []  # (stamp, receipt wall time)
    lock = threading.Lock()

    def on_output(msg: Any) -> None:
        now = time.time()
        with lock:
            outputs.append((msg.header.stamp.to_sec(), now))

    sub = rospy.Subscriber("/odometry/filtered", Odometry, on_output, queue_size=1000)
    node = node_factory(start_timer=True)
    pubs = {
        "/imu/data": rospy.Publisher("/imu/data", Imu, queue_size=100, tcp_nodelay=True),
        "/jackal_velocity_controller/odom": rospy.Publisher(
            "/jackal_velocity_controller/odom", Odometry, queue_size=100, tcp_nodelay=True
        ),
    }
    deadline = time.monotonic() + 10.0
    while time.monotonic() < deadline and not (
        all(p.get_num_connections() > 0 for p in pubs.values()) and sub.get_num_connections() > 0
    ):
        time.sleep(0.01)
    sent: list[tuple[float, float]] = []  # (stamp, send wall time)
    first = messages[0][1].header.stamp.to_sec()
    start = time.time() + 0.5
    for topic, msg in messages:
        offset = msg.header.stamp.to_sec() - first
        if offset > END_TO_END_S:
            break
        wait = start + offset - time.time()
        if wait > 0:
            time.sleep(wait)
        now = time.time()
        msg.header.stamp = rospy.Time.from_sec(now)
        pubs[topic].publish(msg)
        sent.append((msg.header.stamp.to_sec(), now))
    time.sleep(0.5)
    node.shutdown()
    sub.unregister()
    with lock:
        received = sorted(outputs)
    latencies = []
    j = 0
    for stamp, sent_at in sorted(sent):
        while j < len(received) and received[j][0] < stamp - 1e-9:
            j += 1
        if j == len(received):
            break
        latencies.append(received[j][1] - sent_at)
    return latencies


def main() -> int:
    if not BAG.exists():
        print(f"skipped: the peer's data is not at {DATA}")
        return 0
    if shutil.which("rosmaster") is None:
        print("skipped: rosmaster is not installed (see docs/ros1.md)")
        return 0
    home = Path(tempfile.mkdtemp(prefix="roboloc_bench_"))
    master, _ = _start_master(home)
    try:
        import rospy

        from roboloc.config import load_filter_config
        from roboloc.ros1.node import LocalizationNode

        rospy.init_node("roboloc_bench", disable_signals=True)
        config = load_filter_config(CONFIG)
        messages = _messages()

        def factory(*, start_timer: bool) -> Any:
            return LocalizationNode(config, start_timer=start_timer)

        processing_node = factory(start_timer=False)
        listener = rospy.Subscriber("/odometry/filtered", rospy.AnyMsg, lambda m: None)
        time.sleep(1.0)  # let the subscriber connect, so publishing really serialises and sends
        bench_processing(processing_node, messages[:300])  # warm-up, not counted
        processing = bench_processing(processing_node, messages[300:])
        processing_node.shutdown()
        listener.unregister()
        end_to_end = bench_end_to_end(factory, messages)
    finally:
        os.killpg(master.pid, signal.SIGINT)
        try:
            master.wait(timeout=10)
        except subprocess.TimeoutExpired:
            os.killpg(master.pid, signal.SIGKILL)
        shutil.rmtree(home, ignore_errors=True)

    rows = [("case", "messages", "median ms", "p99 ms", "target")]
    for name, values, target in (
        ("processing: callback -> estimate published", processing, "median <= 1 ms"),
        (f"end to end over ROS, {config.frequency:g} Hz timer", end_to_end, "-"),
    ):
        median, p99 = _percentiles(values)
        rows.append((name, str(len(values)), f"{median:.3f}", f"{p99:.3f}", target))
    widths = [max(len(r[i]) for r in rows) for i in range(5)]
    for row in rows:
        print("  ".join(cell.ljust(widths[i]) for i, cell in enumerate(row)))
    print(
        f"(test2.bag, bag2 configuration; end to end includes the wait for the next tick, "
        f"0 to {1e3 / config.frequency:.0f} ms)"
    )
    rospy.signal_shutdown("benchmark done")
    return 0


if __name__ == "__main__":
    sys.exit(main())
