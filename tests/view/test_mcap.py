"""The view written into MCAP (``--view-mcap``, ``--output x.mcap --foxglove-schemas``), read
back with the ``mcap`` reader and compared with the run's own counts."""

from __future__ import annotations

import json
import re
from collections import Counter
from pathlib import Path

import pytest
from mcap.reader import make_reader

from roboloc.cli import EXIT_CONFIG, main
from roboloc.config import load_filter_config
from roboloc.io import open_log
from roboloc.localize.runner import run_log
from roboloc.sensing.messages import NavSatFixMsg

from ._client import message_class
from .conftest import NODE

FOXGLOVE_SCHEMAS = {
    "/roboloc/pose": "foxglove.PoseInFrame",
    "/roboloc/path": "foxglove.PosesInFrame",
    "/roboloc/covariance": "foxglove.SceneUpdate",
    "/tf": "foxglove.FrameTransforms",
    "/roboloc/fix/gps/fix": "foxglove.LocationFix",
    "/roboloc/measurements/imu/data": "roboloc.Measurement",
    "/roboloc/measurements/wheel/odom": "roboloc.Measurement",
    "/roboloc/nis/imu/data": "roboloc.Nis",
    "/roboloc/counts": "roboloc.Counts",
}


def _read(path: Path) -> tuple[dict[str, str], Counter[str], dict[str, Counter[str]]]:
    """Schema name per topic, message count per topic, and the measurement statuses."""
    schemas: dict[str, str] = {}
    counts: Counter[str] = Counter()
    statuses: dict[str, Counter[str]] = {}
    with path.open("rb") as stream:
        reader = make_reader(stream)
        for schema, channel, message in reader.iter_messages():
            schemas[channel.topic] = "" if schema is None else schema.name
            counts[channel.topic] += 1
            if channel.topic.startswith("/roboloc/measurements/"):
                topic = "/" + channel.topic.removeprefix("/roboloc/measurements/")
                body = json.loads(message.data)
                statuses.setdefault(topic, Counter())[body["status"]] += 1
    return schemas, counts, statuses


def test_view_mcap_has_the_channels_and_one_message_per_output(
    tmp_path: Path, gps_log: Path, gated_config: Path
) -> None:
    view, tum = tmp_path / "view.mcap", tmp_path / "est.tum"
    args = ["run", str(gated_config), "--node", NODE, "--bag", str(gps_log), "--quiet"]
    assert main([*args, "--view-mcap", str(view), "-o", str(tum)]) == 0
    schemas, counts, statuses = _read(view)
    for topic, name in FOXGLOVE_SCHEMAS.items():
        assert schemas[topic] == name, topic

    result = run_log(load_filter_config(gated_config, node=NODE), gps_log)
    assert counts["/roboloc/pose"] == result.estimate_count
    assert counts["/roboloc/covariance"] == result.estimate_count
    estimates = [line for line in tum.read_text().splitlines() if not line.startswith("#")]
    assert counts["/roboloc/pose"] == len(estimates)
    for topic in ("/imu/data", "/wheel/odom"):
        stats = result.topics[topic]
        assert statuses[topic]["fused"] + statuses[topic]["initialized"] == stats.fused
        assert statuses[topic]["rejected"] == stats.rejected
    assert statuses["/imu/data"]["rejected"] > 0
    assert counts["/roboloc/fix/gps/fix"] == _fix_count(gps_log)
    assert not list(tmp_path.glob("*.part"))


def _fix_count(path: Path) -> int:
    """How many fixes with a position the log has."""
    with open_log(path) as log:
        return sum(
            1
            for topic, _, record in log.messages(["/gps/fix"])
            if topic == "/gps/fix" and isinstance(record, NavSatFixMsg) and record.status >= 0
        )


def test_foxglove_schemas_output_replaces_the_ros_messages(
    tmp_path: Path, gps_log: Path, gated_config: Path
) -> None:
    out = tmp_path / "run.mcap"
    args = ["run", str(gated_config), "--node", NODE, "--bag", str(gps_log), "--quiet"]
    assert main([*args, "-o", str(out), "--foxglove-schemas"]) == 0
    schemas, counts, _ = _read(out)
    assert schemas["/roboloc/pose"] == "foxglove.PoseInFrame"
    assert not any(name.startswith("nav_msgs") for name in schemas.values())
    assert counts["/roboloc/pose"] > 0


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--foxglove-schemas", "-o", "run.tum"], "must come with an --output ending in .mcap"),
        (["--foxglove-schemas"], "must come with an --output ending in .mcap"),
        (["--rate", "2"], "must come with --foxglove"),
        (["--foxglove", "70000"], r"\[HOST:\]PORT with a port from 0 to 65535"),
        (["--foxglove", "host:"], r"\[HOST:\]PORT"),
        (["--foxglove", "0", "--rate", "0"], "'--rate' parameter must be a positive number"),
        (["--view-mcap", "no/such/dir/v.mcap"], "folder of the MCAP file must exist"),
    ],
)
def test_bad_view_options_are_configuration_errors(
    tmp_path: Path,
    gps_log: Path,
    gated_config: Path,
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
    extra: list[str],
    message: str,
) -> None:
    monkeypatch.chdir(tmp_path)
    args = ["run", str(gated_config), "--node", NODE, "--bag", str(gps_log), "--quiet"]
    assert main([*args, "--foxglove-linger", "0", *extra]) == EXIT_CONFIG
    err = capsys.readouterr().err
    assert re.search(message, err), err


def test_smooth_streams_the_smoothed_estimates(
    tmp_path: Path, gps_log: Path, gated_config: Path
) -> None:
    view, tum = tmp_path / "view.mcap", tmp_path / "smoothed.tum"
    args = ["smooth", str(gated_config), "--node", NODE, "--bag", str(gps_log), "--quiet"]
    assert main([*args, "--view-mcap", str(view), "-o", str(tum)]) == 0
    rows = [line.split() for line in tum.read_text().splitlines() if not line.startswith("#")]
    poses = []
    with view.open("rb") as stream:
        for schema, _, message in make_reader(stream).iter_messages(topics=["/roboloc/pose"]):
            assert schema is not None and schema.name == "foxglove.PoseInFrame"
            poses.append(message_class(schema.name, schema.data).FromString(message.data))
    assert len(poses) == len(rows)
    last, final = poses[-1].pose, [float(v) for v in rows[-1]]
    assert [last.position.x, last.position.y] == pytest.approx(final[1:3], abs=1e-6)
    statuses = _read(view)[2]
    assert statuses["/imu/data"]["rejected"] > 0  # the forward pass's measurements are there
