"""``roboloc ros2 navsat``: its services and topics driven by an rclpy client, and its checks."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from ..ros1._ros import Processes
from ._ros2 import ros2_env
from .test_services import _run_with_client

CLIENT = Path(__file__).with_name("_navsat_client.py")

PARAMS = """\
navsat_transform:
  ros__parameters:
    frequency: 10.0
    wait_for_datum: true
    datum: [42.3758, -71.1474, 0.0]
    use_local_cartesian: true
    broadcast_cartesian_transform: true
    magnetic_declination_radians: 0.0
"""


def test_navsat_services_and_topics(ros2: str, tmp_path: Path) -> None:
    params = tmp_path / "navsat.yaml"
    params.write_text(PARAMS)
    node_args = ["navsat", str(params), "--static-tf", "0 0 0 0 0 0 base_link gps"]
    log = _run_with_client(ros2, tmp_path, node_args, CLIENT)
    result = json.loads((tmp_path / "navsat.json").read_text())
    assert result["datum"] == pytest.approx([0.0, 0.0, 0.0], abs=1e-6)
    # yaw 0: the world's x axis points east, so north is +y
    assert result["north"] == pytest.approx([0.0, 10.0, 0.0], abs=1e-3)
    assert result["to_ll"] == pytest.approx(result["north_ll"], abs=1e-9)
    assert result["odometry_gps"] == pytest.approx([3.0, 4.0, 0.0], abs=1e-3)
    # the datum moved 100 m east: the old one is 100 m west of the world origin (to a few mm:
    # the new tangent plane is not the old one's)
    assert result["old_datum_after_move"] == pytest.approx([-100.0, 0.0, 0.0], abs=1e-2)
    frames = {(t[0], t[1]) for t in result["tf_static"]}
    assert ("map", "local_enu") in frames, result["tf_static"]
    assert "navsat transform, heading from datum" in log
    assert "0 converted" not in log  # the closing summary counts the fix
    assert "UTM zone set to 19T from the next transform" in log  # a transform was known


def test_misspelled_navsat_parameter_stops_the_node(ros2: str, tmp_path: Path) -> None:
    params = tmp_path / "navsat.yaml"
    params.write_text(PARAMS.replace("frequency:", "frequncy:"))
    procs = Processes(ros2_env(0, tmp_path), tmp_path)
    try:
        node = procs.start("node", [ros2, "-m", "roboloc.cli", "ros2", "navsat", str(params)])
        code = node.wait(timeout=120.0)
    finally:
        procs.stop_all()
    log = procs.log("node")
    assert code == 2, log
    assert "frequncy" in log and "frequency" in log
