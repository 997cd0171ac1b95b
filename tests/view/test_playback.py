"""``roboloc view LOG --estimate E``: the log and the trajectory played onto the view."""

from __future__ import annotations

from collections import Counter
from pathlib import Path

import pytest
from mcap.reader import make_reader

from roboloc.cli import EXIT_CONFIG, main

from ._client import message_class
from .conftest import NODE


def test_view_plays_the_log_and_the_estimate(
    tmp_path: Path, gps_log: Path, gated_config: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    tum = tmp_path / "est.tum"
    run = ["run", str(gated_config), "--node", NODE, "--bag", str(gps_log), "--quiet"]
    assert main([*run, "-o", str(tum)]) == 0
    view = tmp_path / "view.mcap"
    assert main(["view", str(gps_log), "--estimate", str(tum), "--view-mcap", str(view)]) == 0
    assert "not shown (no view of their type): /imu/data" in capsys.readouterr().err

    schemas: dict[str, str] = {}
    counts: Counter[str] = Counter()
    last_estimate = None
    with view.open("rb") as stream:
        for schema, channel, message in make_reader(stream).iter_messages():
            assert schema is not None
            schemas[channel.topic] = schema.name
            counts[channel.topic] += 1
            if channel.topic == "/estimate/pose":
                last_estimate = message_class(schema.name, schema.data).FromString(message.data)
    assert schemas["/estimate/pose"] == "foxglove.PoseInFrame"
    assert schemas["/estimate/path"] == "foxglove.PosesInFrame"
    assert schemas["/log/wheel/odom/pose"] == "foxglove.PoseInFrame"
    assert schemas["/log/ground_truth/odom/path"] == "foxglove.PosesInFrame"
    assert schemas["/roboloc/fix/gps/fix"] == "foxglove.LocationFix"
    assert schemas["/tf"] == "foxglove.FrameTransforms"
    rows = [line.split() for line in tum.read_text().splitlines() if not line.startswith("#")]
    assert counts["/estimate/pose"] == len(rows)
    assert last_estimate is not None and last_estimate.frame_id == "odom"
    assert last_estimate.pose.position.x == pytest.approx(float(rows[-1][1]), abs=1e-9)


def test_view_refuses_foxglove_schemas(gps_log: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["view", str(gps_log), "--foxglove-schemas"]) == EXIT_CONFIG
    assert "'--foxglove-schemas' parameter is for roboloc run" in capsys.readouterr().err
