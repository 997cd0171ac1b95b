"""A timed sequence of poses, optionally with the estimator's pose covariance.

Conventions: ``stamps`` in seconds (N,), strictly increasing; ``positions`` (N, 3) in metres;
``q_xyzw`` (N, 4) unit quaternions in ROS order; ``covariance`` (N, 6, 6) or ``None``, over
``x y z roll pitch yaw`` as in geometry_msgs/PoseWithCovariance.  All arrays are float64 and
read-only.  ``orientation`` is False for a source of positions only (a truth without heading):
its ``q_xyzw`` is then the identity placeholder, and metrics of orientation skip it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from roboloc.errors import DataError

__all__ = ["Trajectory", "rotation_matrices", "yaw_angles"]

FloatArray = npt.NDArray[np.float64]


def _frozen(a: npt.ArrayLike) -> FloatArray:
    out = np.array(a, dtype=np.float64)
    out.setflags(write=False)
    return out


@dataclass(frozen=True, eq=False)
class Trajectory:
    """Poses over time.  Build with :meth:`create`, which checks the arrays.

    ``name`` says where it came from (a file and topic) for messages.
    """

    stamps: FloatArray
    positions: FloatArray
    q_xyzw: FloatArray
    covariance: FloatArray | None = None
    name: str = "trajectory"
    orientation: bool = True

    @staticmethod
    def create(
        stamps: npt.ArrayLike,
        positions: npt.ArrayLike,
        q_xyzw: npt.ArrayLike | None = None,
        *,
        covariance: npt.ArrayLike | None = None,
        name: str = "trajectory",
        orientation: bool = True,
    ) -> Trajectory:
        """Check and freeze the arrays; quaternions are normalised (identity when ``None``).

        Raises:
            DataError: naming ``name`` and the problem: wrong shapes, NaN or infinite values,
                a zero quaternion, or stamps that repeat or go back (with the index).
        """
        t = np.array(stamps, dtype=np.float64).reshape(-1)
        n = t.shape[0]
        p = np.array(positions, dtype=np.float64)
        if p.shape != (n, 3):
            raise DataError(f"{name}: positions must have shape ({n}, 3). Got {p.shape}.")
        q = np.tile([0.0, 0.0, 0.0, 1.0], (n, 1)) if q_xyzw is None else np.array(q_xyzw, float)
        if q.shape != (n, 4):
            raise DataError(f"{name}: quaternions must have shape ({n}, 4). Got {q.shape}.")
        for what, values in (("stamps", t), ("positions", p), ("quaternions", q)):
            bad = np.flatnonzero(~np.isfinite(values.reshape(n, -1)).all(axis=1))
            if bad.size:
                raise DataError(f"{name}: pose {bad[0]} has a NaN or infinite value in {what}.")
        norms = np.linalg.norm(q, axis=1)
        bad = np.flatnonzero(norms < 1e-9)
        if bad.size:
            raise DataError(f"{name}: pose {bad[0]} has a zero quaternion.")
        q = q / norms[:, None]
        steps = np.diff(t)
        bad = np.flatnonzero(steps <= 0.0)
        if bad.size:
            k = int(bad[0]) + 1
            kind = "repeats" if steps[k - 1] == 0.0 else "goes back"
            raise DataError(
                f"{name}: the stamp of pose {k} ({t[k]:.9f} s) {kind} "
                f"(previous {t[k - 1]:.9f} s); stamps must increase."
            )
        cov = None
        if covariance is not None:
            cov = np.array(covariance, dtype=np.float64)
            if cov.shape != (n, 6, 6):
                raise DataError(f"{name}: covariance must have shape ({n}, 6, 6). Got {cov.shape}.")
            bad = np.flatnonzero(~np.isfinite(cov.reshape(n, -1)).all(axis=1))
            if bad.size:
                raise DataError(f"{name}: the covariance of pose {bad[0]} is not finite.")
        return Trajectory(
            _frozen(t), _frozen(p), _frozen(q), None if cov is None else _frozen(cov), name,
            orientation,
        )  # fmt: skip

    def __len__(self) -> int:
        return int(self.stamps.shape[0])

    def subset(self, index: npt.ArrayLike) -> Trajectory:
        """The poses at ``index`` (an integer array, increasing)."""
        i = np.asarray(index, dtype=np.int64)
        cov = None if self.covariance is None else self.covariance[i]
        return Trajectory(
            _frozen(self.stamps[i]),
            _frozen(self.positions[i]),
            _frozen(self.q_xyzw[i]),
            None if cov is None else _frozen(cov),
            self.name,
            self.orientation,
        )

    def path_length(self) -> FloatArray:
        """Distance travelled from the first pose to each pose (N,), metres."""
        steps = np.linalg.norm(np.diff(self.positions, axis=0), axis=1)
        return np.concatenate(([0.0], np.cumsum(steps)))


def rotation_matrices(q_xyzw: FloatArray) -> FloatArray:
    """Rotation matrices (N, 3, 3) of unit quaternions (N, 4) in ROS order."""
    x, y, z, w = (q_xyzw[:, i] for i in range(4))
    R = np.empty((q_xyzw.shape[0], 3, 3))
    R[:, 0, 0] = 1.0 - 2.0 * (y * y + z * z)
    R[:, 0, 1] = 2.0 * (x * y - z * w)
    R[:, 0, 2] = 2.0 * (x * z + y * w)
    R[:, 1, 0] = 2.0 * (x * y + z * w)
    R[:, 1, 1] = 1.0 - 2.0 * (x * x + z * z)
    R[:, 1, 2] = 2.0 * (y * z - x * w)
    R[:, 2, 0] = 2.0 * (x * z - y * w)
    R[:, 2, 1] = 2.0 * (y * z + x * w)
    R[:, 2, 2] = 1.0 - 2.0 * (x * x + y * y)
    return R


def yaw_angles(q_xyzw: FloatArray) -> FloatArray:
    """Yaw (N,) of ``Rz(yaw) Ry(pitch) Rx(roll)`` for unit quaternions (N, 4), radians."""
    x, y, z, w = (q_xyzw[:, i] for i in range(4))
    return np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
