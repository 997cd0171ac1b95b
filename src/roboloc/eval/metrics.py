"""Error metrics of an estimated trajectory against a reference: pure functions.

Every function takes *associated* trajectories (equal length, pose ``k`` of one paired with
pose ``k`` of the other, see :func:`roboloc.eval.align.associate`), or associates them itself
where it says so.

* :func:`ate` -- absolute trajectory error of positions, with an optional rigid alignment;
* :func:`rpe` -- relative pose error over a distance (metres) or a time (seconds);
* :func:`final_error` -- distance between the last positions;
* :func:`nees` -- normalised estimation error squared of the position or the pose;
* :func:`recovery_time` -- seconds until an error is and stays below a threshold.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np
import numpy.typing as npt

from roboloc.errors import DataError
from roboloc.eval.align import Alignment, AlignmentMode, align_trajectory, umeyama
from roboloc.eval.trajectory import Trajectory, rotation_matrices

__all__ = [
    "POSE_VARIABLES",
    "AteResult",
    "RpeResult",
    "ate",
    "ate_of",
    "euler_angles",
    "final_error",
    "heading_errors",
    "nees",
    "position_errors",
    "recovery_time",
    "rpe",
    "signal_rmse",
]

FloatArray = npt.NDArray[np.float64]
#: Order of the pose variables in a covariance, as in geometry_msgs/PoseWithCovariance.
POSE_VARIABLES: tuple[str, ...] = ("x", "y", "z", "roll", "pitch", "yaw")


def _check_pairs(estimate: Trajectory, reference: Trajectory) -> None:
    if len(estimate) != len(reference):
        raise DataError(
            f"{estimate.name} and {reference.name} must be associated first: "
            f"{len(estimate)} and {len(reference)} poses."
        )
    if len(estimate) == 0:
        raise DataError(f"{estimate.name}: no poses to evaluate.")


def _stats(errors: FloatArray) -> dict[str, float]:
    return {
        "rmse": float(np.sqrt(np.mean(errors**2))),
        "mean": float(np.mean(errors)),
        "median": float(np.median(errors)),
        "max": float(np.max(errors)),
    }


@dataclass(frozen=True)
class AteResult:
    """Absolute trajectory error: per-pose position errors (metres) after ``alignment``."""

    alignment: Alignment
    stamps: FloatArray
    errors: FloatArray
    rmse: float
    mean: float
    median: float
    max: float

    @property
    def pairs(self) -> int:
        return int(self.errors.shape[0])


def position_errors(estimate: Trajectory, reference: Trajectory) -> FloatArray:
    """Per-pose position error vectors (N, 3), estimate minus reference."""
    _check_pairs(estimate, reference)
    return np.asarray(estimate.positions - reference.positions)


def ate(estimate: Trajectory, reference: Trajectory, *, align: AlignmentMode = "none") -> AteResult:
    """ATE of associated trajectories; ``align`` moves the estimate onto the reference first.

    The errors are ``|| R p_est + t - p_ref ||`` with ``(R, t)`` from :func:`umeyama` over all
    pairs (identity for ``"none"``), as ``evo_ape`` computes its translation part.
    """
    _check_pairs(estimate, reference)
    alignment = umeyama(estimate.positions, reference.positions, align)
    moved = estimate.positions @ alignment.rotation.T + alignment.translation
    errors = np.linalg.norm(moved - reference.positions, axis=1)
    return AteResult(alignment, estimate.stamps.copy(), errors, **_stats(errors))


def final_error(estimate: Trajectory, reference: Trajectory) -> float:
    """Distance (metres) between the last associated positions."""
    _check_pairs(estimate, reference)
    return float(np.linalg.norm(estimate.positions[-1] - reference.positions[-1]))


def euler_angles(q_xyzw: FloatArray) -> FloatArray:
    """Roll, pitch, yaw (N, 3) of unit quaternions, ``R = Rz(yaw) Ry(pitch) Rx(roll)``."""
    R = rotation_matrices(q_xyzw)
    pitch = np.arcsin(np.clip(-R[:, 2, 0], -1.0, 1.0))
    roll = np.arctan2(R[:, 2, 1], R[:, 2, 2])
    yaw = np.arctan2(R[:, 1, 0], R[:, 0, 0])
    return np.stack([roll, pitch, yaw], axis=1)


def _wrap(angles: FloatArray) -> FloatArray:
    return np.asarray((angles + math.pi) % (2.0 * math.pi) - math.pi)


def heading_errors(estimate: Trajectory, reference: Trajectory) -> FloatArray:
    """Yaw error (N,) in radians, wrapped into [-pi, pi): estimate minus reference.

    Empty when either trajectory has no orientation.
    """
    _check_pairs(estimate, reference)
    if not (estimate.orientation and reference.orientation):
        return np.zeros(0)
    return _wrap(euler_angles(estimate.q_xyzw)[:, 2] - euler_angles(reference.q_xyzw)[:, 2])


@dataclass(frozen=True)
class RpeResult:
    """Relative pose error over ``delta`` metres or seconds: one value per pose pair."""

    delta: float
    unit: Literal["m", "s"]
    translation_errors: FloatArray
    rotation_errors_rad: FloatArray
    translation_rmse: float
    translation_mean: float
    rotation_rmse_deg: float

    @property
    def pairs(self) -> int:
        return int(self.translation_errors.shape[0])


def rpe(
    estimate: Trajectory,
    reference: Trajectory,
    *,
    delta: float,
    unit: Literal["m", "s"] = "m",
) -> RpeResult:
    """RPE of associated trajectories over ``delta`` metres travelled or ``delta`` seconds.

    For every pose ``i`` the partner ``j`` is the first pose at least ``delta`` further along
    the reference (path length or time).  The error is the relative motion of the estimate
    seen from the reference's relative motion, ``(Ref_i^-1 Ref_j)^-1 (Est_i^-1 Est_j)``; its
    translation norm (metres) and rotation angle (radians) are reported.  When either has no
    orientation, the error is that of the displacements in the world frame,
    ``|(p_est_j - p_est_i) - (p_ref_j - p_ref_i)|``, and the rotation errors are NaN.

    Raises:
        DataError: for a ``delta`` that is not > 0, an unknown unit, or when no pair is that far
            apart.
    """
    _check_pairs(estimate, reference)
    if not (math.isfinite(delta) and delta > 0.0):
        raise DataError(f"The RPE delta must be a number > 0. Got {delta!r}.")
    if unit not in ("m", "s"):
        raise DataError(f"The RPE unit must be 'm' or 's'. Got {unit!r}.")
    along = reference.path_length() if unit == "m" else reference.stamps - reference.stamps[0]
    j = np.searchsorted(along, along + delta - 1e-12, side="left")
    i = np.flatnonzero(j < len(reference))
    if i.size == 0:
        raise DataError(
            f"No two poses of {reference.name} are {delta} {unit} apart "
            f"(it spans {along[-1]:.3f} {unit})."
        )
    j = j[i]
    if not (estimate.orientation and reference.orientation):
        pe, pr = np.asarray(estimate.positions), np.asarray(reference.positions)
        t_err = np.linalg.norm((pe[j] - pe[i]) - (pr[j] - pr[i]), axis=1)
        return RpeResult(
            delta=float(delta),
            unit=unit,
            translation_errors=t_err,
            rotation_errors_rad=np.full(t_err.shape, math.nan),
            translation_rmse=float(np.sqrt(np.mean(t_err**2))),
            translation_mean=float(np.mean(t_err)),
            rotation_rmse_deg=math.nan,
        )
    Re = rotation_matrices(estimate.q_xyzw)
    Rr = rotation_matrices(reference.q_xyzw)

    def relative(R: FloatArray, p: FloatArray) -> tuple[FloatArray, FloatArray]:
        Ri_T = np.transpose(R[i], (0, 2, 1))
        rot = Ri_T @ R[j]
        trans = np.einsum("nab,nb->na", Ri_T, p[j] - p[i])
        return rot, trans

    rot_e, trans_e = relative(Re, np.asarray(estimate.positions))
    rot_r, trans_r = relative(Rr, np.asarray(reference.positions))
    rot_r_T = np.transpose(rot_r, (0, 2, 1))
    err_rot = rot_r_T @ rot_e
    err_trans = np.einsum("nab,nb->na", rot_r_T, trans_e - trans_r)
    t_err = np.linalg.norm(err_trans, axis=1)
    cos_angle = np.clip((np.trace(err_rot, axis1=1, axis2=2) - 1.0) / 2.0, -1.0, 1.0)
    r_err = np.arccos(cos_angle)
    return RpeResult(
        delta=float(delta),
        unit=unit,
        translation_errors=t_err,
        rotation_errors_rad=r_err,
        translation_rmse=float(np.sqrt(np.mean(t_err**2))),
        translation_mean=float(np.mean(t_err)),
        rotation_rmse_deg=math.degrees(float(np.sqrt(np.mean(r_err**2)))),
    )


def nees(
    estimate: Trajectory,
    reference: Trajectory,
    variables: Sequence[str] = ("x", "y"),
) -> FloatArray:
    """NEES (N,): ``e^T P^-1 e`` over the chosen pose ``variables`` (see :data:`POSE_VARIABLES`).

    ``e`` is the estimate minus the reference (angle differences wrapped), ``P`` the
    corresponding block of the estimate's covariance.  Use ``("x", "y")`` for a planar position
    (2 degrees of freedom), ``("x", "y", "z")`` in 3D, ``("x", "y", "yaw")`` for a planar pose.

    Raises:
        DataError: when the estimate has no covariance, a variable is unknown, or a covariance
            block is not positive definite (naming the pose).
    """
    _check_pairs(estimate, reference)
    if estimate.covariance is None:
        raise DataError(
            f"{estimate.name} has no covariance, so its NEES cannot be computed; use a log "
            "(.bag/.mcap, nav_msgs/Odometry or PoseWithCovarianceStamped) as the estimate."
        )
    unknown = [v for v in variables if v not in POSE_VARIABLES]
    if unknown or not variables:
        raise DataError(
            f"NEES variables must be some of {', '.join(POSE_VARIABLES)}. Got {list(variables)}."
        )
    index = [POSE_VARIABLES.index(v) for v in variables]
    if any(k >= 3 for k in index) and not (estimate.orientation and reference.orientation):
        source = reference.name if estimate.orientation else estimate.name
        raise DataError(
            f"{source} has positions only, so the NEES of {', '.join(variables)} cannot be "
            "computed; use position variables."
        )
    error6 = np.zeros((len(estimate), 6))
    error6[:, :3] = estimate.positions - reference.positions
    if any(k >= 3 for k in index):
        error6[:, 3:] = _wrap(euler_angles(estimate.q_xyzw) - euler_angles(reference.q_xyzw))
    e = error6[:, index]
    P = estimate.covariance[:, index][:, :, index]
    try:
        L = np.linalg.cholesky(P)
    except np.linalg.LinAlgError as err:
        eigenvalues = np.linalg.eigvalsh(P)
        bad = int(np.flatnonzero(eigenvalues.min(axis=1) <= 0.0)[0])
        raise DataError(
            f"{estimate.name}: the covariance of {', '.join(variables)} at pose {bad} "
            f"(t = {estimate.stamps[bad]:.3f} s) is not positive definite."
        ) from err
    solved = np.linalg.solve(L, e[:, :, None])[:, :, 0]
    return np.asarray(np.sum(solved**2, axis=1))


def recovery_time(
    stamps: npt.ArrayLike,
    errors: npt.ArrayLike,
    *,
    start_s: float,
    threshold: float = 1.0,
    hold_s: float = 5.0,
) -> float | None:
    """Seconds from ``start_s`` until ``errors`` drop below ``threshold`` and stay there.

    "Stay" means for at least ``hold_s`` seconds or until the end of the series.  Returns 0 if
    the error is already below at ``start_s``, and ``None`` if it never recovers.
    """
    t = np.asarray(stamps, dtype=np.float64)
    err = np.asarray(errors, dtype=np.float64)
    if t.shape != err.shape:
        raise DataError(f"Stamps and errors must have the same shape. Got {t.shape}, {err.shape}.")
    after = np.flatnonzero(t >= start_s)
    if after.size == 0:
        return None
    t, err = t[after], err[after]
    above = np.flatnonzero(err >= threshold)
    k = 0
    while k < t.shape[0]:
        if err[k] >= threshold:
            k += 1
            continue
        following = int(np.searchsorted(above, k))
        if following == above.size or t[above[following]] - t[k] >= hold_s:
            return float(t[k] - start_s)
        k = int(above[following]) + 1
    return None


def ate_of(
    estimate: Trajectory, reference: Trajectory, align: AlignmentMode
) -> tuple[AteResult, Trajectory]:
    """:func:`ate` and the aligned estimate (for plots)."""
    result = ate(estimate, reference, align=align)
    return result, align_trajectory(estimate, result.alignment)


def signal_rmse(
    t_s: npt.ArrayLike, values: npt.ArrayLike, truth_t_s: npt.ArrayLike, truth: npt.ArrayLike
) -> float:
    """RMSE of an estimated signal (a rate, a speed) at times ``t_s`` against a sampled truth,
    linearly interpolated at those times; times outside the truth's span are left out.

    Raises:
        DataError: if the lengths disagree or no time falls inside the truth's span.
    """
    t = np.asarray(t_s, dtype=np.float64)
    v = np.asarray(values, dtype=np.float64)
    tt = np.asarray(truth_t_s, dtype=np.float64)
    tv = np.asarray(truth, dtype=np.float64)
    if t.shape != v.shape or tt.shape != tv.shape or tt.ndim != 1:
        raise DataError(
            f"signal_rmse needs times and values of one length each. Got {t.shape}, {v.shape} "
            f"and {tt.shape}, {tv.shape}."
        )
    inside = (t >= tt[0]) & (t <= tt[-1]) if tt.size else np.zeros(t.shape, dtype=bool)
    if not np.any(inside):
        raise DataError("signal_rmse: no estimate falls inside the truth's time span.")
    error = v[inside] - np.interp(t[inside], tt, tv)
    return float(np.sqrt(np.mean(error * error)))
