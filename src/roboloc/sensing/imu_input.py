"""The driving IMU of the IMU-driven process model: its messages become prediction inputs.

With ``process_model: imu`` the gyro and accelerometer of the IMU named by
``process_model_imu`` drive the prediction (:class:`roboloc.core.imu_ekf.ImuEkf`): each of its
sensor_msgs/Imu messages becomes one :class:`~roboloc.core.strapdown.ImuSample`, in the IMU's
own axes with the mount's rotation (``base_link <- frame_id`` from the transform tree), queued
in the fusion loop like a measurement.  Its orientation, when its ``_config`` fuses one, is
still a measurement (the sensor pipeline makes it).

A bad sample is dropped and counted on the topic, never fused: a repeated or older stamp, a
NaN or infinite reading, a rate above :data:`~roboloc.core.strapdown.MAX_GYRO_RATE` (35 rad/s,
beyond any MEMS gyro), an unknown frame (a bad stamp is counted by the sensor pipeline, which
checks every sensor of the topic).  The filter then coasts on its last good sample and,
after ``process_model_imu_timeout`` seconds, falls back to the motion model.

The per-sample noise is the message's covariance diagonal; when the message does not give one
(first element -1, or not positive) the defaults below, typical of a MEMS IMU sampled at
100-200 Hz, are used.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from roboloc.config import FilterConfig, SensorConfig
from roboloc.core.strapdown import MAX_GYRO_RATE, ImuSample
from roboloc.diagnostics import Diagnostics
from roboloc.errors import FrameError
from roboloc.frames import TransformTree, normalize_frame_id
from roboloc.sensing._checks import DropError, check_stamp
from roboloc.sensing.messages import ImuMsg

__all__ = ["DEFAULT_ACCEL_VARIANCE", "DEFAULT_GYRO_VARIANCE", "ImuInput"]

FloatArray = npt.NDArray[np.float64]

#: Per-sample gyro variance when a message gives none: (0.005 rad/s)^2.
DEFAULT_GYRO_VARIANCE = 0.005**2
#: Per-sample accelerometer variance when a message gives none: (0.05 m/s^2)^2.
DEFAULT_ACCEL_VARIANCE = 0.05**2
_MIN_VARIANCE = 1e-12


def _variances(covariance: FloatArray, default: float) -> FloatArray:
    """The diagonal of a 3x3 sensor_msgs covariance, or ``default`` when it is not given."""
    diagonal = np.asarray(covariance, dtype=np.float64).reshape(-1)[[0, 4, 8]]
    if abs(float(diagonal[0]) + 1.0) < 1e-9 or not (
        np.all(np.isfinite(diagonal)) and np.all(diagonal > 0.0)
    ):
        return np.full(3, default)
    return np.maximum(diagonal, _MIN_VARIANCE)


class ImuInput:
    """Turns the driving IMU's messages into :class:`ImuSample` records (or counted drops)."""

    def __init__(
        self,
        config: FilterConfig,
        sensor: SensorConfig,
        tree: TransformTree,
        diagnostics: Diagnostics,
    ) -> None:
        self.sensor = sensor
        self.topic = sensor.topic
        self.tree = tree
        self.diagnostics = diagnostics
        self.base_link_frame = normalize_frame_id(config.base_link_frame)
        self.source = f"{sensor.name}_input"
        self._last_stamp: dict[str, int] = {}

    def reset(self) -> None:
        """Forget the last stamp (after a reset of the filter)."""
        self._last_stamp.clear()

    def convert(self, msg: ImuMsg) -> ImuSample | None:
        """The sample of ``msg``, or ``None`` when it is dropped (counted on the topic)."""
        try:
            return self._sample(msg)
        except DropError as drop:
            self.diagnostics.drop(self.topic, drop.reason, f"{self.source}: {drop.message}")
            return None

    def _sample(self, msg: ImuMsg) -> ImuSample | None:
        """The sample, ``None`` for a bad stamp (counted by the pipeline), or a DropError."""
        gyro = np.asarray(msg.angular_velocity, dtype=np.float64)
        accel = np.asarray(msg.linear_acceleration, dtype=np.float64)
        if not (np.all(np.isfinite(gyro)) and np.all(np.isfinite(accel))):
            raise DropError(
                "non-finite value", "the angular velocity or linear acceleration is not finite"
            )
        rate = float(np.max(np.abs(gyro)))
        if rate > MAX_GYRO_RATE:
            raise DropError(
                "absurd rate",
                f"an angular velocity of {rate:.4g} rad/s is above {MAX_GYRO_RATE:g} rad/s "
                "(beyond any MEMS gyro)",
            )
        try:
            check_stamp(self._last_stamp, self.sensor.name, msg.stamp_ns)
        except DropError:
            # not counted here: the sensor pipeline checks (and counts) every sensor's stamps
            return None
        stamp = msg.stamp_ns * 1e-9
        frame = normalize_frame_id(msg.frame_id) or self.base_link_frame
        try:
            base_from_imu = self.tree.lookup(self.base_link_frame, frame, stamp).rotation
        except FrameError as err:
            raise DropError("unknown frame", str(err)) from err
        return ImuSample(
            source=self.source,
            topic=self.topic,
            stamp=stamp,
            gyro=gyro.copy(),
            accel=accel.copy(),
            gyro_variance=_variances(msg.angular_velocity_covariance, DEFAULT_GYRO_VARIANCE),
            accel_variance=_variances(msg.linear_acceleration_covariance, DEFAULT_ACCEL_VARIANCE),
            base_from_imu=np.array(base_from_imu, dtype=np.float64),
            threshold=self.sensor.twist_rejection_threshold,
        )
