"""Loading a :class:`FilterConfig` from the peer's parameter files, unchanged.

Three forms are read, chosen by extension (``.launch``/``.test``/``.xml`` are XML, ``.yaml``/
``.yml`` YAML) or, for other names, by content:

1. ROS 2 parameter YAML: ``node: {ros__parameters: {...}}``, also under namespaces
   (``ns: {node: {ros__parameters: ...}}``) and with wildcard names such as ``/**``, whose
   parameters apply to every node;
2. ROS 1 rosparam YAML: flat (all keys belong to one node), or one top-level key per node;
3. ROS 1 launch XML (see :mod:`roboloc.config._xml`).

When a file configures several nodes, the state-estimation node is picked: a launch file's
robot_localization ekf/ukf node, or a YAML node whose parameters look like a filter's (a sensor
topic such as ``odom0``, or ``frequency``/``world_frame``/covariances) and not like
navsat_transform_node's or the peer's test checker.  Several candidates need ``node=``.
"""

from __future__ import annotations

import fnmatch
import os
import re
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import cast

from roboloc.errors import ConfigError

from ._parse import parse_filter_params
from ._xml import LaunchNode, read_launch_file
from ._yaml import load_yaml_text, read_text
from .schema import FilterConfig

__all__ = ["load_filter_config"]

_XML_SUFFIXES = frozenset({".launch", ".test", ".xml"})
_YAML_SUFFIXES = frozenset({".yaml", ".yml"})
_SENSOR_TOPIC = re.compile(r"^(odom|imu|pose|twist|range|landmark|wheels)\d+$")
_FILTER_MARKERS = frozenset(
    {
        "frequency",
        "world_frame",
        "process_noise_covariance",
        "initial_estimate_covariance",
        "sensor_timeout",
        "two_d_mode",
    }
)
_NAVSAT_ONLY = frozenset(
    {
        "datum",
        "magnetic_declination_radians",
        "zero_altitude",
        "use_odometry_yaw",
        "yaw_offset",
        "wait_for_datum",
        "broadcast_utm_transform",
        "broadcast_cartesian_transform",
        "publish_filtered_gps",
        "use_local_cartesian",
        "delay",
    }
)
_CHECKER_ONLY = frozenset({"final_x", "final_y", "final_z", "tolerance", "output_location"})
_ROS2_KEY = "ros__parameters"

_Nodes = list[tuple[str, dict[str, object]]]


def load_filter_config(path: str | os.PathLike[str], *, node: str | None = None) -> FilterConfig:
    """Load the configuration of the state-estimation node in a peer parameter file.

    Args:
        path: a ROS 2 parameter YAML, a ROS 1 rosparam YAML or a roslaunch XML file.
        node: the node to read when the file holds several filter nodes (``"ekf_se_map"``);
            a namespaced name may be given in full (``"robot/ekf"``) or by its last part.

    Raises:
        ConfigError: one line naming the file for a missing or unreadable file, a syntax
            error (with its line), no or several filter nodes, an unknown ``node``, or any
            invalid parameter.
    """
    source = str(path)
    suffix = Path(path).suffix.lower()
    if suffix in _XML_SUFFIXES:
        return _from_launch(path, node)
    text = read_text(path)
    if suffix not in _YAML_SUFFIXES and text.lstrip().startswith("<"):
        return _from_launch(path, node)
    data = load_yaml_text(text, source=source)
    if data is None:
        raise ConfigError(f"{source} is empty; it holds no parameters.")
    if not isinstance(data, dict):
        raise ConfigError(
            f"{source} must hold a mapping of parameter (or node) names. Got {type(data).__name__}."
        )
    if _has_ros2_sections(data):
        return _pick_yaml(source, _ros2_nodes(source, data), node)
    if data and all(isinstance(value, dict) for value in data.values()):
        return _pick_yaml(source, _ros1_nodes(data, ""), node)
    if node is not None:
        raise ConfigError(
            f"{source} holds the parameters of a single node without node names; "
            f"node={node!r} cannot be chosen in it. Leave node (--node) out."
        )
    params = cast(dict[str, object], data)
    if not _looks_like_filter(params) and params.keys() & _NAVSAT_ONLY:
        raise ConfigError(
            f"{source} holds navsat_transform_node parameters, not a state-estimation node's."
        )
    return parse_filter_params(params, source=source)


def _looks_like_filter(params: Mapping[str, object]) -> bool:
    keys = params.keys()
    if keys & _NAVSAT_ONLY or keys & _CHECKER_ONLY:
        return False
    return bool(keys & _FILTER_MARKERS) or any(_SENSOR_TOPIC.match(str(k)) for k in keys)


def _has_ros2_sections(data: Mapping[object, object]) -> bool:
    for value in data.values():
        if isinstance(value, dict) and (_ROS2_KEY in value or _has_ros2_sections(value)):
            return True
    return False


