"""A magnetometer (``magN``, sensor_msgs/MagneticField) as a heading, with a disturbance check.

What a field becomes (docs/config.md, "Magnetometers"):

* **Levelled.**  The field ``m`` (tesla, in the sensor's axes, taken as the robot's) is rotated
  by the filter's current roll and pitch, ``h = Ry(pitch) Rx(roll) m``, so ``h`` is the field
  in a frame that turns with the robot's heading only.  Its horizontal part points to magnetic
  north; with the declination ``D`` (east of true north positive) and ROS's ENU convention
  (yaw 0 facing east, north at +90 degrees) the heading is
  ``yaw = pi/2 - D - atan2(h_y, h_x)``.
* **Noise.**  The heading's variance is the field's mean variance over ``|h_xy|^2`` (a covariance
  of zeros, ROS's "unknown", contributes nothing) plus ``magN_heading_variance``.
* **Disturbance.**  The field's norm and dip angle (below the horizontal,
  ``atan2(-h_z, |h_xy|)``) are compared with a running reference: a norm off by more than
  ``magN_norm_tolerance`` (relative) or a dip off by more than ``magN_dip_tolerance`` (radians)
  marks a disturbed field -- dropped and counted as "magnetic disturbance", never fused.  The
  reference starts at the first usable field and follows the accepted ones with the time
  constant ``magN_reference_time_constant``; after ``magN_disturbance_timeout`` seconds of
  nothing but disturbed fields (the robot has moved into another field for good) the current
  field becomes the reference.
* **Bad input** is dropped with a reason: a NaN or infinite field ("non-finite value"), a zero
  field ("zero field"), a NaN, infinite or negative variance ("non-finite covariance",
  "negative variance"), a field within 3 degrees of the vertical ("field nearly vertical": it
  holds no heading).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from roboloc.config import MagnetometerSettings
from roboloc.sensing._checks import DropError
from roboloc.sensing.messages import MagneticFieldMsg

__all__ = ["FieldReading", "MagnetometerReference", "level_field", "read_field"]

FloatArray = npt.NDArray[np.float64]
#: smallest |h_xy| / |m| of a usable field: sin(3 degrees)
MIN_HORIZONTAL_FRACTION = math.sin(math.radians(3.0))


@dataclass(frozen=True)
class FieldReading:
    """A levelled field: heading (rad, ENU), norm (tesla), dip (rad), heading variance."""

    yaw: float
    norm: float
    dip: float
    yaw_variance: float


def level_field(field_body: FloatArray, roll: float, pitch: float) -> FloatArray:
    """``Ry(pitch) Rx(roll) field``: the field in the frame that turns with the heading only."""
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    x, y, z = (float(c) for c in field_body)
    y1, z1 = cr * y - sr * z, sr * y + cr * z
    return np.array([cp * x + sp * z1, y1, -sp * x + cp * z1])


def read_field(
    msg: MagneticFieldMsg, *, roll: float, pitch: float, settings: MagnetometerSettings
) -> FieldReading:
    """The heading, norm and dip of one field at the given roll and pitch.

    Raises:
        DropError: for bad input (see the module docstring).
    """
    field = np.asarray(msg.field_tesla, dtype=np.float64)
    cov = np.asarray(msg.covariance, dtype=np.float64)
    if field.shape != (3,) or not np.all(np.isfinite(field)):
        raise DropError("non-finite value", "the magnetic field has a NaN or infinite value")
    if cov.shape != (3, 3) or not np.all(np.isfinite(cov)):
        raise DropError("non-finite covariance", "the field covariance is NaN or infinite")
    diagonal = np.diag(cov)
    if np.any(diagonal < 0.0):
        raise DropError(
            "negative variance", f"a field variance is negative ({float(diagonal.min()):g} T^2)"
        )
    norm = float(np.linalg.norm(field))
    if not norm > 0.0:
        raise DropError("zero field", "the magnetic field is zero")
    h = level_field(field, roll, pitch)
    horizontal = math.hypot(float(h[0]), float(h[1]))
    if horizontal < MIN_HORIZONTAL_FRACTION * norm:
        raise DropError(
            "field nearly vertical",
            f"the levelled field is within 3 degrees of the vertical ({horizontal:.3g} of "
            f"{norm:.3g} T horizontal): it holds no heading",
        )
    yaw = math.remainder(
        0.5 * math.pi - settings.declination_rad - math.atan2(float(h[1]), float(h[0])),
        2.0 * math.pi,
    )
    dip = math.atan2(-float(h[2]), horizontal)
    variance = float(np.mean(diagonal)) / (horizontal * horizontal) + settings.heading_variance
    return FieldReading(yaw=yaw, norm=norm, dip=dip, yaw_variance=variance)


class MagnetometerReference:
    """The running norm and dip of one magnetometer's undisturbed field, and its verdicts."""

    def __init__(self, settings: MagnetometerSettings) -> None:
        self.settings = settings
        self.norm = math.nan
        self.dip = math.nan
        self._last_s = math.nan
        self._disturbed_since_s: float | None = None
        #: how often the reference was replaced after a long disturbance
        self.resets = 0

    def reset(self) -> None:
        self.norm = self.dip = self._last_s = math.nan
        self._disturbed_since_s = None

    def check(self, reading: FieldReading, t_s: float) -> None:
        """Accept ``reading`` (and follow it) or drop it as disturbed.

        Raises:
            DropError: "magnetic disturbance", naming the norm or dip and its deviation.
        """
        s = self.settings
        if math.isnan(self.norm):
            self._take(reading, t_s)
            return
        norm_off = reading.norm / self.norm - 1.0
        dip_off = reading.dip - self.dip
        if abs(norm_off) > s.norm_tolerance or abs(dip_off) > s.dip_tolerance_rad:
            if self._disturbed_since_s is None:
                self._disturbed_since_s = t_s
            if t_s - self._disturbed_since_s < s.disturbance_timeout_s:
                raise DropError(
                    "magnetic disturbance",
                    f"the field norm is {100.0 * norm_off:+.1f} % and the dip "
                    f"{math.degrees(dip_off):+.1f} deg off the reference (tolerances "
                    f"{100.0 * s.norm_tolerance:g} %, {math.degrees(s.dip_tolerance_rad):g} deg)",
                )
            self.resets += 1
            self._take(reading, t_s)
            return
        self._disturbed_since_s = None
        dt = max(t_s - self._last_s, 0.0)
        alpha = 1.0 - math.exp(-dt / s.reference_time_constant_s)
        self.norm += alpha * (reading.norm - self.norm)
        self.dip += alpha * (reading.dip - self.dip)
        self._last_s = t_s

    def _take(self, reading: FieldReading, t_s: float) -> None:
        self.norm, self.dip, self._last_s = reading.norm, reading.dip, t_s
        self._disturbed_since_s = None
