"""What every Kalman filter of roboloc shares: state, time keeping, initialisation, snapshots.

The time logic is robot_localization's ``FilterBase::processMeasurement``: a measurement newer
than the last one first predicts the state forward to its stamp, then corrects; one that is not
newer only corrects; the very first measurement sets the measured variables (and their
covariance block) directly.

A filter estimates the variables of its :class:`~roboloc.core.layout.StateLayout`: the motion
variables (robot_localization's 15 by default) and bias states after them
(:class:`~roboloc.core.layout.BiasState`): ``x`` has ``n`` variables and ``P`` is (n, n); ``Q`` is
the motion noise over the motion variables and each bias adds its own random-walk noise.

A filter may also carry a control input (:attr:`KalmanFilter.control`, the peer's
``use_control``): right before each prediction, in :meth:`KalmanFilter.process` and
:meth:`KalmanFilter.predict_to`, it writes the commanded accelerations into the state
(:meth:`~roboloc.core.control.ControlInput.apply`) and the filter's own prediction then carries
them.  Without one (``None``, the default) the predictions are exactly those of before.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

from roboloc.core.control import ControlCommand, ControlInput
from roboloc.core.layout import OMNI_3D, BiasState, StateLayout
from roboloc.core.measurement import Measurement, Observation, Outcome
from roboloc.core.process import Omnidirectional
from roboloc.core.smoother import StepRecorder
from roboloc.core.state import Gaussian, wrap_angle
from roboloc.errors import ConfigError, DataError

if TYPE_CHECKING:
    from roboloc.core.models import ModelMeasurement

__all__ = [
    "FilterSnapshot",
    "KalmanFilter",
    "check_bias_terms",
    "check_indices",
    "layout_for_state",
]

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class FilterSnapshot:
    """Everything needed to put a filter back where it was (for lagged-data replay).

    ``control`` is the command its control input held (``None`` without a control input or
    before the first command); :meth:`KalmanFilter.restore` puts it back, and the fusion loop
    re-applies the newest command after a replay.
    """

    x: FloatArray
    P: FloatArray
    last_measurement_time: float
    initialized: bool
    control: ControlCommand | None = None


def check_bias_terms(measurement: Measurement, layout: StateLayout) -> None:
    """A measurement's bias terms must name its rows and bias states of ``layout``, each
    (row, state) pair at most once, with finite coefficients.

    Raises:
        DataError: naming the measurement's source and the term that does not fit.
    """
    m = measurement.size
    n = layout.size
    seen: set[tuple[int, int]] = set()
    for row, index, coefficient in measurement.biases:
        if not (layout.motion_size <= index < n and 0 <= row < m):
            raise DataError(
                f"{measurement.source}: the bias term (row {row}, state {index}) does not fit "
                f"a measurement of {m} variables and a filter of {n} state variables."
            )
        if not math.isfinite(coefficient):
            raise DataError(
                f"{measurement.source}: the coefficient of the bias term (row {row}, state "
                f"{index}) must be finite. Got {coefficient}."
            )
        if (row, index) in seen:
            raise DataError(
                f"{measurement.source}: the bias terms must name each (row, state) pair at "
                f"most once. Got row {row}, state {index} twice in {list(measurement.biases)}."
            )
        seen.add((row, index))


def check_indices(measurement: Measurement, layout: StateLayout) -> None:
    """A measurement's state indices must lie in ``layout`` (its indices are ascending).

    Raises:
        DataError: naming the measurement's source, its last index and the layout's size.
    """
    last = int(measurement.packed[measurement.size])
    if last >= layout.size:
        raise DataError(
            f"{measurement.source}: state index {last} is outside the filter's state of "
            f"{layout.size} variables ({layout.describe()})."
        )


def layout_for_state(n: int, layout: StateLayout | None) -> StateLayout:
    """``layout``, or the peer's 15 variables with ``n - 15`` anonymous bias states."""
    if layout is not None:
        if layout.size != n:
            raise DataError(
                f"The state has {n} variables; its layout has {layout.size} ({layout.describe()})."
            )
        return layout
    k = n - OMNI_3D.motion_size
    if k < 0:
        raise DataError(
            f"A state of the peer's layout has at least {OMNI_3D.motion_size} variables. "
            f"Got {n}; pass its layout."
        )
    return OMNI_3D.with_biases([BiasState(f"bias{i}") for i in range(k)])


def _check_matrix(name: str, value: npt.ArrayLike, m: int) -> FloatArray:
    M = np.array(value, dtype=np.float64)
    if M.shape != (m, m):
        raise ConfigError(f"The {name!r} must be a {m}x{m} matrix. Got shape {M.shape}.")
    if not np.all(np.isfinite(M)):
        raise ConfigError(f"The {name!r} must be finite.")
    if not np.allclose(M, M.T, rtol=1e-9, atol=1e-12):
        raise ConfigError(f"The {name!r} must be symmetric.")
    return M


