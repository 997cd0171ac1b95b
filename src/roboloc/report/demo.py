"""``roboloc demo``: simulate each scenario, fuse it with its shipped config, evaluate, report.

For every scenario, in ``OUT/<name>/``:

1. :func:`roboloc.sim.simulate` and :func:`roboloc.sim.write_log` -> ``<name>.bag``;
2. :func:`roboloc.config.load_filter_config` of ``examples/sim/<name>.yaml`` and
   :func:`roboloc.runner.run_log` -- exactly what ``roboloc run`` does -- then
   :func:`roboloc.io.write_estimates` -> ``fused.bag`` (with covariance) and ``fused.tum``;
3. the truth, the raw odometry and the position fixes are read back from ``<name>.bag`` and the
   estimate from ``fused.bag`` with :func:`roboloc.eval.readers.read_log_topic`, and compared
   by :func:`roboloc.eval.evaluate`;
4. the plots ``trajectory.png``, ``errors.png``, ``nees.png``.

Then ``OUT/summary.json`` (one object per scenario) and ``OUT/report.html``.
"""

from __future__ import annotations

import json
import math
import os
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from roboloc.config import load_filter_config
from roboloc.errors import ConfigError, DataError
from roboloc.eval import evaluate, read_trajectory, recovery_time
from roboloc.eval.evaluate import Evaluation
from roboloc.eval.readers import read_log_topics
from roboloc.eval.trajectory import Trajectory
from roboloc.io import write_estimates
from roboloc.runner import RunResult, run_log
from roboloc.sim import SimulatedRun, get_scenario, simulate, write_log
from roboloc.sim.scenarios import Scenario

__all__ = [
    "DEFAULT_CONFIG_DIR",
    "KIDNAP_RECOVERY_LIMIT_S",
    "KIDNAP_RECOVERY_THRESHOLD_M",
    "ScenarioReport",
    "default_config_dir",
    "evaluate_scenario",
    "run_demo",
    "write_summary",
]

#: The kidnap check: back within this distance ...
KIDNAP_RECOVERY_THRESHOLD_M = 1.0
#: ... within this many seconds of the first position fix after the kidnap ...
KIDNAP_RECOVERY_LIMIT_S = 10.0
#: ... and staying within it for this long (or to the end of the run).
KIDNAP_RECOVERY_HOLD_S = 5.0
#: How far apart an estimate and a truth sample may be to be compared (the truth is at 50 Hz
#: on the same clock as every sensor, so pairs match exactly).
MAX_DT_S = 0.005


def default_config_dir() -> Path:
    """``examples/sim`` of the source tree this module belongs to."""
    return Path(__file__).resolve().parents[3] / "examples" / "sim"


DEFAULT_CONFIG_DIR = default_config_dir()


@dataclass
class ScenarioReport:
    """Everything the report shows for one scenario."""

    scenario: Scenario
    directory: Path
    run: SimulatedRun
    result: RunResult
    fused: Evaluation
    odometry: Evaluation
    fused_se2_ate_m: float
    odometry_se2_ate_m: float
    truth: Trajectory
    raw_odometry: Trajectory
    fixes: Trajectory | None
    kidnap: dict[str, Any] | None
    wall_s: dict[str, float] = field(default_factory=dict)
    plots: dict[str, Path] = field(default_factory=dict)

    @property
    def checks(self) -> dict[str, bool]:
        """The pass/fail checks of the issue that apply to this scenario."""
        out = {
            "fused_ate_at_most_half_odometry": self.fused.ate.rmse <= 0.5 * self.odometry.ate.rmse
        }
        if self.kidnap is not None:
            recovery = self.kidnap["recovery_time_s"]
            out["kidnap_recovered_within_10s"] = (
                recovery is not None and recovery <= KIDNAP_RECOVERY_LIMIT_S
            )
        test = self.fused.nees_position_test
        if self.scenario.noise_matches_filter and test is not None:
            out["nees_position_within_95_bounds"] = test.within
        return out

    def to_dict(self) -> dict[str, Any]:
        position = self.fused.nees_position_test
        pose = self.fused.nees_pose_test
        measurements = {}
        for topic, stats in sorted(self.result.topics.items()):
            decided = stats.fused + stats.rejected
            measurements[topic] = {
                "messages": stats.read,
                "measurements": stats.measurements,
                "fused": stats.fused,
                "rejected": stats.rejected,
                "rejected_percent": 100.0 * stats.rejected / decided if decided else 0.0,
                "dropped": dict(stats.dropped),
            }
        rpe = {f"{r.delta:g}{r.unit}": r.translation_rmse for r in self.fused.rpe}
        return {
            "name": self.scenario.name,
            "description": self.scenario.description,
            "duration_s": self.run.truth.duration_s,
            "ate_rmse_fused_m": self.fused.ate.rmse,
            "ate_rmse_odometry_m": self.odometry.ate.rmse,
            "ate_rmse_fused_se2_aligned_m": self.fused_se2_ate_m,
            "ate_rmse_odometry_se2_aligned_m": self.odometry_se2_ate_m,
            "final_error_m": self.fused.final_error_m,
            "final_error_odometry_m": self.odometry.final_error_m,
            "heading_rmse_fused_deg": self.fused.heading_rmse_deg,
            "heading_rmse_odometry_deg": self.odometry.heading_rmse_deg,
            "rpe_translation_rmse_fused_m": rpe,
            "nees_position_mean": None if position is None else position.mean,
            "nees_position_dof": None if position is None else position.dof,
            "nees_position_bounds": None if position is None else [position.lower, position.upper],
            "nees_position_effective_samples": (
                None if position is None else position.effective_samples
            ),
            "nees_position_verdict": None if position is None else position.verdict,
            "nees_pose_mean": None if pose is None else pose.mean,
            "nees_pose_bounds": None if pose is None else [pose.lower, pose.upper],
            "filter_noise_matches_simulator": self.scenario.noise_matches_filter,
            "estimates": len(self.result.estimates),
            "evaluated_pairs": self.fused.ate.pairs,
            "measurements": measurements,
            "kidnap": self.kidnap,
            "checks": self.checks,
            "wall_time_s": self.wall_s,
            "files": {k: str(v) for k, v in sorted(self.plots.items())},
        }


