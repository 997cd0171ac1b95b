"""An rclpy bag player: ``_player.py BAG2_DIR RATE WORKDIR NODES TOPIC... [--span S]
[--drain NODE]... [--connected NODE]...``.

Plays a ROS 2 bag (its first S seconds with ``--span``; rosbags reads it, each message goes out
as its stored CDR bytes) at RATE times real time, with ``/clock`` (rosgraph_msgs/Clock) set to a
message's log time before it is sent when that moves the clock on by 5 ms or more.  It starts
once every TOPIC has NODES subscribers (at most 400 s: a node without numba's cache compiles its
kernels first), and with ``--connected`` once the ``/diagnostics`` of the nodes whose names end
in NODE report at least one publisher for each topic they count publishers of (the navsat node:
the filter's ``odometry/filtered``, so that its first estimates are not lost to discovery).
After the last message it waits until the ``/diagnostics`` of NODES nodes
(with ``--drain``: of the nodes whose names end in NODE) count every message of the topics they
read as read, then moves the clock on by 50 ms twice, so that the filters tick past the bag's
end without reaching a sensor timeout; then it writes ``WORKDIR/played`` and exits.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rosbags.highlevel import AnyReader
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import NavSatFix

from roboloc.ros2.node import SENSOR_CLASSES, ros_time

TAIL_STEP_S = 0.05
DRAIN_TIMEOUT_S = 120.0
#: a node compiles its kernels before it subscribes (minutes without numba's cache)
SUBSCRIBER_TIMEOUT_S = 400.0
#: what the player can publish: the filter's sensor messages and GPS fixes (for navsat)
CLASSES = {**SENSOR_CLASSES, "sensor_msgs/msg/NavSatFix": NavSatFix}
#: /clock goes out before a message when it moved on by at least this much (ns)
CLOCK_STEP_NS = 5_000_000


def _diagnostics_until(
    node: Any, on_diagnostics: Callable[[Any], None], done: Callable[[], bool], timeout: float
) -> bool:
    """Feed ``/diagnostics`` to ``on_diagnostics`` until ``done()`` or ``timeout`` seconds;
    whether it is done."""
    subscription = node.create_subscription(DiagnosticArray, "/diagnostics", on_diagnostics, 10)
    deadline = time.monotonic() + timeout
    while not done() and time.monotonic() < deadline:
        rclpy.spin_once(node, timeout_sec=0.1)
    node.destroy_subscription(subscription)
    return done()


def _wait_until_read(
    node: Any, *, nodes: int, sent: dict[str, int], drain: Sequence[str], timeout: float
) -> None:
    """Wait until the /diagnostics of ``nodes`` nodes (those whose names end in one of
    ``drain``, when given) each count every message sent on the topics they read as read (a
    slow node may still be working through its queues when the last one is out)."""
    read: dict[str, dict[str, int]] = {}

    def on_diagnostics(msg: Any) -> None:
        for status in msg.status:
            values = {kv.key: kv.value for kv in status.values}
            name, _, topic = status.name.partition(": ")
            if "read" in values and (not drain or name.endswith(tuple(drain))):
                read.setdefault(name, {})[topic] = int(values["read"])

    wanted = {t.lstrip("/"): n for t, n in sent.items()}  # a relative topic of the root namespace

    def caught_up(topics: dict[str, int]) -> bool:
        mine = [t for t in topics if t.lstrip("/") in wanted]
        return bool(mine) and all(topics[t] >= wanted[t.lstrip("/")] for t in mine)

    def done() -> bool:
        return len(read) >= nodes and all(caught_up(topics) for topics in read.values())

    if not _diagnostics_until(node, on_diagnostics, done, timeout):
        raise SystemExit(f"the nodes did not read all of {sent}: {read}")


def _wait_until_connected(node: Any, connected: Sequence[str], timeout: float) -> None:
    """Wait until the ``/diagnostics`` of a node whose name ends in each of ``connected`` has
    its ``... publishers`` values all at least 1."""
    seen: dict[str, bool] = {}

    def on_diagnostics(msg: Any) -> None:
        for status in msg.status:
            counts = [kv.value for kv in status.values if kv.key.endswith(" publishers")]
            name = status.name.partition(": ")[0]
            if counts and name.endswith(tuple(connected)):
                seen[name] = all(int(c) >= 1 for c in counts)

    def done() -> bool:
        return all(any(n.endswith(c) and ok for n, ok in seen.items()) for c in connected)

    if not _diagnostics_until(node, on_diagnostics, done, timeout):
        raise SystemExit(f"the nodes {connected} did not see their publishers: {seen}")


def main(
    bag: Path,
    rate: float,
    workdir: Path,
    nodes: int,
    topics: list[str],
    *,
    span: float = math.inf,
    drain: Sequence[str] = (),
    connected: Sequence[str] = (),
) -> int:
    rclpy.init()
    node = rclpy.create_node("roboloc_test_player")
    clock = node.create_publisher(Clock, "/clock", 10)
    with AnyReader([bag]) as reader:
        connections = [c for c in reader.connections if c.topic in topics]
        qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
        pubs = {
            c.topic: node.create_publisher(CLASSES[c.msgtype], c.topic, qos) for c in connections
        }
        deadline = time.monotonic() + SUBSCRIBER_TIMEOUT_S
        while any(p.get_subscription_count() < nodes for p in pubs.values()):
            if time.monotonic() > deadline:
                raise SystemExit(f"no subscriber on {topics} after {SUBSCRIBER_TIMEOUT_S} s")
            time.sleep(0.05)
        if connected:
            _wait_until_connected(node, connected, SUBSCRIBER_TIMEOUT_S)
        time.sleep(0.5)  # let the subscriptions' discovery settle both ways
        start_wall, start_log, last, clock_ns = time.monotonic(), None, 0, 0
        sent: dict[str, int] = dict.fromkeys(topics, 0)
        for connection, log_ns, raw in reader.messages(connections=connections):
            if start_log is None:
                start_log = log_ns
            if (log_ns - start_log) * 1e-9 > span:
                break
            due = start_wall + (log_ns - start_log) * 1e-9 / rate
            delay = due - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            if log_ns - clock_ns >= CLOCK_STEP_NS:
                clock.publish(Clock(clock=ros_time(log_ns * 1e-9)))
                clock_ns = log_ns
            pubs[connection.topic].publish(bytes(raw))
            sent[connection.topic] += 1
            last = log_ns
        _wait_until_read(node, nodes=nodes, sent=sent, drain=drain, timeout=DRAIN_TIMEOUT_S)
        for k in (1, 2):
            time.sleep(0.5)
            clock.publish(Clock(clock=ros_time(last * 1e-9 + k * TAIL_STEP_S)))
        time.sleep(0.5)
    (workdir / "played").write_text(str(last))
    node.destroy_node()
    rclpy.shutdown()
    return 0


if __name__ == "__main__":
    parser = argparse.ArgumentParser()
    parser.add_argument("bag", type=Path)
    parser.add_argument("rate", type=float)
    parser.add_argument("workdir", type=Path)
    parser.add_argument("nodes", type=int)
    parser.add_argument("topics", nargs="+")
    parser.add_argument("--span", type=float, default=math.inf)
    parser.add_argument("--drain", action="append", default=[])
    parser.add_argument("--connected", action="append", default=[])
    a = parser.parse_args()
    sys.exit(
        main(
            a.bag,
            a.rate,
            a.workdir,
            a.nodes,
            a.topics,
            span=a.span,
            drain=a.drain,
            connected=a.connected,
        )
    )
