"""The navsat node's parameters: from its private namespace or a file, strictly checked.

Both paths end in :func:`roboloc.config.parse_navsat_params`, the offline chain's validation, so
a misspelled key stops the node with the same message a file gives offline.  The one live-only
difference: ``wait_for_datum: true`` without a ``datum`` is accepted here, because a live node can
wait for its ``datum`` service (offline there is nothing to wait for, and the parser refuses it).
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Mapping
from pathlib import Path

from roboloc.config import NavSatConfig, parse_navsat_params
from roboloc.config._xml import read_launch_file
from roboloc.config._yaml import load_yaml_text, read_text
from roboloc.config.navsat import (
    STATIC_TRANSFORMS_NODE,
    _static_node,
    _yaml_nodes,
    looks_like_navsat,
)
from roboloc.config.schema import StaticTransformSpec
from roboloc.errors import ConfigError

from ._params import flatten_params

__all__ = ["load_navsat_file", "navsat_config_from_params", "parse_live_navsat_params"]

_NAVSAT_NODE_TYPES = frozenset({"navsat_transform_node", "navsat_transform"})
_XML_SUFFIXES = frozenset({".launch", ".test", ".xml"})


def parse_live_navsat_params(
    params: Mapping[str, object], *, source: str, node_name: str
) -> NavSatConfig:
    """:func:`~roboloc.config.parse_navsat_params`, also accepting ``wait_for_datum`` without a
    ``datum`` (the node then waits for its ``datum`` service).

    Raises:
        ConfigError: naming the parameter, the node and where it came from.
    """
    waits = params.get("wait_for_datum") is True and "datum" not in params
    if not waits:
        return parse_navsat_params(params, source=source, node_name=node_name)
    if params.get("use_gps_course") is True:
        raise ConfigError(
            f"The 'use_gps_course' and 'wait_for_datum' parameters of {node_name} in {source} are "
            "both true; the heading can come from only one of them."
        )
    rest = {key: value for key, value in params.items() if key != "wait_for_datum"}
    config = parse_navsat_params(rest, source=source, node_name=node_name)
    return dataclasses.replace(config, wait_for_datum=True)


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


def _pick(source: str, names: list[str], node: str | None) -> int:
    if node is not None:
        for index, name in enumerate(names):
            if name == node or name.rsplit("/", 1)[-1] == node:
                return index
        listed = ", ".join(names) or "none"
        raise ConfigError(
            f"{source} has no navsat_transform node {node!r} (navsat nodes: {listed})."
        )
    if not names:
        raise ConfigError(f"{source} holds no navsat_transform node.")
    if len(names) > 1:
        raise ConfigError(
            f"{source} holds several navsat_transform nodes ({', '.join(names)}); pick one with "
            "--node."
        )
    return 0


def load_navsat_file(
    path: str | os.PathLike[str], *, node: str | None = None
) -> tuple[NavSatConfig, tuple[StaticTransformSpec, ...]]:
    """The navsat node of a parameter file, and the static transforms given next to it.

    Accepts a file with only the navsat parameters (ROS 1 or ROS 2 YAML), a multi-node file such
    as the peer's ``dual_ekf_navsat_example.yaml`` (its ``static_transforms`` pseudo-node is read
    too), or launch XML (its navsat_transform_node and static_transform_publisher nodes).

    Raises:
        ConfigError: unreadable file, no (or, without ``node``, several) navsat nodes, or an
            invalid parameter.
    """
    source = str(path)
    suffix = Path(path).suffix.lower()
    text = None if suffix in _XML_SUFFIXES else read_text(path)
    if text is None or (suffix not in (".yaml", ".yml") and text.lstrip().startswith("<")):
        contents = read_launch_file(path)
        candidates = [
            n
            for n in contents.nodes
            if n.pkg == "robot_localization" and n.type in _NAVSAT_NODE_TYPES
        ]
        index = _pick(source, [n.name for n in candidates], node)
        chosen = candidates[index]
        config = parse_live_navsat_params(
            contents.params(chosen), source=source, node_name=chosen.name
        )
        return config, tuple(contents.static_transforms)
    data = load_yaml_text(text, source=source)
    if data is None:
        raise ConfigError(f"{source} is empty; it holds no parameters.")
    nodes = _yaml_nodes(source, data)
    statics: list[StaticTransformSpec] = []
    navsats: list[tuple[str, dict[str, object]]] = []
    for name, params in nodes:
        if name.rsplit("/", 1)[-1] == STATIC_TRANSFORMS_NODE:
            statics.extend(_static_node(source, name, params))
        elif name == "" or looks_like_navsat(name, params):
            navsats.append((name, params))
    index = _pick(source, [name for name, _ in navsats], node)
    name, params = navsats[index]
    return parse_live_navsat_params(params, source=source, node_name=name), tuple(statics)
