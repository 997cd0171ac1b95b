"""``batch``: one configuration over many logs, one Dask task per log (docs/fleet.md).

Each task is what ``roboloc run CONFIG --bag LOG --output ...`` does -- :func:`run_log` (or
:func:`smooth_log` with ``smooth``) of the same configuration -- then, where the log has a
reference, :func:`roboloc.eval.evaluate` as ``roboloc eval`` does.  It writes its own outputs
into ``out_dir/<name>/`` and returns a :class:`LogRow`; the caller writes the summaries.
"""

from __future__ import annotations

import glob
import math
import os
import time
import traceback
import uuid
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from roboloc.config import FilterConfig, load_filter_config
from roboloc.core.state import Gaussian
from roboloc.errors import ConfigError, DataError, RobolocError
from roboloc.eval import Trajectory, evaluate, read_trajectory
from roboloc.eval.nis import OutcomeCollector
from roboloc.frames import estimate_pose
from roboloc.io import SalvageReport, write_estimates
from roboloc.localize.runner import RunResult, run_log
from roboloc.localize.smooth import SMOOTHING_METHODS, smooth_log

from ._engine import ProgressBar, as_completed, fleet_client
from ._objective import innovation_terms

__all__ = [
    "DEFAULT_REFERENCE_TOPIC",
    "BatchResult",
    "LogJob",
    "LogRow",
    "batch",
    "estimates_trajectory",
    "match_references",
    "process_log",
    "run_and_score",
]

#: The topic read from a reference that is itself a log (the simulator's ground truth).
DEFAULT_REFERENCE_TOPIC = "/ground_truth/odom"
#: Largest time difference (s) of an estimate and a reference pose paired by the evaluation.
MAX_DT_S = 0.01


@dataclass(frozen=True, kw_only=True)
class LogJob:
    """One task: the log, where its outputs go, its reference (or None)."""

    log: str
    name: str
    out_dir: str
    reference: str | None = None
    reference_topic: str = DEFAULT_REFERENCE_TOPIC
    smooth: str | None = None
    plot: bool = True


@dataclass(frozen=True, kw_only=True)
class LogRow:
    """What one log gave: its counts always, its scores when it has a reference.

    ``error`` is empty when the log was run to its end; otherwise it says why not (with
    ``error_kind``: ``data``, ``config`` or ``internal``).  A damaged log that could be
    salvaged in part has its scores and an error (``damaged``).
    """

    name: str
    log: str
    error: str = ""
    error_kind: str = ""
    reference: str | None = None
    estimates: int = 0
    output: str | None = None
    plot: str | None = None
    ate_rmse_m: float | None = None
    final_error_m: float | None = None
    nees_position_mean: float | None = None
    final_x_m: float | None = None
    final_y_m: float | None = None
    #: per topic: read, fused, rejected, dropped
    topics: Mapping[str, Mapping[str, int]] = field(default_factory=dict)
    #: per topic: the fused measurements' mean NIS per degree of freedom
    nis_per_dof: Mapping[str, float] = field(default_factory=dict)
    #: per topic, per measured variable (state index): the RMS one-step prediction error
    prediction_error: Mapping[str, Mapping[str, float]] = field(default_factory=dict)
    #: ``roboloc tune``'s two innovation terms of this run (:mod:`._objective`): the mean
    #: ``|ln(NIS/dof)|`` over topics (None: nothing fused) and the mean ``ln(RMS innovation)``
    nis_consistency: float | None = None
    prediction_log_rms: float | None = None
    wall_s: float = 0.0
    worker: str = ""

    @property
    def ok(self) -> bool:
        return not self.error

    def to_dict(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "log": self.log,
            "ok": self.ok,
            "error": self.error,
            "error_kind": self.error_kind,
            "reference": self.reference,
            "estimates": self.estimates,
            "output": self.output,
            "plot": self.plot,
            "ate_rmse_m": self.ate_rmse_m,
            "final_error_m": self.final_error_m,
            "nees_position_mean": self.nees_position_mean,
            "final_x_m": self.final_x_m,
            "final_y_m": self.final_y_m,
            "topics": {t: dict(c) for t, c in self.topics.items()},
            "nis_per_dof": dict(self.nis_per_dof),
            "prediction_error": {t: dict(v) for t, v in self.prediction_error.items()},
            "nis_consistency": self.nis_consistency,
            "prediction_log_rms": self.prediction_log_rms,
            "wall_s": self.wall_s,
            "worker": self.worker,
        }


