"""Orientation errors: the full rotation angle and its split into heading and inclination.

The split follows the BROAD benchmark (Laidig et al., "BROAD - A Benchmark for Robust Inertial
Orientation Estimation", Data 6(7), 2021): the error is the rotation that takes the reference
orientation onto the estimate, expressed in the *global* frame,

    q_err = q_est * q_ref^-1,

and is factored into a rotation about the global vertical (z, up) and the rest:

* **total** -- the angle of ``q_err``: ``2 acos(|w|)``;
* **heading** -- the angle of its rotation about the vertical: ``2 atan(|z| / |w|)``;
* **inclination** -- the angle of what is left once that is removed: ``2 acos(sqrt(w^2 + z^2))``
  (a tilt error; the gravity direction the estimate sees is off by that much).

All angles are in radians in ``[0, pi]``; quaternions are in ROS order ``x, y, z, w`` and
normalised here.  A heading error and an inclination error compose into the total (for a pure
heading or a pure tilt error, the other part is 0).  Pure functions, nothing at import.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from roboloc.errors import DataError
from roboloc.eval.trajectory import Trajectory

__all__ = [
    "OrientationErrors",
    "error_quaternions",
    "orientation_errors",
    "quaternion_errors",
    "quaternion_product_xyzw",
]

FloatArray = npt.NDArray[np.float64]


def _unit_quaternions(q_xyzw: npt.ArrayLike, what: str) -> FloatArray:
    q = np.asarray(q_xyzw, dtype=np.float64)
    if q.ndim != 2 or q.shape[1] != 4:
        raise DataError(f"The {what} quaternions must be an (N, 4) array. Got shape {q.shape}.")
    norm = np.linalg.norm(q, axis=1)
    bad = np.flatnonzero(~(np.isfinite(norm) & (norm > 0.0)))
    if bad.size:
        raise DataError(
            f"The {what} quaternions must be finite and non-zero. Got {q[bad[0]].tolist()} "
            f"at row {int(bad[0])}."
        )
    return np.asarray(q / norm[:, None])


def quaternion_product_xyzw(a_xyzw: FloatArray, b_xyzw: FloatArray) -> FloatArray:
    """Row-wise Hamilton products ``a * b`` (N, 4) of quaternions in ``x, y, z, w`` order."""
    ax, ay, az, aw = (a_xyzw[:, i] for i in range(4))
    bx, by, bz, bw = (b_xyzw[:, i] for i in range(4))
    return np.stack(
        [
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz,
        ],
        axis=1,
    )


def error_quaternions(q_est_xyzw: npt.ArrayLike, q_ref_xyzw: npt.ArrayLike) -> FloatArray:
    """The global-frame errors ``q_est * q_ref^-1`` (N, 4), unit quaternions in xyzw order.

    Raises:
        DataError: for arrays that are not (N, 4) of the same N, or a zero or non-finite row.
    """
    est = _unit_quaternions(q_est_xyzw, "estimated")
    ref = _unit_quaternions(q_ref_xyzw, "reference")
    if est.shape != ref.shape:
        raise DataError(
            f"The estimated and reference quaternions must pair up row by row. Got "
            f"{est.shape[0]} and {ref.shape[0]} rows."
        )
    inverse = ref * np.array([-1.0, -1.0, -1.0, 1.0])
    product = quaternion_product_xyzw(est, inverse)
    return np.asarray(product / np.linalg.norm(product, axis=1)[:, None])


def _rmse_deg(errors: FloatArray) -> float:
    if errors.size == 0:
        return math.nan
    return math.degrees(float(np.sqrt(np.mean(errors * errors))))


@dataclass(frozen=True)
class OrientationErrors:
    """Per-pair orientation errors (radians, each in ``[0, pi]``) and their RMSEs in degrees."""

    total_rad: FloatArray
    heading_rad: FloatArray
    inclination_rad: FloatArray

    @property
    def pairs(self) -> int:
        return int(self.total_rad.shape[0])

    @property
    def rotation_rmse_deg(self) -> float:
        """RMSE of the full 3D error angle (NaN without pairs)."""
        return _rmse_deg(self.total_rad)

    @property
    def heading_rmse_deg(self) -> float:
        """RMSE of the error's rotation about the vertical (NaN without pairs)."""
        return _rmse_deg(self.heading_rad)

    @property
    def inclination_rmse_deg(self) -> float:
        """RMSE of the error's tilt, its part off the vertical (NaN without pairs)."""
        return _rmse_deg(self.inclination_rad)

    def subset(self, mask: npt.ArrayLike) -> OrientationErrors:
        """The errors of the pairs ``mask`` selects (a boolean array or indices)."""
        i = np.asarray(mask)
        return OrientationErrors(self.total_rad[i], self.heading_rad[i], self.inclination_rad[i])


def quaternion_errors(q_est_xyzw: npt.ArrayLike, q_ref_xyzw: npt.ArrayLike) -> OrientationErrors:
    """Total, heading and inclination errors of paired quaternions (see the module docstring).

    Raises:
        DataError: as :func:`error_quaternions`.
    """
    q = error_quaternions(q_est_xyzw, q_ref_xyzw)
    z, w = np.abs(q[:, 2]), np.abs(q[:, 3])
    total = 2.0 * np.arccos(np.clip(w, 0.0, 1.0))
    heading = 2.0 * np.arctan2(z, w)
    inclination = 2.0 * np.arccos(np.clip(np.sqrt(w * w + z * z), 0.0, 1.0))
    return OrientationErrors(total, heading, inclination)


def orientation_errors(estimate: Trajectory, reference: Trajectory) -> OrientationErrors | None:
    """:func:`quaternion_errors` of associated trajectories; ``None`` when either has no
    orientation (a truth of positions only).

    Raises:
        DataError: if the trajectories are not associated (different lengths).
    """
    if len(estimate) != len(reference):
        raise DataError(
            f"{estimate.name} and {reference.name} must be associated first: "
            f"{len(estimate)} and {len(reference)} poses."
        )
    if not (estimate.orientation and reference.orientation):
        return None
    return quaternion_errors(estimate.q_xyzw, reference.q_xyzw)
