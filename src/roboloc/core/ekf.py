"""The extended Kalman filter of robot_localization: its motion model, Joseph-form update.

:class:`Ekf` is the stateful filter used by the fusion loop; :func:`ekf_predict` and
:func:`ekf_correct` are the same steps as pure functions (they copy their inputs).
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from roboloc.core import _kernels
from roboloc.core.filter_base import KalmanFilter
from roboloc.core.measurement import Measurement, Outcome
from roboloc.core.models import ModelMeasurement, huber_noise_scale
from roboloc.core.state import ANGLES, STATE_SIZE, wrap_angle

__all__ = ["Ekf", "ekf_correct", "ekf_predict"]

FloatArray = npt.NDArray[np.float64]

_STATUS_BY_CODE = {
    _kernels.ACCEPTED: "fused",
    _kernels.REJECTED: "rejected",
    _kernels.NOT_POSITIVE_DEFINITE: "failed",
}
_STATUS = tuple(_STATUS_BY_CODE[code] for code in range(len(_STATUS_BY_CODE)))


class _Workspace:
    """Preallocated scratch arrays, so predict and correct allocate nothing."""

    def __init__(self) -> None:
        n = STATE_SIZE
        self.J = np.zeros((n, n))
        self.work = np.zeros((n, n))
        self.L = np.zeros((n, n))
        self.rows = np.zeros((n, n))
        self.K = np.zeros((n, n))
        self.A = np.zeros((n, n))
        self.y = np.zeros(n)
        self.nis = np.zeros(1)
        self.idx = np.zeros(n, dtype=np.int64)
        self.R = np.zeros((n, n))


def _predict(
    x: FloatArray, P: FloatArray, dt: float, Q: FloatArray, dyn: bool, ws: _Workspace
) -> None:
    _kernels.predict_inplace(x, P, dt, Q, dyn, ws.J, ws.work)


def _correct(x: FloatArray, P: FloatArray, m: Measurement, ws: _Workspace) -> Outcome:
    status = _kernels.correct_inplace(
        x, P, m.packed, m.threshold, ws.idx, ws.R, ws.L, ws.rows, ws.K, ws.A, ws.y, ws.nis
    )
    return Outcome(_STATUS[status], ws.nis.item(0))


class Ekf(KalmanFilter):
    """robot_localization's EKF over the 15-variable state.

    Args (keyword-only):
        process_noise: Q (15, 15) per second; a step of ``dt`` adds ``dt * Q``.
        initial_covariance: P before the first measurement.
        initial_state: x before the first measurement (default zeros).
        dynamic_process_noise: scale the pose block of Q by |twist|^2 (the peer's
            ``dynamic_process_noise_covariance``).
    """

    def __init__(
        self,
        *,
        process_noise: npt.ArrayLike,
        initial_covariance: npt.ArrayLike,
        initial_state: npt.ArrayLike | None = None,
        dynamic_process_noise: bool = False,
    ) -> None:
        super().__init__(
            process_noise=process_noise,
            initial_covariance=initial_covariance,
            initial_state=initial_state,
            dynamic_process_noise=dynamic_process_noise,
        )
        self._ws = _Workspace()

    def predict(self, dt: float) -> None:
        ws = self._ws
        _kernels.predict_inplace(
            self.x, self.P, dt, self.Q, self.dynamic_process_noise, ws.J, ws.work
        )

    def correct(self, measurement: Measurement | ModelMeasurement) -> Outcome:
        if isinstance(measurement, Measurement):
            return _correct(self.x, self.P, measurement, self._ws)
        return _correct_model(self.x, self.P, measurement)


def _correct_model(x: FloatArray, P: FloatArray, m: ModelMeasurement) -> Outcome:
    """EKF update through a measurement model's Jacobian (Joseph form), in place."""
    H = np.asarray(m.model.jacobian(x), dtype=np.float64)
    y = m.model.residual(m.z, m.model.h(x))
    S = H @ P @ H.T + m.R
    S = 0.5 * (S + S.T)
    try:
        L = np.linalg.cholesky(S)
    except np.linalg.LinAlgError:
        return Outcome("failed")
    u = np.linalg.solve(L, y)
    nis = float(u @ u)
    if not np.isfinite(nis):
        return Outcome("failed")
    if nis >= m.threshold * m.threshold:
        return Outcome("rejected", nis)
    R = m.R
    scale = huber_noise_scale(nis, m.robust_threshold)
    if scale > 1.0:  # robust update: fuse an outlier with inflated noise
        R = m.R * scale
        S = H @ P @ H.T + R
        try:
            L = np.linalg.cholesky(0.5 * (S + S.T))
        except np.linalg.LinAlgError:
            return Outcome("failed", nis)
    PHt = P @ H.T
    K = np.linalg.solve(L.T, np.linalg.solve(L, PHt.T)).T
    x_new = x + K @ y
    IKH = np.eye(STATE_SIZE) - K @ H
    P_new = IKH @ P @ IKH.T + K @ R @ K.T
    if not (np.all(np.isfinite(x_new)) and np.all(np.isfinite(P_new))):
        return Outcome("failed", nis)
    for i in ANGLES:
        x_new[i] = wrap_angle(float(x_new[i]))
    x[:] = x_new
    P[:] = 0.5 * (P_new + P_new.T)
    return Outcome("fused", nis)


def ekf_predict(
    x: FloatArray, P: FloatArray, dt: float, Q: FloatArray, *, dynamic_process_noise: bool = False
) -> tuple[FloatArray, FloatArray]:
    """Pure EKF prediction: returns new ``(x, P)``, inputs untouched."""
    x2, P2 = np.array(x, dtype=np.float64), np.array(P, dtype=np.float64)
    _predict(x2, P2, dt, np.asarray(Q, dtype=np.float64), dynamic_process_noise, _Workspace())
    return x2, P2


def ekf_correct(
    x: FloatArray, P: FloatArray, measurement: Measurement | ModelMeasurement
) -> tuple[FloatArray, FloatArray, Outcome]:
    """Pure EKF correction: returns new ``(x, P, outcome)``, inputs untouched."""
    x2, P2 = np.array(x, dtype=np.float64), np.array(P, dtype=np.float64)
    if isinstance(measurement, Measurement):
        outcome = _correct(x2, P2, measurement, _Workspace())
    else:
        outcome = _correct_model(x2, P2, measurement)
    return x2, P2, outcome