@dataclass(frozen=True, kw_only=True)
class BatchResult:
    """Every log's row, in the order the logs were given, and the summary files written."""

    rows: tuple[LogRow, ...]
    summary_csv: Path
    summary_json: Path
    summary_html: Path
    wall_s: float

    @property
    def failed(self) -> tuple[LogRow, ...]:
        return tuple(r for r in self.rows if not r.ok)


def estimates_trajectory(estimates: Sequence[Gaussian], *, name: str) -> Trajectory:
    """The estimates as a :class:`Trajectory` with their pose covariance (what NEES reads);
    an estimate whose stamp does not increase is left out, as a writer would."""
    stamps: list[float] = []
    positions: list[Any] = []
    quaternions: list[Any] = []
    covariances: list[Any] = []
    for estimate in estimates:
        if stamps and estimate.stamp <= stamps[-1]:
            continue
        pose = estimate_pose(estimate)
        stamps.append(estimate.stamp)
        positions.append(pose.position)
        quaternions.append(pose.q_xyzw)
        covariances.append(pose.pose_covariance)
    if not stamps:
        raise DataError(f"{name}: the run made no estimate.")
    return Trajectory.create(
        stamps, positions, quaternions, covariance=np.array(covariances), name=name
    )


def _mean_nis_per_dof(collector: OutcomeCollector) -> dict[str, float]:
    out: dict[str, float] = {}
    for topic, outcomes in collector.summary().items():
        nis = sum(float(np.sum(g.values)) for g in outcomes.nis)
        dof = sum(g.dof * int(g.values.size) for g in outcomes.nis)
        if dof > 0:
            out[topic] = nis / dof
    return out


@dataclass(frozen=True, kw_only=True)
class Scored:
    """A run and its scores (None without a reference)."""

    result: RunResult
    trajectory: Trajectory | None
    ate_rmse_m: float | None
    final_error_m: float | None
    nees_position_mean: float | None
    nis_per_dof: Mapping[str, float]
    #: per topic, per measured variable: the RMS one-step prediction error (innovation)
    prediction_error: Mapping[str, Mapping[str, float]] = field(default_factory=dict)


def run_and_score(
    config: FilterConfig,
    log: str | os.PathLike[str],
    *,
    reference: Trajectory | None = None,
    smooth: str | None = None,
) -> Scored:
    """``roboloc run`` (or ``roboloc smooth --method smooth``) of ``log``, then, with a
    ``reference``, the evaluation ``roboloc eval`` makes (no alignment, planar by the reference).

    Raises:
        DataError, ConfigError: as :func:`run_log` / :func:`smooth_log`, and when nothing could
            be fused.
    """
    collector = OutcomeCollector(pinned=config.pinned_state_indices)
    if smooth is None:
        result = run_log(config, log, on_outcome=collector)
    else:
        result = smooth_log(config, log, method=smooth)
    if result.final is None:
        raise DataError(f"No measurement of {log} could be fused, so there is no estimate.")
    if not all(math.isfinite(v) for v in result.final.x):
        raise DataError(f"The final estimate of {log} is not finite.")
    trajectory = estimates_trajectory(result.estimates, name=f"estimate of {Path(log).name}")
    ate = final = nees = None
    if reference is not None:
        evaluation = evaluate(trajectory, reference, align="none", max_dt=MAX_DT_S)
        ate, final = evaluation.ate.rmse, evaluation.final_error_m
        if evaluation.nees_position is not None:
            nees = float(np.mean(evaluation.nees_position))
    return Scored(
        result=result,
        trajectory=trajectory,
        ate_rmse_m=ate,
        final_error_m=final,
        nees_position_mean=nees,
        nis_per_dof=_mean_nis_per_dof(collector) if smooth is None else {},
        prediction_error=collector.prediction_error() if smooth is None else {},
    )


def _worker_name() -> str:
    try:
        from distributed import get_worker

        return str(get_worker().address)
    except (ImportError, ValueError):
        return ""


def _counts(result: RunResult) -> dict[str, dict[str, int]]:
    return {
        topic: {
            "read": s.read,
            "fused": s.fused,
            "rejected": s.rejected,
            "dropped": s.dropped_total,
        }
        for topic, s in sorted(result.topics.items())
    }


