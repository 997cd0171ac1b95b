"""The IMU-driven error-state EKF (``process_model: imu``): strapdown prediction, SO(3) attitude.

:class:`ImuEkf` is a :class:`~roboloc.core.filter_base.KalmanFilter` whose prediction is driven
by the samples of one IMU (:class:`~roboloc.core.strapdown.ImuSample`, queued in the fusion loop
like measurements), as an INS or PX4's EKF2 does:

* between samples the state moves by the strapdown step of :mod:`roboloc.core.strapdown` (the
  attitude on SO(3), the velocity by the specific force minus gravity, the position by the
  velocity), with the last sample held;
* a sample overwrites the angular velocity (``R_bi (gyro - b_g)``) and the linear acceleration
  (``R_bi (accel - b_a) + R^T g``) with their covariance; with the angular-acceleration layout
  the gyro is *fused* as a measurement of the rates instead (and the rates, driven by
  ``aroll apitch ayaw``, follow it: the filter differentiates the gyro);
* the bias states ``imuN_gyro_bias_x/_y/_z`` and ``imuN_accel_bias_x/_y/_z`` of the driving IMU
  are used when the layout holds them (zero otherwise) and learn through the correlations;
* the covariance's orientation block is that of a body-frame rotation error ``dtheta``
  (``R_true = R Exp(dtheta)``); after each correction the error is moved into ``R`` and reset.

Measurements keep their meaning: a direct measurement of all three Euler angles is fused as the
rotation error ``Log(R' R_z)`` (its covariance read as that of a body-frame rotation error,
exact to first order at level), one of some of them through the Euler-to-error Jacobian at the
nominal.  Within :data:`GIMBAL_COS` of pitch +-90 degrees roll and yaw are not defined, so their
rows are left out of such a partial measurement (and the measurement is rejected when nothing
is left), counted in :attr:`ImuStats.gimbal_skipped`.  A model reading's Jacobian is taken with
respect to the rotation error (by the chain rule, or by differences on SO(3) near the
singularity).  The published estimate (:meth:`ImuEkf.estimate`) has the Euler angles of ``R``
and the covariance mapped to them (huge for roll and yaw near pitch +-90, as it is).

Bad samples are dropped before they get here (the sensing layer counts them).  When no good
sample has come for :attr:`ImuEkf.imu_timeout` seconds the prediction falls back to the motion
model: the same kinematics with the rates and the acceleration held and driven by the
``process_noise_covariance`` (the peer's constant-velocity, constant-acceleration model, on
SO(3)); :attr:`ImuStats.fallbacks` counts each switch (the localizer warns) and the next good
sample drives the prediction again.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, cast

import numba
import numpy as np
import numpy.typing as npt

from roboloc.core import _kernels, _strapdown_kernels
from roboloc.core.ekf import _Workspace as _EkfWorkspace
from roboloc.core.filter_base import FilterSnapshot, KalmanFilter, check_bias_terms, check_indices
from roboloc.core.layout import OMNI_3D, BiasState, StateLayout
from roboloc.core.measurement import Measurement, Observation, Outcome
from roboloc.core.state import Gaussian
from roboloc.core.strapdown import (
    ImuSample,
    StrapdownIndex,
    exp_so3,
    log_so3,
    matrix_from_rpy,
    rpy_from_error,
    rpy_from_matrix,
)
from roboloc.errors import ConfigError

if TYPE_CHECKING:
    from roboloc.core.models import ModelMeasurement

__all__ = ["DEFAULT_IMU_TIMEOUT", "GIMBAL_COS", "ImuEkf", "ImuStats", "StrapdownSnapshot"]

FloatArray = npt.NDArray[np.float64]

#: How long (s) the prediction coasts on the last good IMU sample before it falls back to the
#: motion model.
DEFAULT_IMU_TIMEOUT = 0.25
#: Within this cosine of pitch (|pitch| > 87.1 degrees) roll and yaw rows of a partial Euler
#: measurement are left out.
GIMBAL_COS = 0.05
#: How far the accelerometer's norm may be from gravity for the first sample to level the
#: attitude (a fraction of g); the levelled roll and pitch may be off by about as much (rad).
_LEVELLING_TOLERANCE = 0.1
_DIFF_STEP = 1e-6
_NO_ANGLES = np.zeros(0, dtype=np.int64)
_STATUS = ("fused", "rejected", "failed", "failed")
_correct_rows = _strapdown_kernels.correct_rows
_OUTSIDE_STATE = _kernels.OUTSIDE_STATE
_ANGLE_ROWS = _strapdown_kernels.ANGLE_ROWS


@dataclass
class ImuStats:
    """What the IMU-driven prediction did: samples taken, falls back to the motion model (and
    whether it is in one now), measurement rows left out near pitch +-90 degrees."""

    samples: int = 0
    fallbacks: int = 0
    in_fallback: bool = False
    gimbal_skipped: int = 0


@dataclass(frozen=True)
class StrapdownSnapshot(FilterSnapshot):
    """A :class:`FilterSnapshot` with the nominal rotation and the input's time."""

    rotation: FloatArray | None = None
    last_sample: float | None = None
    in_fallback: bool = False
    #: the input's first-order hold: its slopes and the last sample's raw gyro and
    #: accelerometer
    hold: FloatArray | None = None


