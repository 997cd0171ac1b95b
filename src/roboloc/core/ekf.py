"""The extended Kalman filter of robot_localization: its motion model, Joseph-form update.

:class:`Ekf` is the stateful filter used by the fusion loop; :func:`ekf_predict` and
:func:`ekf_correct` are the same steps as pure functions (they copy their inputs).

With bias states (``n = 15 + k`` variables, :class:`~roboloc.core.state.BiasState`), the
prediction runs the compiled 15-variable kernel on the motion block, carries the
cross-covariance with the kernel's Jacobian (``P[:15, 15:] = J P[:15, 15:]``) and adds each
bias's random-walk noise; every correction, direct measurements included, is a dense Joseph-form
update over all n variables (compiled, :func:`roboloc.core._kernels.dense_correct_inplace`), so
that the biases learn through their correlations.  Model measurements (ranges, bearings) take
the same dense update with their Jacobian.  Without bias states the compiled 15-variable kernels
run exactly as before.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import numpy.typing as npt

from roboloc.core import _kernels
from roboloc.core.filter_base import KalmanFilter, check_bias_pairs
from roboloc.core.measurement import Measurement, Outcome
from roboloc.core.models import ModelMeasurement
from roboloc.core.state import ANGLES, STATE_SIZE, BiasState, wrap_angle
from roboloc.errors import DataError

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
        self.x15 = np.zeros(n)
        self.P15 = np.zeros((n, n))


def _predict(
    x: FloatArray, P: FloatArray, dt: float, Q: FloatArray, dyn: bool, ws: _Workspace
) -> None:
    _kernels.predict_inplace(x, P, dt, Q, dyn, ws.J, ws.work)


def _predict_augmented(
    x: FloatArray,
    P: FloatArray,
    dt: float,
    Q: FloatArray,
    dyn: bool,
    bias_noise: FloatArray,
    ws: _Workspace,
) -> None:
    """Predict a state with bias states after the 15: the kernel on the motion block, then
    ``P[:15, 15:] = J P[:15, 15:]``, ``P[15:, 15:] += dt diag(bias_noise)``, and the angle
    variances capped over the whole ``P`` (so the cross terms scale with them)."""
    n = STATE_SIZE
    ws.x15[:] = x[:n]
    ws.P15[:] = P[:n, :n]
    _kernels.predict_motion_inplace(ws.x15, ws.P15, dt, Q, dyn, ws.J, ws.work)
    x[:n] = ws.x15
    P[:n, :n] = ws.P15
    cross = ws.J @ P[:n, n:]
    P[:n, n:] = cross
    P[n:, :n] = cross.T
    k = np.arange(n, x.shape[0])
    P[k, k] += dt * bias_noise
    _kernels.cap_angle_variances(P, x.shape[0])


def _correct(x: FloatArray, P: FloatArray, m: Measurement, ws: _Workspace) -> Outcome:
    """A direct measurement: the compiled kernel for 15 variables, else the dense update."""
    if m.biases or x.shape[0] != STATE_SIZE:
        return _correct_direct_dense(x, P, m)
    return _correct_kernel(x, P, m, ws)


def _correct_kernel(x: FloatArray, P: FloatArray, m: Measurement, ws: _Workspace) -> Outcome:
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
        biases: bias states appended after the 15 (default none).
    """

    def __init__(
        self,
        *,
        process_noise: npt.ArrayLike,
        initial_covariance: npt.ArrayLike,
        initial_state: npt.ArrayLike | None = None,
        dynamic_process_noise: bool = False,
        biases: Sequence[BiasState] = (),
    ) -> None:
        super().__init__(
            process_noise=process_noise,
            initial_covariance=initial_covariance,
            initial_state=initial_state,
            dynamic_process_noise=dynamic_process_noise,
            biases=biases,
        )
        self._ws = _Workspace()
        self._augmented = bool(self.biases)

    def predict(self, dt: float) -> None:
        ws = self._ws
        if self._augmented:
            _predict_augmented(
                self.x, self.P, dt, self.Q, self.dynamic_process_noise, self.bias_noise, ws
            )
            return
        _kernels.predict_inplace(
            self.x, self.P, dt, self.Q, self.dynamic_process_noise, ws.J, ws.work
        )

    def correct(self, measurement: Measurement | ModelMeasurement) -> Outcome:
        if isinstance(measurement, Measurement):
            return _correct(self.x, self.P, measurement, self._ws)
        return _correct_model(self.x, self.P, measurement)