def process_log(config: FilterConfig, job: LogJob) -> LogRow:
    """Run one log (the Dask task): outputs into ``job.out_dir``, a row back; a log that cannot
    be run gives a row with its error, never an exception."""
    started = time.perf_counter()
    worker = _worker_name()
    try:
        reference = None
        if job.reference is not None:
            reference = read_trajectory(job.reference, topic=job.reference_topic)
        scored = run_and_score(config, job.log, reference=reference, smooth=job.smooth)
        out = Path(job.out_dir)
        out.mkdir(parents=True, exist_ok=True)
        output = out / "estimate.tum"
        result = scored.result
        write_estimates(
            output,
            result.estimates,
            world_frame=config.world_frame,
            base_link_frame=config.base_link_frame_output,
        )
        plot = None
        if job.plot and scored.trajectory is not None:
            plot = out / "trajectory.png"
            _plot(plot, job.name, scored.trajectory, reference)
        error = kind = ""
        salvage = result.extra.get("salvage")
        if isinstance(salvage, SalvageReport):
            error, kind = f"damaged log: {salvage.describe()}", "damaged"
        elif result.extra.get("read_error"):
            error, kind = f"reading stopped early: {result.extra['read_error']}", "damaged"
        final = estimate_pose(result.final) if result.final is not None else None
        terms = innovation_terms(scored.nis_per_dof, scored.prediction_error)
        return LogRow(
            name=job.name,
            log=job.log,
            error=error,
            error_kind=kind,
            reference=job.reference,
            estimates=result.estimate_count,
            output=str(output),
            plot=None if plot is None else str(plot),
            ate_rmse_m=scored.ate_rmse_m,
            final_error_m=scored.final_error_m,
            nees_position_mean=scored.nees_position_mean,
            final_x_m=None if final is None else float(final.position[0]),
            final_y_m=None if final is None else float(final.position[1]),
            topics=_counts(result),
            nis_per_dof=scored.nis_per_dof,
            prediction_error=scored.prediction_error,
            # a smoothed run records no outcomes: no terms rather than a misleading 0
            nis_consistency=terms.consistency,
            prediction_log_rms=terms.prediction if scored.prediction_error else None,
            wall_s=time.perf_counter() - started,
            worker=worker,
        )
    except (RobolocError, OSError) as err:
        kind = "config" if isinstance(err, ConfigError) else "data"
        return LogRow(
            name=job.name,
            log=job.log,
            error=f"{type(err).__name__}: {err}",
            error_kind=kind,
            reference=job.reference,
            wall_s=time.perf_counter() - started,
            worker=worker,
        )


