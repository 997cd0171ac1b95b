"""The live navsat node against a real ROS master, next to the live map-frame filter.

A private ``rosmaster --core`` on a free loopback port, ``/use_sim_time``; ``roboloc ros1`` runs
the map filter of ``examples/gps/dual_ekf_navsat_test1.yaml`` (it fuses ``odometry/gps``; its
subscription queues made deep enough for the whole span, so that a filter slowed down by a
loaded machine falls behind instead of dropping messages);
``roboloc ros1 navsat`` runs the navsat transform with that file's parameters put on the
parameter server under its name, the peer's way (the inputs by remapping ``gps/fix:=/fix``,
``imu/data:=/imu/data``); ``rosbag play --clock --wait-for-subscribers`` plays the first
:data:`SPAN_S` seconds of test1.bag faster than real time; a probe (``_navsat_probe.py``)
records ``odometry/gps``, ``gps/filtered``, ``/fix`` and ``/tf_static`` and then calls
``fromLL``, ``toLL`` and ``datum``.  The live ``odometry/gps`` is compared with the offline
chain (:func:`roboloc.localize.chain.run_chain`) fix by fix.  Every process is started and
stopped by its PID.
"""

from __future__ import annotations

import json
import math
import subprocess
from pathlib import Path

import numpy as np
import pytest

from roboloc.config import load_chain_config
from roboloc.config._yaml import load_yaml_text, read_text
from roboloc.geo import geodesic_distance_m
from roboloc.localize.chain import run_chain

from ._ros import master_call, missing_ros, python, ros_master, wait_for

pytestmark = pytest.mark.integration

ROOT = Path(__file__).resolve().parents[2]
EXAMPLE = ROOT / "examples" / "gps" / "dual_ekf_navsat_test1.yaml"
FILTER = "ekf_se_map"
NAVSAT = "navsat_transform"
IMU_TF = "0 -0.3 0.52 -1.570796327 0 1.570796327 base_link imu_link"
GPS_TF = "0 0 0 0 0 0 base_link gps"
SPAN_S = 75.0  # seconds of test1.bag played (of 395)
RATE = 3.0  # playback speed (x real time)
# Live vs offline odometry/gps and gps/filtered, per fix / estimate (measured: at most 0.3 mm).
# The transform is fitted from the map filter's estimate at each fix's stamp, live and offline
# (a fix newer than every estimate waits for one).  It was 0.1 m while the navsat node took the
# latest odometry/filtered that had arrived (4-8 mm, 6 cm at a load average of 17): up to a tick
# (1/30 s, ~3 cm of driving) older than offline.  Under load the estimate itself could change,
# which no tolerance of this kind covers: the filter's queues of 10 (the example's) dropped
# messages whenever the node fell ~0.1 s behind at 3x, and rosbag's fixed 1 s start delay (-d 1)
# lost the first messages when the subscribers were slow to connect.  Hence QUEUE and
# --wait-for-subscribers.
TOLERANCE_M = 0.01
PROBE = Path(__file__).with_name("_navsat_probe.py")
QUEUE = 10_000  # messages a filter subscription may hold (more than the span has)


@pytest.fixture
def ros() -> None:
    reason = missing_ros()
    if reason is not None:
        pytest.skip(reason)


def _navsat_params() -> dict[str, object]:
    data = load_yaml_text(read_text(EXAMPLE), source=str(EXAMPLE))
    assert isinstance(data, dict)
    params = dict(data[NAVSAT])
    # the peer's way: the inputs by remapping, not roboloc's gps_topic / imu_topic
    del params["gps_topic"], params["imu_topic"]
    return params


def _deep_filter_file(path: Path) -> Path:
    """The example's map filter alone, its subscriptions' queues deep (JSON is YAML)."""
    data = load_yaml_text(read_text(EXAMPLE), source=str(EXAMPLE))
    assert isinstance(data, dict)
    params = dict(data[FILTER])
    for key in [k for k in params if k.endswith("_queue_size")]:
        params[key] = QUEUE
    path.write_text(json.dumps({FILTER: params}))
    return path