def _kidnap_summary(
    run: SimulatedRun, fused: Evaluation, fixes: Trajectory | None
) -> dict[str, Any] | None:
    if not run.kidnaps:
        return None
    event = run.kidnaps[0]
    t_kidnap = run.stamp_s(event.t_s)
    first_fix = None
    if fixes is not None:
        later = fixes.stamps[fixes.stamps >= t_kidnap]
        first_fix = float(later[0]) if later.size else None
    recovery = None
    if first_fix is not None:
        recovery = recovery_time(
            fused.aligned.stamps,
            fused.ate.errors,
            start_s=first_fix,
            threshold=KIDNAP_RECOVERY_THRESHOLD_M,
            hold_s=KIDNAP_RECOVERY_HOLD_S,
        )
    start = run.stamp_s(0.0)
    return {
        "time_s": t_kidnap - start,
        "displacement_m": math.hypot(event.dx_m, event.dy_m),
        "rotation_deg": math.degrees(event.dyaw_rad),
        "first_fix_after_s": None if first_fix is None else first_fix - start,
        "recovery_threshold_m": KIDNAP_RECOVERY_THRESHOLD_M,
        "recovery_time_s": recovery,
    }


def evaluate_scenario(
    scenario: str | Scenario,
    out_dir: str | os.PathLike[str],
    *,
    seed: int,
    config_dir: str | os.PathLike[str] | None = None,
    plots: bool = True,
) -> ScenarioReport:
    """Simulate, fuse, evaluate and plot one scenario into ``out_dir/<name>/``.

    ``scenario`` is a shipped scenario's name or a :class:`~roboloc.sim.scenarios.Scenario`;
    its configuration is ``config_dir/<name>.yaml``.

    Raises:
        ConfigError: for an unknown scenario or a missing / invalid configuration.
        DataError: when writing or reading a log fails.
    """
    if isinstance(scenario, str):
        scenario = get_scenario(scenario)
    name = scenario.name
    configs = Path(config_dir) if config_dir is not None else default_config_dir()
    config_path = configs / f"{name}.yaml"
    if not config_path.is_file():
        raise ConfigError(
            f"The configuration {config_path} of scenario {name!r} does not exist; "
            "pass the folder of the shipped configurations with --config-dir."
        )
    directory = Path(out_dir) / name
    directory.mkdir(parents=True, exist_ok=True)
    wall: dict[str, float] = {}
    started = time.perf_counter()
    run = simulate(scenario, np.random.default_rng(seed))
    log_path = directory / f"{name}.bag"
    write_log(log_path, run)
    wall["simulate"] = time.perf_counter() - started

    started = time.perf_counter()
    config = load_filter_config(config_path)
    result = run_log(config, log_path)
    if result.final is None:
        raise DataError(f"Scenario {name!r}: no measurement could be fused.")
    fused_log = directory / "fused.bag"
    for target in (fused_log, directory / "fused.tum"):
        write_estimates(
            target,
            result.estimates,
            world_frame=config.world_frame,
            base_link_frame=config.base_link_frame_output,
        )
    wall["fuse"] = time.perf_counter() - started

    started = time.perf_counter()
    topics = [scenario.ground_truth.topic, scenario.odometry.topic]
    if scenario.fix is not None:
        topics.append(scenario.fix.topic)
    logged = read_log_topics(log_path, topics)
    truth = logged[scenario.ground_truth.topic]
    raw_odometry = logged[scenario.odometry.topic]
    fixes = None if scenario.fix is None else logged[scenario.fix.topic]
    estimate = read_trajectory(fused_log, topic="/odometry/filtered")
    fused = evaluate(estimate, truth, align="none", max_dt=MAX_DT_S, planar=True)
    odometry = evaluate(raw_odometry, truth, align="none", max_dt=MAX_DT_S, planar=True)
    fused_se2 = evaluate(estimate, truth, align="se2", max_dt=MAX_DT_S, planar=True)
    odometry_se2 = evaluate(raw_odometry, truth, align="se2", max_dt=MAX_DT_S, planar=True)
    kidnap = _kidnap_summary(run, fused, fixes)
    wall["evaluate"] = time.perf_counter() - started

    report = ScenarioReport(
        scenario=scenario,
        directory=directory,
        run=run,
        result=result,
        fused=fused,
        odometry=odometry,
        fused_se2_ate_m=fused_se2.ate.rmse,
        odometry_se2_ate_m=odometry_se2.ate.rmse,
        truth=truth,
        raw_odometry=raw_odometry,
        fixes=fixes,
        kidnap=kidnap,
        wall_s=wall,
        plots={"log": log_path, "estimate": fused_log, "estimate_tum": directory / "fused.tum"},
    )
    if plots:
        started = time.perf_counter()
        _plot(report)
        wall["plots"] = time.perf_counter() - started
    return report


