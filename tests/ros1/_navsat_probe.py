"""The ROS client side of the navsat integration test, run as its own process.

``python _navsat_probe.py WORKDIR``: subscribes to ``/odometry/gps``, ``/gps/filtered``, ``/fix``
and ``/tf_static``, writes ``WORKDIR/ready`` once connected, records while the test plays the bag,
and when ``WORKDIR/bag_done`` appears calls the navsat node's services (``fromLL``, ``toLL``,
``datum``).  The observations go to ``WORKDIR/probe.json``; the test asserts on them.
"""

from __future__ import annotations

import json
import sys
import threading
import time
from pathlib import Path
from typing import Any

import rospy
from geometry_msgs.msg import Point
from nav_msgs.msg import Odometry
from sensor_msgs.msg import NavSatFix
from tf2_msgs.msg import TFMessage

from roboloc.ros1._srv import (
    from_ll_service_class,
    geo_point_class,
    geo_pose_class,
    set_datum_service_class,
    to_ll_service_class,
)

TIMEOUT_S = 20.0


class Recorder:
    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.gps_odometry: list[dict[str, Any]] = []
        self.filtered: list[dict[str, Any]] = []
        self.fixes: list[dict[str, Any]] = []
        self.tf_static: list[dict[str, Any]] = []

    def on_gps_odometry(self, msg: Any) -> None:
        p = msg.pose.pose.position
        with self.lock:
            self.gps_odometry.append(
                {
                    "stamp_ns": msg.header.stamp.to_nsec(),
                    "frame_id": msg.header.frame_id,
                    "child_frame_id": msg.child_frame_id,
                    "position": [p.x, p.y, p.z],
                    "covariance": list(msg.pose.covariance),
                }
            )

    def on_filtered(self, msg: Any) -> None:
        with self.lock:
            self.filtered.append(
                {
                    "stamp_ns": msg.header.stamp.to_nsec(),
                    "lat_lon_alt": [msg.latitude, msg.longitude, msg.altitude],
                    "covariance": list(msg.position_covariance),
                }
            )

    def on_fix(self, msg: Any) -> None:
        with self.lock:
            self.fixes.append(
                {"stamp_ns": msg.header.stamp.to_nsec(), "lat_lon": [msg.latitude, msg.longitude]}
            )

    def on_tf_static(self, msg: Any) -> None:
        with self.lock:
            for t in msg.transforms:
                tr, r = t.transform.translation, t.transform.rotation
                self.tf_static.append(
                    {
                        "parent": t.header.frame_id,
                        "child": t.child_frame_id,
                        "translation": [tr.x, tr.y, tr.z],
                        "rotation": [r.x, r.y, r.z, r.w],
                    }
                )


def _wait(what: str, ready: Any, timeout: float = TIMEOUT_S) -> None:
    deadline = time.monotonic() + timeout
    while not ready():
        if time.monotonic() > deadline:
            raise TimeoutError(f"probe: timed out waiting for {what}")
        time.sleep(0.01)


def main(workdir: Path) -> int:
    rospy.init_node("roboloc_navsat_probe", disable_signals=True)
    rec = Recorder()
    subs = [
        rospy.Subscriber("/odometry/gps", Odometry, rec.on_gps_odometry, queue_size=1000),
        rospy.Subscriber("/gps/filtered", NavSatFix, rec.on_filtered, queue_size=1000),
        rospy.Subscriber("/tf_static", TFMessage, rec.on_tf_static, queue_size=100),
    ]
    fix_sub = rospy.Subscriber("/fix", NavSatFix, rec.on_fix, queue_size=1000)
    _wait("the navsat node's publishers", lambda: all(s.get_num_connections() > 0 for s in subs))
    (workdir / "ready").write_text("ready")
    _wait("the end of the bag", (workdir / "bag_done").exists, timeout=600.0)
    time.sleep(0.5)  # let the last messages arrive
    for sub in [*subs, fix_sub]:
        if sub is not subs[2]:
            sub.unregister()
    result: dict[str, Any] = {}
    with rec.lock:
        result["gps_odometry"] = list(rec.gps_odometry)
        result["filtered"] = list(rec.filtered)
        result["fixes"] = list(rec.fixes)
        result["tf_static_before_datum"] = list(rec.tf_static)

    for name in ("/fromLL", "/toLL", "/datum"):
        rospy.wait_for_service(name, timeout=TIMEOUT_S)
    from_ll = rospy.ServiceProxy("/fromLL", from_ll_service_class())
    to_ll = rospy.ServiceProxy("/toLL", to_ll_service_class())
    datum = rospy.ServiceProxy("/datum", set_datum_service_class())
    geo_point = geo_point_class()

    # fromLL of the last fix that became a measurement: the same map point (x, y) as its
    # odometry/gps message; toLL back to the same latitude and longitude
    by_stamp = {f["stamp_ns"]: f["lat_lon"] for f in result["fixes"]}
    last = next((m for m in reversed(result["gps_odometry"]) if m["stamp_ns"] in by_stamp), None)
    if last is not None:
        lat, lon = by_stamp[last["stamp_ns"]]
        point = from_ll(ll_point=geo_point(latitude=lat, longitude=lon, altitude=0.0)).map_point
        result["from_ll_last_fix"] = {
            "stamp_ns": last["stamp_ns"],
            "lat_lon": [lat, lon],
            "map_point": [point.x, point.y, point.z],
        }
        back = to_ll(map_point=point).ll_point
        result["to_ll_back"] = [back.latitude, back.longitude, back.altitude]
    try:
        to_ll(map_point=Point(x=float("nan"), y=0.0, z=0.0))
        result["to_ll_nan"] = "accepted"
    except rospy.ServiceException as err:
        result["to_ll_nan"] = f"refused: {err}"

    # datum: the robot at the world origin at (lat0, lon0), facing east (identity orientation)
    lat0, lon0 = result["fixes"][0]["lat_lon"] if result["fixes"] else (42.0, -71.0)
    pose = geo_pose_class()()
    pose.position.latitude, pose.position.longitude, pose.position.altitude = lat0, lon0, 0.0
    pose.orientation.w = 1.0
    datum(geo_pose=pose)
    origin = from_ll(ll_point=geo_point(latitude=lat0, longitude=lon0, altitude=0.0)).map_point
    result["datum_origin"] = [origin.x, origin.y, origin.z]
    bad = geo_pose_class()()
    bad.position.latitude, bad.position.longitude = 123.0, lon0
    bad.orientation.w = 1.0
    try:
        datum(geo_pose=bad)
        result["datum_bad"] = "accepted"
    except rospy.ServiceException as err:
        result["datum_bad"] = f"refused: {err}"
    time.sleep(0.5)
    with rec.lock:
        result["tf_static_after_datum"] = list(rec.tf_static)
    (workdir / "probe.json").write_text(json.dumps(result))
    rospy.signal_shutdown("probe done")
    return 0


if __name__ == "__main__":
    sys.exit(main(Path(sys.argv[1])))
