"""``roboloc demo``: simulate each scenario, fuse it with its shipped config, evaluate, report.

For every scenario, in ``OUT/<name>/``:

1. :func:`roboloc.sim.simulate` and :func:`roboloc.sim.write_log` -> ``<name>.bag``;
2. :func:`roboloc.config.load_filter_config` of ``examples/sim/<name>.yaml`` and
   :func:`roboloc.localize.runner.run_log` -- exactly what ``roboloc run`` does; for a file with
   filters and a navsat transform (``gps_navsat``), :func:`roboloc.config.load_chain_config` and
   :func:`roboloc.localize.chain.run_chain`, as ``roboloc run`` does for such a file, evaluating
   the filter ``roboloc run --output`` writes (the map filter) -- then
   :func:`roboloc.io.write_estimates` -> ``fused.bag`` (with covariance) and ``fused.tum``.
   Every measurement's outcome (with its NIS) goes to an
   :class:`~roboloc.eval.nis.OutcomeCollector`: NIS per sensor and the rejected percentage;
3. the truth, the raw odometry and the position fixes are read back from ``<name>.bag`` and the
   estimate from ``fused.bag`` with :func:`roboloc.eval.readers.read_log_topic`, and compared
   by :func:`roboloc.eval.evaluate`; for a scenario of one filter, the same log smoothed by
   :func:`roboloc.localize.smooth.smooth_log` with each method (``smoothed_<method>.bag``) and
   evaluated the same way;
4. the plots ``trajectory.png``, ``errors.png``, ``nees.png``.

Then ``OUT/summary.json`` (one object per scenario) and ``OUT/report.html``.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from roboloc.config import FilterConfig, load_chain_config, load_filter_config
from roboloc.config.navsat import is_chain_file
from roboloc.core.state import Gaussian
from roboloc.errors import ConfigError, DataError
from roboloc.eval import evaluate, read_trajectory, recovery_time
from roboloc.eval.evaluate import Evaluation
from roboloc.eval.nis import OutcomeCollector, TopicOutcomes
from roboloc.eval.readers import read_log_topics
from roboloc.eval.trajectory import Trajectory
from roboloc.io import write_estimates
from roboloc.localize.chain import ChainResult, run_chain
from roboloc.localize.runner import RunResult, run_log
from roboloc.localize.smooth import SMOOTHING_METHODS, smooth_log
from roboloc.report._adaptive import adaptive_figures, with_adaptive_noise
from roboloc.report.html import write_html_report
from roboloc.sensing.messages import NAVSAT_STATUS_NO_FIX
from roboloc.sim import GpsFix, SimulatedRun, get_scenario, simulate, write_log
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
    outcomes: dict[str, TopicOutcomes] = field(default_factory=dict)
    chain: ChainResult | None = None
    gps: dict[str, Any] | None = None
    wall_s: dict[str, float] = field(default_factory=dict)
    plots: dict[str, Path] = field(default_factory=dict)
    #: the filter's and the smoothers' ATE, max error and NEES (``None``: not smoothed)
    smoothing: dict[str, dict[str, Any]] | None = None
    #: the same log fused with the demo's adaptive-noise setting (``None``: not run)
    adaptive: dict[str, Any] | None = None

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
        if self.gps is not None:
            out["map_ate_at_most_gps_sigma"] = self.fused.ate.rmse <= self.gps["sigma_xy_m"]
            if self.gps["multipath_fixes"]:
                out["multipath_jumps_rejected"] = self.gps["multipath_fixes_fused"] == 0
        return out

    def to_dict(self) -> dict[str, Any]:
        position = self.fused.nees_position_test
        pose = self.fused.nees_pose_test
        measurements = {}
        for topic, stats in sorted(self.result.topics.items()):
            outcomes = self.outcomes.get(topic)
            measurements[topic] = {
                "messages": stats.read,
                "measurements": stats.measurements,
                "fused": stats.fused,
                "rejected": stats.rejected,
                "rejected_percent": 0.0 if outcomes is None else outcomes.rejected_percent,
                "dropped": dict(stats.dropped),
                "outcomes": {} if outcomes is None else outcomes.counts,
                "nis": [] if outcomes is None else [g.to_dict() for g in outcomes.nis],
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
            "gps": self.gps,
            "checks": self.checks,
            "smoothing": self.smoothing,
            "adaptive": self.adaptive,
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


def _collector(config: FilterConfig) -> OutcomeCollector:
    return OutcomeCollector(pinned=config.pinned_state_indices)


def _fuse(
    config_path: Path,
    log_path: Path,
    *,
    adapt: Callable[[FilterConfig], FilterConfig] | None = None,
) -> tuple[FilterConfig, RunResult, OutcomeCollector, ChainResult | None]:
    """What ``roboloc run CONFIG --bag LOG`` runs: one filter, or a chain of filters and a
    navsat transform; the filter whose estimates ``--output`` writes, its outcomes.  ``adapt``
    changes each filter's configuration first (the adaptive-noise setting)."""
    if not is_chain_file(config_path):
        config = load_filter_config(config_path)
        if adapt is not None:
            config = adapt(config)
        collector = _collector(config)
        return config, run_log(config, log_path, on_outcome=collector), collector, None
    chain = load_chain_config(config_path)
    if adapt is not None:
        chain = dataclasses.replace(chain, filters=tuple(adapt(f) for f in chain.filters))
    collectors: dict[str, OutcomeCollector] = {}

    def hook(node: str) -> OutcomeCollector:
        collectors[node] = _collector(chain.filter(node))
        return collectors[node]

    result = run_chain(chain, log_path, on_outcome=hook)
    name = result.output_filter
    return chain.filter(name), result.filters[name], collectors[name], result


