"""The BROAD loader on a synthetic HDF5 trial and on the real files in ../shared."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import numpy.typing as npt
import pytest
from scipy.spatial.transform import Rotation

from roboloc.cli import EXIT_CONFIG, main
from roboloc.config import load_filter_config
from roboloc.datasets import convert_broad
from roboloc.datasets.broad import IMU_TOPIC, MAG_TOPIC, START_S, initial_orientation, read_broad
from roboloc.errors import DataError
from roboloc.eval import evaluate, read_trajectory
from roboloc.io import open_log, write_estimates
from roboloc.localize.runner import run_log
from roboloc.sensing.messages import ImuMsg, MagneticFieldMsg
from tests.conftest import SHARED_DATA

h5py = pytest.importorskip("h5py", reason="the BROAD loader needs h5py (the datasets extra)")

BROAD = SHARED_DATA / "broad"
FloatArray = npt.NDArray[np.float64]
RATE = 100.0
#: the field in ENU (uT): north and down, dip 68 degrees
FIELD_ENU = np.array([0.0, 18.0, -18.0 * math.tan(math.radians(68.0))])


def _trial(n: int = 400, *, yaw0: float = 0.6) -> dict[str, FloatArray]:
    """A level IMU turning about the vertical at 0.5 rad/s; tracking lost for 10 samples."""
    t = np.arange(n) / RATE
    yaw = yaw0 + 0.5 * t
    rot = Rotation.from_euler("z", yaw[:, None])
    q_xyzw = rot.as_quat()
    gyr = np.tile([0.0, 0.0, 0.5], (n, 1))
    acc = np.tile([0.0, 0.0, 9.81], (n, 1))
    mag = rot.inv().apply(FIELD_ENU)
    quat = np.column_stack((q_xyzw[:, 3], q_xyzw[:, :3]))
    quat[200:210] = math.nan
    pos = np.tile([0.1, 0.2, 1.0], (n, 1))
    movement = np.zeros(n, dtype=bool)
    movement[150:350] = True
    return {
        "imu_gyr": gyr,
        "imu_acc": acc,
        "imu_mag": mag,
        "opt_quat": quat,
        "opt_pos": pos,
        "movement": movement,
    }


def _write(path: Path, arrays: dict[str, FloatArray], *, rate: float | None = RATE) -> Path:
    with h5py.File(path, "w") as f:
        for name, values in arrays.items():
            f.create_dataset(name, data=values)
        if rate is not None:
            f.attrs["sampling_rate"] = rate
    return path


def test_synthetic_trial_converts(tmp_path: Path) -> None:
    arrays = _trial()
    arrays["imu_gyr"][5] = math.nan  # one bad IMU sample
    source = _write(tmp_path / "01_synthetic.hdf5", arrays)
    result = convert_broad(source, tmp_path / "out")
    assert result.dropped == {"IMU sample not finite": 1}
    assert result.notes["untracked_samples"] == 10 and result.notes["scored_samples"] == 190
    assert result.messages == 2 * 399 and result.map is None
    with open_log(result.log) as log:
        assert log.topics[IMU_TOPIC].msgtype == "sensor_msgs/msg/Imu"
        assert log.topics[MAG_TOPIC].msgtype == "sensor_msgs/msg/MagneticField"
        records = list(log.messages([IMU_TOPIC, MAG_TOPIC]))
    imu = next(r for _, _, r in records if isinstance(r, ImuMsg))
    field = next(r for _, _, r in records if isinstance(r, MagneticFieldMsg))
    assert imu.orientation_covariance[0, 0] == -1.0  # no orientation
    np.testing.assert_allclose(imu.angular_velocity, [0.0, 0.0, 0.5])
    assert imu.stamp_ns == round(START_S * 1e9)
    np.testing.assert_allclose(field.field_tesla, arrays["imu_mag"][0] * 1e-6, rtol=1e-12)
    truth = read_trajectory(result.truth)
    assert len(truth) == 390
    assert result.scored_truth is not None
    scored = read_trajectory(result.scored_truth)
    assert len(scored) == 190
    assert scored.stamps[0] == pytest.approx(START_S + 150 / RATE)
    expected = Rotation.from_euler("z", 0.6 + 0.5 * 1.5).as_quat()
    assert abs(float(np.dot(scored.q_xyzw[0], expected))) == pytest.approx(1.0, abs=1e-9)


def test_synthetic_trial_runs_and_scores(tmp_path: Path) -> None:
    source = _write(tmp_path / "02_synthetic.hdf5", _trial())
    result = convert_broad(source, tmp_path / "out")
    config = load_filter_config(result.config)
    assert [s.name for s in config.sensors] == ["imu0", "mag0"]
    run = run_log(config, result.log)
    assert run.topics[MAG_TOPIC].fused > 300
    assert result.scored_truth is not None
    estimate = tmp_path / "est.tum"
    write_estimates(estimate, run.estimates, world_frame="map", base_link_frame="base_link")
    evaluation = evaluate(read_trajectory(estimate), read_trajectory(result.scored_truth))
    assert evaluation.orientation is not None
    # the heading follows gyro and magnetometer; the IMU stays level
    assert evaluation.orientation.heading_rmse_deg < 1.0
    assert evaluation.orientation.inclination_rmse_deg < 0.5


@pytest.mark.parametrize(("roll", "pitch", "yaw"), [(0.0, 0.0, 0.3), (0.4, -0.2, -2.0)])
def test_initial_orientation_from_one_sample(roll: float, pitch: float, yaw: float) -> None:
    rot = Rotation.from_euler("ZYX", [yaw, pitch, roll])
    acc = rot.inv().apply([0.0, 0.0, 9.81])
    mag = rot.inv().apply(FIELD_ENU)
    got = initial_orientation(acc, mag)
    np.testing.assert_allclose(got, (roll, pitch, yaw), atol=1e-9)


def test_bad_files_are_named(tmp_path: Path) -> None:
    with pytest.raises(DataError, match="does not exist"):
        read_broad(tmp_path / "missing.hdf5")
    text = tmp_path / "text.hdf5"
    text.write_text("not hdf5", encoding="utf-8")
    with pytest.raises(DataError, match=r"Cannot read .* as an HDF5 file"):
        read_broad(text)
    arrays = _trial(50)
    del arrays["movement"]
    with pytest.raises(DataError, match="has no 'movement' array"):
        read_broad(_write(tmp_path / "a.hdf5", arrays))
    arrays = _trial(50)
    arrays["opt_quat"] = arrays["opt_quat"][:, :3]
    with pytest.raises(DataError, match=r"'opt_quat' must be a table of 4 columns"):
        read_broad(_write(tmp_path / "b.hdf5", arrays))
    with pytest.raises(DataError, match="no 'sampling_rate' attribute"):
        read_broad(_write(tmp_path / "c.hdf5", _trial(50), rate=None))
    with pytest.raises(DataError, match=r"sampling rate must be a number > 0\. Got -1\.0"):
        read_broad(_write(tmp_path / "d.hdf5", _trial(50), rate=-1.0))
    arrays = _trial(50)
    arrays["movement"] = arrays["movement"][:10]
    with pytest.raises(DataError, match="one flag per sample"):
        read_broad(_write(tmp_path / "e.hdf5", arrays))


def test_untracked_trial_and_used_folder(tmp_path: Path) -> None:
    arrays = _trial(50)
    arrays["opt_quat"][:] = math.nan
    with pytest.raises(DataError, match="0 tracked"):
        convert_broad(_write(tmp_path / "a.hdf5", arrays), tmp_path / "out")
    good = _write(tmp_path / "b.hdf5", _trial(50))
    convert_broad(good, tmp_path / "out2")
    with pytest.raises(DataError, match=r"already holds log\.mcap"):
        convert_broad(good, tmp_path / "out2")


@pytest.mark.integration
@pytest.mark.parametrize(
    ("name", "samples", "movement", "untracked", "scored"),
    [
        ("07_undisturbed_fast_rotation_B", 52518, 33617, 1594, 33617),
        ("15_undisturbed_fast_translation_A", 52556, 30226, 86, 30140),
    ],
)
def test_real_trials_read(
    name: str, samples: int, movement: int, untracked: int, scored: int
) -> None:
    path = BROAD / f"{name}.hdf5"
    if not path.is_file():
        pytest.skip(f"real data {path} is absent (../shared/data is not next to the repository)")
    trial = read_broad(path)
    assert trial.rate_hz == pytest.approx(285.714, abs=1e-3)
    assert trial.gyr.shape == (samples, 3) and int(trial.movement.sum()) == movement
    assert int((~trial.tracked).sum()) == untracked
    # BROAD's RMSE skips the movement samples without tracking (NaN); so does truth_movement.tum
    assert int((trial.tracked & trial.movement).sum()) == scored


def test_command_line_convert_and_eval(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    source = _write(tmp_path / "03_synthetic.hdf5", _trial())
    out = tmp_path / "out"
    assert main(["dataset", "convert", "broad", str(source), "--output", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "no map" in printed and "truth_movement.tum" in printed
    assert main(["dataset", "convert", "broad", str(source), "-o", str(tmp_path / "x"),
                 "--robot", "1"]) == EXIT_CONFIG  # fmt: skip
    capsys.readouterr()
    # the truth against itself: every orientation error is zero
    scored = str(out / "truth_movement.tum")
    assert main(["eval", "-e", scored, "-r", scored, "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["pairs"] == 190
    for key in ("rotation_rmse_deg", "heading_rmse_deg", "inclination_rmse_deg"):
        assert result[key] == pytest.approx(0.0, abs=1e-6)


#: the first seconds of trial 07 the next test runs (26.5 s at rest, then fast rotations)
HEAD_S = 60.0
#: bounds of the next test (degrees): the default configuration measured 3.11 total and 2.34
#: inclination (VQF: 2.10 and 1.39 on the same samples; before the accelerometer's low-pass and
#: the heading about the vertical 6.10 and 5.36), with a margin
TOTAL_BOUND_DEG = 4.0
INCLINATION_BOUND_DEG = 3.0


@pytest.mark.integration
def test_real_trial_with_the_default_config_holds_the_orientation(tmp_path: Path) -> None:
    """The first minute of trial 07 (33.5 s of fast rotations after the rest), converted with
    the default configuration, run and scored as BROAD scores: the bounds hold what this
    configuration measured on it, with a margin (docs/datasets.md); VQF is not beaten (2.10
    deg total, 9D, on the same samples)."""
    path = BROAD / "07_undisturbed_fast_rotation_B.hdf5"
    if not path.is_file():
        pytest.skip(f"real data {path} is absent (../shared/data is not next to the repository)")
    trial = read_broad(path)
    n = round(HEAD_S * trial.rate_hz)
    head = {
        "imu_gyr": trial.gyr[:n], "imu_acc": trial.acc[:n], "imu_mag": trial.mag_ut[:n],
        "opt_quat": trial.q_wxyz[:n], "opt_pos": trial.position[:n],
        "movement": trial.movement[:n],
    }  # fmt: skip
    source = _write(tmp_path / "07_head.hdf5", head, rate=trial.rate_hz)
    result = convert_broad(source, tmp_path / "out")
    config = load_filter_config(result.config)
    assert config.process_model == "imu"
    run = run_log(config, result.log)
    assert result.scored_truth is not None
    estimate = tmp_path / "est.tum"
    write_estimates(estimate, run.estimates, world_frame="map", base_link_frame="base_link")
    evaluation = evaluate(read_trajectory(estimate), read_trajectory(result.scored_truth))
    errors = evaluation.orientation
    assert errors is not None
    # every scored sample has an estimate at its stamp (one per IMU sample)
    assert errors.pairs >= int((trial.tracked & trial.movement)[:n].sum())
    assert errors.rotation_rmse_deg < TOTAL_BOUND_DEG
    assert errors.inclination_rmse_deg < INCLINATION_BOUND_DEG