def _subscribed(uri: str, node: str, topics: list[str], proc: subprocess.Popen[bytes]) -> bool:
    if proc.poll() is not None:
        raise AssertionError(f"{node} ended with exit code {proc.returncode}")
    _, subscribers, _ = master_call(uri, "getSystemState")
    by_topic = {topic: nodes for topic, nodes in subscribers}
    return all(f"/{node}" in by_topic.get(topic, []) for topic in topics)


def test_live_navsat_matches_the_offline_chain(ros: None, peer_data: Path, tmp_path: Path) -> None:
    bag = peer_data / "test1.bag"
    roboloc = Path(python()).with_name("roboloc")
    with ros_master(tmp_path) as (procs, uri):
        master_call(uri, "setParam", "/use_sim_time", True)
        for key, value in _navsat_params().items():
            master_call(uri, "setParam", f"/{NAVSAT}/{key}", value)
        # argparse takes the options before the positional arguments (or right after CONFIG)
        ekf = procs.start(
            "ekf",
            [str(roboloc), "ros1", "--node", FILTER, "--static-tf", IMU_TF,
             str(_deep_filter_file(tmp_path / "ekf_se_map.yaml")), f"__name:={FILTER}"],
        )  # fmt: skip
        navsat = procs.start(
            "navsat",
            [str(roboloc), "ros1", "--static-tf", IMU_TF, "--static-tf", GPS_TF, "navsat",
             f"__name:={NAVSAT}", "gps/fix:=/fix", "imu/data:=/imu/data"],
        )  # fmt: skip
        try:
            ekf_topics = ["/husky_velocity_controller/odom", "/odometry/gps", "/imu/data"]
            wait_for("the filter", lambda: _subscribed(uri, FILTER, ekf_topics, ekf), timeout=90.0)
            navsat_topics = ["/odometry/filtered", "/fix", "/imu/data"]
            wait_for(
                "the navsat node",
                lambda: _subscribed(uri, NAVSAT, navsat_topics, navsat),
                timeout=90.0,
            )
            probe = procs.start("probe", [python(), str(PROBE), str(tmp_path)])
            wait_for("the probe", (tmp_path / "ready").exists, timeout=60.0)
            player = procs.start(
                "rosbag",
                ["rosbag", "play", "--clock", "-r", str(RATE), "--wait-for-subscribers",
                 "-u", str(SPAN_S), "-q", str(bag)],
            )  # fmt: skip
            player.wait(timeout=SPAN_S / RATE + 120.0)
            assert player.returncode == 0, procs.log("rosbag")
            (tmp_path / "bag_done").write_text("done")
            probe.wait(timeout=120.0)
            assert probe.returncode == 0, procs.log("probe")
            assert ekf.poll() is None, procs.log("ekf")
            assert navsat.poll() is None, procs.log("navsat")
        except (TimeoutError, subprocess.TimeoutExpired, AssertionError) as err:
            raise AssertionError(
                f"{err}\n--- navsat ---\n{procs.log('navsat')}\n--- ekf ---\n{procs.log('ekf')}"
                f"\n--- probe ---\n{procs.log('probe')}"
            ) from err
        assert procs.stop("navsat") is not None
        summary = procs.log("navsat")
    result = json.loads((tmp_path / "probe.json").read_text())

    # odometry/gps appears, in the map frame, finite, with a positive position covariance
    live = result["gps_odometry"]
    assert len(live) > 100, summary
    for m in live:
        assert (m["frame_id"], m["child_frame_id"]) == ("map", "base_link")
        assert all(math.isfinite(v) for v in m["position"])
        cov = np.array(m["covariance"]).reshape(6, 6)
        assert np.all(np.isfinite(cov)) and np.all(np.diag(cov)[:2] > 0.0)
        assert m["position"][2] == 0.0  # zero_altitude

    # ... and close to the offline chain's measurement of the same fix
    offline = run_chain(load_chain_config(EXAMPLE), bag)
    assert offline.navsat is not None
    by_stamp = {m.stamp_ns: m.pose.position for m in offline.navsat.gps_odometry}
    matched = [
        (np.array(m["position"]), by_stamp[m["stamp_ns"]])
        for m in live
        if m["stamp_ns"] in by_stamp
    ]
    assert len(matched) >= 0.95 * len(live)
    gaps = np.array([float(np.hypot(*(a - b)[:2])) for a, b in matched])
    print(
        f"live vs offline odometry/gps over {gaps.size} fixes: median {np.median(gaps):.4f} m, "
        f"max {gaps.max():.4f} m"
    )
    assert gaps.max() < TOLERANCE_M

    # gps/filtered (publish_filtered_gps) appears, near the fixes
    filtered = result["filtered"]
    assert len(filtered) > 100
    fixes = np.array([f["lat_lon"] for f in result["fixes"]])
    for f in filtered:
        lat, lon, _ = f["lat_lon_alt"]
        assert math.isfinite(lat) and math.isfinite(lon)
    last = filtered[-1]["lat_lon_alt"]
    assert geodesic_distance_m(last[0], last[1], *fixes[-1]) < 20.0
    # ... and at the offline chain's filtered fix of the same estimate (same stamp)
    offline_filtered = {round(f.stamp_ns, -3): f for f in offline.navsat.filtered_gps}
    pairs = [
        (f["lat_lon_alt"], offline_filtered[round(f["stamp_ns"], -3)])
        for f in filtered
        if round(f["stamp_ns"], -3) in offline_filtered
    ]
    assert len(pairs) >= 0.5 * len(filtered)
    filtered_gaps = np.array(
        [geodesic_distance_m(a[0], a[1], b.latitude_deg, b.longitude_deg) for a, b in pairs]
    )
    print(
        f"live vs offline gps/filtered over {filtered_gaps.size} estimates: median "
        f"{np.median(filtered_gaps):.4f} m, max {filtered_gaps.max():.4f} m"
    )
    assert filtered_gaps.max() < TOLERANCE_M

    # broadcast_utm_transform: map -> utm on /tf_static
    tfs = result["tf_static_before_datum"]
    assert any(t["parent"] == "map" and t["child"] == "utm" for t in tfs), tfs

    # the services: fromLL of a fix is its odometry/gps position; toLL goes back
    mapped = result["from_ll_last_fix"]
    same = next(m for m in live if m["stamp_ns"] == mapped["stamp_ns"])
    assert np.allclose(mapped["map_point"][:2], same["position"][:2], atol=1e-6)
    assert np.allclose(result["to_ll_back"][:2], mapped["lat_lon"], atol=1e-9)
    assert result["to_ll_nan"].startswith("refused") and "not finite" in result["to_ll_nan"]
    # datum: the world origin is at the datum now, and the new transform is broadcast
    assert np.allclose(result["datum_origin"], [0.0, 0.0, 0.0], atol=1e-6)
    assert result["datum_bad"].startswith("refused")
    assert len(result["tf_static_after_datum"]) > len(tfs)
    # the shutdown summary counts the fixes
    assert "fixes" in summary and "converted" in summary


def test_misspelled_parameter_stops_the_navsat_node(ros: None, tmp_path: Path) -> None:
    roboloc = Path(python()).with_name("roboloc")
    with ros_master(tmp_path) as (procs, uri):
        for key, value in (("frequency", 30.0), ("yaw_ofset", 0.5)):
            master_call(uri, "setParam", f"/navsat/{key}", value)
        node = procs.start("node", [str(roboloc), "ros1", "navsat", "__name:=navsat"])
        try:
            code = node.wait(timeout=60.0)
        finally:
            procs.stop("node")
        log = procs.log("node")
    assert code == 2, log
    assert "Unknown navsat_transform parameter 'yaw_ofset'" in log
    assert "Did you mean 'yaw_offset'?" in log
    assert "/navsat" in log