def _converted_fixes(result: ChainResult) -> Trajectory | None:
    """The navsat transform's map-frame positions of the fixes (before the filter's gate)."""
    nav = result.navsat
    if nav is None or not nav.gps_odometry:
        return None
    stamps = [m.stamp_ns * 1e-9 for m in nav.gps_odometry]
    positions = [m.pose.position for m in nav.gps_odometry]
    return Trajectory.create(stamps, positions, name="GPS fixes (navsat output)")


def _gps_summary(run: SimulatedRun, fix: GpsFix, result: ChainResult) -> dict[str, Any]:
    """What became of the fixes, and of those inside the scripted multipath windows."""
    nav = result.navsat
    if nav is None:
        raise DataError(f"Scenario {run.scenario.name!r}: the chain has no navsat transform.")
    fused = {
        round(stamp, 6) for stamp, status, _ in nav.outcomes if status in ("fused", "initialized")
    }
    gate = {round(stamp, 6) for stamp, status, _ in nav.outcomes if status == "rejected"}
    converted = {round(m.stamp_ns * 1e-9, 6) for m in nav.gps_odometry}
    # the simulator's own sample times decide what is inside a window, as they did for the fixes
    truth_t = run.truth.t
    in_window = []
    for f in nav.fixes:
        k = round((f.stamp_ns - run.start_ns) * 1e-9 / run.truth.dt_s)
        t_sim = float(truth_t[min(max(k, 0), truth_t.shape[0] - 1)])
        if f.status > NAVSAT_STATUS_NO_FIX and any(a <= t_sim < b for a, b in fix.multipath):
            in_window.append(round(f.stamp_ns * 1e-9, 6))
    gps_topic = nav.topics.get(fix.topic)
    t = nav.transform
    return {
        "sigma_xy_m": fix.sigma_xy_m,
        "datum_lat_lon_deg": [fix.datum_lat_deg, fix.datum_lon_deg],
        "heading_source": None if t is None else t.source,
        "grid": None if t is None else t.grid,
        "fixes": nav.stats.fixes,
        "converted": nav.stats.converted,
        "jumps_rejected": nav.stats.jumps_rejected,
        "gate_rejected": len(gate),
        "fused": len(fused),
        "dropped": {} if gps_topic is None else dict(gps_topic.dropped),
        "multipath_offset_m": fix.multipath_offset_m,
        "multipath_windows_s": [list(w) for w in fix.multipath],
        "multipath_fixes": len(in_window),
        "multipath_fixes_fused": sum(1 for s in in_window if s in fused),
        "multipath_fixes_rejected_as_jumps": sum(1 for s in in_window if s not in converted),
        "multipath_fixes_rejected_by_gate": sum(1 for s in in_window if s in gate),
    }


def _figures(evaluation: Evaluation, wall_s: float | None) -> dict[str, Any]:
    nees = evaluation.nees_position
    return {
        "ate_rmse_m": evaluation.ate.rmse,
        "ate_max_m": evaluation.ate.max,
        "nees_position_mean": None if nees is None else float(np.mean(nees)),
        "wall_s": wall_s,
    }


def _written_and_evaluated(
    path: Path, estimates: Sequence[Gaussian], config: FilterConfig, truth: Trajectory
) -> Evaluation:
    """``estimates`` written to ``path`` (with covariance), read back and evaluated against the
    truth as the filter's estimate is."""
    write_estimates(
        path,
        estimates,
        world_frame=config.world_frame,
        base_link_frame=config.base_link_frame_output,
    )
    estimate = read_trajectory(path, topic="/odometry/filtered")
    return evaluate(estimate, truth, align="none", max_dt=MAX_DT_S, planar=True)


