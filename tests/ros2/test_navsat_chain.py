"""The navsat chain live over ROS 2 against the offline chain, on the first 75 s of test1.bag.

The peer's dual_ekf_navsat_example.yaml layout with test1.bag's topics
(``examples/gps/dual_ekf_navsat_test1.yaml``, as the ROS 1 live test runs it) written as a ROS 2
parameter file: ``roboloc ros2`` runs its map-frame filter ``ekf_se_map`` (it fuses
``odometry/gps``), ``roboloc ros2 navsat`` its ``navsat_transform`` with the inputs remapped the
peer's way (``gps/fix:=/fix``, ``imu/data:=/imu/data``), both on ``use_sim_time``.  test1.bag,
converted to a ROS 2 bag with rosbags, is played by the rclpy player (``_player.py``) with
``/clock`` at 2x, once the navsat node sees the filter's ``odometry/filtered`` publisher (its
``/diagnostics``); a probe (``_gps_probe.py``) records every ``odometry/gps`` (and the
``odometry/filtered`` the navsat node was given), which is compared with the offline chain's
(:func:`roboloc.localize.chain.run_chain`) measurement of the same fix, matched by stamp:
within 1 cm (issue 14).

Two things make the live chain equal the offline one whatever the load.  The filter runs with
its default reorder window (0.25 s): test1.bag's IMU is logged 36 ms after its stamp, after
the odometry of the same instant, so live (``/clock`` follows the log time) most IMU messages
come after the filter has fused a newer one; within the window they are fused in stamp order,
as offline (with ``--reorder-window 0`` about 6,000 of 8,000 measurements were fused late,
without prediction, and the filter's own estimate drifted 0.4-0.8 m from the offline one in
the first 14 s).  And the navsat transform pairs each fix with the filter's estimate at the
fix's stamp, holding a fix newer than every estimate until one at or after it arrives
(:class:`~roboloc.sensing.odometry_history.FixHold`), in both chains; with the latest
estimate received (the peer's way) the GPS course started on later fixes whenever the filter's
first estimates reached the navsat node late (0.49 m median in a loaded ``make test``).
"""

from __future__ import annotations

import json
import math
import re
import subprocess
from pathlib import Path

import numpy as np
import pytest

from roboloc.config import load_chain_config
from roboloc.config._yaml import load_yaml_text, read_text
from roboloc.localize.chain import run_chain

from ..conftest import PEER
from ..ros1._ros import Processes, wait_for
from ..ros1.test_navsat_node import (
    EXAMPLE,
    FILTER,
    GPS_TF,
    IMU_TF,
    NAVSAT,
    QUEUE,
    SPAN_S,
)
from ._ros2 import convert_to_ros2, ros2_env

pytestmark = pytest.mark.integration

RATE = 2.0
PLAYER = Path(__file__).with_name("_player.py")
PROBE = Path(__file__).with_name("_gps_probe.py")
GPS_ODOMETRY = "/odometry/gps"
#: live against offline, per fix (issue 14; measured: at most 0.3 mm)
LIVE_TOLERANCE_M = 0.01
FILTERED = "/odometry/filtered"  # recorded too, to tell what the navsat node was given