#: the outcome of every sample taken as the input (records are immutable: one serves all)
_FUSED = Outcome("fused")


class _Workspace(_EkfWorkspace):
    """The EKF's update workspace plus the strapdown kernels' scratch (few, large arrays: each
    argument of a compiled call costs its dispatch time)."""

    def __init__(self, n: int) -> None:
        super().__init__(n, 0)
        self.predict = np.zeros((3, max(n, 24), max(n, 24)))
        self.take = np.zeros((12, n))
        self.mats = np.zeros((5, n, n))
        self.vecs = np.zeros((6, n))
        self.before = self.vecs[1, :3]
        self.inject = self.vecs[2:5]
        self.nis = self.vecs[5, :1]


class ImuEkf(KalmanFilter):
    """The IMU-driven error-state EKF (see the module docstring).

    Args (keyword-only): as :class:`~roboloc.core.ekf.Ekf` (the diagonal of ``process_noise``
    drives the position and the velocity, with the angular-acceleration layout also the rates
    and their accelerations, and every motion variable in the fallback motion model), plus
    ``imu`` (the driving IMU's sensor name, whose bias states it reads),
    ``gravity`` (m/s^2, ``gravitational_acceleration``) and ``imu_timeout`` (s).

    Raises:
        ConfigError: a layout without the 3D pose, velocity, rates and acceleration, or a bad
            gravity or timeout.
    """

    def __init__(
        self,
        *,
        process_noise: npt.ArrayLike,
        initial_covariance: npt.ArrayLike,
        initial_state: npt.ArrayLike | None = None,
        biases: Sequence[BiasState] = (),
        layout: StateLayout = OMNI_3D,
        imu: str = "imu0",
        gravity: float = 9.80665,
        imu_timeout: float = DEFAULT_IMU_TIMEOUT,
        level: bool = True,
        interval_samples: bool = False,
    ) -> None:
        if not (math.isfinite(gravity) and gravity >= 0.0):
            raise ConfigError(f"The 'gravity' must be a finite number >= 0. Got {gravity!r}.")
        if not (math.isfinite(imu_timeout) and imu_timeout > 0.0):
            raise ConfigError(
                f"The 'imu_timeout' must be a positive number of seconds. Got {imu_timeout!r}."
            )
        self.rotation = np.eye(3)
        #: whether the first sample levels roll and pitch (not for a robot held level, such as
        #: two_d_mode's)
        self.level = level
        #: a sample is the mean rate and specific force over the interval that ends at its
        #: stamp (``process_model_imu_sample: interval``): it drives the step to its stamp
        self.interval_samples = interval_samples
        self.stats = ImuStats()
        self.last_sample: float | None = None
        #: the last sample before the latest counted fallback
        self._fallback_counted_for = math.nan
        #: the input's first-order hold: the time since the held sample (set at each step),
        #: the slopes of the rate and the specific force, the last sample's raw gyro and
        #: accelerometer (set by each sample)
        self._hold = np.zeros(13)
        self._no_hold = np.zeros(7)
        super().__init__(
            process_noise=process_noise,
            initial_covariance=initial_covariance,
            initial_state=initial_state,
            biases=biases,
            layout=layout,
        )
        self.imu = imu
        self.gravity = float(gravity)
        self.imu_timeout = float(imu_timeout)
        self.at = StrapdownIndex.of(self.layout, imu)
        at = self.at
        self._o0 = at.orientation
        #: the gyro is fused as a measurement of the rates (the angular-acceleration layout)
        self.rate_observed = at.angular_acceleration >= 0
        n = self.layout.size
        m = self.layout.motion_size
        bias_q = np.zeros(n)
        bias_q[m:] = self.bias_noise
        diag = np.zeros(n)
        diag[:m] = np.diag(self.Q)
        self._q_fallback = diag + bias_q
        # driven by the IMU: the motion noise on the position and the velocity only (what the
        # IMU does not model: lever arms, vibration, unmodelled forces); the attitude, rates and
        # acceleration take the samples' noise
        self._q_imu = bias_q.copy()
        for start in (at.position, at.velocity):
            self._q_imu[start : start + 3] = diag[start : start + 3]
        if self.rate_observed:
            for start in (at.rate, at.angular_acceleration):
                self._q_imu[start : start + 3] = diag[start : start + 3]
        # the rows of the error transition that are not the identity's (the rates' only when
        # the angular acceleration moves them)
        moved = [at.position, at.orientation, at.velocity]
        if self.rate_observed:
            moved.append(at.rate)
        self._rows = np.concatenate([at.block(s) for s in moved])
        blocks = [at.position, at.orientation, at.velocity, at.rate, at.acceleration]
        if self.rate_observed:
            blocks.append(at.angular_acceleration)
        self._cols = np.concatenate([at.block(s) for s in blocks])
        self._plan = _strapdown_kernels.predict_plan(at.packed, self._rows, self._cols)
        self._ws = _Workspace(n)
        self._sync_rotation()
        # the compiled steps, called past numba's dispatcher (see :func:`_entry_point`) while
        # the filter holds the arrays they were bound to
        self._bound = (self.x, self.P, self.rotation)
        self._predict_step = _entry_point(
            _strapdown_kernels.predict, self.x, self.P, self.rotation, 0.0, self.gravity,
            self._plan, self._q_imu, self._hold, self._ws.predict,
        )  # fmt: skip
        self._take_step = _entry_point(
            _strapdown_kernels.take_input, self.x, self.P, self.rotation, np.empty((7, 3)),
            self.at.packed, self.gravity, True, self._ws.take, self._hold, 0.0,
        )  # fmt: skip

    # -- the nominal rotation --------------------------------------------------------------------
    def _orientation_start(self) -> int:
        return self.layout.index("roll")

    def _sync_rotation(self) -> None:
        """The nominal rotation from the state's Euler angles (after a reset, a set state, an
        initialisation: whatever wrote the angles directly)."""
        o = self._orientation_start()
        self.rotation[:] = matrix_from_rpy(*(float(v) for v in self.x[o : o + 3]))

    def reset(self) -> None:
        super().reset()
        self._sync_rotation()
        self.last_sample = None
        self.stats.in_fallback = False
        self._hold[:] = 0.0

    def set_state(self, x: npt.ArrayLike, P: npt.ArrayLike, stamp: float) -> None:
        super().set_state(x, P, stamp)
        self._sync_rotation()

    def snapshot(self) -> StrapdownSnapshot:
        base = super().snapshot()
        return StrapdownSnapshot(
            base.x,
            base.P,
            base.last_measurement_time,
            base.initialized,
            base.control,
            self.rotation.copy(),
            self.last_sample,
            self.stats.in_fallback,
            self._hold.copy(),
        )

    def restore(self, snapshot: FilterSnapshot) -> None:
        super().restore(snapshot)
        if isinstance(snapshot, StrapdownSnapshot) and snapshot.rotation is not None:
            self.rotation[:] = snapshot.rotation
            self.last_sample = snapshot.last_sample
            self.stats.in_fallback = snapshot.in_fallback
            if snapshot.hold is not None:
                self._hold[:] = snapshot.hold
        else:
            self._sync_rotation()

    # -- prediction ------------------------------------------------------------------------------
    def _driven_by_imu(self, until: float) -> bool:
        """Whether a step to ``until`` is driven by the IMU (else the motion model)."""
        last = self.last_sample
        driven = last is not None and until - last <= self.imu_timeout
        stats = self.stats
        if not driven and last is not None and not stats.in_fallback:
            stats.in_fallback = True
            if last != self._fallback_counted_for:  # a replay does not count it again
                self._fallback_counted_for = last
                stats.fallbacks += 1
        return driven

    def predict(self, dt: float) -> None:
        t = self.last_measurement_time
        last = self.last_sample
        if last is not None and t + dt - last <= self.imu_timeout:  # driven by the IMU
            hold = self._hold
            hold[0] = t - last
            q = self._q_imu
        else:
            self._driven_by_imu(t + dt)  # counts the fallback
            hold = self._no_hold
            q = self._q_fallback
        step = self._predict_step if self._holds_bound() else _strapdown_kernels.predict
        step(self.x, self.P, self.rotation, dt, self.gravity, self._plan, q, hold, self._ws.predict)

    # -- the input -------------------------------------------------------------------------------
    def process(self, measurement: Observation) -> Outcome:
        """As the base class; with :attr:`interval_samples` a sample of the driving IMU first
        becomes the input of the step to its own stamp (held flat over it: the interval the
        sample covers), then is taken at its stamp as usual."""
        if (
            self.interval_samples
            and not self.rate_observed
            and isinstance(measurement, ImuSample)
            and self.initialized
            and not self.stats.in_fallback
            and self.last_sample is not None
            and measurement.stamp - self.last_measurement_time > 0.0
            and measurement.stamp - self.last_sample <= self.imu_timeout
        ):
            self._take(measurement.packed, True, 0.0)
            self._hold[0] = 0.0
            self.last_sample = self.last_measurement_time
        return super().process(measurement)

    def fuse_imu(self, sample: ImuSample) -> Outcome:
        """Make ``sample`` the prediction's input from its stamp on (the filter has predicted
        to it); with the angular-acceleration layout its gyro is fused as a measurement.

        Until the next sample the input is extrapolated from this one by the slopes between
        the two latest samples (a first-order hold: a sample is a point value of a changing
        rate and specific force, and holding it flat lags half a sample), unless the previous
        sample is older than :attr:`imu_timeout` or the prediction was in its fallback."""
        stats = self.stats
        if self.rate_observed:
            self._fuse_gyro(sample)
        last = self.last_sample
        gap = 0.0
        if last is not None and not stats.in_fallback:
            gap = sample.stamp - last
            if gap > self.imu_timeout:
                gap = 0.0
        self._take(sample.packed, not self.rate_observed, gap)
        self.last_sample = sample.stamp
        stats.samples += 1
        stats.in_fallback = False
        return _FUSED

    def _take(self, packed: FloatArray, rate: bool, gap: float) -> None:
        """:func:`~roboloc.core._strapdown_kernels.take_input` of a sample's ``packed``."""
        take = self._take_step if self._holds_bound() else _strapdown_kernels.take_input
        take(self.x, self.P, self.rotation, packed, self.at.packed, self.gravity, rate,
             self._ws.take, self._hold, gap)  # fmt: skip

    def _holds_bound(self) -> bool:
        """Whether the state, covariance and rotation are still the arrays the compiled steps
        were bound to (a caller may have replaced one)."""
        bound = self._bound
        return self.x is bound[0] and self.P is bound[1] and self.rotation is bound[2]

    def _fuse_gyro(self, sample: ImuSample) -> Outcome:
        """The gyro as a measurement of ``R_bi' w + b_g`` (the rates observe it)."""
        at = self.at
        n = self.size
        Rbi = sample.base_from_imu
        H = np.zeros((3, n))
        H[:, at.rate : at.rate + 3] = Rbi.T
        predicted = Rbi.T @ self.x[at.rate : at.rate + 3]
        if at.gyro_bias >= 0:
            H[:, at.gyro_bias : at.gyro_bias + 3] = np.eye(3)
            predicted = predicted + self.x[at.gyro_bias : at.gyro_bias + 3]
        return self._dense(H, sample.gyro - predicted, np.diag(sample.gyro_variance),
                           sample.threshold, math.inf)  # fmt: skip

    # -- corrections -----------------------------------------------------------------------------
    def _inject(self) -> None:
        _strapdown_kernels.inject(
            self.x, self.P, self.rotation, self._o0, self._ws.before, self._ws.inject
        )

    def _keep_angles(self) -> None:
        o = self._o0
        self._ws.before[:] = self.x[o : o + 3]

    def _dense(
        self, H: FloatArray, y: FloatArray, R: FloatArray, threshold: float, robust: float
    ) -> Outcome:
        ws = self._ws
        self._keep_angles()
        status = _kernels.dense_correct_inplace(
            self.x, self.P, np.ascontiguousarray(H), np.ascontiguousarray(y),
            np.ascontiguousarray(R), float(threshold), float(robust), ws.nis, _NO_ANGLES,
        )  # fmt: skip
        if status == _kernels.ACCEPTED:
            self._inject()
        return Outcome(_STATUS[status], ws.nis.item(0))

    def _rows_update(
        self, measurement: Measurement, packed: FloatArray, *, orientation_rows: bool
    ) -> int:
        """:func:`~roboloc.core._strapdown_kernels.correct_rows`; its status code."""
        ws = self._ws
        if not measurement.biases:
            status: int = _strapdown_kernels.correct_rows(
                self.x, self.P, self.rotation, packed, measurement.threshold, self._o0,
                orientation_rows, ws.bias, ws.mats, ws.vecs, ws.idx,
            )  # fmt: skip
        else:
            check_bias_terms(measurement, self.layout)
            measurement.bias_terms(ws.bias)
            try:
                status = _strapdown_kernels.correct_rows(
                    self.x, self.P, self.rotation, packed, measurement.threshold, self._o0,
                    orientation_rows, ws.bias, ws.mats, ws.vecs, ws.idx,
                )  # fmt: skip
            finally:
                ws.bias[0] = 0.0
        if status == _kernels.OUTSIDE_STATE:
            check_indices(measurement, self.layout)  # raises, naming the index
        return status

    def correct(self, measurement: Observation) -> Outcome:
        if type(measurement) is Measurement:  # the common case, one call less
            return self.fuse_direct(measurement)
        return measurement.fuse(self)

    def fuse_direct(self, measurement: Measurement) -> Outcome:
        if measurement.biases:
            status = self._rows_update(measurement, measurement.packed, orientation_rows=False)
        else:  # the common case inline: _rows_update without the bias terms
            ws = self._ws
            status = _correct_rows(
                self.x, self.P, self.rotation, measurement.packed, measurement.threshold,
                self._o0, False, ws.bias, ws.mats, ws.vecs, ws.idx,
            )  # fmt: skip
            if status == _OUTSIDE_STATE:
                check_indices(measurement, self.layout)  # raises, naming the index
        if status != _ANGLE_ROWS:
            return Outcome(_STATUS[status], self._ws.nis.item(0))
        o = self._o0
        idx = measurement.indices
        angle_rows = np.flatnonzero((idx >= o) & (idx < o + 3))
        if angle_rows.shape[0] < 3:
            return self._partial_orientation(measurement, angle_rows)
        # a full orientation: the rotation error itself
        m = measurement.size
        packed = measurement.packed.copy()
        z = packed[1 + m : 1 + 2 * m]
        measured = matrix_from_rpy(*(float(v) for v in z[angle_rows]))
        z[angle_rows] = self.x[o : o + 3] + log_so3(self.rotation.T @ measured)
        status = self._rows_update(measurement, packed, orientation_rows=True)
        return Outcome(_STATUS[status], self._ws.nis.item(0))

    def _partial_orientation(
        self, measurement: Measurement, angle_rows: npt.NDArray[np.int64]
    ) -> Outcome:
        """Some of roll, pitch, yaw (with other rows): the Euler-to-error Jacobian's rows."""
        o = self._o0
        n = self.size
        idx = measurement.indices
        z = measurement.z
        roll, pitch = float(self.x[o]), float(self.x[o + 1])
        G = rpy_from_error(roll, pitch) if abs(math.cos(pitch)) >= GIMBAL_COS else None
        keep = []
        for row, i in enumerate(idx):
            if o <= i < o + 3 and G is None and i != o + 1:
                continue  # roll or yaw at the singularity: not defined
            keep.append(row)
        if len(keep) < len(idx):
            self.stats.gimbal_skipped += 1
        if not keep:
            return Outcome("rejected")
        terms_of: dict[int, list[tuple[int, float]]] = {}
        for row, index, coefficient in measurement.biases:
            terms_of.setdefault(row, []).append((index, coefficient))
        H = np.zeros((len(keep), n))
        y = np.zeros(len(keep))
        for r, row in enumerate(keep):
            i = int(idx[row])
            if o <= i < o + 3:
                if G is not None:
                    H[r, o : o + 3] = G[i - o]
                else:  # the pitch row is defined everywhere
                    H[r, o : o + 3] = (0.0, math.cos(roll), -math.sin(roll))
                y[r] = _wrap(float(z[row]) - float(self.x[i]))
            else:
                H[r, i] = 1.0
                y[r] = float(z[row]) - float(self.x[i])
            for b, coefficient in terms_of.get(row, ()):
                H[r, b] += coefficient
                y[r] -= coefficient * float(self.x[b])
        R = measurement.R[np.ix_(keep, keep)]
        return self._dense(H, y, R, measurement.threshold, math.inf)

    def fuse_model(self, measurement: ModelMeasurement) -> Outcome:
        model = measurement.model
        o = self._o0
        H = np.array(model.jacobian(self.x), dtype=np.float64)
        on_so3 = model.rotation_jacobian(self.rotation)
        if on_so3 is not None:
            H[:, o : o + 3] = on_so3
        elif np.any(H[:, o : o + 3] != 0.0):
            if abs(math.cos(float(self.x[o + 1]))) >= GIMBAL_COS:
                H[:, o : o + 3] = H[:, o : o + 3] @ rpy_from_error(
                    float(self.x[o]), float(self.x[o + 1])
                )
            else:
                H[:, o : o + 3] = self._model_rotation_columns(measurement)
        y = model.residual(measurement.z, model.h(self.x))
        return self._dense(H, y, measurement.R, measurement.threshold, measurement.robust_threshold)

    def _model_rotation_columns(self, measurement: ModelMeasurement) -> FloatArray:
        """``dh / d(dtheta)`` by central differences on SO(3) (near the Euler singularity)."""
        model = measurement.model
        o = self._o0
        out = np.zeros((model.size, 3))
        for k in range(3):
            step = np.zeros(3)
            step[k] = _DIFF_STEP
            xp = self.x.copy()
            xm = self.x.copy()
            xp[o : o + 3] = rpy_from_matrix(self.rotation @ exp_so3(step))
            xm[o : o + 3] = rpy_from_matrix(self.rotation @ exp_so3(-step))
            out[:, k] = model.residual(model.h(xp), model.h(xm)) / (2.0 * _DIFF_STEP)
        return out

    # -- initialisation --------------------------------------------------------------------------
    def initialize(self, measurement: Observation) -> Outcome:
        """As :meth:`KalmanFilter.initialize`, and an IMU sample may start the filter too: at
        the initial state, levelled by the accelerometer when it reads about ``g`` and the
        initial state does not know its roll and pitch better than that (see
        :data:`_LEVELLING_TOLERANCE`)."""
        return measurement.fuse(_ImuInitializer(self))

    def _initialize_from_sample(self, sample: ImuSample) -> Outcome:
        at = self.at
        f = sample.accel.copy()
        if at.accel_bias >= 0:
            f -= self.x[at.accel_bias : at.accel_bias + 3]
        f = sample.base_from_imu @ f
        norm = float(np.linalg.norm(f))
        o = self._o0
        # a reading within the tolerance of g may still tilt by about the tolerance (rad): the
        # robot accelerating, the accelerometer's bias; a robot held level (two_d_mode) keeps
        # its initial roll and pitch
        if (
            self.level
            and self.gravity > 0.0
            and abs(norm - self.gravity) <= _LEVELLING_TOLERANCE * self.gravity
        ):
            self.x[o] = math.atan2(f[1], f[2])
            self.x[o + 1] = math.atan2(-f[0], math.hypot(f[1], f[2]))
        self._sync_rotation()
        self.initialized = True
        self.last_measurement_time = sample.stamp
        self.fuse_imu(sample)
        return Outcome("initialized")

    # -- the published estimate --------------------------------------------------------------------
    def estimate(self, stamp: float | None = None) -> Gaussian:
        """The estimate with the covariance's orientation block mapped from the rotation error
        to the Euler angles (the layout's meaning)."""
        t = self.last_measurement_time if stamp is None else stamp
        o = self._o0
        roll, pitch = float(self.x[o]), float(self.x[o + 1])
        cp = math.cos(pitch)
        if abs(cp) < 1e-6:
            pitch = math.copysign(math.acos(1e-6), pitch)
        G = rpy_from_error(roll, pitch)
        P = self.P.copy()
        T = slice(o, o + 3)
        P[T, :] = G @ P[T, :]
        P[:, T] = P[:, T] @ G.T
        return Gaussian(t, self.x.copy(), P, self.layout)

    def error_estimate(self, stamp: float | None = None) -> Gaussian:
        """The estimate with the filter's own covariance (orientation block: the body-frame
        rotation error's)."""
        return super().estimate(stamp)


