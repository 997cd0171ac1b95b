"""A listener of ``/odometry/filtered``, run as its own process by ``test_roslaunch.py``.

``python _odometry_probe.py WORKDIR``: subscribes to ``/odometry/filtered`` and records how many
messages arrived, the last one and which node published them, until ``WORKDIR/done`` appears;
then it writes ``WORKDIR/odometry.json`` and exits.  The test asserts on that file.
"""

from __future__ import annotations

import json
import sys
import threading
import time
from pathlib import Path
from typing import Any

import rospy
from nav_msgs.msg import Odometry

NODE_NAME = "roboloc_odometry_probe"
MAX_WAIT_S = 300.0


class LastOdometry:
    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.count = 0
        self.last: dict[str, Any] | None = None
        self.publishers: set[str] = set()

    def on_message(self, msg: Any) -> None:
        p = msg.pose.pose.position
        record = {
            "stamp": msg.header.stamp.to_sec(),
            "frame_id": msg.header.frame_id,
            "child_frame_id": msg.child_frame_id,
            "position": [p.x, p.y, p.z],
        }
        caller = str(getattr(msg, "_connection_header", {}).get("callerid", "?"))
        with self.lock:
            self.count += 1
            self.last = record
            self.publishers.add(caller)

    def result(self) -> dict[str, Any]:
        with self.lock:
            return {"count": self.count, "last": self.last, "publishers": sorted(self.publishers)}


def main(workdir: Path) -> int:
    rospy.init_node(NODE_NAME, disable_signals=True)
    odometry = LastOdometry()
    rospy.Subscriber("/odometry/filtered", Odometry, odometry.on_message, queue_size=1000)
    deadline = time.monotonic() + MAX_WAIT_S
    while not (workdir / "done").exists():
        if time.monotonic() > deadline:
            print(f"probe: no {workdir / 'done'} after {MAX_WAIT_S:.0f} s", file=sys.stderr)
            return 1
        time.sleep(0.05)
    (workdir / "odometry.json").write_text(json.dumps(odometry.result()))
    rospy.signal_shutdown("probe done")
    return 0


if __name__ == "__main__":
    sys.exit(main(Path(sys.argv[1])))
