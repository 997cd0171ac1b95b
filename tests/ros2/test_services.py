"""The live ROS 2 node's services, bad input and parameter checks, driven by rclpy clients."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import pytest

from ..ros1._ros import Processes
from ._ros2 import ros2_env

CLIENT = Path(__file__).with_name("_client.py")

PARAMS = """\
ekf:
  ros__parameters:
    frequency: 30.0
    world_frame: odom
    disabled_at_startup: true
    odom0: /odom
    odom0_config: [false, false, false, false, false, false,
                   true, true, false, false, false, true,
                   false, false, false]
"""


def _run_with_client(ros2: str, workdir: Path, node_args: list[str], client: Path) -> str:
    """Run ``roboloc ros2 NODE_ARGS`` and the client script to its end; the node's log.

    The node must still be running when the client is done (nothing it did stopped it), and
    end with exit code 0 when stopped.
    """
    procs = Processes(ros2_env(0, workdir), workdir)
    try:
        node = procs.start("node", [ros2, "-m", "roboloc.cli", "ros2", *node_args])
        driver = procs.start("client", [ros2, str(client), str(workdir)])
        try:
            driver.wait(timeout=300.0)
        except subprocess.TimeoutExpired as err:
            raise AssertionError(f"{err}\n{procs.log('client')}\n{procs.log('node')}") from err
        assert driver.returncode == 0, f"{procs.log('client')}\n--- node ---\n{procs.log('node')}"
        assert node.poll() is None, procs.log("node")
        assert procs.stop("node") == 0, procs.log("node")
    finally:
        procs.stop_all()
    return procs.log("node")


def test_services_and_bad_input(ros2: str, tmp_path: Path) -> None:
    params = tmp_path / "ekf.yaml"
    params.write_text(PARAMS)
    log = _run_with_client(ros2, tmp_path, [str(params)], CLIENT)
    result = json.loads((tmp_path / "client.json").read_text())
    assert result["estimates_while_disabled"] == 0
    assert result["estimates_after_enable"] > 5
    assert result["set_pose"] == pytest.approx([10.0, -5.0, 1.0], abs=1e-3)
    assert result["after_reset"] == pytest.approx([0.0, 0.0, 0.0], abs=1e-3)
    # the set_pose service, in a frame the node knows from /tf_static only
    assert result["set_pose_service"] == pytest.approx([103.0, 2.0, 0.0], abs=1e-3)
    assert result["tf"][:2] == ["odom", "base_link"]  # REP-105, world_frame odom
    assert result["tf"][2:] == pytest.approx([103.0, 2.0, 0.0], abs=1e-3)
    assert result["toggle"] == [True, False, True]  # off, off again (no change), on
    dropped = result["dropped"]
    assert dropped.get("non-finite value", 0) >= 1, dropped
    assert dropped.get("unknown frame", 0) >= 1, dropped
    assert dropped.get("stamp far from receive time", 0) >= 1, dropped  # a stamp jump
    assert result["estimates_at_end"] > result["estimates_after_enable"]
    assert "enabled." in log and "reset." in log


def test_misspelled_parameter_stops_the_node(ros2: str, tmp_path: Path) -> None:
    procs = Processes(ros2_env(0, tmp_path), tmp_path)
    argv = [ros2, "-m", "roboloc.cli", "ros2", "--ros-args", "-r", "__node:=ekf",
            "-p", "frequency:=30.0", "-p", "odom0:=/odom",
            "-p", "odom0_confg:=[true, true, false, false, false, true, false, false, false, "
            "false, false, false, false, false, false]"]  # fmt: skip
    try:
        node = procs.start("node", argv)
        code = node.wait(timeout=120.0)
    finally:
        procs.stop_all()
    log = procs.log("node")
    assert code == 2, log
    assert "Unknown parameter 'odom0_confg'" in log
    assert "odom0_config" in log  # the suggestion
    assert "/ekf" in log


def test_missing_params_file_is_a_config_error(ros2: str, tmp_path: Path) -> None:
    procs = Processes(ros2_env(0, tmp_path), tmp_path)
    missing = tmp_path / "nope.yaml"
    try:
        node = procs.start("node", [ros2, "-m", "roboloc.cli", "ros2", "--ros-args",
                                    "--params-file", str(missing)])  # fmt: skip
        code = node.wait(timeout=120.0)
    finally:
        procs.stop_all()
    log = procs.log("node")
    assert code == 2, log
    assert str(missing) in log


LIFECYCLE_CLIENT = Path(__file__).with_name("_lifecycle_client.py")


def test_lifecycle_node_publishes_only_while_active(ros2: str, tmp_path: Path) -> None:
    params = tmp_path / "ekf.yaml"
    params.write_text(PARAMS.replace("disabled_at_startup: true", "disabled_at_startup: false"))
    log = _run_with_client(ros2, tmp_path, ["--lifecycle", str(params)], LIFECYCLE_CLIENT)
    result = json.loads((tmp_path / "lifecycle.json").read_text())
    assert result["ok"] == [True, True, True]  # configure, activate, deactivate
    unconfigured, configured, active, deactivated = result["counts"]
    assert (unconfigured, configured) == (0, 0)
    assert active > 10  # 30 Hz for 1.5 s, less start-up
    assert deactivated <= 2  # at most what was on its way when deactivate answered
    assert "managed: waiting for configure" in log