def _smoothing(
    config: FilterConfig, log_path: Path, directory: Path, truth: Trajectory, fused: Evaluation
) -> dict[str, dict[str, Any]]:
    """``roboloc smooth`` with each method over the scenario's log, evaluated as the filter is
    (``<method>.bag`` written and read back); the filter's figures beside them."""
    out = {"filter": _figures(fused, None)}
    for method in SMOOTHING_METHODS:
        started = time.perf_counter()
        result = smooth_log(config, log_path, method=method)
        wall = time.perf_counter() - started
        path = directory / f"smoothed_{method}.bag"
        evaluation = _written_and_evaluated(path, result.estimates, config, truth)
        out[method] = _figures(evaluation, wall)
    return out


def _adaptive(
    config_path: Path,
    log_path: Path,
    directory: Path,
    truth: Trajectory,
    run: SimulatedRun,
    fixes: Trajectory | None,
) -> dict[str, Any]:
    """The log fused with the adaptive-noise setting (``adaptive.bag``), evaluated as the
    filter is."""
    config, result, _, _ = _fuse(config_path, log_path, adapt=with_adaptive_noise)
    evaluation = _written_and_evaluated(directory / "adaptive.bag", result.estimates, config, truth)
    return adaptive_figures(evaluation, result, _kidnap_summary(run, evaluation, fixes))


def evaluate_scenario(
    scenario: str | Scenario,
    out_dir: str | os.PathLike[str],
    *,
    seed: int,
    config_dir: str | os.PathLike[str] | None = None,
    plots: bool = True,
    smoothing: bool = True,
    adaptive: bool = False,
) -> ScenarioReport:
    """Simulate, fuse, evaluate and plot one scenario into ``out_dir/<name>/``.

    ``scenario`` is a shipped scenario's name or a :class:`~roboloc.sim.scenarios.Scenario`;
    its configuration is ``config_dir/<name>.yaml``.  With ``smoothing`` a scenario of one
    filter on the omnidirectional process model (``roboloc smooth`` refuses the IMU-driven
    one) is also smoothed (every method) and evaluated the same way; with ``adaptive`` the log
    is fused again with the demo's adaptive-noise setting
    (:func:`~roboloc.report._adaptive.with_adaptive_noise`) and evaluated the same way
    (``adaptive.bag``).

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
    config, result, collector, chain_result = _fuse(config_path, log_path)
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
    pose_fixes = scenario.fix is not None and not isinstance(scenario.fix, GpsFix)
    if pose_fixes and scenario.fix is not None:
        topics.append(scenario.fix.topic)
    logged = read_log_topics(log_path, topics)
    truth = logged[scenario.ground_truth.topic]
    raw_odometry = logged[scenario.odometry.topic]
    fixes = None
    if pose_fixes and scenario.fix is not None:
        fixes = logged[scenario.fix.topic]
    elif chain_result is not None:
        fixes = _converted_fixes(chain_result)
    estimate = read_trajectory(fused_log, topic="/odometry/filtered")
    fused = evaluate(estimate, truth, align="none", max_dt=MAX_DT_S, planar=True)
    odometry = evaluate(raw_odometry, truth, align="none", max_dt=MAX_DT_S, planar=True)
    fused_se2 = evaluate(estimate, truth, align="se2", max_dt=MAX_DT_S, planar=True)
    odometry_se2 = evaluate(raw_odometry, truth, align="se2", max_dt=MAX_DT_S, planar=True)
    kidnap = _kidnap_summary(run, fused, fixes)
    smoothed = None
    if smoothing and chain_result is None and config.process_model == "omni":
        smoothed = _smoothing(config, log_path, directory, truth, fused)
    gps = None
    if isinstance(scenario.fix, GpsFix) and chain_result is not None:
        gps = _gps_summary(run, scenario.fix, chain_result)
    wall["evaluate"] = time.perf_counter() - started
    adaptive_summary = None
    if adaptive:
        started = time.perf_counter()
        adaptive_summary = _adaptive(config_path, log_path, directory, truth, run, fixes)
        wall["adaptive"] = time.perf_counter() - started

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
        outcomes=collector.summary(),
        chain=chain_result,
        gps=gps,
        wall_s=wall,
        smoothing=smoothed,
        adaptive=adaptive_summary,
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
    smoothing: bool = True,
    adaptive: bool = True,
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
        reports.append(
            evaluate_scenario(
                name,
                out,
                seed=seed,
                config_dir=config_dir,
                plots=plots,
                smoothing=smoothing,
                adaptive=adaptive,
            )
        )
    write_summary(out / "summary.json", reports)
    if plots:
        write_html_report(out / "report.html", reports, seed=seed)
    return reports
