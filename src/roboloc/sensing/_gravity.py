"""An IMU's accelerometer as the direction of gravity (``imuN_gravity: true``): what observes
tilt when nothing measures position or velocity.

An orientation filter (Mahony, Madgwick, VQF) corrects roll and pitch from the accelerometer:
at rest, or moving at a steady velocity, it reads the specific force ``f = R' g_up`` (``R`` =
world_from_body, ``g_up = (0, 0, g)``), whose direction is the body's tilt.  When the body
accelerates, ``f`` also holds the acceleration: noise for this measurement.

What a sample becomes (docs/imu.md, "The accelerometer as gravity"):

* **The reading.**  ``z = g f_b / |f_b|`` with ``f_b = R_bi f`` the accelerometer turned into
  base_link (the mount's rotation from the transform tree), predicted as
  ``h(x) = g R(roll, pitch)' e_z = g (-sin p, sin r cos p, cos r cos p)``
  (:class:`GravityDirection`; yaw does not enter).  Only the direction is compared: an
  acceleration along gravity leaves the tilt alone.  The accelerometer bias, if the state holds
  it, is not in the model (a bias of 0.05 m/s^2 tilts by 0.3 degrees at most).
* **Noise.**  Per axis, the accelerometer's mean variance (the message's diagonal; none given:
  nothing) scaled by ``(g / |f_b|)^2``, plus ``imuN_gravity_variance`` (the motion's
  acceleration as noise), plus ``(|f_b| - g)^2``: the norm's distance from gravity is a lower
  bound of the acceleration this sample carries, so the measurement weakens as the body
  accelerates (the adaptive gain of the orientation filters, as a variance).
* **Low-passed in an inertial frame** (``imuN_gravity_time_constant``, 3 s; VQF's ``tauAcc``):
  what is read is not the sample but a running first-order low-pass of the specific force in
  base_link, turned back at every sample by the bias-corrected gyro's rotation since the last
  one (:class:`GravityLowPass`): the average of ``f`` in a frame that does not turn with the
  body.  There the motion's acceleration averages out (it integrates to a velocity, which stays
  bounded) while gravity stays, so the reading holds the tilt during long, violent motion,
  where single samples are off by many degrees in the same direction for seconds and a norm
  check keeps a biased few of them (BROAD trial 15: 5 % of the samples within 1 m/s^2 of g).
  The time constant 0 fuses each sample as it comes.
* **Accelerating samples** whose norm is more than ``imuN_gravity_norm_tolerance`` from ``g``
  are not fused: dropped and counted on the topic as "accelerating".

It is a model measurement (:class:`~roboloc.core.models.ModelMeasurement`): the peer-style EKF
fuses it through its roll and pitch, the IMU-driven EKF through its rotation error.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from roboloc.config.schema import GravitySettings
from roboloc.core.layout import OMNI_3D, StateLayout
from roboloc.core.models import MeasurementModel
from roboloc.core.strapdown import exp_so3
from roboloc.sensing._checks import DropError

__all__ = ["GravityDirection", "GravityLowPass", "gravity_reading"]

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class GravityDirection(MeasurementModel):
    """The direction of gravity in base_link, scaled by ``gravity``: ``g R(roll, pitch)' e_z``
    (what an accelerometer at rest reads, normalised to ``g``)."""

    gravity: float = 9.80665
    size: int = 3
    angular: tuple[bool, ...] = (False, False, False)
    layout: StateLayout = field(default=OMNI_3D, kw_only=True)

    def __post_init__(self) -> None:
        self.layout.index("roll")  # a ConfigError naming the layout when it has no tilt
        self.layout.index("pitch")

    def h(self, x: FloatArray) -> FloatArray:
        roll = float(x[self.layout.index("roll")])
        pitch = float(x[self.layout.index("pitch")])
        cr, sr = math.cos(roll), math.sin(roll)
        cp, sp = math.cos(pitch), math.sin(pitch)
        g = self.gravity
        return np.array([-g * sp, g * sr * cp, g * cr * cp])

    def jacobian(self, x: FloatArray) -> FloatArray:
        i_roll, i_pitch = self.layout.index("roll"), self.layout.index("pitch")
        roll, pitch = float(x[i_roll]), float(x[i_pitch])
        cr, sr = math.cos(roll), math.sin(roll)
        cp, sp = math.cos(pitch), math.sin(pitch)
        g = self.gravity
        J = np.zeros((3, np.shape(x)[0]))
        J[:, i_roll] = (0.0, g * cr * cp, -g * sr * cp)
        J[:, i_pitch] = (-g * cp, -g * sr * sp, -g * cr * sp)
        return J


class GravityLowPass:
    """The specific force low-passed in a frame the gyro keeps inertial, in body axes.

    ``update(f, w, t)`` turns the running vector by the rotation ``Exp(w dt)`` of the body
    since the last sample (into the new body axes: ``Exp(-w dt) v``), then moves it toward
    ``f`` by ``1 - exp(-dt / tau)``.  A first sample, a stamp that does not advance, or a gap
    longer than the time constant restarts it at ``f``.
    """

    def __init__(self, time_constant_s: float) -> None:
        self.time_constant_s = time_constant_s
        self.vector: FloatArray | None = None
        self._last_s = math.nan

    def reset(self) -> None:
        self.vector = None
        self._last_s = math.nan

    def update(self, force: FloatArray, rate: FloatArray, t_s: float) -> FloatArray:
        """The low-passed vector after the sample ``force`` (m/s^2) with the body rate ``rate``
        (rad/s, bias-corrected), both in body axes, at ``t_s``."""
        dt = t_s - self._last_s
        if self.vector is None or not 0.0 < dt <= self.time_constant_s:
            self.vector = np.array(force, dtype=np.float64)
        else:
            turned = exp_so3(-dt * np.asarray(rate, dtype=np.float64)) @ self.vector
            alpha = -math.expm1(-dt / self.time_constant_s)
            self.vector = turned + alpha * (np.asarray(force, dtype=np.float64) - turned)
        self._last_s = t_s
        return self.vector


def gravity_reading(
    accel: FloatArray,
    accel_covariance: FloatArray,
    base_from_imu: FloatArray,
    *,
    gravity: float,
    settings: GravitySettings,
) -> tuple[FloatArray, FloatArray]:
    """``(z, R)`` of one accelerometer sample (see the module docstring).

    Raises:
        DropError: "non-finite value" (a NaN or infinite reading or covariance), "zero
            acceleration" (free fall: no direction), "accelerating" (the norm is more than the
            tolerance away from ``gravity``).
    """
    f = np.asarray(base_from_imu, dtype=np.float64) @ np.asarray(accel, dtype=np.float64)
    cov = np.asarray(accel_covariance, dtype=np.float64).reshape(-1)
    if not (np.all(np.isfinite(f)) and np.all(np.isfinite(cov))):
        raise DropError(
            "non-finite value", "the linear acceleration or its covariance is not finite"
        )
    norm = float(np.linalg.norm(f))
    if not norm > 0.0:
        raise DropError("zero acceleration", "the accelerometer reads zero: no gravity direction")
    off = norm - gravity
    if abs(off) > settings.norm_tolerance:
        raise DropError(
            "accelerating",
            f"the accelerometer's norm is {norm:.3g} m/s^2, {off:+.3g} from gravity (tolerance "
            f"{settings.norm_tolerance:g}): not fused as the direction of gravity",
        )
    diagonal = cov[[0, 4, 8]] if cov.shape == (9,) else np.zeros(3)
    own = float(np.mean(np.maximum(diagonal, 0.0))) if diagonal[0] != -1.0 else 0.0
    scale = gravity / norm
    variance = own * scale * scale + settings.variance + off * off
    return f * scale, np.eye(3) * max(variance, 1e-12)
