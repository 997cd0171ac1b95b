"""Helpers of the ROS 1 integration tests: a private ROS master and processes by PID.

Everything runs on loopback: the master listens on a free 127.0.0.1 port, every process gets
``ROS_IP=127.0.0.1`` (so it advertises and connects to loopback addresses only) and a private
``ROS_HOME`` for its logs.  Each process is started in its own session and stopped by its PID
(SIGINT, then SIGTERM, then SIGKILL).
"""

from __future__ import annotations

import contextlib
import importlib.util
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
import xmlrpc.client
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, cast

if TYPE_CHECKING:
    from ..view._client import Received

__all__ = [
    "Processes",
    "free_port",
    "master_call",
    "missing_ros",
    "python",
    "read_view",
    "ros_env",
    "ros_master",
    "wait_for",
]

ROS_MODULES = (
    "rospy",
    "rosgraph",
    "tf2_ros",
    "genpy",
    "nav_msgs",
    "sensor_msgs",
    "geometry_msgs",
    "diagnostic_msgs",
    "std_srvs",
    "tf2_msgs",
    "rosgraph_msgs",
)
ROS_PROGRAMS = ("rosmaster", "rosbag")


def missing_ros() -> str | None:
    """What of ROS 1 is missing here (for a skip message), or None when all is installed."""
    missing = [m for m in ROS_MODULES if importlib.util.find_spec(m) is None]
    missing += [p for p in ROS_PROGRAMS if shutil.which(p) is None]
    if not missing:
        return None
    return (
        f"ROS 1 is not installed ({', '.join(missing)} missing); on Debian: apt-get install "
        "python3-rospy python3-rosbag python3-rosmaster python3-tf2-ros python3-nav-msgs "
        "python3-sensor-msgs python3-geometry-msgs python3-diagnostic-msgs python3-std-srvs "
        "python3-tf2-msgs python3-rosgraph-msgs (docs/ros1.md)"
    )


def master_call(uri: str, method: str, *args: Any) -> Any:
    """Call the ROS master's XML-RPC ``method`` as /roboloc_test; its value, or RuntimeError."""
    proxy = xmlrpc.client.ServerProxy(uri)
    reply = cast(tuple[int, str, Any], getattr(proxy, method)("/roboloc_test", *args))
    code, message, value = reply
    if code != 1:
        raise RuntimeError(f"the ROS master refused {method}{args}: {message}")
    return value


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        port: int = s.getsockname()[1]
        return port


def ros_env(master_uri: str, home: Path) -> dict[str, str]:
    """The environment of every process of a test: this master, loopback, private logs."""
    env = dict(os.environ)
    for key in ("ROS_HOSTNAME", "ROS_NAMESPACE"):
        env.pop(key, None)
    env.update(
        ROS_MASTER_URI=master_uri,
        ROS_IP="127.0.0.1",
        ROS_HOME=str(home),
        ROS_LOG_DIR=str(home / "log"),
        PYTHONUNBUFFERED="1",
    )
    return env


def wait_for(what: str, ready: Callable[[], bool], *, timeout: float, poll: float = 0.05) -> None:
    """Poll ``ready`` until it is true; raise TimeoutError naming ``what`` after ``timeout`` s."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if ready():
            return
        time.sleep(poll)
    raise TimeoutError(f"timed out after {timeout:.0f} s waiting for {what}")


class Processes:
    """Processes started for one test, each logged to a file and stopped by PID."""

    def __init__(self, env: dict[str, str], log_dir: Path) -> None:
        self.env = env
        self.log_dir = log_dir
        self.procs: dict[str, subprocess.Popen[bytes]] = {}

    def start(self, name: str, argv: Sequence[str]) -> subprocess.Popen[bytes]:
        log = open(self.log_dir / f"{name}.log", "wb")  # noqa: SIM115 - closed with the process
        proc = subprocess.Popen(
            list(argv),
            env=self.env,
            stdout=log,
            stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL,
            start_new_session=True,
        )
        log.close()
        self.procs[name] = proc
        return proc

    def log(self, name: str) -> str:
        path = self.log_dir / f"{name}.log"
        return path.read_text(errors="replace") if path.exists() else ""

    def stop(self, name: str, *, timeout: float = 5.0) -> int | None:
        """Stop one process by its PID: SIGINT, then SIGTERM, then SIGKILL."""
        proc = self.procs.get(name)
        if proc is None:
            return None
        for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGKILL):
            if proc.poll() is not None:
                break
            with contextlib.suppress(ProcessLookupError):
                os.kill(proc.pid, sig)
            with contextlib.suppress(subprocess.TimeoutExpired):
                proc.wait(timeout=timeout)
        return proc.poll()

    def stop_all(self) -> None:
        for name in reversed(list(self.procs)):
            self.stop(name)


@contextlib.contextmanager
def ros_master(tmp: Path) -> Iterator[tuple[Processes, str]]:
    """A private ``rosmaster --core`` on a free loopback port; stops everything on exit."""
    port = free_port()
    uri = f"http://127.0.0.1:{port}"
    home = tmp / "ros_home"
    (home / "log").mkdir(parents=True)
    procs = Processes(ros_env(uri, home), tmp)
    try:
        procs.start("rosmaster", ["rosmaster", "--core", "-p", str(port)])

        def up() -> bool:
            try:
                master_call(uri, "getPid")
            except (OSError, RuntimeError):
                return False
            return True

        wait_for("the ROS master", up, timeout=20.0)
        yield procs, uri
    finally:
        procs.stop_all()


def python() -> str:
    """The interpreter of this test run (the venv's, which sees Debian's rospy)."""
    return sys.executable


def read_view(port: int, *, frames: int, timeout_s: float = 60.0) -> Received:
    """What a live node's Foxglove view (``--foxglove 127.0.0.1:PORT``) sends in its first
    ``frames`` data frames, read by the view tests' WebSocket client (connecting as soon as the
    server is up, within ``timeout_s``)."""
    from ..view._client import FoxgloveClient

    client = FoxgloveClient(f"ws://127.0.0.1:{port}", timeout_s=timeout_s)
    try:
        return client.read(until_closed=False, limit=frames)
    finally:
        client.close()