class KalmanFilter(ABC):
    """State ``x`` (n,) and covariance ``P`` (n, n) with robot_localization's time logic.

    ``layout`` names the motion variables (default: the peer's 15); ``process_noise``,
    ``initial_covariance`` and ``initial_state`` are over them.  ``n`` is their number plus the
    number of ``biases`` (bias states, appended in their order, each starting at its initial
    value and variance, uncorrelated with the rest).  Subclasses implement :meth:`predict` and
    :meth:`fuse_direct` and :meth:`fuse_model` (the updates a measurement asks for, see
    :class:`~roboloc.core.measurement.Observation`).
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
        ms = layout.motion_size
        self.Q = _check_matrix("process_noise_covariance", process_noise, ms)
        P0 = _check_matrix("initial_estimate_covariance", initial_covariance, ms)
        x0 = np.zeros(ms) if initial_state is None else np.array(initial_state, float)
        if x0.shape != (ms,) or not np.all(np.isfinite(x0)):
            raise ConfigError(f"The 'initial_state' must be {ms} finite numbers. Got {x0.shape}.")
        self.biases: tuple[BiasState, ...] = tuple(layout.biases) + tuple(biases)
        for bias in self.biases:
            if not isinstance(bias, BiasState):
                raise ConfigError(f"A filter's biases must be BiasState records. Got {bias!r}.")
        names = [b.name for b in self.biases]
        if len(set(names)) != len(names):
            raise ConfigError(f"The bias states must have distinct names. Got {names}.")
        #: the state's variables: the motion variables, then the bias states
        self.layout = StateLayout.create(layout.motion, self.biases)
        #: the motion model over the layout
        self.model = Omnidirectional(self.layout)
        k = len(self.biases)
        n = ms + k
        if k:
            x0 = np.concatenate((x0, [b.initial for b in self.biases]))
            P0 = np.block(
                [
                    [P0, np.zeros((ms, k))],
                    [np.zeros((k, ms)), np.diag([b.variance for b in self.biases])],
                ]
            )
        #: per-second random-walk variance of each bias state (k,)
        self.bias_noise = np.array([b.noise for b in self.biases], dtype=np.float64)
        self._P0 = P0
        self._x0 = x0
        self.dynamic_process_noise = dynamic_process_noise
        self.x = np.empty(n)
        self.P = np.empty((n, n))
        #: the control input applied before each prediction (``None``: no control term)
        self.control: ControlInput | None = None
        #: records the forward pass for smoothing (:class:`~roboloc.core.smoother.StepRecorder`)
        self.observer: StepRecorder | None = None
        self.initialized = False
        self.last_measurement_time = 0.0
        self.reset()

    @property
    def size(self) -> int:
        """The number of state variables: the motion variables plus one per bias state."""
        return int(self.x.shape[0])

    def reset(self) -> None:
        """Back to the initial state and covariance, uninitialised."""
        if self.observer is not None and self.initialized:  # the segment's last filtered state
            self.observer.finish(self.last_measurement_time, self.x, self.P)
        self.x[:] = self._x0
        for i in self.layout.angles:
            self.x[i] = wrap_angle(float(self.x[i]))
        self.P[:] = self._P0
        self.initialized = False
        self.last_measurement_time = 0.0
        if self.observer is not None:
            self.observer.restarted()

    # -- the filter-specific steps ------------------------------------------------------------
    @abstractmethod
    def predict(self, dt: float) -> None:
        """Advance the state by ``dt`` > 0 seconds."""

    @abstractmethod
    def fuse_direct(self, measurement: Measurement) -> Outcome:
        """Fuse a direct measurement (and its bias terms) at the current state time."""

    @abstractmethod
    def fuse_model(self, measurement: ModelMeasurement) -> Outcome:
        """Fuse a reading of a measurement model at the current state time."""

    def correct(self, measurement: Observation) -> Outcome:
        """Fuse one measurement at the current state time (its kind picks the update)."""
        return measurement.fuse(self)

    # -- shared logic ---------------------------------------------------------------------------
    def initialize(self, measurement: Observation) -> Outcome:
        """Set the measured variables and their covariance block from ``measurement``.

        A model measurement (a range, a bearing) cannot set state variables directly: the
        filter starts from its initial state and covariance and fuses it normally.
        """
        return measurement.fuse(_Initializer(self))

    def _initialize_model(self, measurement: ModelMeasurement) -> Outcome:
        self.initialized = True
        self.last_measurement_time = measurement.stamp
        outcome = self.correct(measurement)
        return Outcome("initialized", outcome.nis) if outcome.status == "fused" else outcome

    def _initialize_direct(self, measurement: Measurement) -> Outcome:
        idx = measurement.indices
        check_indices(measurement, self.layout)
        self._check_bias_rows(measurement)
        self.x[idx] = measurement.z
        for row, bias_index, coefficient in measurement.biases:  # the reading includes them
            self.x[idx[row]] -= coefficient * self.x[bias_index]
        self.P[np.ix_(idx, idx)] = measurement.R
        for i in self.layout.angles:
            self.x[i] = wrap_angle(float(self.x[i]))
        self.initialized = True
        self.last_measurement_time = measurement.stamp
        return Outcome("initialized")

    def process(self, measurement: Observation) -> Outcome:
        """Predict to the measurement's time (if it is newer) and correct."""
        observer = self.observer
        if not self.initialized:
            outcome = self.initialize(measurement)
            if observer is not None and self.initialized:
                observer.started(self.last_measurement_time, self.x, self.P)
            return outcome
        dt = measurement.stamp - self.last_measurement_time
        if dt > 0.0:
            if self.control is not None:
                self.control.apply(self.x, measurement.stamp, dt)
            if self.observer is None:
                self.predict(dt)
            else:
                self._observed_predict(dt)
        outcome = self.correct(measurement)
        if dt >= 0.0:
            self.last_measurement_time = measurement.stamp
        if observer is not None and outcome.status == "fused":
            observer.fused(measurement)
        return outcome

    def set_state(self, x: npt.ArrayLike, P: npt.ArrayLike, stamp: float) -> None:
        """Start over at the motion state ``x`` (m,) with covariance ``P`` (m, m) at ``stamp``.

        ``m`` is the number of motion variables of the layout.  The peer's ``set_pose``: the
        filter is reset and initialised there; bias states, if any, restart from their initial
        values.
        """
        xm = np.asarray(x, dtype=np.float64)
        Pm = np.asarray(P, dtype=np.float64)
        m = self.layout.motion_size
        if xm.shape != (m,) or Pm.shape != (m, m):
            raise DataError(
                f"set_state needs x of shape ({m},) and P of shape ({m}, {m}). "
                f"Got {xm.shape} and {Pm.shape}."
            )
        self.reset()
        self.x[:m] = xm
        self.P[:m, :m] = Pm
        self.initialized = True
        self.last_measurement_time = stamp
        if self.observer is not None:
            self.observer.started(stamp, self.x, self.P)

    def hold_until(self, stamp: float) -> None:
        """Move the filter's time forward to ``stamp`` without predicting (no-op if not
        initialised or not later): the state is held, as the peer's filter is while toggled
        off, so that the next measurement does not predict across the pause."""
        if self.initialized and stamp > self.last_measurement_time:
            self.last_measurement_time = stamp

    def predict_to(self, stamp: float) -> None:
        """Predict forward to ``stamp`` (no-op if not initialised or not later)."""
        if self.initialized:
            dt = stamp - self.last_measurement_time
            if dt > 0.0:
                if self.control is not None:
                    self.control.apply(self.x, stamp, dt)
                self._observed_predict(dt)
                self.last_measurement_time = stamp

    @property
    def prediction_applied(self) -> bool:
        """Whether the last :meth:`predict` changed the state (a UKF may refuse a step)."""
        return True

    def _observed_predict(self, dt: float) -> None:
        """:meth:`predict`, told to the :attr:`observer` (if any) when it was applied."""
        observer = self.observer
        if observer is None:
            self.predict(dt)
            return
        t0, x0, P0 = self.last_measurement_time, self.x.copy(), self.P.copy()
        self.predict(dt)
        if self.prediction_applied:
            observer.predicted(t0, dt, x0, P0, self.x, self.P)

    def snapshot(self) -> FilterSnapshot:
        command = None if self.control is None else self.control.command
        return FilterSnapshot(
            self.x.copy(), self.P.copy(), self.last_measurement_time, self.initialized, command
        )

    def restore(self, snapshot: FilterSnapshot) -> None:
        self.x[:] = snapshot.x
        self.P[:] = snapshot.P
        self.last_measurement_time = snapshot.last_measurement_time
        self.initialized = snapshot.initialized
        if self.control is not None:
            self.control.command = snapshot.control
        if self.observer is not None:
            self.observer.restored(snapshot.last_measurement_time)

    def estimate(self, stamp: float | None = None) -> Gaussian:
        """A frozen copy of the current estimate (stamped with the last measurement time)."""
        t = self.last_measurement_time if stamp is None else stamp
        return Gaussian(t, self.x.copy(), self.P.copy(), self.layout)

    def is_finite(self) -> bool:
        return bool(np.all(np.isfinite(self.x)) and np.all(np.isfinite(self.P)))

    def _check_bias_rows(self, measurement: Measurement) -> None:
        """A measurement's bias terms must name bias states of this filter and its rows."""
        check_bias_terms(measurement, self.layout)

    def _check_finite_dt(self, dt: float) -> None:
        if not math.isfinite(dt) or dt < 0.0:
            raise ValueError(f"A prediction step must be a finite, non-negative time. Got {dt}.")


class _Initializer:
    """The first measurement's update (a :class:`~roboloc.core.measurement.Fuser`): a direct
    measurement sets its variables, a model reading is fused from the initial state."""

    def __init__(self, filt: KalmanFilter) -> None:
        self._filter = filt

    def fuse_direct(self, measurement: Measurement) -> Outcome:
        return self._filter._initialize_direct(measurement)

    def fuse_model(self, measurement: ModelMeasurement) -> Outcome:
        return self._filter._initialize_model(measurement)
