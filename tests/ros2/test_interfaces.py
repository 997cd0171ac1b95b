"""The interfaces that have no wheel (roboloc.ros2.build_interfaces) between two processes.

tf2_msgs/TFMessage and robot_localization's SetPose and FromLL, built from their definitions
by the wheels' rosidl generators: a message and two service calls go through, and the type
names and RIHS01 hashes the endpoints advertise are those of the official definitions, computed
apart from rosidl by rosbags (TFMessage from rosbags' own copy of Jazzy's tf2_msgs; the services
from their fields as robot_localization defines them).
"""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import pytest
from rosbags.typesys import Stores, get_typestore
from rosbags.typesys.msg import get_types_from_msg

from ..ros1._ros import Processes
from ._ros2 import await_output, ros2_env

SCRIPT = Path(__file__).with_name("_interfaces.py")

_FIELDS = {
    "geographic_msgs/msg/GeoPoint": "float64 latitude\nfloat64 longitude\nfloat64 altitude\n",
    "robot_localization/srv/SetPose_Request": "geometry_msgs/PoseWithCovarianceStamped pose\n",
    "robot_localization/srv/SetPose_Response": "",
    "robot_localization/srv/FromLL_Request": "geographic_msgs/GeoPoint ll_point\n",
    "robot_localization/srv/FromLL_Response": "geometry_msgs/Point map_point\n",
}


def _official_hashes() -> dict[str, str]:
    store = get_typestore(Stores.ROS2_JAZZY)
    for name, text in _FIELDS.items():
        # rosbags files every parsed type under <package>/msg/; a service part keeps srv/
        (definition,) = get_types_from_msg(text, name).values()
        store.register({name: definition})
    return {name: store.hash_rihs01(name) for name in ["tf2_msgs/msg/TFMessage", *_FIELDS]}


def test_generated_interfaces_interoperate(ros2: str, tmp_path: Path) -> None:
    done = subprocess.run(
        [ros2, "-c", "import tf2_msgs.msg, robot_localization.srv, geographic_msgs.msg"],
        env=ros2_env(0, tmp_path),
        capture_output=True,
        text=True,
        check=False,
    )
    if done.returncode != 0:
        pytest.skip(
            "the generated interfaces are not installed: run python -m "
            f"roboloc.ros2.build_interfaces with {ros2} ({done.stderr.strip()[-200:]})"
        )
    procs = Processes(ros2_env(0, tmp_path), tmp_path)
    try:
        procs.start("serve", [ros2, str(SCRIPT), "serve", str(tmp_path)])
        caller = procs.start("call", [ros2, str(SCRIPT), "call", str(tmp_path)])
        await_output(procs, caller, tmp_path / "called.json", timeout=90.0)
    finally:
        procs.stop_all()
    called = json.loads((tmp_path / "called.json").read_text())
    assert called["tf"] == ["odom", "base_link", 1.5]
    assert called["set_pose"] is True
    assert called["from_ll"] == [25.0, 12.5, 4.0]  # after one set_pose call
    official = _official_hashes()
    advertised = called["advertised"]
    tf_type = ["tf2_msgs::msg::dds_::TFMessage_", official["tf2_msgs/msg/TFMessage"]]
    assert advertised["/tf"] == [tf_type]
    for service, ros_name in (("set_pose", "SetPose"), ("fromLL", "FromLL")):
        for part, suffix in (("request", "Request"), ("reply", "Response")):
            name = f"robot_localization/srv/{ros_name}_{suffix}"
            dds_name = f"robot_localization::srv::dds_::{ros_name}_{suffix}_"
            assert advertised[f"{service} {part}"] == [[dds_name, official[name]]]