def _correct_direct_dense(x: FloatArray, P: FloatArray, m: Measurement) -> Outcome:
    """A direct measurement (plus its bias states) as a dense Joseph-form update over all n."""
    idx = m.indices
    n = x.shape[0]
    check_bias_pairs(m, n)
    H = np.zeros((idx.shape[0], n))
    H[np.arange(idx.shape[0]), idx] = 1.0
    predicted = x[idx].copy()
    for row, bias_index in m.biases:
        H[row, bias_index] = 1.0
        predicted[row] += x[bias_index]
    y = m.z - predicted
    for k, i in enumerate(idx):
        if i in ANGLES:
            y[k] = wrap_angle(float(y[k]))
    return _joseph(x, P, H, y, np.array(m.R), m.threshold, math.inf)


def _correct_model(x: FloatArray, P: FloatArray, m: ModelMeasurement) -> Outcome:
    """EKF update through a measurement model's Jacobian (Joseph form), in place."""
    H = np.asarray(m.model.jacobian(x), dtype=np.float64)
    y = m.model.residual(m.z, m.model.h(x))
    return _joseph(x, P, H, y, m.R, m.threshold, m.robust_threshold)


def _joseph(
    x: FloatArray,
    P: FloatArray,
    H: FloatArray,
    y: FloatArray,
    R: FloatArray,
    threshold: float,
    robust_threshold: float,
) -> Outcome:
    """The dense EKF update ``x += K y``, Joseph-form ``P``, gated and robust, in place.

    Compiled (:func:`roboloc.core._kernels.dense_correct_inplace`); ``x`` and ``P`` change only
    when the measurement is fused.
    """
    nis = np.empty(1)
    status = _kernels.dense_correct_inplace(
        x,
        P,
        np.ascontiguousarray(H, dtype=np.float64),
        np.ascontiguousarray(y, dtype=np.float64),
        np.ascontiguousarray(R, dtype=np.float64),
        float(threshold),
        float(robust_threshold),
        nis,
    )
    return Outcome(_STATUS[status], nis.item(0))


def ekf_predict(
    x: FloatArray,
    P: FloatArray,
    dt: float,
    Q: FloatArray,
    *,
    dynamic_process_noise: bool = False,
    bias_noise: npt.ArrayLike | None = None,
) -> tuple[FloatArray, FloatArray]:
    """Pure EKF prediction: returns new ``(x, P)``, inputs untouched.

    ``x`` may hold bias states after the 15; ``bias_noise`` is then their per-second
    random-walk variances (default zeros).  ``Q`` is the 15x15 motion noise.
    """
    x2, P2 = np.array(x, dtype=np.float64), np.array(P, dtype=np.float64)
    Q2 = np.asarray(Q, dtype=np.float64)
    k = x2.shape[0] - STATE_SIZE
    if k == 0 and bias_noise is None:
        _predict(x2, P2, dt, Q2, dynamic_process_noise, _Workspace())
        return x2, P2
    noise = np.zeros(k) if bias_noise is None else np.array(bias_noise, dtype=np.float64)
    if noise.shape != (k,):
        raise DataError(
            f"bias_noise must have {k} entries (one per bias state). Got {noise.shape}."
        )
    _predict_augmented(x2, P2, dt, Q2, dynamic_process_noise, noise, _Workspace())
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
