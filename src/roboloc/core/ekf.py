"""The extended Kalman filter of robot_localization: its motion model, Joseph-form update.

:class:`Ekf` is the stateful filter used by the fusion loop; :func:`ekf_predict` and
:func:`ekf_correct` are the same steps as pure functions (they copy their inputs).

The state is that of a :class:`~roboloc.core.layout.StateLayout` (the peer's 15 variables by
default).  Over the peer's layout the prediction runs the hand-unrolled 15-variable kernel of
:mod:`roboloc.core._kernels`; over any other layout the layout-driven kernel
(:mod:`roboloc.core._motion_kernels`) does the same step.

Every update is the one linear update of :mod:`roboloc.core._update_kernels` (Joseph form,
gated, angles wrapped, committed only when finite): a direct measurement as a selection of state
rows (specialised for the peer's 15 variables), each row plus its bias terms (bias states times
coefficients) when the measurement has any, so that the biases learn through their
correlations; a model
measurement (ranges, bearings) with the dense ``H`` of its Jacobian and its robust (Huber)
threshold.  The measurement picks which (:class:`~roboloc.core.measurement.Observation`).

With bias states (:class:`~roboloc.core.layout.BiasState`) over the peer's motion variables,
the prediction runs the compiled 15-variable kernel on the motion block, carries the
cross-covariance with the kernel's Jacobian (``P[:m, m:] = J P[:m, m:]``) and adds each bias's
random-walk noise; over another layout the layout kernel moves all n variables at once.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import numpy.typing as npt

from roboloc.core import _kernels
from roboloc.core.filter_base import (
    KalmanFilter,
    check_bias_terms,
    check_indices,
    layout_for_state,
)
from roboloc.core.layout import OMNI_3D, BiasState, StateLayout
from roboloc.core.measurement import Measurement, Observation, Outcome
from roboloc.core.models import ModelMeasurement
from roboloc.core.process import Omnidirectional
from roboloc.errors import DataError

__all__ = ["Ekf", "ekf_correct", "ekf_predict"]

FloatArray = npt.NDArray[np.float64]

_STATUS_BY_CODE = {
    _kernels.ACCEPTED: "fused",
    _kernels.REJECTED: "rejected",
    _kernels.NOT_POSITIVE_DEFINITE: "failed",
    _kernels.NON_FINITE: "failed",
    _kernels.ROLLED_BACK: "rolled back",
}
# indexed by code; OUTSIDE_STATE raises before the outcome is read
_STATUS = tuple(_STATUS_BY_CODE.get(code, "failed") for code in range(_kernels.ROLLED_BACK + 1))


class _Workspace:
    """Preallocated scratch arrays, so predict and correct allocate nothing: ``n`` state
    variables, ``m`` of them motion variables (the peer's kernel's Jacobian and copies)."""

    def __init__(self, n: int, m: int) -> None:
        self.J = np.zeros((m, m))
        self.work = np.zeros((m, m))
        self.L = np.zeros((n, n))
        self.rows = np.zeros((n, n))
        self.K = np.zeros((n, n))
        self.A = np.zeros((n, n))
        self.y = np.zeros(n)
        self.nis = np.zeros(1)
        self.idx = np.zeros(n, dtype=np.int64)
        #: the packed bias terms of the measurement being fused (``bias[0] == 0``: none);
        #: room for one term per (row, state) pair, none between corrections
        self.bias = np.zeros(1 + 3 * n * n)
        self.R = np.zeros((n, n))
        self.x15 = np.zeros(m)
        self.P15 = np.zeros((m, m))


class _Steps:
    """Which kernels a layout runs, with their workspaces (one per filter or pure call)."""

    def __init__(self, layout: StateLayout) -> None:
        self.layout = layout
        self.angles = layout.angles
        self.size = layout.size
        m = layout.motion_size
        #: the peer's 15 motion variables: its hand-unrolled kernels
        self.peer_motion = layout.motion == OMNI_3D.motion
        self.peer = self.peer_motion and not layout.biases
        self.model = Omnidirectional(layout)
        self.ws = _Workspace(layout.size, m)
        self.density = np.zeros((layout.size, layout.size))
        self._density_of: tuple[FloatArray | None, FloatArray | None] = (None, None)

    def predict(
        self,
        x: FloatArray,
        P: FloatArray,
        dt: float,
        Q: FloatArray,
        dyn: bool,
        bias_noise: FloatArray,
    ) -> None:
        ws = self.ws
        if self.peer:
            _kernels.predict_inplace(x, P, dt, Q, dyn, ws.J, ws.work)
        elif self.peer_motion:
            _predict_augmented(x, P, dt, Q, dyn, bias_noise, ws)
        else:
            self.model.predict(x, P, dt, self._density(Q, bias_noise), dynamic=dyn)

    def _density(self, Q: FloatArray, bias_noise: FloatArray) -> FloatArray:
        """The (n, n) noise density of ``Q`` and ``bias_noise``, rebuilt only when another
        array is passed (a filter's own ``Q`` and ``bias_noise`` are fixed once it exists)."""
        if Q is not self._density_of[0] or bias_noise is not self._density_of[1]:
            self.density = self.model.noise_density(Q, bias_noise)
            self._density_of = (Q, bias_noise)
        return self.density

    def correct(self, x: FloatArray, P: FloatArray, m: Measurement) -> Outcome:
        """A direct measurement: the linear update of selected state rows, each plus its bias
        terms when the measurement has any."""
        packed = m.packed
        if packed[int(packed[0])] >= self.size:  # its last index is its largest
            check_indices(m, self.layout)  # raises, naming the index and the layout
        ws = self.ws
        if m.biases:
            check_bias_terms(m, self.layout)
            m.bias_terms(ws.bias)
            try:
                return self._correct_rows(x, P, m)
            finally:
                ws.bias[0] = 0.0
        if self.peer:
            return self.correct_peer(x, P, m)
        return self._correct_rows(x, P, m)

    def correct_peer(self, x: FloatArray, P: FloatArray, m: Measurement) -> Outcome:
        """The peer's 15 variables, no bias terms: its unrolled kernel, which refuses an index
        outside the state (then :func:`check_indices` raises, naming it)."""
        ws = self.ws
        status = _kernels.correct_inplace(
            x, P, m.packed, m.threshold, ws.idx, ws.R, ws.L, ws.rows, ws.K, ws.A, ws.y, ws.nis
        )
        if status == _kernels.OUTSIDE_STATE:
            check_indices(m, self.layout)  # raises for an index outside the state
            raise DataError(f"{m.source}: {m.size} rows do not fit a state of {self.size}.")
        return Outcome(_STATUS[status], ws.nis.item(0), ws.y[: int(m.packed[0])].copy())

    def _correct_rows(self, x: FloatArray, P: FloatArray, m: Measurement) -> Outcome:
        ws = self.ws
        status = _kernels.correct_layout_inplace(
            x, P, m.packed, m.threshold, self.angles, ws.idx, ws.bias, ws.R, ws.L, ws.rows, ws.K,
            ws.A, ws.y, ws.nis,
        )  # fmt: skip
        return Outcome(_STATUS[status], ws.nis.item(0), ws.y[: int(m.packed[0])].copy())

    def correct_model(self, x: FloatArray, P: FloatArray, m: ModelMeasurement) -> Outcome:
        """EKF update through a measurement model's Jacobian (Joseph form), in place."""
        H = np.asarray(m.model.jacobian(x), dtype=np.float64)
        y = m.model.residual(m.z, m.model.h(x))
        return _joseph(x, P, H, y, m.R, m.threshold, m.robust_threshold, self.angles)


def _predict_augmented(
    x: FloatArray,
    P: FloatArray,
    dt: float,
    Q: FloatArray,
    dyn: bool,
    bias_noise: FloatArray,
    ws: _Workspace,
) -> None:
    """Predict the peer's motion variables with bias states after them: the kernel on the
    motion block, then ``P[:m, m:] = J P[:m, m:]``, ``P[m:, m:] += dt diag(bias_noise)``, and
    the angle variances capped over the whole ``P`` (so the cross terms scale with them)."""
    n = OMNI_3D.motion_size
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


class Ekf(KalmanFilter):
    """robot_localization's EKF over a state layout (by default the peer's 15 variables).

    Args (keyword-only):
        process_noise: Q (m, m) per second over the m motion variables; a step of ``dt`` adds
            ``dt * Q``.
        initial_covariance: P before the first measurement.
        initial_state: x before the first measurement (default zeros).
        dynamic_process_noise: scale the pose block of Q by |twist|^2 (the peer's
            ``dynamic_process_noise_covariance``).
        biases: bias states appended after the motion variables (default none).
        layout: the motion variables (default the peer's 15).
    """

    def __init__(
        self,
        *,
        process_noise: npt.ArrayLike,
        initial_covariance: npt.ArrayLike,
        initial_state: npt.ArrayLike | None = None,
        dynamic_process_noise: bool = False,
        biases: Sequence[BiasState] = (),
        layout: StateLayout = OMNI_3D,
    ) -> None:
        super().__init__(
            process_noise=process_noise,
            initial_covariance=initial_covariance,
            initial_state=initial_state,
            dynamic_process_noise=dynamic_process_noise,
            biases=biases,
            layout=layout,
        )
        self._steps = _Steps(self.layout)

    def predict(self, dt: float) -> None:
        steps = self._steps
        if steps.peer:  # the peer's 15 variables: its kernel, without a further call
            ws = steps.ws
            _kernels.predict_inplace(
                self.x, self.P, dt, self.Q, self.dynamic_process_noise, ws.J, ws.work
            )
            return
        steps.predict(self.x, self.P, dt, self.Q, self.dynamic_process_noise, self.bias_noise)

    def fuse_direct(self, measurement: Measurement) -> Outcome:
        steps = self._steps
        if steps.peer and not measurement.biases:  # the hot path: the kernel checks the indices
            return steps.correct_peer(self.x, self.P, measurement)
        return steps.correct(self.x, self.P, measurement)

    def fuse_model(self, measurement: ModelMeasurement) -> Outcome:
        return self._steps.correct_model(self.x, self.P, measurement)


class _PureFuser:
    """The EKF's updates on given arrays (a :class:`~roboloc.core.measurement.Fuser`)."""

    def __init__(self, steps: _Steps, x: FloatArray, P: FloatArray) -> None:
        self.steps, self.x, self.P = steps, x, P

    def fuse_direct(self, measurement: Measurement) -> Outcome:
        return self.steps.correct(self.x, self.P, measurement)

    def fuse_model(self, measurement: ModelMeasurement) -> Outcome:
        return self.steps.correct_model(self.x, self.P, measurement)


def _joseph(
    x: FloatArray,
    P: FloatArray,
    H: FloatArray,
    y: FloatArray,
    R: FloatArray,
    threshold: float,
    robust_threshold: float,
    angles: npt.NDArray[np.int64],
) -> Outcome:
    """The linear update with a dense ``H`` (``x += K y``, Joseph-form ``P``, gated and robust)
    in place; ``x`` and ``P`` change only when the measurement is fused.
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
        angles,
    )
    return Outcome(_STATUS[status], nis.item(0), np.array(y, dtype=np.float64))


def ekf_predict(
    x: FloatArray,
    P: FloatArray,
    dt: float,
    Q: FloatArray,
    *,
    dynamic_process_noise: bool = False,
    bias_noise: npt.ArrayLike | None = None,
    layout: StateLayout | None = None,
) -> tuple[FloatArray, FloatArray]:
    """Pure EKF prediction: returns new ``(x, P)``, inputs untouched.

    ``layout`` names the variables of ``x`` (default: the peer's 15, with any further entries
    bias states); ``Q`` is the motion noise over its motion variables and ``bias_noise`` the
    bias states' per-second random-walk variances (default zeros).
    """
    x2, P2 = np.array(x, dtype=np.float64), np.array(P, dtype=np.float64)
    Q2 = np.asarray(Q, dtype=np.float64)
    lay = layout_for_state(x2.shape[0], layout)
    k = len(lay.biases)
    noise = np.zeros(k) if bias_noise is None else np.array(bias_noise, dtype=np.float64)
    if noise.shape != (k,):
        raise DataError(
            f"bias_noise must have {k} entries (one per bias state). Got {noise.shape}."
        )
    _Steps(lay).predict(x2, P2, dt, Q2, dynamic_process_noise, noise)
    return x2, P2


def ekf_correct(
    x: FloatArray,
    P: FloatArray,
    measurement: Observation,
    *,
    layout: StateLayout | None = None,
) -> tuple[FloatArray, FloatArray, Outcome]:
    """Pure EKF correction: returns new ``(x, P, outcome)``, inputs untouched."""
    x2, P2 = np.array(x, dtype=np.float64), np.array(P, dtype=np.float64)
    steps = _Steps(layout_for_state(x2.shape[0], layout))
    outcome = measurement.fuse(_PureFuser(steps, x2, P2))
    return x2, P2, outcome
