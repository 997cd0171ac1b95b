"""The keys of a ``magN`` sensor (docs/config.md, "Magnetometers"), checked once."""

from __future__ import annotations

import math
from collections.abc import Mapping

from . import _values as v
from ._limits import MAX_COVARIANCE_MAGNITUDE, MAX_DURATION
from ._values import Where
from .schema import MagnetometerSettings

__all__ = ["parse_magnetometer"]

_DEFAULTS = MagnetometerSettings()


def parse_magnetometer(
    where: Where, params: Mapping[str, object], name: str
) -> MagnetometerSettings:
    """The :class:`MagnetometerSettings` of sensor ``name`` from its ``name_*`` keys.

    Raises:
        ConfigError: naming the key for a value of the wrong type or out of its range.
    """

    def key(suffix: str) -> str:
        return f"{name}_{suffix}"

    def value(suffix: str, default: float) -> object:
        return params.get(key(suffix), default)

    d = _DEFAULTS
    return MagnetometerSettings(
        declination_rad=v.number(
            where, key("magnetic_declination_radians"),
            value("magnetic_declination_radians", d.declination_rad),
            minimum=-math.pi, maximum=math.pi,
        ),
        heading_variance=v.number(
            where, key("heading_variance"), value("heading_variance", d.heading_variance),
            minimum=0.0, maximum=MAX_COVARIANCE_MAGNITUDE,
        ),
        norm_tolerance=v.number(
            where, key("norm_tolerance"), value("norm_tolerance", d.norm_tolerance),
            positive=True, maximum=10.0,
        ),
        dip_tolerance_rad=v.number(
            where, key("dip_tolerance"), value("dip_tolerance", d.dip_tolerance_rad),
            positive=True, maximum=math.pi,
        ),
        reference_time_constant_s=v.number(
            where, key("reference_time_constant"),
            value("reference_time_constant", d.reference_time_constant_s),
            positive=True, maximum=MAX_DURATION,
        ),
        disturbance_timeout_s=v.number(
            where, key("disturbance_timeout"),
            value("disturbance_timeout", d.disturbance_timeout_s),
            positive=True, allow_inf=True,
        ),
    )  # fmt: skip
