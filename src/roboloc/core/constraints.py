"""Motion constraints of a non-holonomic (wheeled) robot: no sideways slip, and a forward speed
whose sign the wheels tell.

Two pieces, both pure:

* :class:`NonholonomicMeasurement` -- the pseudo-measurement of zero lateral (and, outside
  ``two_d_mode``, vertical) body velocity, a plain direct :class:`~roboloc.core.measurement.
  Measurement` that also carries the wheel odometry's own forward-speed reading at its stamp;
* :class:`ReversalTest` and :func:`reverse_heading` -- the sign of that reading against the
  filter's forward speed.  A state whose heading is 180 degrees off while its positions track
  has the world-frame velocity right and the body-frame one backwards (``vx < 0`` for a robot
  driving forward).  Such a state predicts the odometry's forward speed with the wrong sign;
  the odometry is then rejected by its gate and nothing else pulls the heading round.  The
  test accumulates, reading by reading, the log-likelihood ratio of the reversed state
  (heading + 180 degrees, body velocities negated) against the current one, as a one-sided
  CUSUM; past its threshold the state is reversed.

A reversed state describes the same world-frame motion: the rotation ``R_world_body`` becomes
``R_world_body Rz(pi)``, which in the intrinsic Z-Y-X Euler angles is ``yaw + pi``, ``-pitch``,
``-roll`` exactly, and every body-frame vector ``(a, b, c)`` becomes ``(-a, -b, c)``.  The
covariance is transformed by the same sign flips.  Bias states are left as they are.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from roboloc.core.layout import StateLayout
from roboloc.core.measurement import Measurement, pack_measurement
from roboloc.errors import ConfigError

__all__ = [
    "DEFAULT_NONHOLONOMIC_VARIANCE",
    "DEFAULT_REVERSAL_THRESHOLD",
    "NONHOLONOMIC_TOPIC",
    "NonholonomicMeasurement",
    "ReversalTest",
    "nonholonomic_measurement",
    "reverse_heading",
]

FloatArray = npt.NDArray[np.float64]

#: The pseudo-topic the constraint's measurements are counted on.
NONHOLONOMIC_TOPIC = "nonholonomic"
#: Variance (m/s)^2 of the zero lateral and vertical body velocity: a std of 0.03 m/s, the
#: slip of a wheeled robot on a firm floor or road, well under its odometry's own noise.
DEFAULT_NONHOLONOMIC_VARIANCE = 1e-3
#: Log-likelihood ratio (natural log) past which the reversed state is taken: odds of
#: e^20 (about 5e8 to 1), which one reading of a robot driving at a few times its odometry's
#: standard deviation passes, and the lag of a filter through a deliberate change of direction
#: (a few readings of small opposite speeds) does not.
DEFAULT_REVERSAL_THRESHOLD = 20.0

#: The variables a reversal negates: body-frame x and y components, roll and pitch.
_NEGATED = (
    "roll",
    "pitch",
    "vx",
    "vy",
    "vroll",
    "vpitch",
    "ax",
    "ay",
    "aroll",
    "apitch",
)


@dataclass(frozen=True, slots=True)
class NonholonomicMeasurement(Measurement):
    """Zero lateral (and vertical) body velocity, with the forward-speed reading it came with.

    Attributes (beyond :class:`~roboloc.core.measurement.Measurement`'s):
        forward_speed: the wheel odometry's forward speed at ``stamp`` (m/s, body frame).
        forward_variance: its variance, (m/s)^2.
    """

    forward_speed: float = 0.0
    forward_variance: float = 0.0


def nonholonomic_measurement(
    layout: StateLayout,
    *,
    stamp: float,
    variance: float,
    forward_speed: float,
    forward_variance: float,
    pinned: tuple[int, ...] = (),
) -> NonholonomicMeasurement:
    """The pseudo-measurement ``vy = 0`` (and ``vz = 0`` unless ``pinned`` holds it) of
    ``layout`` at ``stamp``, carrying the odometry's forward-speed reading.

    Raises:
        ConfigError: if the layout holds neither ``vy`` nor an unpinned ``vz``.
    """
    rows = [layout.find(name) for name in ("vy", "vz")]
    indices = [i for i in rows if i >= 0 and i not in pinned]
    if not indices:
        raise ConfigError(
            "The 'nonholonomic' parameter needs vy or vz among the state variables. "
            f"Got {', '.join(layout.names)}."
        )
    m = len(indices)
    packed = pack_measurement(indices, np.zeros(m), np.eye(m) * variance)
    return NonholonomicMeasurement(
        NONHOLONOMIC_TOPIC,
        NONHOLONOMIC_TOPIC,
        stamp,
        packed,
        forward_speed=forward_speed,
        forward_variance=forward_variance,
    )


def reverse_heading(x: FloatArray, P: FloatArray, layout: StateLayout) -> None:
    """Turn the state ``x`` (n,), ``P`` (n, n) of ``layout`` by 180 degrees about the body's
    vertical axis, in place: the same world-frame motion, the body facing the other way.

    Raises:
        ConfigError: if the layout has no ``yaw``.
    """
    yaw = layout.find("yaw")
    if yaw < 0:
        raise ConfigError(
            f"A heading reversal needs yaw among the state variables. Got {layout.names}."
        )
    signs = np.ones(x.shape[0])
    for name in _NEGATED:
        i = layout.find(name)
        if i >= 0:
            signs[i] = -1.0
    x *= signs
    x[yaw] = math.remainder(float(x[yaw]) + math.pi, 2.0 * math.pi)
    P *= signs[:, None]
    P *= signs[None, :]


class ReversalTest:
    """A one-sided CUSUM of the log-likelihood ratio "the state is reversed" per reading.

    For a forward-speed reading ``v`` (variance ``r``) and the filter's forward speed ``u``
    (variance ``s``), the reversed state predicts ``-u`` with the same variance, so the
    reading's log-likelihood ratio of reversed against current is ``-2 v u / (r + s)``.
    :meth:`update` adds it to a sum kept at or above zero and answers True (and restarts the
    sum) when the sum passes ``threshold``.
    """

    def __init__(self, threshold: float = DEFAULT_REVERSAL_THRESHOLD) -> None:
        if not (threshold > 0.0 and math.isfinite(threshold)):
            raise ConfigError(
                "The 'nonholonomic_reversal_threshold' parameter must be a positive number. "
                f"Got {threshold}."
            )
        self.threshold = threshold
        #: the accumulated log-likelihood ratio
        self.evidence = 0.0
        #: how many reversals the test has called for
        self.reversals = 0

    def reset(self) -> None:
        self.evidence = 0.0

    def update(
        self, reading: float, reading_variance: float, speed: float, variance: float
    ) -> bool:
        """Add one reading's evidence; True when the state should be reversed now."""
        total = reading_variance + variance
        if not (total > 0.0 and math.isfinite(total) and math.isfinite(reading * speed)):
            return False
        self.evidence = max(0.0, self.evidence - 2.0 * reading * speed / total)
        if self.evidence > self.threshold:
            self.evidence = 0.0
            self.reversals += 1
            return True
        return False
