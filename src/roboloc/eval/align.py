"""Time association of two trajectories and their rigid alignment (Umeyama, without scale).

* :func:`associate` pairs every estimate pose with the reference pose nearest in time, within
  ``max_dt`` seconds; unmatched estimate poses are left out.
* :func:`umeyama` finds the rotation and translation that best map one point set onto another
  in the least-squares sense (S. Umeyama, IEEE TPAMI 13(4), 1991), in 3D (``"se3"``) or in the
  plane (``"se2"``: a rotation about z and a translation in x and y; z is left as it is).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
import numpy.typing as npt

from roboloc.errors import DataError
from roboloc.eval.trajectory import Trajectory, rotation_matrices
from roboloc.frames import quaternion_from_matrix

__all__ = [
    "ALIGNMENTS",
    "Alignment",
    "AlignmentMode",
    "align_trajectory",
    "associate",
    "umeyama",
]

FloatArray = npt.NDArray[np.float64]
AlignmentMode = Literal["none", "se2", "se3"]
ALIGNMENTS: tuple[AlignmentMode, ...] = ("none", "se2", "se3")


def associate(
    estimate: Trajectory,
    reference: Trajectory,
    *,
    max_dt: float = 0.01,
    offset_s: float = 0.0,
) -> tuple[Trajectory, Trajectory]:
    """Matched pairs: ``(estimate poses, reference poses)`` of equal length.

    Each estimate pose at ``t`` is paired with the reference pose whose stamp is nearest to
    ``t + offset_s`` (the earlier one on a tie) if they differ by at most ``max_dt`` seconds.

    Raises:
        DataError: for a negative or non-finite ``max_dt``, or when no pose can be paired
            (naming both time ranges).
    """
    if not (math.isfinite(max_dt) and max_dt >= 0.0):
        raise DataError(f"The maximum time difference must be a number >= 0 s. Got {max_dt!r}.")
    if len(estimate) == 0 or len(reference) == 0:
        empty = estimate.name if len(estimate) == 0 else reference.name
        raise DataError(f"Cannot associate: {empty} has no poses.")
    ref_t = reference.stamps
    want = estimate.stamps + offset_s
    right = np.clip(np.searchsorted(ref_t, want, side="left"), 0, len(ref_t) - 1)
    left = np.clip(right - 1, 0, len(ref_t) - 1)
    take_left = np.abs(want - ref_t[left]) <= np.abs(ref_t[right] - want)
    nearest = np.where(take_left, left, right)
    ok = np.abs(ref_t[nearest] - want) <= max_dt
    if not ok.any():
        raise DataError(
            f"No pose of {estimate.name} ({estimate.stamps[0]:.3f} .. {estimate.stamps[-1]:.3f} s)"
            f" is within {max_dt} s of a pose of {reference.name} "
            f"({ref_t[0]:.3f} .. {ref_t[-1]:.3f} s)."
        )
    return estimate.subset(np.flatnonzero(ok)), reference.subset(nearest[ok])


@dataclass(frozen=True)
class Alignment:
    """``reference ~= rotation @ estimate + translation`` for positions."""

    mode: AlignmentMode
    rotation: FloatArray
    translation: FloatArray

    @property
    def yaw_rad(self) -> float:
        return math.atan2(float(self.rotation[1, 0]), float(self.rotation[0, 0]))


def umeyama(source: FloatArray, target: FloatArray, mode: AlignmentMode) -> Alignment:
    """The rigid motion of ``mode`` that maps ``source`` (N, 3) onto ``target`` (N, 3).

    Raises:
        DataError: for arrays of different or wrong shape, or fewer than two points.
    """
    if mode not in ALIGNMENTS:
        raise DataError(f"The alignment must be one of {', '.join(ALIGNMENTS)}. Got {mode!r}.")
    if source.shape != target.shape or source.ndim != 2 or source.shape[1] != 3:
        raise DataError(
            f"Alignment needs two (N, 3) point sets. Got {source.shape} and {target.shape}."
        )
    if mode == "none":
        return Alignment(mode, np.eye(3), np.zeros(3))
    if source.shape[0] < 2:
        raise DataError(f"Alignment needs at least two poses. Got {source.shape[0]}.")
    dims = 2 if mode == "se2" else 3
    x = source[:, :dims]
    y = target[:, :dims]
    mu_x, mu_y = x.mean(axis=0), y.mean(axis=0)
    sigma = (y - mu_y).T @ (x - mu_x) / x.shape[0]
    U, _, Vt = np.linalg.svd(sigma)
    S = np.eye(dims)
    if np.linalg.det(U) * np.linalg.det(Vt) < 0.0:
        S[-1, -1] = -1.0
    R_small = U @ S @ Vt
    t_small = mu_y - R_small @ mu_x
    rotation = np.eye(3)
    rotation[:dims, :dims] = R_small
    translation = np.zeros(3)
    translation[:dims] = t_small
    return Alignment(mode, rotation, translation)


def align_trajectory(trajectory: Trajectory, alignment: Alignment) -> Trajectory:
    """``trajectory`` moved by ``alignment`` (positions and orientations; covariance rotated)."""
    if alignment.mode == "none":
        return trajectory
    R = alignment.rotation
    positions = trajectory.positions @ R.T + alignment.translation
    rotations = R @ rotation_matrices(trajectory.q_xyzw)
    q = np.array([quaternion_from_matrix(m) for m in rotations]).reshape(-1, 4)
    covariance = None
    if trajectory.covariance is not None:
        # the position block rotates with the frame; the angle blocks are left as they are
        # (Euler-angle covariances do not rotate linearly)
        covariance = np.array(trajectory.covariance)
        covariance[:, :3, :3] = R @ covariance[:, :3, :3] @ R.T
        covariance[:, :3, 3:] = R @ covariance[:, :3, 3:]
        covariance[:, 3:, :3] = covariance[:, 3:, :3] @ R.T
    return Trajectory.create(
        trajectory.stamps,
        positions,
        q,
        covariance=covariance,
        name=trajectory.name,
        orientation=trajectory.orientation,
    )