def _plot(path: Path, name: str, estimate: Trajectory, reference: Trajectory | None) -> None:
    """A top view of the estimate (and the reference): the plot of the log's row."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure, ax = plt.subplots(figsize=(4.8, 4.2))
    if reference is not None:
        ax.plot(reference.positions[:, 0], reference.positions[:, 1], "k-", lw=1.8, label="truth")
    ax.plot(estimate.positions[:, 0], estimate.positions[:, 1], "-", color="tab:blue", lw=1.2,
            label="estimate")  # fmt: skip
    ax.set_title(name, fontsize=9)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7)
    figure.tight_layout()
    figure.savefig(path, dpi=80)
    plt.close(figure)


def _log_name(path: str) -> str:
    return Path(path.rstrip("/")).stem or "log"


def match_references(
    logs: Sequence[str],
    *,
    reference_dir: str | os.PathLike[str] | None = None,
    references: str | None = None,
) -> dict[str, str]:
    """Each log's reference by name: the file in ``reference_dir``, or among the files the glob
    ``references`` matches, whose name without suffix is the log's (a ``.tum`` first).  A log
    without one is left out.

    Raises:
        ConfigError: both given, or ``reference_dir`` is not a folder.
    """
    if reference_dir is not None and references is not None:
        raise ConfigError(
            "The 'reference_dir' and 'references' parameters exclude each other. Got both."
        )
    if reference_dir is not None:
        folder = Path(reference_dir)
        if not folder.is_dir():
            raise ConfigError(
                f"The 'reference_dir' parameter must be a folder. Got {str(folder)!r}."
            )
        candidates = sorted(str(p) for p in folder.iterdir())
    elif references is not None:
        candidates = sorted(glob.glob(references))
    else:
        return {}
    by_name: dict[str, str] = {}
    for path in sorted(candidates, key=lambda p: (Path(p).suffix != ".tum", p)):
        by_name.setdefault(_log_name(path), path)
    found = {}
    for log in logs:
        ref = by_name.get(_log_name(log))
        if ref is not None:
            found[log] = ref
    return found


def _jobs(
    logs: Sequence[str],
    out_dir: Path,
    refs: Mapping[str, str],
    *,
    reference_topic: str,
    smooth: str | None,
    plots: bool,
) -> list[LogJob]:
    jobs = []
    used: set[str] = set()
    for log in logs:
        name = base = _log_name(log)
        k = 1
        while name in used:
            k += 1
            name = f"{base}_{k}"
        used.add(name)
        jobs.append(
            LogJob(
                log=log,
                name=name,
                out_dir=str(out_dir / name),
                reference=refs.get(log),
                reference_topic=reference_topic,
                smooth=smooth,
                plot=plots,
            )
        )
    return jobs


def _sizes(jobs: Sequence[LogJob]) -> list[int]:
    """Each job's rank by its log's size on disk (the largest highest; a path that cannot be
    read, or a bag directory, counts its files' sizes or 0)."""
    sizes = []
    for job in jobs:
        path = Path(job.log)
        try:
            size = (
                sum(p.stat().st_size for p in path.iterdir() if p.is_file())
                if path.is_dir()
                else path.stat().st_size
            )
        except OSError:
            size = 0
        sizes.append(size)
    order = sorted(range(len(jobs)), key=lambda k: sizes[k])
    ranks = [0] * len(jobs)
    for rank, k in enumerate(order):
        ranks[k] = rank
    return ranks


def batch(
    config: str | os.PathLike[str] | FilterConfig,
    logs: Sequence[str | os.PathLike[str]],
    *,
    out_dir: str | os.PathLike[str],
    reference_dir: str | os.PathLike[str] | None = None,
    references: str | None = None,
    reference_topic: str = DEFAULT_REFERENCE_TOPIC,
    workers: int | None = None,
    scheduler: str | None = None,
    smooth: str | None = None,
    node: str | None = None,
    progress: bool = True,
    plots: bool = True,
) -> BatchResult:
    """Run ``config`` over every log on Dask, one task per log; write ``summary.csv``,
    ``summary.json`` and ``summary.html`` into ``out_dir`` (created) and return the rows.

    The tasks run on a local cluster of ``workers`` processes (default 2), or on the cluster
    of the scheduler at ``scheduler``; the logs, references and ``out_dir`` must then be
    paths the workers see.  A log that fails gives a row with its error; the others go on.

    Raises:
        ConfigError: the configuration is invalid (before any task), bad options, or the
            ``fleet`` extra is not installed.
    """
    from ._summary import write_summaries

    if smooth is not None and smooth not in SMOOTHING_METHODS:
        raise ConfigError(
            f"The 'smooth' parameter must be one of {', '.join(SMOOTHING_METHODS)}. Got {smooth!r}."
        )
    if not logs:
        raise ConfigError("The 'logs' parameter must name at least one log. Got none.")
    started = time.perf_counter()
    loaded = config if isinstance(config, FilterConfig) else load_filter_config(config, node=node)
    out = Path(out_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise DataError(f"Cannot create the output folder {out}: {err}") from err
    names = [str(p) for p in logs]
    refs = match_references(names, reference_dir=reference_dir, references=references)
    jobs = _jobs(names, out, refs, reference_topic=reference_topic, smooth=smooth, plots=plots)
    rows: dict[str, LogRow] = {}
    with fleet_client(workers=workers, scheduler=scheduler) as client:
        # the configuration goes with each task (no scattered copy: a copy held by a worker
        # that dies cannot be recomputed, and its tasks would be cancelled with it)
        token = uuid.uuid4().hex[:8]
        # longest first: the scheduler runs higher priorities first, and a log's size is what
        # its run takes, so the last task to finish is a short one (less time with an idle
        # worker at the end)
        sizes = _sizes(jobs)
        futures = [
            client.submit(
                process_log,
                loaded,
                job,
                key=f"roboloc-batch-{job.name}-{k}-{token}",
                pure=False,
                priority=rank,
            )
            for k, (job, rank) in enumerate(zip(jobs, sizes, strict=True))
        ]
        by_key = {f.key: job for f, job in zip(futures, jobs, strict=True)}
        bar = ProgressBar(len(jobs), label="logs", enabled=progress)
        try:
            for future in as_completed(futures):
                job = by_key[future.key]
                try:
                    row: LogRow = future.result()
                except Exception as err:
                    text = "".join(traceback.format_exception_only(type(err), err)).strip()
                    row = LogRow(name=job.name, log=job.log, error=text, error_kind="internal")
                rows[job.name] = row
                bar.advance(failed=not row.ok)
        finally:
            bar.close()
    ordered = tuple(rows[job.name] for job in jobs)
    csv_path, json_path, html_path = write_summaries(out, ordered, config_source=loaded.source)
    return BatchResult(
        rows=ordered,
        summary_csv=csv_path,
        summary_json=json_path,
        summary_html=html_path,
        wall_s=time.perf_counter() - started,
    )
