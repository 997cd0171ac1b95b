"""Zero-velocity updates: when the wheels and the IMUs agree that the robot stands still, a
measurement of zero linear velocity and zero angular rate.

Parked, a robot's wheel odometry reads exactly nothing, but nothing in the filter ties the
IMU's gyro bias to that: the rates the wheels give (zero) and the gyro's (its bias) are two
readings of one state variable, and the filter splits the difference by their noises.  A
zero-velocity update (ZUPT) states what standing still means -- the body's velocity and
angular rate are zero, with a small variance -- so the gyro reading is all bias, and the bias
state learns it (docs/config.md, "Zero-velocity updates").

:class:`StillnessDetector` reads every message of the wheel-speed sensors and the IMUs.  A
sample is *moving* when a wheel sensor's fused speed (norm) is at least ``speed_threshold`` or
its fused rate at least ``rate_threshold``, or an IMU's gyro rate (norm) is at least
``gyro_threshold`` or its accelerometer norm differs from gravity by at least
``acceleration_threshold``.  The robot stands still at time ``t`` when no source had a moving
sample over the last ``hold_time`` seconds (a source's first sample counts as moving: the
detector knows nothing before it) and every source has a sample within that time.  Each
wheel-speed message at such a time also gives a ZUPT measurement, stamped as the message,
source and topic ``zupt``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import numpy.typing as npt

from roboloc.config.schema import SensorConfig, ZeroVelocitySettings
from roboloc.core.layout import StateLayout
from roboloc.core.measurement import Measurement, pack_measurement

__all__ = ["ZUPT_TOPIC", "StillnessDetector"]

FloatArray = npt.NDArray[np.float64]

#: The source and pseudo-topic of the zero-velocity measurements (a row of the run summary).
ZUPT_TOPIC = "zupt"
_LINEAR = ("vx", "vy", "vz")
_ANGULAR = ("vroll", "vpitch", "vyaw")


class StillnessDetector:
    """Decides from wheel speeds and IMU samples whether the robot stands still.

    Args:
        settings: the thresholds, the hold time and the ZUPT's variances.
        sensors: the filter's sensors; those that measure speed
            (:attr:`~roboloc.config.SensorConfig.measures_speed`) and the IMUs are its sources.
        layout: the filter's state (the ZUPT measures the velocities it holds).
        pinned: state indices two_d_mode already pins to zero (left out of the ZUPT).
        gravity: the gravitational acceleration (m/s^2) an accelerometer at rest reads.
    """

    def __init__(
        self,
        settings: ZeroVelocitySettings,
        sensors: Sequence[SensorConfig],
        layout: StateLayout,
        *,
        pinned: Sequence[int] = (),
        gravity: float,
    ) -> None:
        self.settings = settings
        self.gravity = gravity
        self._speed = {s.name: np.array(s.update_vector[6:12], dtype=np.bool_) for s in sensors
                       if s.measures_speed}  # fmt: skip
        self._imus = {s.name for s in sensors if s.kind == "imu"}
        #: per source: (stamp of its last sample, stamp of its last moving sample)
        self._seen: dict[str, tuple[float, float]] = {}
        variances = []
        indices = []
        for names, variance in ((_LINEAR, settings.linear_variance),
                                (_ANGULAR, settings.angular_variance)):  # fmt: skip
            for name in names:
                i = layout.find(name)
                if i >= 0 and i not in pinned:
                    indices.append(i)
                    variances.append(variance)
        order = np.argsort(indices)
        #: the ZUPT's packed measurement (zeros; the same array every time, never written)
        self._packed: FloatArray | None = None
        if indices:
            at = np.array(indices, dtype=np.int64)[order]
            R = np.diag(np.array(variances)[order])
            self._packed = pack_measurement(at, np.zeros(at.shape[0]), R)
            self._packed.setflags(write=False)

    @property
    def sources(self) -> tuple[str, ...]:
        """The sensors the decision reads: the wheel-speed sensors, then the IMUs."""
        return (*self._speed, *sorted(self._imus))

    def reset(self) -> None:
        """Forget every sample (the robot's state is unknown again)."""
        self._seen.clear()

    def _sample(self, name: str, stamp: float, moving: bool) -> None:
        first = name not in self._seen
        last_moving = stamp if (moving or first) else self._seen[name][1]
        self._seen[name] = (stamp, last_moving)

    def imu(
        self, sensor: str, stamp: float, gyro: FloatArray | None, accel: FloatArray | None
    ) -> None:
        """An IMU sample: its gyro rates (rad/s) and accelerometer reading (m/s^2) in its own
        frame, either None when the message does not provide it."""
        if sensor not in self._imus:
            return
        s = self.settings
        moving = False
        if gyro is not None:
            moving = not float(np.linalg.norm(gyro)) < s.gyro_threshold
        if accel is not None and not moving:
            deviation = abs(float(np.linalg.norm(accel)) - self.gravity)
            moving = not deviation < s.acceleration_threshold
        self._sample(sensor, stamp, moving)

    def speed(
        self, sensor: str, stamp: float, linear: FloatArray, angular: FloatArray
    ) -> Measurement | None:
        """A wheel-speed sample (the twist's linear and angular velocity; of an odom or twist
        sensor only the components it fuses count); the ZUPT measurement when the robot stands
        still now, else None."""
        fused = self._speed.get(sensor)
        if fused is None:
            return None
        s = self.settings
        lin = np.where(fused[:3], linear, 0.0)
        ang = np.where(fused[3:], angular, 0.0)
        speed, rate = float(np.linalg.norm(lin)), float(np.linalg.norm(ang))
        moving = not (speed < s.speed_threshold and rate < s.rate_threshold)  # NaN: moving
        self._sample(sensor, stamp, moving)
        return self._zupt(stamp) if not moving else None

    def still(self, stamp: float) -> bool:
        """Whether every source has sampled within the hold time and none moved in it."""
        hold = self.settings.hold_time
        for name in self.sources:
            seen = self._seen.get(name)
            if seen is None or stamp - seen[0] > hold or stamp - seen[1] < hold:
                return False
        return True

    def _zupt(self, stamp: float) -> Measurement | None:
        if self._packed is None or not self.still(stamp):
            return None
        return Measurement(ZUPT_TOPIC, ZUPT_TOPIC, stamp, self._packed, math.inf)