@pytest.fixture(scope="module")
def bag1_ros2(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """test1.bag as a ROS 2 bag (sqlite3) with Jazzy's message definitions."""
    if not (PEER / "test1.bag").exists():
        pytest.skip(f"robot_localization regression data not found at {PEER}")
    return convert_to_ros2(PEER / "test1.bag", tmp_path_factory.mktemp("bag1") / "test1")


def _ros2_value(value: object) -> object:
    """A parameter value as rclpy reads it: a list of numbers all floats (rcl's YAML parser
    takes only lists of one type; the example mixes ``0`` and ``0.001``)."""
    if isinstance(value, list) and any(isinstance(v, float) for v in value):
        return [float(v) for v in value]
    return value


def _params_file(path: Path) -> Path:
    """The example's map filter and navsat transform as a ROS 2 parameter file (JSON is YAML).

    The navsat inputs come by remapping, the peer's way, not by roboloc's ``gps_topic`` /
    ``imu_topic``.
    """
    data = load_yaml_text(read_text(EXAMPLE), source=str(EXAMPLE))
    assert isinstance(data, dict)
    navsat = {k: v for k, v in data[NAVSAT].items() if k not in ("gps_topic", "imu_topic")}
    nodes = {FILTER: data[FILTER], NAVSAT: navsat}
    params = {
        name: {"ros__parameters": {k: _ros2_value(v) for k, v in values.items()}}
        for name, values in nodes.items()
    }
    path.write_text(json.dumps(params, indent=1))
    return path


def test_live_navsat_chain_matches_the_offline_chain(
    ros2: str, peer_data: Path, bag1_ros2: Path, tmp_path: Path
) -> None:
    params = _params_file(tmp_path / "navsat_chain.yaml")
    chain = load_chain_config(EXAMPLE)
    config = next(c for c in chain.filters if c.node_name == FILTER)
    deep = [a for s in config.sensors for a in ("-p", f"{s.name}_queue_size:={QUEUE}")]
    sim = ["-p", "use_sim_time:=true"]
    topics = ["/husky_velocity_controller/odom", "/imu/data", "/fix"]
    procs = Processes(ros2_env(0, tmp_path), tmp_path)
    roboloc = [ros2, "-m", "roboloc.cli", "ros2"]
    try:
        procs.start("ekf", [*roboloc, "--static-tf", IMU_TF,
                            "--ros-args", "--params-file",
                            str(params), "-r", f"__node:={FILTER}", *sim, *deep])  # fmt: skip
        procs.start("navsat", [*roboloc, "--static-tf", IMU_TF, "--static-tf", GPS_TF, "navsat",
                               "--ros-args", "--params-file", str(params), "-r",
                               f"__node:={NAVSAT}", "-r", "gps/fix:=/fix", "-r",
                               "imu/data:=/imu/data", *sim])  # fmt: skip
        procs.start("probe", [ros2, str(PROBE), str(tmp_path), GPS_ODOMETRY, FILTERED])
        wait_for("the probe", (tmp_path / "ready").exists, timeout=60.0)
        # every sensor topic subscribed by its node (/fix: the navsat node, which subscribes
        # odometry/filtered with it); the player waits for the filter to read all it sent
        player = procs.start("player", [ros2, str(PLAYER), str(bag1_ros2), str(RATE),
                                        str(tmp_path), "1", *topics, "--span", str(SPAN_S),
                                        "--drain", FILTER, "--connected", NAVSAT])  # fmt: skip
        player.wait(timeout=SPAN_S / RATE + 600.0)
        assert player.returncode == 0, procs.log("player")
        (tmp_path / "stop").write_text("")
        wait_for("the probe's record", (tmp_path / "gps_probe.json").exists, timeout=60.0)
        for name in ("ekf", "navsat"):
            assert procs.stop(name) == 0, procs.log(name)
    except (TimeoutError, subprocess.TimeoutExpired, AssertionError) as err:
        logs = "".join(f"\n--- {n} ---\n{procs.log(n)}" for n in ("ekf", "navsat", "player"))
        raise AssertionError(f"{err}{logs}") from err
    finally:
        procs.stop_all()
    summary = procs.log("navsat")
    live = json.loads((tmp_path / "gps_probe.json").read_text())[GPS_ODOMETRY]
    # 2.5 fixes a second, the first ~15 s spent on the delay and the course heading
    assert len(live) > 100, summary
    for m in live:
        assert (m["frame_id"], m["child_frame_id"]) == ("map", "base_link")
        assert all(math.isfinite(v) for v in m["position"])
        assert m["position"][2] == 0.0  # zero_altitude
        cov = np.array(m["covariance"]).reshape(6, 6)
        assert np.all(np.diag(cov)[:2] > 0.0)

    offline = run_chain(chain, peer_data / "test1.bag")
    assert offline.navsat is not None
    by_stamp = {m.stamp_ns: m.pose.position for m in offline.navsat.gps_odometry}
    missing = [m["stamp_ns"] for m in live if m["stamp_ns"] not in by_stamp]
    assert not missing, f"live fixes the offline chain did not convert: {missing}"
    gaps = np.array([float(np.linalg.norm(np.array(m["position"]) - by_stamp[m["stamp_ns"]]))
                     for m in live])  # fmt: skip
    print(
        f"live vs offline odometry/gps over {gaps.size} fixes: median {np.median(gaps):.5f} m, "
        f"max {gaps.max():.5f} m"
    )
    assert gaps.max() < LIVE_TOLERANCE_M, f"worst fix {gaps.max():.4f} m off\n{summary}"
    # the same transform (from the GPS course, at the same fix), its heading within 1 mrad
    found = re.search(r"transform from gps_course at t=([\d.]+) s, .* yaw (-?[\d.]+) rad", summary)
    assert found is not None and offline.navsat.transform is not None, summary
    assert float(found[1]) == pytest.approx(offline.navsat.transform.stamp, abs=1e-3)
    assert float(found[2]) == pytest.approx(offline.navsat.transform.yaw_rad, abs=1e-3)
    # every fix of the span the offline chain converted came out live too
    end_ns = live[-1]["stamp_ns"]
    expected = [s for s in by_stamp if live[0]["stamp_ns"] <= s <= end_ns]
    assert len(live) == len(expected), summary
    assert "converted" in summary
