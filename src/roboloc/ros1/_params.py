"""The node's parameters from the ROS parameter server, checked as strictly as a file's.

``rospy.get_param("~")`` returns the private namespace as nested dictionaries (a parameter
``~a/b`` comes as ``{"a": {"b": ...}}``).  :func:`flatten_params` joins nested names with ``.``
(the ROS 2 spelling the schema uses, e.g. ``diagnostic_updater.period``) and
:func:`config_from_params` hands the result to :func:`roboloc.config.parse_filter_params`, so a
misspelled parameter stops the node with the same message a file would give.

roslaunch loads ``<rosparam>`` text with PyYAML (YAML 1.1), which leaves ``1e-9`` (an exponent
without a decimal point) a string; the peer's templates write covariances that way and the peer
reads each matrix entry through a string stream.  Such strings, alone or in a list, are read as
floats here (:func:`roboloc.config.exponent_floats`), as roboloc's own file reader reads them.
"""

from __future__ import annotations

from collections.abc import Mapping

from roboloc.config import FilterConfig, exponent_floats, parse_filter_params
from roboloc.errors import ConfigError

__all__ = ["config_from_params", "flatten_params"]


def flatten_params(params: Mapping[str, object], *, prefix: str = "") -> dict[str, object]:
    """Nested parameter dictionaries as one flat dictionary with ``.``-joined names."""
    flat: dict[str, object] = {}
    for key, value in params.items():
        if not isinstance(key, str):
            raise ConfigError(f"Parameter names must be strings. Got {key!r}.")
        name = f"{prefix}.{key}" if prefix else key
        if isinstance(value, Mapping):
            if not value:
                # an empty namespace holds no parameter; it still must not hide a typo
                flat[name] = value
            flat.update(flatten_params(value, prefix=name))
        else:
            flat[name] = exponent_floats(value)
    return flat


def config_from_params(params: object, *, node_name: str) -> FilterConfig:
    """The validated configuration of the node ``node_name`` from its private parameters.

    Raises:
        ConfigError: naming the parameter and the node when a parameter is unknown or invalid,
            or when the node has no parameters at all.
    """
    source = "the ROS parameter server"
    if not isinstance(params, Mapping):
        raise ConfigError(
            f"The private namespace of {node_name} must hold parameters; got {params!r}."
        )
    if not params:
        raise ConfigError(
            f"{node_name} has no private parameters on the parameter server; load the "
            "filter's parameters under its name (e.g. with a launch file) or pass a CONFIG file."
        )
    return parse_filter_params(flatten_params(params), source=source, node_name=node_name)
