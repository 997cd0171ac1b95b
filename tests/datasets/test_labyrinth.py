"""The Labyrinth UWB loader on a synthetic folder and on the real one in ../shared."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from roboloc.config import load_filter_config
from roboloc.config.maps import load_landmark_map
from roboloc.datasets import convert_labyrinth
from roboloc.datasets.labyrinth import dead_reckoning, read_labyrinth
from roboloc.errors import DataError
from roboloc.eval import read_trajectory
from roboloc.localize.runner import run_log
from tests.conftest import SHARED_DATA
from tests.datasets._synthetic import ate_against

LABYRINTH = SHARED_DATA / "labyrinth_uwb"
ANCHORS = {105: (0.0, 0.0), 107: (0.0, 2.4), 108: (2.4, 2.4), 109: (2.4, 0.0)}
HALF = 0.0785


def _write(folder: Path, *, n: int = 240, dt: float = 0.128) -> np.ndarray:
    """A robot on a circle; wheel columns in the data's (swapped) convention."""
    rng = np.random.default_rng(4)
    v, w = 0.3, 0.25
    x, y, yaw = 1.2, 0.4, 0.0
    inputs, truth = [], []
    ids = list(ANCHORS)
    for k in range(n):
        t = 0.128 + k * dt
        aid = ids[k % 4]
        ax, ay = ANCHORS[aid]
        r = math.hypot(x - ax, y - ay) + rng.normal(0.0, 0.05)
        inputs.append(f"range2 {t} {r} 0.01 {ax} {ay} {aid} 0")
        left, right = v - w * HALF, v + w * HALF  # track = 2 * 0.0785
        # the file lists the left wheel first, although its readme says right
        inputs.append(f"odom2diff {t} {left} {right} 0 {HALF} 0.0001 0.0001 0.0001")
        truth.append(f"point2 {t} {x} {y} 0 0 0 0")
        x += v * math.cos(yaw) * dt
        y += v * math.sin(yaw) * dt
        yaw += w * dt
    (folder / "Indoor_UWB_Input.txt").write_text("\n".join(inputs) + "\n", encoding="utf-8")
    (folder / "Indoor_UWB_GT.txt").write_text("\n".join(truth) + "\n", encoding="utf-8")
    return np.array([[float(f) for f in line.split()[1:4]] for line in truth])


def test_synthetic_folder_converts_and_localizes(tmp_path: Path) -> None:
    data = tmp_path / "data"
    data.mkdir()
    truth = _write(data)
    result = convert_labyrinth(data, tmp_path / "out")
    assert result.map is not None
    beacons = load_landmark_map(result.map)
    assert sorted(beacons) == ["105", "107", "108", "109"]
    assert beacons["108"].position == (2.4, 2.4, 0.0)
    config = load_filter_config(result.config)
    assert config.sensor("wheels0").track == pytest.approx(2 * HALF)
    assert read_trajectory(result.truth).orientation is False  # the truth has no heading
    assert result.notes["initial_heading_rad"] == pytest.approx(0.0, abs=0.1)
    run = run_log(config, result.log)
    assert run.topics["/wheels"].fused == len(truth)
    assert ate_against(run.estimates, result.truth, max_dt=0.01) < 0.05


def test_dead_reckoning_conventions(tmp_path: Path) -> None:
    data = tmp_path / "data"
    data.mkdir()
    truth = _write(data)
    _, wheels, _ = read_labyrinth(data)
    start = (float(truth[0, 1]), float(truth[0, 2]), 0.0)
    errors = {}
    for swap in (False, True):
        dr = dead_reckoning(wheels, start, swap=swap, half_track=True)
        errors[swap] = float(np.max(np.hypot(dr[:, 1] - truth[:, 1], dr[:, 2] - truth[:, 2])))
    assert errors[True] < 1e-6 < 0.5 < errors[False]


@pytest.mark.parametrize(
    ("line", "match"),
    [
        ("range2 1.0 2.0 0.01 0 0 105\n", "has 8 fields, got 7"),
        ("imu 1.0 2.0\n", "unknown measurement type 'imu'"),
        ("range2 1.0 nan 0.01 0 0 105 0\n", "NaN or infinite"),
        ("range2 1.0 x 0.01 0 0 105 0\n", "could not convert"),
        ("range2 9.0 2.0 0.01 5 5 105 0\n", "anchor 105 is at"),
    ],
)
def test_bad_lines_are_named(tmp_path: Path, line: str, match: str) -> None:
    data = tmp_path / "data"
    data.mkdir()
    _write(data, n=8)
    path = data / "Indoor_UWB_Input.txt"
    path.write_text(path.read_text() + line, encoding="utf-8")
    with pytest.raises(DataError, match=match):
        convert_labyrinth(data, tmp_path / "out")


def test_missing_files(tmp_path: Path) -> None:
    with pytest.raises(DataError, match="does not exist"):
        convert_labyrinth(tmp_path / "nope", tmp_path / "out")
    with pytest.raises(DataError, match=r"Indoor_UWB_Input.txt does not exist"):
        convert_labyrinth(tmp_path, tmp_path / "out")


@pytest.mark.integration
def test_real_labyrinth(tmp_path: Path) -> None:
    if not (LABYRINTH / "Indoor_UWB_Input.txt").exists():
        pytest.skip(f"Labyrinth data not found at {LABYRINTH}")
    result = convert_labyrinth(LABYRINTH, tmp_path / "out")
    default = load_filter_config(result.config)
    assert default.filter_type == "ukf"  # the start heading is not known (the loader's docs)
    config = replace(default, filter_type="ekf")
    run = run_log(config, result.log)
    fused = ate_against(run.estimates, result.truth, max_dt=0.03)
    # the same configuration without the UWB ranges: dead reckoning in the filter
    wheels_only = tuple(s for s in config.sensors if s.kind == "wheels")
    dr_run = run_log(replace(config, sensors=wheels_only), result.log)
    dr = ate_against(dr_run.estimates, result.truth, max_dt=0.03)
    assert dr <= 0.30
    assert fused < dr
    # the target; measured 0.051 m with the range offset and scale estimated and the
    # motion noise taken from the wheel speeds (0.082 m with the fixed noise before)
    assert fused <= 0.08
    # the estimated offset and scale together explain the ranges' +0.10 m excess (at ~2 m)
    final = run.final
    assert final is not None
    offset = final.x[config.bias_index("range0_bias")]
    scale = final.x[config.bias_index("range0_scale")]
    assert 0.05 <= offset + 2.0 * scale <= 0.15
    ukf = run_log(replace(config, filter_type="ukf"), result.log)  # measured 0.051 m
    assert ate_against(ukf.estimates, result.truth, max_dt=0.03) <= 0.08
