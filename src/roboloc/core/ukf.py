"""The unscented Kalman filter over robot_localization's 15-variable state, kept finite and SPD.

Same state, motion model (:mod:`roboloc.core.motion`, compiled in
:mod:`roboloc.core._ukf_kernels`), measurement records, time logic and fusion loop as the EKF;
the peer's ``ukf_localization_node`` parameters ``alpha``, ``kappa`` and ``beta`` set the sigma
points.  Bias states (:class:`~roboloc.core.layout.BiasState`) are variables after the 15, as in
the EKF: the sigma points span all ``n = 15 + k``, the motion model leaves the biases as they
are, each gains its random-walk variance per second, and measurements read them (a direct
measurement's bias terms, a model's bias and scale indices).  Where the peer's UKF turns NaN,
this one does not (docs/ukf.md):

* sums over sigma points are taken over deviations from the central point, so the huge negative
  central weight of small ``alpha`` cancels nothing; roll, pitch and yaw are averaged on the
  circle and their residuals wrapped;
* the covariance is symmetrised after every step and checked by a Cholesky factorisation; when
  that fails it is repaired (:func:`nearest_positive_definite`: eigenvalue clipping of the
  correlation matrix, then diagonal jitter if needed), and the repair is counted in
  :attr:`Ukf.stats`;
* the variance of an angle is capped at pi^2 (one turn of uncertainty says everything);
* a step whose result is not finite is not applied: the state stays as it was before the step
  and the measurement's outcome is "failed".

:func:`ukf_predict` and :func:`ukf_correct` are the same steps as pure functions.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from roboloc.core import _ukf_kernels as _k
from roboloc.core.filter_base import (
    KalmanFilter,
    check_bias_terms,
    check_indices,
    layout_for_state,
)
from roboloc.core.layout import OMNI_3D, BiasState, StateLayout
from roboloc.core.measurement import Measurement, Observation, Outcome
from roboloc.core.models import ModelMeasurement, huber_noise_scale
from roboloc.core.process import Omnidirectional
from roboloc.core.state import wrap_angle
from roboloc.errors import ConfigError, DataError, NumericalError

__all__ = [
    "EIGENVALUE_FLOOR",
    "SigmaWeights",
    "Ukf",
    "UkfStats",
    "nearest_positive_definite",
    "ukf_correct",
    "ukf_predict",
]

FloatArray = npt.NDArray[np.float64]

#: Smallest eigenvalue kept when repairing a covariance, relative to the variances (the repair
#: works on the correlation matrix, whose diagonal is 1).
EIGENVALUE_FLOOR = 1e-10


@dataclass(frozen=True)
class SigmaWeights:
    """Scaled unscented-transform weights for ``n`` variables (``c = n + lambda``).

    ``c = alpha^2 (n + kappa)``, with ``n = 15`` plus one per bias state.

    Attributes:
        alpha, kappa, beta: the peer's parameters.
        n: the number of state variables (15, plus one per bias state).
        gamma: ``sqrt(c)``; sigma points are ``x +- gamma * L[:, j]`` with ``P = L L'``.
        w: weight of each of the ``2n`` outer points, ``1 / (2c)``, for mean and covariance.
        wm0, wc0: mean and covariance weights of the central point.
    """

    alpha: float
    kappa: float
    beta: float
    n: int
    gamma: float
    w: float
    wm0: float
    wc0: float

    @staticmethod
    def create(alpha: float, kappa: float, beta: float, *, n: int) -> SigmaWeights:
        """Validated weights for a state of ``n`` variables.

        Raises:
            ConfigError: if a parameter is not finite, ``alpha`` is not positive, or
                ``alpha^2 (n + kappa)`` is not positive (no sigma-point spread).
        """
        for name, value in (("alpha", alpha), ("kappa", kappa), ("beta", beta)):
            if not math.isfinite(value):
                raise ConfigError(f"The UKF parameter {name!r} must be finite. Got {value!r}.")
        if not alpha > 0.0:
            raise ConfigError(f"The UKF parameter 'alpha' must be positive. Got {alpha!r}.")
        if n < 1:
            raise ConfigError(f"A UKF state has at least one variable. Got n={n}.")
        c = alpha * alpha * (n + kappa)
        if not c > 0.0 or not math.isfinite(1.0 / (2.0 * c)):
            raise ConfigError(
                "The UKF parameters must give a positive sigma-point spread "
                f"alpha^2 * (n + kappa) for its n = {n} state variables. Got alpha={alpha!r}, "
                f"kappa={kappa!r}: {c!r}."
            )
        w = 1.0 / (2.0 * c)
        wm0 = (c - n) / c
        wc0 = wm0 + 1.0 - alpha**2 + beta
        return SigmaWeights(alpha, kappa, beta, n, math.sqrt(c), w, wm0, wc0)

    @property
    def beta_term(self) -> float:
        """``beta - alpha^2``: the weight of the mean-offset term in the covariance."""
        return self.beta - self.alpha * self.alpha


@dataclass
class UkfStats:
    """What the numerical safeguards did (counts since construction)."""

    repairs: int = 0
    """Covariances repaired because their Cholesky factorisation failed."""
    angle_caps: int = 0
    """Angle variances capped at pi^2 by a prediction."""
    non_finite: int = 0
    """Steps not applied because their result was not finite."""
    failed_predictions: int = 0
    """Predictions not applied (non-finite or unrepairable covariance)."""


def nearest_positive_definite(P: FloatArray) -> FloatArray | None:
    """A symmetric positive definite matrix close to ``P``, or None if ``P`` is not finite.

    ``P`` is symmetrised and scaled to its correlation matrix (variables with no positive
    variance keep unit scale), whose eigenvalues are clipped at :data:`EIGENVALUE_FLOOR`; the
    result is scaled back.  If rounding still defeats the Cholesky factorisation, a growing
    multiple of the diagonal is added until it succeeds.
    """
    if not np.all(np.isfinite(P)):
        return None
    S = 0.5 * (P + P.T)
    diag = np.diag(S)
    d = np.sqrt(np.where(diag > 0.0, diag, 1.0))
    scale = np.outer(d, d)
    eigenvalues, V = np.linalg.eigh(S / scale)
    C = (V * np.maximum(eigenvalues, EIGENVALUE_FLOOR)) @ V.T
    out: FloatArray = 0.5 * (C + C.T) * scale
    jitter = EIGENVALUE_FLOOR
    for _ in range(64):
        try:
            np.linalg.cholesky(out)
        except np.linalg.LinAlgError:
            out[np.diag_indices(out.shape[0])] += jitter * d * d
            jitter *= 4.0
            continue
        return out
    return None  # pragma: no cover - the jitter reaches any finite scale long before


class _Workspace:
    """Preallocated scratch arrays for ``n`` variables (packed, see
    :mod:`roboloc.core._ukf_kernels`)."""

    def __init__(self, n: int) -> None:
        self.mats = np.zeros((_k.MATS, n, n))
        self.mats[1] = math.nan  # Pf, the matrix the cached factor belongs to: none yet
        self.Dt = np.zeros((1, n, 2 * n))
        self.vecs = np.zeros((_k.VECS, n))
        self.idx = np.zeros((1, n), dtype=np.int64)
        #: the packed bias terms of the measurement being fused (``bias[0] == 0``: none);
        #: room for one term per (row, state) pair, none between corrections
        self.bias = np.zeros(1 + 3 * n * n)

    @property
    def out(self) -> float:
        return float(self.vecs[-1, 0])


def _repair(P: FloatArray, stats: UkfStats) -> bool:
    fixed = nearest_positive_definite(P)
    if fixed is None:
        return False
    P[:] = fixed
    stats.repairs += 1
    return True


class _Layout:
    """How the kernels see a layout: the peer's 15 motion variables (its hand-unrolled kernels)
    or any other (the layout-driven ones), with the arrays the latter take."""

    def __init__(self, layout: StateLayout) -> None:
        self.layout = layout
        self.peer = layout.motion == OMNI_3D.motion
        self.model = Omnidirectional(layout)
        self.angles = layout.angles
        self.emb = np.zeros((2, 18))
        self._density: FloatArray = np.zeros((0, 0))
        self._density_of: tuple[FloatArray | None, FloatArray | None] = (None, None)

    def density(self, Q: FloatArray, bias_noise: FloatArray) -> FloatArray:
        """The (n, n) noise per second the prediction adds, rebuilt only when another array is
        passed (a filter's own ``Q`` and ``bias_noise`` are fixed once it exists)."""
        if self.peer and not self.layout.biases:
            return Q
        if Q is not self._density_of[0] or bias_noise is not self._density_of[1]:
            self._density = self.model.noise_density(Q, bias_noise)
            self._density_of = (Q, bias_noise)
        return self._density


def _predict(
    x: FloatArray,
    P: FloatArray,
    dt: float,
    Q: FloatArray,
    dyn: bool,
    sw: SigmaWeights,
    ws: _Workspace,
    stats: UkfStats,
    lay: _Layout,
) -> bool:
    """One prediction in place (``Q`` is the (n, n) noise density, see :meth:`_Layout.density`);
    False (state untouched) if it could not be done."""
    model = lay.model
    for _ in range(2):
        if lay.peer:
            status = _k.predict_inplace(
                x, P, dt, Q, dyn, sw.gamma, sw.w, sw.beta_term, ws.mats, ws.Dt, ws.vecs
            )
        else:
            status = _k.predict_layout_inplace(
                x, P, dt, Q, dyn, sw.gamma, sw.w, sw.beta_term, ws.mats, ws.Dt, ws.vecs,
                model.at, model.angles, model.spans, lay.emb,
            )  # fmt: skip
        stats.angle_caps += int(ws.out)
        if status == _k.ACCEPTED:
            return True
        if status == _k.ACCEPTED_NEEDS_REPAIR:
            _repair(P, stats)  # P is finite here, so the repair succeeds
            return True
        if status == _k.NEEDS_REPAIR and _repair(P, stats):
            continue
        break
    if status == _k.NON_FINITE:
        stats.non_finite += 1
    stats.failed_predictions += 1
    return False


def _correct(
    x: FloatArray, P: FloatArray, m: Measurement, ws: _Workspace, stats: UkfStats, lay: _Layout
) -> Outcome:
    """A direct measurement through the kernel (the linear update); its bias terms must have
    been checked."""
    if not m.biases:
        return _correct_kernel(x, P, m, ws, stats, lay)
    m.bias_terms(ws.bias)
    try:
        return _correct_kernel(x, P, m, ws, stats, lay)
    finally:
        ws.bias[0] = 0.0


def _correct_kernel(
    x: FloatArray, P: FloatArray, m: Measurement, ws: _Workspace, stats: UkfStats, lay: _Layout
) -> Outcome:
    for _ in range(2):
        if lay.peer:
            status = _k.correct_inplace(
                x, P, m.packed, m.threshold, ws.mats, ws.vecs, ws.idx, ws.bias
            )
        else:
            status = _k.correct_layout_inplace(
                x, P, m.packed, m.threshold, ws.mats, ws.vecs, ws.idx, ws.bias, lay.angles
            )
        nis = ws.out
        innovation = ws.vecs[_k.INNOVATION, : int(m.packed[0])].copy()
        if status == _k.ACCEPTED:
            return Outcome("fused", nis, innovation)
        if status == _k.ACCEPTED_NEEDS_REPAIR:
            _repair(P, stats)
            return Outcome("fused", nis, innovation)
        if status == _k.REJECTED:
            return Outcome("rejected", nis, innovation)
        if status == _k.ROLLED_BACK:
            return Outcome("rolled back", nis, innovation)
        if status == _k.NEEDS_REPAIR and _repair(P, stats):
            continue
        break
    if status == _k.NON_FINITE:
        stats.non_finite += 1
    return Outcome("failed", nis)


def _factor(P: FloatArray, stats: UkfStats) -> FloatArray | None:
    """Cholesky factor of ``P``, repairing ``P`` first if needed (None: not repairable)."""
    try:
        L = np.asarray(np.linalg.cholesky(P), dtype=np.float64)
    except np.linalg.LinAlgError:
        if not _repair(P, stats):
            return None
        L = np.asarray(np.linalg.cholesky(P), dtype=np.float64)
    return L


def _correct_model(
    x: FloatArray,
    P: FloatArray,
    m: ModelMeasurement,
    sw: SigmaWeights,
    stats: UkfStats,
    angles: npt.NDArray[np.int64],
) -> Outcome:
    """Sigma-point update through a measurement model's ``h`` (and its residual), in place.

    Deviations from the central point again: ``dz_k = residual(h(x + d_k), h(x))``; the predicted
    reading is ``h(x)`` plus their weighted (circular, for angular outputs) mean; ``Pzz``, ``Pxz``
    as in the prediction; the gate and the robust (Huber) noise scaling are the EKF's.
    """
    if not np.all(np.isfinite(P)):
        stats.non_finite += 1
        return Outcome("failed")
    L = _factor(P, stats)
    if L is None:
        return Outcome("failed")
    model = m.model
    Dx = np.concatenate([sw.gamma * L, -sw.gamma * L], axis=1)  # (n, 2n), biases included
    h0 = np.asarray(model.h(x), dtype=np.float64)
    Dz = np.empty((model.size, Dx.shape[1]))
    for k in range(Dx.shape[1]):
        Dz[:, k] = model.residual(model.h(x + Dx[:, k]), h0)
    sx = sw.w * Dx.sum(axis=1)
    sz = sw.w * Dz.sum(axis=1)
    offset = sz.copy()
    for a, angular in enumerate(model.angular):
        if angular:
            c = 1.0 - sw.w * float(np.sum(2.0 * np.sin(0.5 * Dz[a]) ** 2))
            offset[a] = math.atan2(sw.w * float(np.sum(np.sin(Dz[a]))), c)
    y = model.residual(m.z, h0 + offset)
    Pzz = sw.w * Dz @ Dz.T + sw.beta_term * np.outer(sz, sz)
    Pxz = sw.w * Dx @ Dz.T + sw.beta_term * np.outer(sx, sz)
    R = m.R
    reported = math.nan
    for attempt in range(2):
        S = Pzz + 0.5 * (R + R.T)
        try:
            Ls = np.linalg.cholesky(0.5 * (S + S.T))
        except np.linalg.LinAlgError:
            return Outcome("failed")
        v = np.linalg.solve(Ls, y)
        nis = float(v @ v)
        if not math.isfinite(nis):
            stats.non_finite += 1
            return Outcome("failed")
        if attempt == 0:
            reported = nis
            if nis >= m.threshold * m.threshold:
                return Outcome("rejected", nis, y)
            scale = huber_noise_scale(nis, m.robust_threshold)
            if scale <= 1.0:
                break
            R = m.R * scale  # robust update: fuse an outlier with inflated noise
    Bt = np.linalg.solve(Ls, Pxz.T)  # Ls^-1 Pxz'
    x_new = x + Bt.T @ np.linalg.solve(Ls, y)
    P_new = P - Bt.T @ Bt
    P_new = 0.5 * (P_new + P_new.T)
    if not (np.all(np.isfinite(x_new)) and np.all(np.isfinite(P_new))):
        stats.non_finite += 1
        return Outcome("failed", reported)
    for i in angles:
        x_new[i] = wrap_angle(float(x_new[i]))
    x[:] = x_new
    P[:] = P_new
    try:
        np.linalg.cholesky(P)
    except np.linalg.LinAlgError:
        _repair(P, stats)
    return Outcome("fused", reported, y)


class Ukf(KalmanFilter):
    """Unscented Kalman filter over a state layout (the peer's ``ukf_localization_node``).

    Args (keyword-only):
        process_noise: Q (m, m) per second over the m motion variables; a step of ``dt`` adds
            ``dt * Q``.
        initial_covariance: P before the first measurement.
        initial_state: x before the first measurement (default zeros).
        dynamic_process_noise: scale the pose block of Q by |twist|^2.
        alpha: sigma-point spread (``0 < alpha``, the peer's default 0.001).
        kappa: secondary scaling (default 0); ``alpha^2 (n + kappa)`` must be positive.
        beta: prior-distribution term in the central covariance weight (2 is optimal for
            Gaussians).
        biases: bias states appended after the motion variables (default none), so
            ``n = m + len(biases)`` variables and ``2n`` outer sigma points.
        layout: the motion variables (default the peer's 15).

    Raises:
        ConfigError: on bad matrices, a bad initial state, bad sigma-point parameters or bad
            bias states.
    """

    def __init__(
        self,
        *,
        process_noise: npt.ArrayLike,
        initial_covariance: npt.ArrayLike,
        initial_state: npt.ArrayLike | None = None,
        dynamic_process_noise: bool = False,
        alpha: float = 0.001,
        kappa: float = 0.0,
        beta: float = 2.0,
        biases: Sequence[BiasState] = (),
        layout: StateLayout = OMNI_3D,
    ) -> None:
        self.weights = SigmaWeights.create(alpha, kappa, beta, n=layout.size + len(biases))
        super().__init__(
            process_noise=process_noise,
            initial_covariance=initial_covariance,
            initial_state=initial_state,
            dynamic_process_noise=dynamic_process_noise,
            biases=biases,
            layout=layout,
        )
        self.stats = UkfStats()
        self._ws = _Workspace(self.size)
        self._lay = _Layout(self.layout)
        self._predict_failed = False

    def predict(self, dt: float) -> None:
        """Advance by ``dt`` seconds; if that fails the state is left as it was.

        A failed prediction makes the next :meth:`correct` report "failed" (and, inside
        :meth:`process` or :meth:`predict_to`, the filter's time stays where it was).
        """
        Q = self._lay.density(self.Q, self.bias_noise)
        ok = _predict(
            self.x,
            self.P,
            dt,
            Q,
            self.dynamic_process_noise,
            self.weights,
            self._ws,
            self.stats,
            self._lay,
        )
        self._predict_failed = not ok

    def correct(self, measurement: Observation) -> Outcome:
        """Fuse one measurement ("failed" right after a failed prediction)."""
        if self._predict_failed:
            self._predict_failed = False
            return Outcome("failed")
        return measurement.fuse(self)

    def fuse_direct(self, measurement: Measurement) -> Outcome:
        check_indices(measurement, self.layout)
        if measurement.biases:
            self._check_bias_rows(measurement)
        return _correct(self.x, self.P, measurement, self._ws, self.stats, self._lay)

    def fuse_model(self, measurement: ModelMeasurement) -> Outcome:
        return _correct_model(
            self.x, self.P, measurement, self.weights, self.stats, self.layout.angles
        )

    @property
    def prediction_applied(self) -> bool:
        return not self._predict_failed

    def process(self, measurement: Observation) -> Outcome:
        self._predict_failed = False
        before = self.last_measurement_time
        failures = self.stats.failed_predictions
        outcome = super().process(measurement)
        if self.stats.failed_predictions != failures:
            self.last_measurement_time = before  # a failed prediction does not advance time
        return outcome

    def predict_to(self, stamp: float) -> None:
        before = self.last_measurement_time
        self._predict_failed = False
        super().predict_to(stamp)
        if self._predict_failed:
            self._predict_failed = False
            self.last_measurement_time = before


def _copies(
    x: npt.ArrayLike, P: npt.ArrayLike, layout: StateLayout | None
) -> tuple[FloatArray, FloatArray, StateLayout]:
    """Float copies of a state (n,) and its covariance (n, n), checked, and their layout."""
    x2, P2 = np.array(x, dtype=np.float64), np.array(P, dtype=np.float64)
    n = x2.shape[0] if x2.ndim == 1 else 0
    if n < 1 or P2.shape != (n, n):
        raise DataError(
            f"A UKF state needs x of shape (n,) and P of shape (n, n). "
            f"Got {x2.shape} and {P2.shape}."
        )
    return x2, P2, layout_for_state(n, layout)


def ukf_predict(
    x: FloatArray,
    P: FloatArray,
    dt: float,
    Q: FloatArray,
    *,
    dynamic_process_noise: bool = False,
    alpha: float = 0.001,
    kappa: float = 0.0,
    beta: float = 2.0,
    bias_noise: npt.ArrayLike | None = None,
    layout: StateLayout | None = None,
) -> tuple[FloatArray, FloatArray]:
    """Pure UKF prediction: returns new ``(x, P)``, inputs untouched.

    ``layout`` names the variables of ``x`` (default: the peer's 15, any further entries bias
    states; the sigma weights are those of its ``n``); ``bias_noise`` is the bias states'
    per-second random-walk variances (default zeros); ``Q`` the motion noise over the motion
    variables.

    Raises:
        DataError: if the shapes of ``x``, ``P``, ``Q`` or ``bias_noise`` do not fit.
        NumericalError: if the prediction is not finite (or ``P`` cannot be repaired).
    """
    x2, P2, lay = _copies(x, P, layout)
    n = x2.shape[0]
    m = lay.motion_size
    Q2 = np.asarray(Q, dtype=np.float64)
    noise = np.zeros(n - m) if bias_noise is None else np.array(bias_noise, float)
    if Q2.shape != (m, m) or noise.shape != (n - m,):
        raise DataError(
            f"A UKF prediction of {n} variables needs Q of shape ({m}, {m}) and bias_noise of "
            f"{n - m} entries (one per bias state). Got {Q2.shape} and {noise.shape}."
        )
    sw = SigmaWeights.create(alpha, kappa, beta, n=n)
    kernels = _Layout(lay)
    density = kernels.density(Q2, noise)
    ok = _predict(
        x2, P2, dt, density, dynamic_process_noise, sw, _Workspace(n), UkfStats(), kernels
    )
    if not ok:
        raise NumericalError(f"The UKF prediction over {dt!r} s did not give a finite state.")
    return x2, P2


class _PureFuser:
    """The UKF's updates on given arrays (a :class:`~roboloc.core.measurement.Fuser`)."""

    def __init__(
        self, x: FloatArray, P: FloatArray, layout: StateLayout, weights: SigmaWeights
    ) -> None:
        self.x, self.P, self.layout, self.weights = x, P, layout, weights

    def fuse_direct(self, measurement: Measurement) -> Outcome:
        check_indices(measurement, self.layout)
        check_bias_terms(measurement, self.layout)
        ws, lay = _Workspace(self.x.shape[0]), _Layout(self.layout)
        return _correct(self.x, self.P, measurement, ws, UkfStats(), lay)

    def fuse_model(self, measurement: ModelMeasurement) -> Outcome:
        angles = self.layout.angles
        return _correct_model(self.x, self.P, measurement, self.weights, UkfStats(), angles)


def ukf_correct(
    x: FloatArray,
    P: FloatArray,
    measurement: Observation,
    *,
    layout: StateLayout | None = None,
    alpha: float = 0.001,
    kappa: float = 0.0,
    beta: float = 2.0,
) -> tuple[FloatArray, FloatArray, Outcome]:
    """Pure UKF correction: returns new ``(x, P, outcome)``, inputs untouched.

    ``layout`` names the variables of ``x`` (as in :func:`ukf_predict`); the measurement's
    bias terms may read its bias states.  The update of a measurement of state variables does
    not depend on ``alpha``, ``kappa`` or ``beta`` (the unscented transform of a linear
    function is exact for any sigma points); that of a model reading takes its sigma points
    from them.

    Raises:
        DataError: if the shapes of ``x`` and ``P`` do not fit, or a bias term names no bias
            state of ``x`` or no row of the measurement.
        ConfigError: if ``alpha``, ``kappa`` or ``beta`` are not valid sigma-point parameters.
    """
    x2, P2, lay = _copies(x, P, layout)
    sw = SigmaWeights.create(alpha, kappa, beta, n=x2.shape[0])
    outcome = measurement.fuse(_PureFuser(x2, P2, lay, sw))
    return x2, P2, outcome
