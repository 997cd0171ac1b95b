"""Issue 3 on real data: MRCLAM dataset 6, robot 1, odometry-only dead reckoning through
`roboloc run`, evaluated by `roboloc eval --json` against the Vicon truth."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import yaml

from roboloc.cli import EXIT_CONFIG, main
from roboloc.config import load_filter_config
from tests.conftest import SHARED_DATA
from tests.datasets._synthetic import write_mrclam

MRCLAM = SHARED_DATA / "mrclam_ds6"


def _convert_run_eval(
    source: Path, robot: int, out: Path, capsys: pytest.CaptureFixture[str]
) -> dict[str, object]:
    argv = ["dataset", "convert", "mrclam", str(source), "--robot", str(robot), "--odometry-only",
            "--output", str(out), "--quiet"]  # fmt: skip
    assert main(argv) == 0
    estimate = out / "est.tum"
    run = ["run", str(out / "config.yaml"), "--bag", str(out / "log.mcap"), "--output",
           str(estimate), "--quiet"]  # fmt: skip
    assert main(run) == 0
    capsys.readouterr()
    assert main(["eval", "--estimate", str(estimate), "--reference", str(out / "truth.tum"),
                 "--json"]) == 0  # fmt: skip
    result: dict[str, object] = json.loads(capsys.readouterr().out)
    return result


def test_odometry_only_config_fuses_nothing_but_the_odometry(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    data = tmp_path / "data"
    data.mkdir()
    write_mrclam(data, robot=3, lag_s=0.2, duration_s=40.0)
    result = _convert_run_eval(data, 3, tmp_path / "out", capsys)
    config = load_filter_config(tmp_path / "out" / "config.yaml")
    assert [s.topic for s in config.sensors] == ["/odom_cmd"]
    notes = yaml.safe_load((tmp_path / "out" / "conversion.yaml").read_text())["notes"]
    assert notes["configuration"] == "odometry only (dead reckoning)"
    assert isinstance(result["ate_rmse_m"], float) and result["pairs"]
    # the other datasets have no odometry-only variant
    assert main(["dataset", "convert", "labyrinth", str(data), "--odometry-only",
                 "-o", str(tmp_path / "x")]) == EXIT_CONFIG  # fmt: skip
    assert "--odometry-only is an MRCLAM option" in capsys.readouterr().err


@pytest.mark.integration
def test_robot1_dead_reckoning_against_vicon(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    if not (MRCLAM / "Robot1_Odometry.dat").exists():
        pytest.skip(f"MRCLAM data not found at {MRCLAM}")
    result = _convert_run_eval(MRCLAM, 1, tmp_path / "dr", capsys)
    ate = result["ate_rmse_m"]
    assert isinstance(ate, float)
    # dead reckoning drifts by metres in 770 s (the data's README: about 2.7 m; docs/evaluation.md
    # explains the difference); the fused EKF's target is 0.16 m, so this is no fused estimate
    assert 2.0 <= ate <= 3.0, ate
    assert isinstance(result["pairs"], int) and result["pairs"] > 10_000
    assert result["align"] == "none"
