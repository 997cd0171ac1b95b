"""Honest covariances: noise scales estimated from the innovations, and a divergence monitor.

Three opt-in mechanisms the fusion loop (:class:`~roboloc.core.fusion.FusionLoop`) runs around
each fused measurement; docs/adaptive.md explains each estimator and its defaults.

* :class:`NoiseScale`: a scale ``s`` on a source's reported ``R`` (or on the process noise
  ``Q``) that makes the mean normalised innovation squared per degree of freedom equal to 1.
  After each measurement of ``m`` variables with squared Mahalanobis distance ``nis`` (computed
  with the scaled noise), ``s <- clip(s * (1 + (nis / m - 1) / N), lower, upper)``: a
  stochastic approximation (constant gain ``1 / N``) whose memory is an exponentially weighted
  window of about ``N`` measurements.  Its fixed point is ``E[nis / m] = 1`` whatever part of
  the innovation covariance ``HPH'`` takes; a measurement further than ``outlier`` per degree
  of freedom counts as ``outlier`` (a bounded influence: one wild reading moves the scale by at
  most ``(outlier - 1) / N``).
  The "position" form of the process scale learns only from fused measurements of the
  position (a fix, a range or landmark model) and scales only the position block of ``Q``
  (``Q <- D Q0 D``, ``D`` = ``sqrt(s)`` on x, y, z): the fixes measure the position, so their
  innovations tell how large the position's share of ``Q`` should be, not the velocities'.
* :class:`DivergenceMonitor`: per source, the sum of the last ``window`` squared distances
  (each capped at its own chi-square quantile, so that one outlier alone cannot trip it)
  against the chi-square quantile of their summed degrees of freedom at ``probability``.  A
  source whose noise is adapted is not watched: its scale answers its inconsistency (a slipping
  wheel is a sensor gone wrong, not a state, and inflating the state would only make the filter
  follow it).
  Only fused measurements count: one a gate rejected is kept out already, and a configured
  gate keeps its meaning (rejected for ever, as the peer does); a source that the *default*
  gate rejected until the gate recovery re-admitted it is treated as a divergence too.
* :func:`inflate`: the covariance of the states a source measures scaled by a factor, with
  their cross-covariances scaled by its square root (``P <- D P D``, so ``P`` stays positive
  semi-definite).

The chi-square quantiles are computed here (the core imports no scipy): the Wilson-Hilferty
approximation refined by Newton steps on the exact survival function.
"""

from __future__ import annotations

import dataclasses
import math
from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from roboloc.core.filter_base import KalmanFilter
from roboloc.core.measurement import Measurement, Outcome
from roboloc.core.models import ModelMeasurement
from roboloc.core.strapdown import ImuSample
from roboloc.errors import ConfigError

__all__ = [
    "ESTIMATORS",
    "SENSOR_ESTIMATORS",
    "Adaptation",
    "AdaptiveNoise",
    "DivergenceMonitor",
    "DivergenceSettings",
    "NoiseScale",
    "Recovery",
    "chi2_survival",
    "chi2_upper_quantile",
    "inflate",
    "normal_upper_quantile",
]

FloatArray = npt.NDArray[np.float64]
#: The estimators of a noise scale (:class:`AdaptiveNoise`).
ESTIMATORS = ("nis", "whiteness", "position")
#: The estimators of a sensor's measurement-noise scale: one scale for the source ("nis"), or
#: one per measured row ("rows").
SENSOR_ESTIMATORS = ("nis", "rows")
#: what the fusion loop hands over: measurements, and the samples of a driving IMU
AnyObservation = Measurement | ModelMeasurement | ImuSample


