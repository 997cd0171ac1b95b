"""One call that evaluates an estimate against a reference: what ``roboloc eval`` prints."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
import numpy.typing as npt

from roboloc.errors import DataError
from roboloc.eval.align import AlignmentMode, align_trajectory, associate
from roboloc.eval.metrics import (
    AteResult,
    RpeResult,
    ate,
    euler_angles,
    final_error,
    heading_errors,
    nees,
    rpe,
)
from roboloc.eval.orientation import OrientationErrors, orientation_errors
from roboloc.eval.stats import ConsistencyTest, consistency_test
from roboloc.eval.trajectory import Trajectory

__all__ = ["Evaluation", "evaluate", "is_planar"]

FloatArray = npt.NDArray[np.float64]
RpeDelta = tuple[float, Literal["m", "s"]]


def is_planar(trajectory: Trajectory, *, tolerance: float = 1e-6) -> bool:
    """Whether every pose has z, roll and pitch within ``tolerance`` of 0 (metres, radians)."""
    rp = euler_angles(trajectory.q_xyzw)[:, :2]
    return bool(
        np.all(np.abs(trajectory.positions[:, 2]) <= tolerance) and np.all(np.abs(rp) <= tolerance)
    )


@dataclass(frozen=True)
class Evaluation:
    """The metrics of one estimate against one reference (associated, aligned as asked)."""

    estimate: Trajectory
    reference: Trajectory
    aligned: Trajectory
    ate: AteResult
    final_error_m: float
    heading_errors_rad: FloatArray
    rpe: tuple[RpeResult, ...]
    planar: bool
    nees_position: FloatArray | None
    nees_pose: FloatArray | None
    nees_position_test: ConsistencyTest | None
    nees_pose_test: ConsistencyTest | None
    #: total / heading / inclination errors of every pair (BROAD's split), ``None`` when the
    #: reference or the estimate has no orientation
    orientation: OrientationErrors | None = None

    @property
    def heading_rmse_deg(self) -> float:
        """RMSE of the yaw differences (Euler yaw, estimate minus reference); NaN when the
        reference has no orientation.  Equal to ``orientation.heading_rmse_deg`` whenever
        the roll and pitch errors vanish (planar data); the JSON reports the latter."""
        if self.heading_errors_rad.size == 0:
            return math.nan
        return math.degrees(float(np.sqrt(np.mean(self.heading_errors_rad**2))))

    def to_dict(self) -> dict[str, Any]:
        """Plain numbers for JSON."""

        def test(t: ConsistencyTest | None) -> dict[str, Any] | None:
            if t is None:
                return None
            return {
                "mean": t.mean,
                "dof": t.dof,
                "samples": t.samples,
                "effective_samples": t.effective_samples,
                "bounds": [t.lower, t.upper],
                "confidence": t.confidence,
                "verdict": t.verdict,
            }

        o = self.orientation
        return {
            "estimate": self.estimate.name,
            "reference": self.reference.name,
            "pairs": self.ate.pairs,
            "align": self.ate.alignment.mode,
            "ate_rmse_m": self.ate.rmse,
            "ate_mean_m": self.ate.mean,
            "ate_median_m": self.ate.median,
            "ate_max_m": self.ate.max,
            "final_error_m": self.final_error_m,
            "heading_rmse_deg": None if o is None else _finite_or_none(o.heading_rmse_deg),
            "rotation_rmse_deg": None if o is None else _finite_or_none(o.rotation_rmse_deg),
            "inclination_rmse_deg": None if o is None else _finite_or_none(o.inclination_rmse_deg),
            "rpe": [
                {
                    "delta": r.delta,
                    "unit": r.unit,
                    "pairs": r.pairs,
                    "translation_rmse_m": r.translation_rmse,
                    "rotation_rmse_deg": _finite_or_none(r.rotation_rmse_deg),
                }
                for r in self.rpe
            ],
            "planar": self.planar,
            "nees_position": test(self.nees_position_test),
            "nees_pose": test(self.nees_pose_test),
        }


def _finite_or_none(value: float) -> float | None:
    return value if math.isfinite(value) else None


def evaluate(
    estimate: Trajectory,
    reference: Trajectory,
    *,
    align: AlignmentMode = "none",
    max_dt: float = 0.01,
    offset_s: float = 0.0,
    rpe_deltas: Sequence[RpeDelta] = ((10.0, "m"), (1.0, "s")),
    planar: bool | None = None,
    confidence: float = 0.95,
) -> Evaluation:
    """Associate, align, and compute ATE, final error, orientation errors (total, heading,
    inclination: :mod:`roboloc.eval.orientation`), RPE and (with a covariance) NEES.

    The orientation errors are those of the aligned estimate (the alignment's rotation applied)
    over every associated pair; a reference that holds only the samples to score (a BROAD
    ``truth_movement.tum``) limits them, like every metric, to those samples.

    ``planar`` (default: detected from the reference) picks the NEES variables: x, y and
    x, y, yaw in the plane, else x, y, z and the full pose.  An RPE delta longer than the
    trajectory is skipped.
    """
    est, ref = associate(estimate, reference, max_dt=max_dt, offset_s=offset_s)
    ate_result = ate(est, ref, align=align)
    aligned = align_trajectory(est, ate_result.alignment)
    flat = is_planar(ref) if planar is None else planar
    rpes: list[RpeResult] = []
    for delta, unit in rpe_deltas:
        try:
            rpes.append(rpe(aligned, ref, delta=delta, unit=unit))
        except DataError:
            continue  # the trajectory is shorter than delta
    nees_position = nees_pose = None
    position_test = pose_test = None
    if aligned.covariance is not None:
        position_vars = ("x", "y") if flat else ("x", "y", "z")
        pose_vars = ("x", "y", "yaw") if flat else ("x", "y", "z", "roll", "pitch", "yaw")
        nees_position = nees(aligned, ref, position_vars)
        position_test = consistency_test(nees_position, len(position_vars), confidence=confidence)
        if ref.orientation:
            nees_pose = nees(aligned, ref, pose_vars)
            pose_test = consistency_test(nees_pose, len(pose_vars), confidence=confidence)
    return Evaluation(
        estimate=est,
        reference=ref,
        aligned=aligned,
        ate=ate_result,
        final_error_m=final_error(aligned, ref),
        heading_errors_rad=heading_errors(aligned, ref),
        rpe=tuple(rpes),
        planar=flat,
        nees_position=nees_position,
        nees_pose=nees_pose,
        nees_position_test=position_test,
        nees_pose_test=pose_test,
        orientation=orientation_errors(aligned, ref),
    )
