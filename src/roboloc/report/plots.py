"""PNG plots of an evaluation, drawn with matplotlib's Agg backend (imported when first used).

* :func:`plot_trajectories` -- truth, raw odometry, estimate (and position fixes) in the plane;
* :func:`plot_errors` -- x, y and heading error over time with the filter's 3-sigma bounds;
* :func:`plot_nees` -- position NEES over time against its chi-square bounds.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from roboloc.eval.evaluate import Evaluation
from roboloc.eval.metrics import POSE_VARIABLES
from roboloc.eval.trajectory import Trajectory

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = ["Marker", "Span", "plot_errors", "plot_nees", "plot_trajectories"]

_DPI = 110


@dataclass(frozen=True)
class Span:
    """A shaded time interval (absolute seconds), e.g. a position-fix outage."""

    start_s: float
    end_s: float
    label: str


@dataclass(frozen=True)
class Marker:
    """A vertical line at an absolute time, e.g. a kidnap."""

    t_s: float
    label: str
    extra: dict[str, Any] = field(default_factory=dict)


def _pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


def _save(figure: Figure, path: str | os.PathLike[str]) -> None:
    plt = _pyplot()
    figure.savefig(path, dpi=_DPI)
    plt.close(figure)


def _events(ax: Any, t0: float, spans: Sequence[Span], markers: Sequence[Marker]) -> None:
    for k, span in enumerate(spans):
        ax.axvspan(
            span.start_s - t0,
            span.end_s - t0,
            color="0.85",
            zorder=0,
            label=span.label if k == 0 else None,
        )
    for k, marker in enumerate(markers):
        ax.axvline(
            marker.t_s - t0, color="tab:red", lw=1.2, ls=":", label=marker.label if k == 0 else None
        )


def plot_trajectories(
    path: str | os.PathLike[str],
    *,
    title: str,
    truth: Trajectory,
    estimate: Trajectory,
    odometry: Trajectory | None = None,
    fixes: Trajectory | None = None,
    markers_xy: Sequence[tuple[float, float, str]] = (),
    estimate_label: str = "roboloc EKF estimate",
) -> None:
    """Top view (x, y in metres) of the truth, the raw odometry, the estimate and the fixes."""
    plt = _pyplot()
    figure, ax = plt.subplots(figsize=(7.5, 6.5))
    if fixes is not None and len(fixes):
        ax.scatter(
            fixes.positions[:, 0],
            fixes.positions[:, 1],
            s=4,
            color="0.6",
            alpha=0.6,
            label="position fixes (GPS-like)",
            zorder=1,
        )
    ax.plot(truth.positions[:, 0], truth.positions[:, 1], color="black", lw=2.2, label="truth")
    if odometry is not None:
        ax.plot(
            odometry.positions[:, 0],
            odometry.positions[:, 1],
            color="tab:orange",
            lw=1.4,
            ls="--",
            label="raw wheel odometry",
        )
    ax.plot(
        estimate.positions[:, 0],
        estimate.positions[:, 1],
        color="tab:blue",
        lw=1.4,
        label=estimate_label,
    )
    ax.plot(*truth.positions[0, :2], marker="o", color="green", ms=8, ls="", label="start")
    for x, y, label in markers_xy:
        ax.plot(x, y, marker="X", color="tab:red", ms=10, ls="", label=label)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(title)
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize=8, framealpha=0.85)
    figure.tight_layout()
    _save(figure, path)


def plot_errors(
    path: str | os.PathLike[str],
    evaluation: Evaluation,
    *,
    title: str,
    t0: float,
    spans: Sequence[Span] = (),
    markers: Sequence[Marker] = (),
) -> None:
    """x, y and heading error of the estimate over time with +-3 sigma of its covariance."""
    plt = _pyplot()
    est, ref = evaluation.aligned, evaluation.reference
    t = est.stamps - t0
    errors = est.positions - ref.positions
    rows = [
        ("x error [m]", errors[:, 0], POSE_VARIABLES.index("x")),
        ("y error [m]", errors[:, 1], POSE_VARIABLES.index("y")),
    ]
    if evaluation.heading_errors_rad.size:  # not when the reference has positions only
        heading = (
            "heading error [deg]",
            evaluation.heading_errors_rad,
            POSE_VARIABLES.index("yaw"),
        )
        rows.append(heading)
    figure, axes = plt.subplots(len(rows), 1, figsize=(9, 2.5 * len(rows)), sharex=True)
    for ax, (label, values, index) in zip(axes, rows, strict=True):
        scale = 1.0 if index < 3 else math.degrees(1.0)
        ax.plot(t, values * scale, color="tab:blue", lw=1.0, label="error (estimate - truth)")
        limit = float(np.percentile(np.abs(values * scale), 99.5))
        if est.covariance is not None:
            sigma3 = 3.0 * np.sqrt(np.maximum(est.covariance[:, index, index], 0.0)) * scale
            limit = max(limit, float(np.percentile(sigma3, 99.0)))
            ax.fill_between(t, -sigma3, sigma3, color="tab:blue", alpha=0.15, label="±3σ (filter)")
            ax.plot(t, sigma3, color="tab:blue", lw=0.6, alpha=0.6)
            ax.plot(t, -sigma3, color="tab:blue", lw=0.6, alpha=0.6)
        ax.axhline(0.0, color="black", lw=0.6)
        _events(ax, t0, spans, markers)
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3)
        ax.set_ylim(-1.3 * limit - 1e-3, 1.3 * limit + 1e-3)
    axes[0].legend(loc="upper right", fontsize=8, ncol=2, framealpha=0.85)
    axes[-1].set_xlabel("time since start [s]")
    axes[0].set_title(title)
    figure.tight_layout()
    _save(figure, path)


def plot_nees(
    path: str | os.PathLike[str],
    evaluation: Evaluation,
    *,
    title: str,
    t0: float,
    spans: Sequence[Span] = (),
    markers: Sequence[Marker] = (),
) -> None:
    """Position NEES per estimate, its running mean, and the chi-square bounds of the mean."""
    from scipy.stats import chi2

    plt = _pyplot()
    values = evaluation.nees_position
    test = evaluation.nees_position_test
    figure, ax = plt.subplots(figsize=(9, 5.5))
    if values is None or test is None:
        ax.text(0.5, 0.5, "no covariance in the estimate: no NEES", ha="center", va="center")
        ax.set_axis_off()
        _save(figure, path)
        return
    t = evaluation.aligned.stamps - t0
    floor = 1e-4
    ax.semilogy(t, np.maximum(values, floor), color="tab:blue", lw=0.5, alpha=0.5,
                label=f"position NEES (dof {test.dof})")  # fmt: skip
    window = max(1, len(values) // 40)
    kernel = np.ones(window)
    running = np.convolve(values, kernel, mode="same") / np.convolve(
        np.ones_like(values), kernel, mode="same"
    )
    ax.semilogy(t, np.maximum(running, floor), color="tab:blue", lw=1.8,
                label=f"running mean ({window} samples)")  # fmt: skip
    per_sample = float(chi2.ppf(0.975, test.dof))
    ax.axhline(test.dof, color="black", lw=1.0, label=f"expected mean = dof = {test.dof}")
    ax.axhspan(test.lower, test.upper, color="tab:green", alpha=0.25,
               label=f"95% bounds of the mean [{test.lower:.2f}, {test.upper:.2f}] "
               f"(N_eff = {test.effective_samples:.0f})")  # fmt: skip
    ax.axhline(per_sample, color="tab:red", lw=0.8, ls="--",
               label=f"97.5% point of one sample ({per_sample:.2f})")  # fmt: skip
    ax.axhline(test.mean, color="tab:purple", lw=1.2, ls="-.",
               label=f"mean NEES {test.mean:.2f}: {test.verdict}")  # fmt: skip
    _events(ax, t0, spans, markers)
    ax.set_xlabel("time since start [s]")
    ax.set_ylabel("NEES (log scale)")
    ax.set_title(title)
    ax.grid(True, which="both", alpha=0.25)
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.16), ncol=2, fontsize=8, frameon=False)
    figure.tight_layout()
    _save(figure, path)
