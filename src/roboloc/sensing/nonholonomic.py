"""The non-holonomic constraints at the sensor side (``nonholonomic: true``; docs/config.md).

:class:`NonholonomicConstraint` turns each message of a wheel-odometry sensor into the
pseudo-measurement of :mod:`roboloc.core.constraints` (zero lateral and vertical body
velocity, with the message's forward speed), and runs the sign test of that speed against the
filter's forward speed at the same stamp (its prior: the pseudo-measurement is queued
before the odometry's own measurements, so the test sees the state the odometry is about to
correct).  The forward speed is read from what the sensor pipeline
made of the message: the ``vx`` row of an odom or twist sensor's twist measurement (already
in the body frame, its variance from the message), or, for a wheels sensor, the mean of the
two wheel speeds (variance a quarter of the sum of theirs).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import numpy.typing as npt

from roboloc.config import FilterConfig
from roboloc.config.schema import NonholonomicSettings
from roboloc.core.constraints import (
    NonholonomicMeasurement,
    ReversalTest,
    nonholonomic_measurement,
    reverse_heading,
)
from roboloc.core.layout import StateLayout
from roboloc.core.measurement import Measurement
from roboloc.sensing.messages import WheelSpeedsMsg

__all__ = ["NonholonomicConstraint"]

FloatArray = npt.NDArray[np.float64]


class NonholonomicConstraint:
    """The pseudo-measurements and the reversal test of one filter's configuration.

    Args:
        config: the filter configuration (its ``nonholonomic`` settings must be set).
        settings: those settings.
        layout: the filter's state layout (motion variables and bias states).

    Raises:
        ConfigError: if the layout lacks ``vx`` or ``yaw``, or has neither ``vy`` nor an
            unpinned ``vz``.
    """

    def __init__(
        self, config: FilterConfig, settings: NonholonomicSettings, layout: StateLayout
    ) -> None:
        self.settings = settings
        self.layout = layout
        self._pinned = config.pinned_state_indices
        self._vx = layout.index("vx")
        layout.index("yaw")
        # the sensors whose messages carry the forward speed, by topic
        self._twist_sources: dict[str, tuple[str, ...]] = {}
        self._wheel_topics: set[str] = set()
        for sensor in config.sensors:
            if sensor.kind == "wheels":
                self._wheel_topics.add(sensor.topic)
            elif sensor.kind in ("odom", "twist") and sensor.update_vector[6]:
                known = self._twist_sources.get(sensor.topic, ())
                self._twist_sources[sensor.topic] = (*known, f"{sensor.name}_twist")
        # a pseudo-measurement now, to check the layout at construction
        nonholonomic_measurement(
            layout,
            stamp=0.0,
            variance=settings.variance,
            forward_speed=0.0,
            forward_variance=1.0,
            pinned=self._pinned,
        )
        self.test = ReversalTest(settings.reversal_threshold)

    @property
    def reversals(self) -> int:
        """How many times the state was turned round."""
        return self.test.reversals

    def reset(self) -> None:
        self.test.reset()

    def pseudo(
        self, topic: str, record: object, measurements: Sequence[object]
    ) -> NonholonomicMeasurement | None:
        """The pseudo-measurement of one message on ``topic``, or None when the message gave
        no forward speed (not an odometry topic, or its twist part was dropped)."""
        reading = self._forward_speed(topic, record, measurements)
        if reading is None:
            return None
        speed, variance, stamp = reading
        return nonholonomic_measurement(
            self.layout,
            stamp=stamp,
            variance=self.settings.variance,
            forward_speed=speed,
            forward_variance=variance,
            pinned=self._pinned,
        )

    def _forward_speed(
        self, topic: str, record: object, measurements: Sequence[object]
    ) -> tuple[float, float, float] | None:
        sources = self._twist_sources.get(topic, ())
        for m in measurements:
            if isinstance(m, Measurement) and m.source in sources:
                rows = np.flatnonzero(m.indices == self._vx)
                if rows.size:
                    row = int(rows[0])
                    return float(m.z[row]), float(m.R[row, row]), m.stamp
        if topic in self._wheel_topics and isinstance(record, WheelSpeedsMsg):
            speed = 0.5 * (record.left + record.right)
            variance = 0.25 * (record.left_variance + record.right_variance)
            return speed, variance, record.stamp_ns * 1e-9
        return None

    def check(self, x: FloatArray, P: FloatArray, measurement: NonholonomicMeasurement) -> bool:
        """Run the sign test of the reading against the filter's forward speed ``vx`` (its
        state ``x``, ``P`` at the measurement's stamp, before the odometry's own update);
        when it calls for it, turn the state round in place and return True."""
        i = self._vx
        reverse = self.test.update(
            measurement.forward_speed, measurement.forward_variance, float(x[i]), float(P[i, i])
        )
        if reverse:
            reverse_heading(x, P, self.layout)
        return reverse
