"""The CMU Plaza loader on a synthetic .mat file and on Plaza 1 in ../shared."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from scipy.io import savemat

from roboloc.config import load_filter_config
from roboloc.config.maps import load_landmark_map
from roboloc.datasets import convert_plaza
from roboloc.errors import DataError
from roboloc.io import open_log
from roboloc.localize.runner import run_log
from tests.conftest import SHARED_DATA
from tests.datasets._synthetic import ate_against

PLAZA = SHARED_DATA / "cmu_plaza" / "Plaza1_.mat"
BEACONS = np.array([[0.0, -20.0, 10.0], [1.0, 20.0, -10.0], [5.0, 20.0, 25.0], [6.0, -20.0, 25.0]])


def _arrays(n: int = 600) -> dict[str, np.ndarray]:
    """A robot on an arc at 5 Hz; ranges in the order they come in the file (not sorted)."""
    rng = np.random.default_rng(8)
    dt, v, w = 0.2, 1.0, 0.05
    t = 3000.0 + dt * np.arange(n)
    x, y, h = np.zeros(n), np.zeros(n), np.zeros(n)
    for i in range(1, n):
        h[i] = h[i - 1] + w * dt
        x[i] = x[i - 1] + v * dt * math.cos(h[i])
        y[i] = y[i - 1] + v * dt * math.sin(h[i])
    gt = np.column_stack((t, x, y, h))
    dr = np.column_stack((t[1:], np.full(n - 1, v * dt), np.diff(h)))
    td = []
    for i in range(3, n, 2):
        b = BEACONS[(i // 2) % 4]
        r = math.hypot(x[i] - b[1], y[i] - b[2]) + rng.normal(0.0, 0.3)
        td.append((t[i] + 0.05, 2.0, b[0], r))
    td[10], td[11] = td[11], td[10]  # out of order, as in Plaza 1
    return {"GT": gt, "DR": dr, "DRp": gt, "TD": np.array(td), "TL": BEACONS}


def test_synthetic_file_converts_and_localizes(tmp_path: Path) -> None:
    mat = tmp_path / "P.mat"
    savemat(mat, _arrays())
    result = convert_plaza(mat, tmp_path / "out")
    assert result.notes["ranges_out_of_order"] == 1
    assert result.map is not None
    assert sorted(load_landmark_map(result.map)) == ["0", "1", "5", "6"]
    with open_log(result.log) as log:
        assert log.topics["/uwb"].msgtype == "roboloc_msgs/msg/RangeObservation"
        stamps = [ns for _, ns, _ in log.messages(["/uwb"])]
    assert stamps == sorted(stamps)
    run = run_log(load_filter_config(result.config), result.log)
    assert run.topics["/odom"].fused == 599
    assert ate_against(run.estimates, result.truth, max_dt=0.01) < 0.5


def test_bad_files_are_named(tmp_path: Path) -> None:
    with pytest.raises(DataError, match="does not exist"):
        convert_plaza(tmp_path / "none.mat", tmp_path / "out")
    junk = tmp_path / "junk.mat"
    junk.write_bytes(b"not a matlab file at all" * 10)
    with pytest.raises(DataError, match=r"Cannot read .* as a MATLAB file"):
        convert_plaza(junk, tmp_path / "out")
    arrays = _arrays(50)
    del arrays["TL"]
    savemat(tmp_path / "a.mat", arrays)
    with pytest.raises(DataError, match="has no TL array"):
        convert_plaza(tmp_path / "a.mat", tmp_path / "out")
    arrays = _arrays(50)
    arrays["DR"] = arrays["DR"][:, :2]
    savemat(tmp_path / "b.mat", arrays)
    with pytest.raises(DataError, match=r"DR must be a table of 3 columns"):
        convert_plaza(tmp_path / "b.mat", tmp_path / "out")
    arrays = _arrays(50)
    arrays["TD"][3, 3] = np.nan
    savemat(tmp_path / "c.mat", arrays)
    with pytest.raises(DataError, match="TD holds NaN"):
        convert_plaza(tmp_path / "c.mat", tmp_path / "out")


@pytest.mark.integration
def test_plaza1(tmp_path: Path) -> None:
    if not PLAZA.exists():
        pytest.skip(f"CMU Plaza data not found at {PLAZA}")
    result = convert_plaza(PLAZA, tmp_path / "out")
    config = load_filter_config(result.config)
    wheels_only = tuple(s for s in config.sensors if s.kind == "twist")
    dr = ate_against(
        run_log(replace(config, sensors=wheels_only), result.log).estimates,
        result.truth,
        max_dt=0.01,
    )
    assert dr < 2.0  # the issue quotes 1.9 m for dead reckoning
    # the targets: ATE <= 1.0 m, max <= 2.5 m (EKF measured 0.39 m and 1.53 m with the
    # range offset, range scale and yaw-rate bias estimated; 3.72 m and 8.43 m without)
    fused = run_log(config, result.log)
    assert fused.final is not None and np.all(np.isfinite(fused.final.x))
    assert ate_against(fused.estimates, result.truth, max_dt=0.01) <= 0.6
    assert ate_against(fused.estimates, result.truth, max_dt=0.01, statistic="max") <= 2.0
    # ranges read about 7 % long in Plaza 1 (a fit against the truth: docs/datasets.md)
    assert 0.05 <= fused.final.x[config.bias_index("range0_scale")] <= 0.09
    # the same configuration with the UKF (measured 0.42 m, max 1.80 m)
    ukf = run_log(replace(config, filter_type="ukf"), result.log)
    assert ukf.final is not None and np.all(np.isfinite(ukf.final.x))
    assert ate_against(ukf.estimates, result.truth, max_dt=0.01) <= 0.6
    assert ate_against(ukf.estimates, result.truth, max_dt=0.01, statistic="max") <= 2.5
    assert 0.05 <= ukf.final.x[config.bias_index("range0_scale")] <= 0.09


def test_command_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from roboloc.cli import main

    mat = tmp_path / "P.mat"
    savemat(mat, _arrays(100))
    assert main(["dataset", "convert", "plaza", str(mat), "-o", str(tmp_path / "out")]) == 0
    assert "ranges_out_of_order: 1" in capsys.readouterr().out
    assert main(["dataset", "convert", "plaza", str(mat), "--robot", "1", "-o", "x"]) == 2
    assert "--robot is an MRCLAM option" in capsys.readouterr().err
