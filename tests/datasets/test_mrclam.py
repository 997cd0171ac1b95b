"""The MRCLAM loader on a synthetic folder (any robot number) and on robot 1 of ../shared."""

from __future__ import annotations

import shutil
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import yaml

from roboloc.cli import main
from roboloc.config import load_filter_config
from roboloc.config.maps import load_landmark_map
from roboloc.datasets import convert_mrclam
from roboloc.datasets.mrclam import POSITION_NOISE, estimate_command_lag
from roboloc.errors import DataError
from roboloc.io import open_log
from roboloc.localize.runner import run_log
from tests.conftest import SHARED_DATA
from tests.datasets._synthetic import ate_against, write_mrclam

MRCLAM = SHARED_DATA / "mrclam_ds6"


def test_synthetic_robot_converts_and_localizes(tmp_path: Path) -> None:
    data = tmp_path / "data"
    data.mkdir()
    write_mrclam(data, robot=3, lag_s=0.3)
    out = tmp_path / "out"
    result = convert_mrclam(data, 3, out)
    assert result.notes["odometry_lag_s"] == pytest.approx(0.3, abs=0.03)
    assert result.notes["odometry_lag_estimated"] is True
    assert result.dropped == {"other robot": 1, "unknown barcode": 1}
    for name in ("log.mcap", "truth.tum", "landmarks.yaml", "config.yaml", "conversion.yaml"):
        assert (out / name).is_file()
    landmarks = load_landmark_map(out / "landmarks.yaml")
    assert sorted(landmarks) == ["6", "7", "8", "9"]
    assert landmarks["7"].position == (0.0, 3.0, 0.0)
    with open_log(out / "log.mcap") as log:
        assert log.topics["/odom_cmd"].msgtype == "geometry_msgs/msg/TwistWithCovarianceStamped"
        assert log.topics["/landmarks"].msgtype == "roboloc_msgs/msg/LandmarkObservation"
    document = yaml.safe_load((out / "config.yaml").read_text(encoding="utf-8"))
    noise = document["roboloc_ekf"]["ros__parameters"]["process_noise_covariance"]
    assert noise[:2] == [POSITION_NOISE, POSITION_NOISE]  # the position's own random walk
    config = load_filter_config(out / "config.yaml")
    run = run_log(config, out / "log.mcap")
    assert run.topics["/landmarks"].dropped_total == 0
    assert ate_against(run.estimates, out / "truth.tum", max_dt=0.015) < 0.1


def test_lag_estimate_follows_the_data(tmp_path: Path) -> None:
    for lag in (0.0, 0.15, 0.5):
        folder = tmp_path / f"lag{lag}"
        folder.mkdir()
        truth = write_mrclam(folder, robot=1, lag_s=lag, duration_s=40.0, seed=1)
        from roboloc.datasets._common import load_table

        odometry = load_table(folder / "Robot1_Odometry.dat", columns=3, what="odometry")
        assert estimate_command_lag(odometry, truth) == pytest.approx(lag, abs=0.03)


def test_short_overlap_falls_back_to_the_default_lag(tmp_path: Path) -> None:
    data = tmp_path / "data"
    data.mkdir()
    write_mrclam(data, robot=2, lag_s=0.3, duration_s=20.0)
    result = convert_mrclam(data, 2, tmp_path / "out")
    assert result.notes["odometry_lag_estimated"] is False
    assert result.notes["odometry_lag_s"] == 0.2


def test_bad_folders_are_named(tmp_path: Path) -> None:
    with pytest.raises(DataError, match="does not exist"):
        convert_mrclam(tmp_path / "nope", 1, tmp_path / "out")
    data = tmp_path / "data"
    data.mkdir()
    write_mrclam(data, robot=4, lag_s=0.2, duration_s=5.0)
    with pytest.raises(DataError, match=r"Robot1_Odometry.dat.*robots present: Robot4"):
        convert_mrclam(data, 1, tmp_path / "out")
    with pytest.raises(DataError, match="numbered from 1"):
        convert_mrclam(data, 0, tmp_path / "out")
    odometry = data / "Robot4_Odometry.dat"
    odometry.write_text(odometry.read_text() + "1248444100.5\t0.1\n", encoding="utf-8")
    with pytest.raises(DataError, match="expected 3 columns, got 2"):
        convert_mrclam(data, 4, tmp_path / "out")


