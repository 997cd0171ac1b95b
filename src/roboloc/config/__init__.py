"""Configuration: the peer robot_localization's parameter files, read unchanged, checked strictly.

:func:`load_filter_config` reads a ROS 2 parameter YAML, a ROS 1 rosparam YAML or a roslaunch
XML file and returns the validated :class:`FilterConfig` of its ekf/ukf node;
:func:`parse_filter_params` does the same for a mapping already in memory.  Every parameter is
described in docs/config.md.
"""

from __future__ import annotations

from ._parse import parse_filter_params
from ._yaml import exponent_floats
from .loaders import load_filter_config
from .navsat import (
    ChainConfig,
    Datum,
    NavSatConfig,
    load_chain_config,
    load_navsat_file,
    parse_live_navsat_params,
    parse_navsat_params,
)
from .schema import (
    GRAVITY_TIME_CONSTANT_S,
    LIVE_ONLY_KEYS,
    FilterConfig,
    FilterType,
    GravitySettings,
    MagnetometerSettings,
    SensorConfig,
    SensorKind,
    StaticTransformSpec,
)

__all__ = [
    "GRAVITY_TIME_CONSTANT_S",
    "LIVE_ONLY_KEYS",
    "ChainConfig",
    "Datum",
    "FilterConfig",
    "FilterType",
    "GravitySettings",
    "MagnetometerSettings",
    "NavSatConfig",
    "SensorConfig",
    "SensorKind",
    "StaticTransformSpec",
    "exponent_floats",
    "load_chain_config",
    "load_filter_config",
    "load_navsat_file",
    "parse_filter_params",
    "parse_live_navsat_params",
    "parse_navsat_params",
]