def _plot(report: ScenarioReport) -> None:
    from roboloc.report.plots import Marker, Span, plot_errors, plot_nees, plot_trajectories

    run, name, directory = report.run, report.scenario.name, report.directory
    t0 = run.stamp_s(0.0)
    spans: list[Span] = []
    if report.scenario.fix is not None:
        spans = [
            Span(run.stamp_s(a), run.stamp_s(b), "position-fix outage")
            for a, b in report.scenario.fix.outages
        ]
    markers = [Marker(run.stamp_s(k.t_s), "kidnap") for k in run.kidnaps]
    kidnap_xy = []
    for k in run.kidnaps:
        index = int(np.searchsorted(run.truth.t, k.t_s))
        kidnap_xy.append((float(run.truth.x[index]), float(run.truth.y[index]), "kidnapped to"))
    paths = {
        "trajectory_png": directory / "trajectory.png",
        "errors_png": directory / "errors.png",
        "nees_png": directory / "nees.png",
    }
    plot_trajectories(
        paths["trajectory_png"],
        title=f"{name}: top view",
        truth=report.truth,
        estimate=report.fused.aligned,
        odometry=report.raw_odometry,
        fixes=report.fixes,
        markers_xy=kidnap_xy,
    )
    plot_errors(
        paths["errors_png"],
        report.fused,
        title=f"{name}: estimate error with the filter's ±3σ bounds",
        t0=t0,
        spans=spans,
        markers=markers,
    )
    plot_nees(
        paths["nees_png"],
        report.fused,
        title=f"{name}: position NEES (x, y)",
        t0=t0,
        spans=spans,
        markers=markers,
    )
    report.plots.update(paths)


def write_summary(path: str | os.PathLike[str], reports: Sequence[ScenarioReport]) -> None:
    """``summary.json``: a list with one object per scenario."""
    text = json.dumps([r.to_dict() for r in reports], indent=2, allow_nan=False)
    Path(path).write_text(text + "\n", encoding="utf-8")


def run_demo(
    names: Sequence[str],
    out_dir: str | os.PathLike[str],
    *,
    seed: int = 1,
    config_dir: str | os.PathLike[str] | None = None,
    plots: bool = True,
    progress: Callable[[str], None] | None = None,
) -> list[ScenarioReport]:
    """Run :func:`evaluate_scenario` for each name, then write summary.json and report.html."""
    out = Path(out_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise DataError(f"Cannot create the output folder {out}: {err}") from err
    for name in names:
        get_scenario(name)  # fail on a misspelled name before any work
    reports: list[ScenarioReport] = []
    for name in names:
        if progress is not None:
            progress(name)
        reports.append(evaluate_scenario(name, out, seed=seed, config_dir=config_dir, plots=plots))
    write_summary(out / "summary.json", reports)
    if plots:
        from roboloc.report.html import write_html_report

        write_html_report(out / "report.html", reports, seed=seed)
    return reports