@dataclass(frozen=True, kw_only=True)
class AdaptiveNoise:
    """How a noise scale is estimated (docs/adaptive.md).

    Attributes:
        window: the estimator's memory in measurements (its gain is ``1 / window``), >= 2.
        lower: the smallest scale, > 0.
        upper: the largest scale, >= ``lower``.
        outlier: a measurement's squared distance per degree of freedom counts as at most
            this, > 1.
        estimator: "nis" (the scale at which the mean NIS per degree of freedom is 1) or, for
            the process noise only, "whiteness" (the scale at which the position fixes'
            successive normalised innovations are uncorrelated) or "position" (a scale on the
            position block of ``Q`` only, at which the fused position measurements' mean NIS
            per degree of freedom is 1; docs/adaptive.md), or, for a sensor only, "rows" (one
            scale per measured row, at which that row's mean squared normalised innovation is
            1: a range read long inflates the range's noise, not the bearing's).
    """

    window: int = 50
    lower: float = 0.1
    upper: float = 100.0
    outlier: float = 25.0
    estimator: str = "nis"

    def __post_init__(self) -> None:
        if self.estimator not in ESTIMATORS + SENSOR_ESTIMATORS[1:]:
            known = ESTIMATORS + SENSOR_ESTIMATORS[1:]
            raise ConfigError(
                f"The 'estimator' parameter must be one of {', '.join(known)}. "
                f"Got {self.estimator!r}."
            )
        if self.window < 2:
            raise ConfigError(f"The 'window' parameter must be at least 2. Got {self.window}.")
        if not (0.0 < self.lower <= self.upper < math.inf):
            raise ConfigError(
                "The 'bounds' parameter must be two finite numbers 0 < lower <= upper. "
                f"Got [{self.lower}, {self.upper}]."
            )
        if not (1.0 < self.outlier < math.inf):
            raise ConfigError(
                f"The 'outlier' parameter must be a finite number above 1. Got {self.outlier}."
            )


@dataclass(frozen=True, kw_only=True)
class DivergenceSettings:
    """When a source is judged inconsistent with the estimate, and what is done then.

    Attributes:
        window: the number of a source's last measurements tested together, >= 1.
        probability: the chance that a consistent source trips the test, in (0, 0.5).
        max_inflation: the largest factor on the affected states' covariance, >= 1.
    """

    window: int = 10
    probability: float = 1e-4
    max_inflation: float = 1e4

    def __post_init__(self) -> None:
        if self.window < 1:
            raise ConfigError(f"The 'window' parameter must be at least 1. Got {self.window}.")
        if not (0.0 < self.probability < 0.5):
            raise ConfigError(
                f"The 'probability' parameter must be in (0, 0.5). Got {self.probability}."
            )
        if not (1.0 <= self.max_inflation < math.inf):
            raise ConfigError(
                f"The 'max_inflation' parameter must be a finite number >= 1. "
                f"Got {self.max_inflation}."
            )


def normal_upper_quantile(probability: float) -> float:
    """``z`` with ``P(Z > z) = probability`` for a standard normal ``Z``: the rational start of
    Abramowitz and Stegun 26.2.23 (error below 4.5e-4), then three Newton steps on ``erfc``."""
    if not (0.0 < probability < 1.0):
        raise ValueError(f"The 'probability' must be in (0, 1). Got {probability}.")
    p = probability
    # a start from the tail approximation, then Newton on Q(z) = erfc(z / sqrt 2) / 2
    t = math.sqrt(-2.0 * math.log(min(p, 1.0 - p)))
    z = t - (2.515517 + 0.802853 * t + 0.010328 * t * t) / (
        1.0 + 1.432788 * t + 0.189269 * t * t + 0.001308 * t * t * t
    )
    if p > 0.5:
        z = -z
    for _ in range(3):
        q = 0.5 * math.erfc(z / math.sqrt(2.0))
        density = math.exp(-0.5 * z * z) / math.sqrt(2.0 * math.pi)
        z += (q - p) / density
    return z


