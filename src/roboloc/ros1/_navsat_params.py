"""The navsat node's parameters from its private namespace, strictly checked.

They go through :func:`roboloc.config.parse_live_navsat_params`, the offline chain's validation
(:func:`roboloc.config.load_navsat_file` reads a file the same way), so a misspelled key stops
the node with the same message a file gives offline.
"""

from __future__ import annotations

from collections.abc import Mapping

from roboloc.config import NavSatConfig, parse_live_navsat_params
from roboloc.errors import ConfigError

from ._params import flatten_params

__all__ = ["navsat_config_from_params"]


def navsat_config_from_params(params: object, *, node_name: str) -> NavSatConfig:
    """The validated configuration of the navsat node ``node_name`` from its private namespace.

    Raises:
        ConfigError: a parameter is unknown or invalid (naming it and the node).
    """
    source = "the ROS parameter server"
    if not isinstance(params, Mapping):
        raise ConfigError(
            f"The private namespace of {node_name} must hold parameters; got {params!r}."
        )
    return parse_live_navsat_params(flatten_params(params), source=source, node_name=node_name)