def test_output_folder_is_not_overwritten(tmp_path: Path) -> None:
    data = tmp_path / "data"
    data.mkdir()
    write_mrclam(data, robot=5, lag_s=0.2, duration_s=10.0)
    convert_mrclam(data, 5, tmp_path / "out")
    with pytest.raises(DataError, match=r"already holds log\.mcap"):
        convert_mrclam(data, 5, tmp_path / "out")


def test_command_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    data = tmp_path / "data"
    data.mkdir()
    write_mrclam(data, robot=2, lag_s=0.2, duration_s=10.0)
    out = tmp_path / "out"
    assert main(["dataset", "convert", "mrclam", str(data), "--robot", "2", "-o", str(out)]) == 0
    assert "odometry_lag_s" in capsys.readouterr().out
    assert main(["dataset", "convert", "mrclam", str(data), "-o", str(tmp_path / "o2")]) == 2
    assert "needs --robot" in capsys.readouterr().err
    assert main(["dataset", "convert", "mrclam", str(tmp_path), "--robot", "2", "-o", "x"]) == 3


@pytest.mark.integration
def test_robot1_of_dataset6(tmp_path: Path) -> None:
    if not (MRCLAM / "Robot1_Odometry.dat").exists():
        pytest.skip(f"MRCLAM data not found at {MRCLAM}")
    result = convert_mrclam(MRCLAM, 1, tmp_path / "out")
    assert 0.1 <= float(str(result.notes["odometry_lag_s"])) <= 0.3
    assert result.dropped["other robot"] > 0
    info = yaml.safe_load((tmp_path / "out" / "conversion.yaml").read_text())
    assert info["messages"] == result.messages
    config = load_filter_config(result.config)
    for filter_type in ("ekf", "ukf"):  # the target for both: ATE <= 0.16 m
        run = run_log(replace(config, filter_type=filter_type), result.log)
        assert ate_against(run.estimates, result.truth, max_dt=0.01) <= 0.16, filter_type


@pytest.mark.integration
def test_robot1_perturbed_as_another_robot(tmp_path: Path) -> None:
    """The one default configuration on robot 1's real data made to look like a worse robot.

    Only robot 1 is in ../shared; robots differ in command lag and range noise, so this run
    numbers the files as robot 4, makes the commands lead by 0.15 s more, adds 0.15 m of range
    noise and replaces 5 % of the ranges with uniform outliers (written to tmp_path).
    """
    if not (MRCLAM / "Robot1_Odometry.dat").exists():
        pytest.skip(f"MRCLAM data not found at {MRCLAM}")
    from roboloc.datasets._common import load_table

    rng = np.random.default_rng(3)
    data = tmp_path / "data"
    data.mkdir()
    for name in ("Landmark_Groundtruth.dat", "Barcodes.dat"):
        shutil.copy(MRCLAM / name, data / name)
    shutil.copy(MRCLAM / "Robot1_Groundtruth.dat", data / "Robot4_Groundtruth.dat")
    odometry = load_table(MRCLAM / "Robot1_Odometry.dat", columns=3, what="odometry")
    odometry[:, 0] -= 0.15
    np.savetxt(data / "Robot4_Odometry.dat", odometry, fmt="%.3f\t%.6f\t%.6f")
    sightings = load_table(MRCLAM / "Robot1_Measurement.dat", columns=4, what="measurement")
    sightings[:, 2] += rng.normal(0.0, 0.15, len(sightings))
    wrong = rng.random(len(sightings)) < 0.05
    sightings[wrong, 2] = rng.uniform(0.5, 6.0, int(wrong.sum()))
    np.savetxt(data / "Robot4_Measurement.dat", sightings, fmt="%.3f\t%d\t%.4f\t%.4f")

    result = convert_mrclam(data, 4, tmp_path / "out")
    lag = float(str(result.notes["odometry_lag_s"]))
    unperturbed = 0.19  # the lag estimated for robot 1 as it is
    assert lag == pytest.approx(unperturbed + 0.15, abs=0.03)
    config = load_filter_config(result.config)
    for filter_type in ("ekf", "ukf"):  # measured 0.178 m (EKF) and 0.171 m (UKF)
        run = run_log(replace(config, filter_type=filter_type), result.log)
        assert ate_against(run.estimates, result.truth, max_dt=0.01) <= 0.2, filter_type