def chi2_survival(x: float, dof: int) -> float:
    """``P(X > x)`` for ``X`` chi-square with ``dof`` degrees of freedom, by the finite sums of
    the regularised upper incomplete gamma function at integer and half-integer order."""
    if x <= 0.0:
        return 1.0
    h = 0.5 * x
    log_h = math.log(h)
    if dof % 2 == 0:
        terms = (math.exp(i * log_h - h - math.lgamma(i + 1.0)) for i in range(dof // 2))
        return min(math.fsum(terms), 1.0)
    terms = (math.exp((i + 0.5) * log_h - h - math.lgamma(i + 1.5)) for i in range((dof - 1) // 2))
    return min(math.erfc(math.sqrt(h)) + math.fsum(terms), 1.0)


def chi2_upper_quantile(dof: int, probability: float) -> float:
    """``q`` with ``P(X > q) = probability`` for ``X`` chi-square with ``dof`` degrees of
    freedom: the Wilson-Hilferty cube-root approximation, then Newton steps on
    :func:`chi2_survival` (relative error below 1e-9)."""
    if dof < 1:
        raise ValueError(f"The 'dof' must be at least 1. Got {dof}.")
    z = normal_upper_quantile(probability)
    c = 2.0 / (9.0 * dof)
    q = max(dof * (1.0 - c + z * math.sqrt(c)) ** 3, 1e-3)
    k = 0.5 * dof
    for _ in range(50):
        log_density = (k - 1.0) * math.log(q) - 0.5 * q - k * math.log(2.0) - math.lgamma(k)
        step = (chi2_survival(q, dof) - probability) / math.exp(log_density)
        q = max(q + step, 0.5 * q)
        if abs(step) <= 1e-12 * q:
            break
    return q


class NoiseScale:
    """One noise scale and its estimator (see the module docstring)."""

    def __init__(self, settings: AdaptiveNoise) -> None:
        self.settings = settings
        self._gain = 1.0 / settings.window
        #: the current scale on the reported noise (with one scale per row: their geometric
        #: mean)
        self.value = 1.0
        #: the scale of each measured row ("rows" estimator; None until the first measurement,
        #: and for the other estimators)
        self.rows: FloatArray | None = None
        #: the measurements that moved it
        self.samples = 0

    def reset(self) -> None:
        self.value = 1.0
        self.rows = None
        self.samples = 0

    def update(self, nis: float, size: int) -> None:
        """Take one squared distance ``nis`` of a measurement of ``size`` variables (computed
        with the scaled noise), counted as at most the outlier limit; NaN is left out."""
        ratio = nis / size
        if not ratio >= 0.0:
            return
        ratio = min(ratio, self.settings.outlier)
        s = self.value * (1.0 + (ratio - 1.0) * self._gain)
        self.value = min(max(s, self.settings.lower), self.settings.upper)
        self.samples += 1

    def update_rows(self, ratios: FloatArray) -> None:
        """Take one squared normalised innovation per row (``v_i^2 / S_ii``, computed with the
        scaled noise): each row's scale moves as :meth:`update` moves the source's; a NaN row
        is left out.  A measurement of another size than the last starts the rows afresh."""
        rows = self.rows
        if rows is None or rows.shape != ratios.shape:
            rows = self.rows = np.ones(ratios.shape)
        settings = self.settings
        ok = ratios >= 0.0
        if not np.any(ok):
            return
        capped = np.minimum(ratios[ok], settings.outlier)
        rows[ok] = np.clip(rows[ok] * (1.0 + (capped - 1.0) * self._gain), settings.lower,
                           settings.upper)  # fmt: skip
        self.value = float(np.exp(np.mean(np.log(rows))))
        self.samples += 1

    def update_correlation(self, correlation: float) -> None:
        """Take one lag-one correlation of successive whitened innovations (per degree of
        freedom, clipped to [-1, 1]): ``s <- clip(s * exp(c / N), lower, upper)``.  Its fixed
        point is ``E[c] = 0``, white innovations; NaN is left out."""
        if not math.isfinite(correlation):
            return
        c = min(max(correlation, -1.0), 1.0)
        s = self.value * math.exp(c * self._gain)
        self.value = min(max(s, self.settings.lower), self.settings.upper)
        self.samples += 1


class DivergenceMonitor:
    """The windowed chi-square test of each source's squared distances."""

    def __init__(self, settings: DivergenceSettings) -> None:
        self.settings = settings
        self._windows: dict[str, deque[tuple[float, int, float]]] = {}
        self._cap: dict[int, float] = {}
        self._limit: dict[int, float] = {}

    def reset(self) -> None:
        self._windows.clear()

    def forget(self, source: str) -> None:
        """Start the source's window afresh (after a recovery)."""
        self._windows.pop(source, None)

    def _quantile(self, table: dict[int, float], dof: int) -> float:
        q = table.get(dof)
        if q is None:
            q = table[dof] = chi2_upper_quantile(dof, self.settings.probability)
        return q

    def record(self, source: str, nis: float, size: int) -> float:
        """Take one squared distance; the factor by which the source's window exceeds its
        consistent size when the test trips (then > 1), else 0.

        The factor is the larger of the window's mean squared distance per degree of freedom
        (uncapped) and the last one's: how much larger the innovations are than the covariance
        says, at least enough to make the innovation that tripped the test consistent.
        """
        if not (nis >= 0.0) or size < 1:
            return 0.0
        window = self._windows.get(source)
        if window is None:
            window = self._windows[source] = deque(maxlen=self.settings.window)
        cap = self._quantile(self._cap, size)
        window.append((min(nis, cap), size, nis))
        if len(window) < self.settings.window:
            return 0.0
        capped = 0.0
        raw = 0.0
        dof = 0
        for c, m, r in window:
            capped += c
            raw += r
            dof += m
        if capped <= self._quantile(self._limit, dof):
            return 0.0
        return max(raw / dof, nis / size, 1.0 + 1e-9)


def inflate(P: FloatArray, indices: npt.ArrayLike, factor: float) -> None:
    """Scale in place the variances of ``indices`` by ``factor`` (>= 1) and their covariances
    with the other states by ``sqrt(factor)``: ``P <- D P D`` with ``D`` = ``sqrt(factor)`` on
    ``indices`` and 1 elsewhere."""
    if factor > 1.0:
        _scale_block(P, indices, factor)


def _scale_block(P: FloatArray, indices: npt.ArrayLike, factor: float) -> None:
    """``P <- D P D`` in place, ``D`` = ``sqrt(factor)`` on ``indices`` and 1 elsewhere (any
    factor > 0: it keeps ``P`` positive semi-definite)."""
    idx = np.asarray(indices, dtype=np.int64)
    if idx.size == 0:
        return
    d = np.ones(P.shape[0])
    d[idx] = math.sqrt(factor)
    P *= d[:, None]
    P *= d[None, :]


@dataclass(frozen=True)
class Recovery:
    """What the divergence recovery did after one measurement: the source judged inconsistent,
    the factor on the covariance of the states it measures, and those states' indices."""

    source: str
    factor: float
    states: tuple[int, ...]
    readmitted: bool


class Adaptation:
    """The adaptive noise scales and the divergence recovery of one filter.

    Args:
        filt: the filter (its ``Q`` is rescaled in place of the original, which is kept).
        noise: the measurement-noise estimator of each sensor by name (``odom0``): its sources
            (``odom0_twist``, ``odom0_pose``, or ``odom0`` for a model sensor) get one scale
            each.
        process: the process-noise estimator (``None``: ``Q`` fixed); it learns from the
            sources without a measurement-noise scale, whose reported noise is trusted.
        divergence: the divergence monitor's settings (``None``: no monitor).
        pinned: the states measured as constants alongside every measurement (two_d_mode's
            z, roll, pitch, ...): not counted in a measurement's degrees of freedom, never
            inflated.
    """

    def __init__(
        self,
        filt: KalmanFilter,
        *,
        noise: Mapping[str, AdaptiveNoise],
        process: AdaptiveNoise | None,
        divergence: DivergenceSettings | None,
        pinned: tuple[int, ...] = (),
    ) -> None:
        self.filter = filt
        self._pinned = frozenset(pinned)
        self._noise = dict(noise)
        self._Q0 = filt.Q.copy()
        self._applied_q = 1.0
        self.process = None if process is None else NoiseScale(process)
        self._whiteness = process is not None and process.estimator == "whiteness"
        self._position_only = process is not None and process.estimator == "position"
        found = (filt.layout.find(name) for name in ("x", "y", "z"))
        self._position = frozenset(i for i in found if i >= 0) - self._pinned
        #: the whitened position innovation of the measurement being fused, by source
        self._pending: tuple[str, FloatArray] | None = None
        #: the last one fused or gated, by source
        self._last_innovation: dict[str, FloatArray] = {}
        self.monitor = None if divergence is None else DivergenceMonitor(divergence)
        #: the measurement-noise scale of each source seen so far
        self.scales: dict[str, NoiseScale] = {}
        self._of_source: dict[str, NoiseScale | None] = {}
        #: the state's share of each row's innovation variance, by source ("rows" estimator)
        self._row_prior: dict[str, FloatArray] = {}
        self.active = bool(self._noise) or self.process is not None or self.monitor is not None

    def reset(self) -> None:
        """Every scale back to 1 and the monitor's windows emptied (a filter reset)."""
        for scale in self.scales.values():
            scale.reset()
        if self.process is not None:
            self.process.reset()
            self._apply_q(force=True)
        if self.monitor is not None:
            self.monitor.reset()
        self._pending = None
        self._last_innovation.clear()
        self._row_prior.clear()

    def scale_of(self, source: str) -> NoiseScale | None:
        """The measurement-noise scale of ``source`` (None: its noise is not adapted)."""
        try:
            return self._of_source[source]
        except KeyError:
            pass
        settings = None
        for name, candidate in self._noise.items():
            if source == name or source.startswith(name + "_"):
                settings = candidate
                break
        scale = None if settings is None else NoiseScale(settings)
        if scale is not None:
            self.scales[source] = scale
        self._of_source[source] = scale
        return scale

    def prepare(self, measurement: AnyObservation) -> AnyObservation:
        """The measurement to fuse: its noise times its source's scale (itself when the scale
        is 1 or not adapted); the filter's ``Q`` brought up to the process scale."""
        if self.process is not None:
            self._apply_q()
        if isinstance(measurement, Measurement):
            if self._whiteness:
                self._pending = self._whitened_position(measurement)
            scale = self.scale_of(measurement.source)
            if scale is None:
                return measurement
            m = measurement.size
            if scale.settings.estimator == "rows":
                self._row_prior[measurement.source] = self._direct_prior(measurement)
                factor = self._row_factor(scale, m)
                if factor is None:
                    return measurement
            elif scale.value == 1.0:
                return measurement
            else:
                factor = np.full((m, m), scale.value)
            packed = measurement.packed.copy()
            packed[1 + 2 * m :] *= factor.ravel()
            return dataclasses.replace(measurement, packed=packed)
        if isinstance(measurement, ModelMeasurement):
            scale = self.scale_of(measurement.source)
            if scale is None:
                return measurement
            if scale.settings.estimator == "rows":
                J = measurement.model.jacobian(self.filter.x)
                prior = np.einsum("ij,jk,ik->i", J, self.filter.P, J)
                self._row_prior[measurement.source] = prior
                factor = self._row_factor(scale, measurement.model.size)
                if factor is None:
                    return measurement
                return dataclasses.replace(measurement, R=measurement.R * factor)
            if scale.value == 1.0:
                return measurement
            return dataclasses.replace(measurement, R=measurement.R * scale.value)
        return measurement

    def _direct_prior(self, measurement: Measurement) -> FloatArray:
        """The state's share of each row's innovation variance (``P_ii``, before the filter
        predicts to the stamp); NaN on a pinned row, which then teaches its scale nothing."""
        idx = measurement.indices
        prior = np.diag(self.filter.P)[idx].copy()
        for k, i in enumerate(idx):
            if int(i) in self._pinned:
                prior[k] = math.nan
        return prior

    @staticmethod
    def _row_factor(scale: NoiseScale, size: int) -> FloatArray | None:
        """``sqrt(s_i s_j)``, the factor on each entry of ``R`` (``D R D``, ``D = sqrt(s)``), or
        None while every row's scale is 1."""
        rows = scale.rows
        if rows is None or rows.shape != (size,) or np.all(rows == 1.0):
            return None
        d = np.sqrt(rows)
        return np.asarray(np.outer(d, d), dtype=np.float64)

    def _learn_rows(
        self, scale: NoiseScale, measurement: Measurement | ModelMeasurement, outcome: Outcome
    ) -> None:
        """Each row's squared innovation over its variance (the state's share, taken in
        :meth:`prepare`, plus the row's scaled noise) into the source's row scales."""
        prior = self._row_prior.pop(measurement.source, None)
        v = outcome.innovation
        if prior is None or v is None or v.shape != prior.shape:
            return
        noise = np.diag(measurement.R).copy()
        rows = scale.rows
        if rows is not None and rows.shape == noise.shape:
            noise *= rows
        scale.update_rows(np.asarray(v * v / (prior + noise), dtype=np.float64))

    def learn(
        self, measurement: AnyObservation, outcome: Outcome, readmitted: bool
    ) -> Recovery | None:
        """Take what the filter did with ``measurement`` (as queued, not scaled); a recovery
        when the monitor judged its source inconsistent (or the gate recovery re-admitted it)
        and the covariance was inflated."""
        if not isinstance(measurement, (Measurement, ModelMeasurement)):
            return None
        if outcome.status not in ("fused", "rejected"):
            return None
        size = self._dof(measurement)
        if size == 0:
            return None
        nis = outcome.nis
        scale = self.scale_of(measurement.source)
        if scale is not None and scale.settings.estimator == "rows":
            self._learn_rows(scale, measurement, outcome)
        elif scale is not None:
            scale.update(nis, size)
        elif self._whiteness:
            self._learn_whiteness(measurement, outcome.status == "fused")
        elif self.process is not None and self._position_only:
            if outcome.status == "fused" and self._measures_position(measurement):
                self.process.update(nis, size)
        elif self.process is not None:
            self.process.update(nis, size)
        if self.monitor is None or scale is not None:
            return None  # a source with adaptive noise answers its inconsistency by its scale
        factor = 0.0
        if outcome.status == "fused":  # a gate keeps a rejected one out already
            factor = self.monitor.record(measurement.source, nis, size)
        if factor <= 1.0 and not readmitted:
            return None
        if factor <= 1.0:
            factor = max(nis / size, 1.0)
        factor = min(factor, self.monitor.settings.max_inflation)
        states = self._states_of(measurement)
        inflate(self.filter.P, states, factor)
        self.monitor.forget(measurement.source)
        return Recovery(measurement.source, factor, states, readmitted)

    def _whitened_position(self, measurement: Measurement) -> tuple[str, FloatArray] | None:
        """``L^-1 v``: the innovation of the position rows of a trusted source's measurement
        (``v = z - x``), whitened by the Cholesky factor ``L`` of ``S = P + R`` on those rows;
        taken before the filter predicts to the measurement's stamp (the fusion loop fuses
        every measurement in turn, so that is at most one measurement interval earlier)."""
        if not self._position or self.scale_of(measurement.source) is not None:
            return None
        indices = measurement.indices
        rows = [k for k, i in enumerate(indices) if int(i) in self._position]
        if not rows:
            return None
        idx = indices[rows]
        P = self.filter.P
        S = P[np.ix_(idx, idx)] + measurement.R[np.ix_(rows, rows)]
        v = measurement.z[rows] - self.filter.x[idx]
        try:
            L = np.linalg.cholesky(S)
        except np.linalg.LinAlgError:
            return None
        u = np.linalg.solve(L, v)
        if not np.all(np.isfinite(u)):
            return None
        return measurement.source, u

    def _learn_whiteness(self, measurement: Measurement | ModelMeasurement, fused: bool) -> None:
        """The process scale moved by the correlation of the source's whitened position
        innovation with its previous fused one.  A gated one is left out: an outlier run (a
        multipath jump) is correlated with itself and would read as a drift."""
        pending, self._pending = self._pending, None
        process = self.process
        if pending is None or process is None or pending[0] != measurement.source or not fused:
            return
        source, u = pending
        previous = self._last_innovation.get(source)
        self._last_innovation[source] = u
        if previous is None or previous.shape != u.shape:
            return
        process.update_correlation(float(u @ previous) / u.size)

    def _measures_position(self, measurement: Measurement | ModelMeasurement) -> bool:
        """Whether the measurement observes a position state (x, y or z, not pinned)."""
        return any(i in self._position for i in self._states_of(measurement))

    def _dof(self, measurement: Measurement | ModelMeasurement) -> int:
        """The measurement's degrees of freedom: its rows less those of pinned states (measured
        as the constant the state is pinned at, they add nothing to its squared distance)."""
        if isinstance(measurement, ModelMeasurement):
            return measurement.model.size
        if not self._pinned:
            return measurement.size
        return sum(1 for i in measurement.indices if int(i) not in self._pinned)

    def _states_of(self, measurement: Measurement | ModelMeasurement) -> tuple[int, ...]:
        """The motion states a measurement observes (a model's: nonzero Jacobian columns)."""
        motion = self.filter.layout.motion_size
        if isinstance(measurement, Measurement):
            observed = [int(i) for i in measurement.indices]
        else:
            J = measurement.model.jacobian(self.filter.x)
            observed = [int(i) for i in np.flatnonzero(np.any(J[:, :motion] != 0.0, axis=0))]
        return tuple(i for i in observed if i < motion and i not in self._pinned)

    def _apply_q(self, *, force: bool = False) -> None:
        """Give the filter ``Q0`` times the process scale when it moved by more than 1 % (a new
        array: the filters rebuild their noise density when ``Q`` is another object)."""
        process = self.process
        if process is None:
            return
        value = process.value
        if force or abs(value - self._applied_q) > 0.01 * self._applied_q:
            if self._position_only:
                Q = self._Q0.copy()
                _scale_block(Q, sorted(self._position), value)
                self.filter.Q = Q
            else:
                self.filter.Q = self._Q0 * value
            self._applied_q = value

    @property
    def process_scale(self) -> float:
        """The scale on ``Q`` now in force (1 without adaptive process noise)."""
        return self._applied_q
