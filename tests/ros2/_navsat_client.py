"""Drives a running ``roboloc ros2 navsat`` node: ``_navsat_client.py WORKDIR``.

The node has a configured datum (42.3758 N, 71.1474 W, yaw 0, a local ENU plane).  In turn:
``fromLL`` of the datum and of a point 10 m north of it; ``toLL`` of that point's answer; one
``odometry/filtered`` at the world origin, then a fix 3 m east and 4 m north of the datum, until
``odometry/gps`` brings its measurement; ``/tf_static`` (the world -> local_enu transform);
then ``datum`` moved 100 m east and ``fromLL`` of the old datum; ``setUTMZone`` 19T.  Writes
``WORKDIR/navsat.json`` and exits (after 120 s at the latest).
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path
from typing import Any

import rclpy
from geographic_msgs.msg import GeoPoint
from geometry_msgs.msg import Point
from nav_msgs.msg import Odometry
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from robot_localization.srv import FromLL, SetDatum, SetUTMZone, ToLL
from sensor_msgs.msg import NavSatFix
from tf2_msgs.msg import TFMessage

from roboloc.geo import LocalTangentPlane

DATUM = (42.3758, -71.1474)
PLANE = LocalTangentPlane(DATUM[0], DATUM[1], 0.0)
DEADLINE_S = 120.0


def main(workdir: Path) -> int:
    rclpy.init()
    node = rclpy.create_node("navsat_test_client")
    deadline = time.monotonic() + DEADLINE_S
    gps: list[list[float]] = []
    static: list[list[Any]] = []

    def on_gps(msg: Any) -> None:
        p = msg.pose.pose.position
        gps.append([p.x, p.y, p.z])

    def on_static(msg: Any) -> None:
        for t in msg.transforms:
            v = t.transform.translation
            static.append([t.header.frame_id, t.child_frame_id, v.x, v.y, v.z])

    latched = QoSProfile(
        depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL
    )
    node.create_subscription(Odometry, "/odometry/gps", on_gps, 10)
    node.create_subscription(TFMessage, "/tf_static", on_static, latched)
    odometry = node.create_publisher(Odometry, "/odometry/filtered", 10)
    fixes = node.create_publisher(NavSatFix, "/gps/fix", 10)

    def call(service: Any, name: str, request: Any) -> Any:
        client = node.create_client(service, name)
        if not client.wait_for_service(timeout_sec=max(1.0, deadline - time.monotonic())):
            raise SystemExit(f"no service {name}")
        future = client.call_async(request)
        rclpy.spin_until_future_complete(node, future, timeout_sec=30.0)
        return future.result()

    def from_ll(lat: float, lon: float) -> list[float]:
        point = GeoPoint(latitude=lat, longitude=lon, altitude=0.0)
        m = call(FromLL, "/fromLL", FromLL.Request(ll_point=point)).map_point
        return [m.x, m.y, m.z]

    out: dict[str, Any] = {"datum": from_ll(*DATUM)}
    north = PLANE.geodetic_from_enu(0.0, 10.0, 0.0)
    out["north"] = from_ll(north[0], north[1])
    x, y, z = out["north"]
    ll = call(ToLL, "/toLL", ToLL.Request(map_point=Point(x=x, y=y, z=z))).ll_point
    out["to_ll"] = [ll.latitude, ll.longitude]
    out["north_ll"] = [north[0], north[1]]
    fix_ll = PLANE.geodetic_from_enu(3.0, 4.0, 0.0)
    while not gps and time.monotonic() < deadline:
        stamp = node.get_clock().now().to_msg()
        estimate = Odometry()
        estimate.header.stamp, estimate.header.frame_id = stamp, "map"
        estimate.child_frame_id = "base_link"
        estimate.pose.pose.orientation.w = 1.0
        for i in range(6):
            estimate.pose.covariance[7 * i] = 0.01
        odometry.publish(estimate)
        fix = NavSatFix()
        fix.header.stamp, fix.header.frame_id = stamp, "gps"
        fix.status.status = 0  # STATUS_FIX (Jazzy's default is STATUS_UNKNOWN)
        fix.latitude, fix.longitude, fix.altitude = fix_ll
        fix.position_covariance = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 4.0]
        fix.position_covariance_type = 2
        fixes.publish(fix)
        end = time.monotonic() + 0.2
        while time.monotonic() < end:
            rclpy.spin_once(node, timeout_sec=0.02)
    out["odometry_gps"] = gps[0] if gps else None
    moved = PLANE.geodetic_from_enu(100.0, 0.0, 0.0)
    request = SetDatum.Request()
    request.geo_pose.position = GeoPoint(latitude=moved[0], longitude=moved[1], altitude=0.0)
    request.geo_pose.orientation.w = 1.0
    call(SetDatum, "/datum", request)
    out["old_datum_after_move"] = from_ll(*DATUM)
    call(SetUTMZone, "/setUTMZone", SetUTMZone.Request(utm_zone="19T"))
    end = time.monotonic() + 1.0
    while time.monotonic() < end:
        rclpy.spin_once(node, timeout_sec=0.02)
    out["tf_static"] = static
    (workdir / "navsat.json").write_text(json.dumps(out))
    node.destroy_node()
    rclpy.shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main(Path(sys.argv[1])))
