"""``roboloc run ... --foxglove 127.0.0.1:PORT`` as a process, read by a real Foxglove client."""

from __future__ import annotations

import math
import os
import signal
import socket
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from roboloc.cli import EXIT_CONFIG, main

from ._client import SUBPROTOCOLS, FoxgloveClient, free_port
from .conftest import NODE

SRC = Path(__file__).resolve().parents[2] / "src"


def _start(args: list[str]) -> subprocess.Popen[str]:
    env = dict(os.environ, PYTHONPATH=str(SRC))
    return subprocess.Popen(
        [sys.executable, "-m", "roboloc.cli", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    )


@pytest.fixture
def processes() -> Iterator[list[subprocess.Popen[str]]]:
    started: list[subprocess.Popen[str]] = []
    yield started
    for process in started:  # stopped by their own PID only
        if process.poll() is None:
            process.send_signal(signal.SIGINT)
            try:
                process.wait(timeout=10)
            except subprocess.TimeoutExpired:
                process.kill()
                process.wait()


def _start_run(
    processes: list[subprocess.Popen[str]], config: Path, log: Path, out: Path, *extra: str
) -> subprocess.Popen[str]:
    """``roboloc run`` of the gated filter over ``log`` into ``out``, waiting for a viewer."""
    process = _start(
        ["run", str(config), "--node", NODE, "--bag", str(log), "-o", str(out),
         "--foxglove-wait", "60", "--quiet", *extra]
    )  # fmt: skip
    processes.append(process)
    return process


def _last_tum(path: Path) -> np.ndarray:
    rows = [line.split() for line in path.read_text().splitlines() if line[:1] not in ("#", "")]
    return np.array([float(v) for v in rows[-1]])


def test_live_run_streams_every_channel(
    tmp_path: Path, gps_log: Path, gated_config: Path, processes: list[subprocess.Popen[str]]
) -> None:
    port = free_port()
    out = tmp_path / "est.tum"
    process = _start_run(
        processes, gated_config, gps_log, out, "--foxglove", f"127.0.0.1:{port}",
        "--foxglove-linger", "3",
    )  # fmt: skip
    client = FoxgloveClient(f"ws://127.0.0.1:{port}")
    assert client.subprotocol in SUBPROTOCOLS
    received = client.read()
    _, stderr = process.communicate(timeout=120)
    assert process.returncode == 0, stderr
    assert f"Foxglove server at ws://127.0.0.1:{port}" in stderr

    channels = received.channels
    schemas = {topic: (c.encoding, c.schema_name) for topic, c in channels.items()}
    assert schemas["/roboloc/pose"] == ("protobuf", "foxglove.PoseInFrame")
    assert schemas["/roboloc/path"] == ("protobuf", "foxglove.PosesInFrame")
    assert schemas["/roboloc/covariance"] == ("protobuf", "foxglove.SceneUpdate")
    assert schemas["/tf"] == ("protobuf", "foxglove.FrameTransforms")
    assert schemas["/roboloc/fix/gps/fix"] == ("protobuf", "foxglove.LocationFix")
    assert schemas["/roboloc/log"] == ("protobuf", "foxglove.Log")
    for sensor in ("wheel/odom", "imu/data"):
        assert schemas[f"/roboloc/measurements/{sensor}"] == ("json", "roboloc.Measurement")
        assert schemas[f"/roboloc/nis/{sensor}"] == ("json", "roboloc.Nis")

    messages = received.messages
    # every estimate arrived (the client subscribed before the run began), the last one last
    poses = messages["/roboloc/pose"]
    estimates = [line for line in out.read_text().splitlines() if not line.startswith("#")]
    assert len(poses) == len(estimates)
    final = _last_tum(out)
    last_time, last = poses[-1]
    assert last["frame_id"] == "odom"
    position = last["pose"]["position"]
    assert [position["x"], position["y"], position["z"]] == pytest.approx(final[1:4], abs=1e-6)
    q = last["pose"]["orientation"]
    assert [q["x"], q["y"], q["z"], q["w"]] == pytest.approx(final[4:8], abs=1e-6)
    assert last_time == pytest.approx(final[0] * 1e9, abs=1e3)

    # the ellipse: a closed line around the pose, at most a few metres across
    _, update = messages["/roboloc/covariance"][-1]
    (entity,) = update["entities"]
    (line,) = entity["lines"]
    xs = [p["x"] for p in line["points"]]
    ys = [p["y"] for p in line["points"]]
    assert len(xs) == 36
    assert np.mean(xs) == pytest.approx(final[1], abs=1e-6)
    assert np.mean(ys) == pytest.approx(final[2], abs=1e-6)
    assert 0.0 < max(xs) - min(xs) < 10.0

    # the fixes: on the simulated datum, with their covariance
    fixes = [m for _, m in messages["/roboloc/fix/gps/fix"]]
    assert len(fixes) > 10
    assert all(abs(f["latitude"]) > 1.0 and len(f["position_covariance"]) == 9 for f in fixes)

    # measurements: both statuses of the gated IMU, values named by state variable
    imu = [m for _, m in messages["/roboloc/measurements/imu/data"]]
    statuses = {m["status"] for m in imu}
    assert {"fused", "rejected"} <= statuses
    assert all(m["rejected"] == (m["status"] == "rejected") for m in imu)
    rejected = [m for m in imu if m["rejected"]]
    assert all(m["nis"] >= m["threshold"] ** 2 for m in rejected if m["threshold"] is not None)
    odom = [m for _, m in messages["/roboloc/measurements/wheel/odom"]]
    assert {"vx", "vy", "vyaw"} <= set(odom[0]["values"])
    nis = [m["nis"] for _, m in messages["/roboloc/nis/wheel/odom"]]
    assert nis and all(math.isfinite(v) and v >= 0 for v in nis)

    # counts: the last ones add up to the measurement messages
    _, counts = messages["/roboloc/counts"][-1]
    assert counts["rejected"]["imu/data"] == len(rejected)
    assert counts["fused"]["wheel/odom"] == len(odom)
    # the transforms: the estimate's and the log's static mounts
    children = {t["child_frame_id"] for _, m in messages["/tf"] for t in m["transforms"]}
    assert {"base_link", "imu_link", "gps"} <= children
    # warnings: the gate's rejections were warned about
    logs = [m for _, m in messages["/roboloc/log"]]
    assert any("rejected" in m["message"] and m["level"] == "WARNING" for m in logs)


def test_client_that_disconnects_mid_run_does_not_stop_it(
    tmp_path: Path, gps_log: Path, gated_config: Path, processes: list[subprocess.Popen[str]]
) -> None:
    port = free_port()
    out = tmp_path / "est.tum"
    process = _start_run(
        processes, gated_config, gps_log, out, "--foxglove", str(port),
        "--foxglove-linger", "0", "--rate", "4",
    )  # fmt: skip
    client = FoxgloveClient(f"ws://127.0.0.1:{port}")
    received = client.read(until_closed=False, limit=50)
    client.close()
    assert sum(len(m) for m in received.messages.values()) == 50
    _, stderr = process.communicate(timeout=120)
    assert process.returncode == 0, stderr
    assert out.is_file() and len(out.read_text().splitlines()) > 100


def test_port_in_use_is_a_configuration_error(
    tmp_path: Path,
    gps_log: Path,
    gated_config: Path,
    capsys: pytest.CaptureFixture[str],
) -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        code = main(
            ["run", str(gated_config), "--node", NODE, "--bag", str(gps_log),
             "--foxglove", f"127.0.0.1:{port}", "--foxglove-linger", "0", "--quiet"]
        )  # fmt: skip
    assert code == EXIT_CONFIG
    err = capsys.readouterr().err
    assert f"127.0.0.1:{port}" in err and "must name a free port" in err
