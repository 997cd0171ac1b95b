"""The non-holonomic constraints' settings (``nonholonomic``, ``nonholonomic_variance``,
``nonholonomic_reversal_threshold``; docs/config.md)."""

from __future__ import annotations

from collections.abc import Mapping

from . import _values as v
from ._limits import MAX_COVARIANCE_MAGNITUDE
from ._values import Where
from .schema import NonholonomicSettings, SensorConfig

__all__ = ["nonholonomic_settings", "reads_forward_speed"]

#: The keys after ``nonholonomic_`` (each a field of the settings) and their upper bounds (each
#: > 0); a reversal threshold is a log-likelihood ratio, and e^1e6 is beyond any evidence.
_LIMITS = {"variance": MAX_COVARIANCE_MAGNITUDE, "reversal_threshold": 1e6}


def reads_forward_speed(sensor: SensorConfig) -> bool:
    """Whether the sensor tells the robot's forward speed: a wheels sensor, or an odom or
    twist sensor fusing ``vx``."""
    return sensor.kind == "wheels" or (sensor.kind in ("odom", "twist") and sensor.update_vector[6])


def nonholonomic_settings(
    where: Where, params: Mapping[str, object], sensors: tuple[SensorConfig, ...]
) -> NonholonomicSettings | None:
    """The settings with ``nonholonomic: true``, else None (the other two keys are checked
    either way, and kept without effect while it is off).

    Raises:
        ConfigError: for a value that is not a positive number, or the constraint without a
            sensor of the forward speed (nothing to fuse it with, nothing to tell its sign).
    """
    values = v.positive_numbers(where, params, "nonholonomic", _LIMITS)
    if not v.flag(where, "nonholonomic", params.get("nonholonomic", False)):
        return None
    if not any(reads_forward_speed(s) for s in sensors):
        raise where.error(
            "The 'nonholonomic' parameter needs a sensor of the forward speed (a wheels "
            "sensor, or an odom or twist sensor fusing vx). Got none."
        )
    return NonholonomicSettings(**values)
