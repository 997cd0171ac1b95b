"""roboloc smooth: the RTS pass over a simulated log and the command's outputs and errors."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from roboloc.cli import EXIT_CONFIG, EXIT_DATA, main
from roboloc.config import load_filter_config
from roboloc.errors import ConfigError, DataError
from roboloc.eval import signal_rmse
from roboloc.io import read_tum, write_records
from roboloc.localize.runner import RunResult, run_log
from roboloc.localize.smooth import smooth_log
from roboloc.sim import SimulatedRun, get_scenario, simulate, write_log
from tests._records import pose_msg, update_vector

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"


def _ate(result: RunResult, run: SimulatedRun) -> float:
    t = np.array([e.stamp for e in result.estimates]) - run.start_ns * 1e-9
    xy = np.array([e.select(("x", "y"))[0] for e in result.estimates])
    ex = signal_rmse(t, xy[:, 0], run.truth.t, run.truth.x)
    ey = signal_rmse(t, xy[:, 1], run.truth.t, run.truth.y)
    return float(np.hypot(ex, ey))


@pytest.fixture(scope="module")
def spin_up(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, SimulatedRun]:
    run = simulate(get_scenario("spin_up"), np.random.default_rng(3))
    log = tmp_path_factory.mktemp("smooth") / "spin_up.bag"
    write_log(log, run)
    return log, run


def test_rts_beats_the_filter_and_keeps_its_stamps(spin_up: tuple[Path, SimulatedRun]) -> None:
    log, run = spin_up
    config = load_filter_config(EXAMPLES / "sim" / "spin_up.yaml")
    filtered = run_log(config, log)
    smoothed = smooth_log(config, log)
    assert [e.stamp for e in smoothed.estimates] == [e.stamp for e in filtered.estimates]
    assert smoothed.extra["smoothing"]["unsmoothed_estimates"] == 0  # type: ignore[index]
    assert _ate(smoothed, run) < 0.85 * _ate(filtered, run)
    # the last estimate has seen everything already: smoothing leaves it as it is
    assert smoothed.final is not None and filtered.final is not None
    np.testing.assert_array_equal(smoothed.final.x, filtered.final.x)
    # and the covariances shrink
    for a, b in zip(smoothed.estimates[::50], filtered.estimates[::50], strict=True):
        assert np.trace(a.P) <= np.trace(b.P) + 1e-12


def test_batch_is_at_least_as_good_as_rts(spin_up: tuple[Path, SimulatedRun]) -> None:
    log, run = spin_up
    config = load_filter_config(EXAMPLES / "sim" / "spin_up.yaml")
    rts = smooth_log(config, log)
    batch = smooth_log(config, log, method="batch")
    assert [e.stamp for e in batch.estimates] == [e.stamp for e in rts.estimates]
    info = batch.extra["smoothing"]
    assert isinstance(info, dict) and info["method"] == "batch" and info["iterations"] >= 1
    assert info["final_cost"] < info["initial_cost"]
    assert _ate(batch, run) <= _ate(rts, run) * 1.001
    for estimate in batch.estimates[::50]:
        assert np.all(np.isfinite(estimate.x)) and np.all(np.linalg.eigvalsh(estimate.P) > 0)


def test_unknown_method_is_a_config_error(spin_up: tuple[Path, SimulatedRun]) -> None:
    config = load_filter_config(EXAMPLES / "sim" / "spin_up.yaml")
    with pytest.raises(ConfigError, match=r"must be one of rts, batch\. Got .lsq."):
        smooth_log(config, spin_up[0], method="lsq")


def test_command_writes_the_smoothed_trajectory(
    spin_up: tuple[Path, SimulatedRun], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "smoothed.tum"
    config = str(EXAMPLES / "sim" / "spin_up.yaml")
    assert main(["smooth", config, "--bag", str(spin_up[0]), "--output", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "smoothed (rts):" in printed and "backward pass" in printed
    times, poses = read_tum(out)
    assert times.size > 100 and np.all(np.isfinite(poses))
    batch = tmp_path / "batch.tum"
    args = ["smooth", config, "--bag", str(spin_up[0]), "--output", str(batch), "--method", "batch"]
    assert main(args) == 0
    printed = capsys.readouterr().out
    assert "smoothed (batch):" in printed and "iterations" in printed
    batch_times, batch_poses = read_tum(batch)
    np.testing.assert_array_equal(batch_times, times)
    assert np.all(np.isfinite(batch_poses))


def test_command_refuses_a_chain_file_and_a_log_without_the_topics(
    spin_up: tuple[Path, SimulatedRun], tmp_path: Path
) -> None:
    chain = str(EXAMPLES / "gps" / "dual_ekf_navsat_test1.yaml")
    assert main(["smooth", chain, "--bag", str(spin_up[0])]) == EXIT_CONFIG
    other = tmp_path / "other.bag"  # no /gps/pose, which the config fuses
    no_fix = dataclasses.replace(get_scenario("spin_up"), fix=None)
    write_log(other, simulate(no_fix, np.random.default_rng(1)))
    config = str(EXAMPLES / "sim" / "spin_up.yaml")
    assert main(["smooth", config, "--bag", str(other)]) == EXIT_DATA


def test_a_log_with_no_fused_measurement_is_a_data_error(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    log = tmp_path / "unusable.bag"
    bad = [pose_msg(1_000_000_000 + k * 20_000_000, (math.nan, 0.0, 0.0)) for k in range(20)]
    write_records(log, [("/pose", m.stamp_ns, m) for m in bad])
    cfg = tmp_path / "ekf.yaml"
    params = {"frequency": 50, "pose0": "/pose", "pose0_config": update_vector("x", "y")}
    cfg.write_text(yaml.safe_dump(params))
    with pytest.raises(DataError, match=r"No measurement of .*unusable\.bag could be fused"):
        smooth_log(load_filter_config(cfg), log, method="batch")
    assert main(["smooth", str(cfg), "--bag", str(log), "--quiet"]) == EXIT_DATA
    assert "could be fused" in capsys.readouterr().err