def _flatten_ros2(prefix: str, value: object, out: dict[str, object]) -> None:
    if isinstance(value, dict):
        for key, item in value.items():
            _flatten_ros2(f"{prefix}.{key}" if prefix else str(key), item, out)
    else:
        out[prefix] = value


def _ros2_nodes(source: str, data: Mapping[object, object]) -> _Nodes:
    """The nodes of a ROS 2 parameter file, with wildcard sections merged into each."""
    found: _Nodes = []

    def walk(section: Mapping[object, object], prefix: str) -> None:
        for key, value in section.items():
            if key == _ROS2_KEY:
                continue
            name = "/".join(part for part in (prefix, str(key).strip("/")) if part) or "/"
            if not isinstance(value, dict):
                raise ConfigError(
                    f"{source} is a ROS 2 parameter file, so '{name}' must be a node or "
                    f"namespace holding {_ROS2_KEY}. Got {type(value).__name__}."
                )
            if _ROS2_KEY in value:
                params = value[_ROS2_KEY]
                if params is None:
                    params = {}
                if not isinstance(params, dict):
                    raise ConfigError(
                        f"{source}: the {_ROS2_KEY} of '{name}' must be a mapping. "
                        f"Got {type(params).__name__}."
                    )
                flat: dict[str, object] = {}
                _flatten_ros2("", params, flat)
                found.append((name, flat))
            walk(value, name)

    walk(data, "")
    wildcards = [(name, params) for name, params in found if "*" in name]
    concrete = [(name, params) for name, params in found if "*" not in name]
    if not concrete:
        return wildcards
    merged: _Nodes = []
    for name, params in concrete:
        combined: dict[str, object] = {}
        for pattern, shared in wildcards:
            if fnmatch.fnmatchcase("/" + name, "/" + pattern.strip("/").replace("**", "*")):
                combined.update(shared)
        combined.update(params)
        merged.append((name, combined))
    return merged


def _ros1_nodes(data: Mapping[object, object], prefix: str) -> _Nodes:
    """Top-level keys are nodes; a key whose values are all mappings is a namespace."""
    found: _Nodes = []
    for key, value in data.items():
        name = f"{prefix}/{key}" if prefix else str(key)
        params = cast(dict[str, object], value)
        if params and all(isinstance(item, dict) for item in params.values()):
            found.extend(_ros1_nodes(cast(Mapping[object, object], params), name))
        else:
            found.append((name, params))
    return found


def _matches(name: str, wanted: str) -> bool:
    wanted = wanted.strip("/")
    return name == wanted or name.rsplit("/", 1)[-1] == wanted


def _choose(
    source: str,
    names: Sequence[str],
    candidates: Sequence[str],
    node: str | None,
    *,
    kind: str = "state-estimation",
    kind_detail: str = "state-estimation (ekf/ukf)",
) -> str:
    """The node to read: ``node`` if given, else the only candidate (``kind`` names them)."""
    listed = ", ".join(names) or "none"
    if node is not None:
        chosen = [name for name in names if _matches(name, node)]
        if not chosen:
            raise ConfigError(f"{source} has no {kind} node {node!r} (nodes: {listed}).")
        if len(chosen) > 1:
            raise ConfigError(
                f"{source} has several nodes called {node!r} ({', '.join(chosen)}); "
                "give the full name."
            )
        return chosen[0]
    if not candidates:
        raise ConfigError(f"{source} holds no {kind_detail} node (nodes: {listed}).")
    if len(candidates) > 1:
        raise ConfigError(
            f"{source} holds several {kind} nodes ({', '.join(candidates)}); "
            "pass node= (--node) to choose one."
        )
    return candidates[0]


def _pick_yaml(source: str, nodes: _Nodes, node: str | None) -> FilterConfig:
    names = [name for name, _ in nodes]
    candidates = [name for name, params in nodes if _looks_like_filter(params)]
    chosen = _choose(source, names, candidates, node)
    params = dict(nodes)[chosen]
    return parse_filter_params(params, source=source, node_name=chosen)


def _from_launch(path: str | os.PathLike[str], node: str | None) -> FilterConfig:
    source = str(path)
    contents = read_launch_file(path)
    names = [launch_node.name for launch_node in contents.nodes]
    filters = [n.name for n in contents.nodes if n.filter_type is not None]
    chosen_name = _choose(source, names, filters, node)
    chosen: LaunchNode = next(n for n in contents.nodes if n.name == chosen_name)
    if chosen.filter_type is None:
        raise ConfigError(
            f"{source}: the node {chosen.name!r} is {chosen.pkg}/{chosen.type}, not a "
            "robot_localization ekf/ukf node."
        )
    return parse_filter_params(
        contents.params(chosen),
        source=source,
        node_name=chosen.name,
        filter_type=chosen.filter_type,
        static_transforms=contents.static_transforms,
    )