def _entry_point(kernel: Any, *args: object) -> Callable[..., Any]:
    """The compiled function of the numba ``kernel`` for the types of ``args``, to be called
    past the dispatcher, which otherwise resolves the type of every argument of every call
    (measured here: 0.5-0.6 us of a call of nine or ten arguments).

    Only for arguments of exactly these types: the compiled function reads an array by the
    layout it was compiled for and does not check it.  The filter binds it to its own arrays
    (and checks at each call that it still holds them) and to records that make their arrays
    themselves (:attr:`ImuSample.packed`)."""
    signature = tuple(numba.typeof(a) for a in args)  # type: ignore[no-untyped-call]
    kernel.compile(signature)
    return cast("Callable[..., Any]", kernel.overloads[signature].entry_point)


def _wrap(angle: float) -> float:
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


class _ImuInitializer:
    """The first measurement's update of an :class:`ImuEkf`: a direct measurement sets its
    variables (and the rotation follows), a model reading is fused from the initial state, an
    IMU sample starts it at the initial state, levelled."""

    def __init__(self, filt: ImuEkf) -> None:
        self._filter = filt

    def fuse_direct(self, measurement: Measurement) -> Outcome:
        outcome = self._filter._initialize_direct(measurement)
        self._filter._sync_rotation()
        return outcome

    def fuse_model(self, measurement: ModelMeasurement) -> Outcome:
        return self._filter._initialize_model(measurement)

    def fuse_imu(self, sample: ImuSample) -> Outcome:
        return self._filter._initialize_from_sample(sample)
