"""navsat_transform_node's parameters, checked as strictly as a filter's, and multi-node files.

:func:`parse_navsat_params` validates the flat parameters of one navsat_transform node into a
:class:`NavSatConfig`; :func:`load_chain_config` reads a parameter file holding several nodes
(the peer's ``dual_ekf_navsat_example.yaml``: two filters and a navsat transform) into a
:class:`ChainConfig`; :func:`load_navsat_file` reads the navsat node of a file for the live
node, where :func:`parse_live_navsat_params` also accepts ``wait_for_datum`` without a
``datum`` (a live node can wait for its ``datum`` service; offline there is nothing to wait
for, and :func:`parse_navsat_params` refuses it).  docs/gps.md lists every parameter.

roboloc adds a few keys the peer does not have (the peer gets its topics by remapping, and has no
course-over-ground heading or jump check): ``gps_topic``, ``imu_topic``, ``gps_odometry_topic``,
``filtered_gps_topic``, ``use_gps_course``, ``gps_course_min_distance``,
``gps_jump_rejection_radius`` and ``utm_zone``.  A multi-node file may also hold a node called
``static_transforms`` whose values are static_transform_publisher argument strings (what a launch
file would start as static_transform_publisher nodes).
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import os
import re
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import cast

from roboloc.errors import ConfigError, FrameError
from roboloc.frames import parse_static_transform_args

from . import _values as v
from ._limits import MAX_DURATION, MAX_FREQUENCY, MAX_STATE_MAGNITUDE, MIN_FREQUENCY
from ._parse import parse_filter_params
from ._values import Where
from ._xml import read_launch_file
from ._yaml import load_yaml_text, read_text
from .loaders import _choose, _has_ros2_sections, _looks_like_filter, _ros1_nodes, _ros2_nodes
from .schema import LIVE_ONLY_KEYS, FilterConfig, StaticTransformSpec

__all__ = [
    "NAVSAT_KEYS",
    "ROBOLOC_NAVSAT_KEYS",
    "STATIC_TRANSFORMS_NODE",
    "ChainConfig",
    "Datum",
    "NavSatConfig",
    "is_chain_file",
    "load_chain_config",
    "load_navsat_file",
    "looks_like_navsat",
    "parse_live_navsat_params",
    "parse_navsat_params",
]

NAVSAT_KEYS: frozenset[str] = frozenset(
    {
        "frequency",
        "delay",
        "magnetic_declination_radians",
        "yaw_offset",
        "zero_altitude",
        "publish_filtered_gps",
        "use_odometry_yaw",
        "wait_for_datum",
        "datum",
        "use_local_cartesian",
        "broadcast_cartesian_transform",
        "broadcast_cartesian_transform_as_parent_frame",
        "broadcast_utm_transform",
        "broadcast_utm_transform_as_parent_frame",
        "transform_timeout",
        "earth_frame_id",
        "broadcast_earth_transform",
    }
)
"""The peer's navsat_transform_node parameters (``broadcast_utm_*`` are the ROS 1 names)."""

ROBOLOC_NAVSAT_KEYS: frozenset[str] = frozenset(
    {
        "gps_topic",
        "imu_topic",
        "gps_odometry_topic",
        "filtered_gps_topic",
        "use_gps_course",
        "gps_course_min_distance",
        "gps_jump_rejection_radius",
        "utm_zone",
    }
)
"""roboloc's additions (topics instead of remapping, course heading, jump check, forced zone)."""

STATIC_TRANSFORMS_NODE = "static_transforms"
"""Name of the pseudo-node of a multi-node YAML file that lists static transforms."""

_MARKERS = frozenset(
    {
        "magnetic_declination_radians",
        "yaw_offset",
        "zero_altitude",
        "use_odometry_yaw",
        "wait_for_datum",
        "datum",
        "broadcast_utm_transform",
        "broadcast_cartesian_transform",
        "publish_filtered_gps",
        "use_local_cartesian",
        "use_gps_course",
        "gps_topic",
    }
)
_ZONE = re.compile(r"^(\d{1,2})([C-HJ-NP-Xc-hj-np-x])$")
_NAVSAT_NODE_TYPES = frozenset({"navsat_transform_node", "navsat_transform"})


@dataclass(frozen=True)
class Datum:
    """A configured datum: where the robot stood (at the world origin) and its ENU heading."""

    lat_deg: float
    lon_deg: float
    yaw_rad: float


@dataclass(frozen=True, kw_only=True, eq=False)
class NavSatConfig:
    """Everything a navsat transform is configured with, validated (see docs/gps.md)."""

    node_name: str = ""
    source: str = "<params>"
    frequency: float = 10.0
    delay: float = 0.0
    magnetic_declination_radians: float = 0.0
    yaw_offset: float = 0.0
    zero_altitude: bool = False
    publish_filtered_gps: bool = False
    use_odometry_yaw: bool = False
    wait_for_datum: bool = False
    datum: Datum | None = None
    use_local_cartesian: bool = False
    broadcast_cartesian_transform: bool = False
    broadcast_cartesian_transform_as_parent_frame: bool = False
    transform_timeout: float = 0.0
    earth_frame_id: str = "earth"
    broadcast_earth_transform: bool = False
    gps_topic: str = "gps/fix"
    imu_topic: str = "imu/data"
    gps_odometry_topic: str = "odometry/gps"
    filtered_gps_topic: str = "gps/filtered"
    use_gps_course: bool = False
    gps_course_min_distance: float = 10.0
    gps_jump_rejection_radius: float = math.inf
    utm_zone: tuple[int, bool] | None = None
    live_only: Mapping[str, object] = field(default_factory=lambda: MappingProxyType({}))
    inactive: Mapping[str, object] = field(default_factory=lambda: MappingProxyType({}))

    @property
    def heading_source(self) -> str:
        """Where the heading of the world frame comes from: datum, odometry, gps_course or imu."""
        if self.wait_for_datum:
            return "datum"
        if self.use_odometry_yaw:
            return "odometry"
        if self.use_gps_course:
            return "gps_course"
        return "imu"


def looks_like_navsat(name: str, params: Mapping[str, object]) -> bool:
    """Whether a node's parameters are a navsat transform's (by its keys or its name)."""
    return bool(params.keys() & _MARKERS) or "navsat" in name.rsplit("/", 1)[-1].lower()


def _check_keys(where: Where, params: Mapping[str, object]) -> None:
    known = NAVSAT_KEYS | ROBOLOC_NAVSAT_KEYS | LIVE_ONLY_KEYS
    for key in params:
        if not isinstance(key, str):
            raise where.error(f"Parameter names must be strings. Got {v.describe(key)}.")
        if key in known or key.startswith("qos_overrides."):
            continue
        matches = difflib.get_close_matches(key, sorted(known), n=1, cutoff=0.6)
        hint = f" Did you mean '{matches[0]}'?" if matches else ""
        raise ConfigError(
            f"Unknown navsat_transform parameter '{key}' in {where}.{hint} "
            "See docs/gps.md for the parameters roboloc accepts."
        )


def _datum(where: Where, value: object) -> Datum:
    expected = (
        "a list [latitude_deg, longitude_deg, yaw_rad] "
        "(ROS 1 also allows [lat, lon, yaw, world_frame, base_link_frame])"
    )
    if not isinstance(value, (list, tuple)) or len(value) not in (3, 5):
        shown = f"{len(value)} values" if isinstance(value, (list, tuple)) else v.describe(value)
        raise where.error(f"The 'datum' parameter must be {expected}. Got {shown}.")
    numbers = v.number_vector(
        where, "datum", list(value[:3]), (3,), expected, magnitude=MAX_STATE_MAGNITUDE
    )
    lat, lon, yaw = (float(x) for x in numbers)
    if not -90.0 <= lat <= 90.0:
        raise where.error(f"The 'datum' latitude must be in [-90, 90] degrees. Got {lat:g}.")
    if not -180.0 <= lon <= 360.0:
        raise where.error(f"The 'datum' longitude must be in [-180, 360] degrees. Got {lon:g}.")
    for index in (3, 4):
        if len(value) == 5:
            v.text(where, f"datum[{index}]", value[index], what="a frame id")
    return Datum(lat, lon, yaw)


def _utm_zone(where: Where, value: object) -> tuple[int, bool]:
    text = v.text(where, "utm_zone", value, what="a UTM zone with its band letter, e.g. '19T'")
    match = _ZONE.match(text)
    zone = int(match.group(1)) if match else 0
    if match is None or not 1 <= zone <= 60:
        raise where.error(
            "The 'utm_zone' parameter must be a zone number 1-60 and a latitude band letter "
            f"C-X (not I or O), e.g. '19T' or '59G'. Got {text!r}."
        )
    return zone, match.group(2).upper() >= "N"


def _topic(where: Where, params: Mapping[str, object], key: str, default: str) -> str:
    return v.text(where, key, params.get(key, default), what="a topic name (a string)")


def parse_navsat_params(
    params: Mapping[str, object], *, source: str = "<params>", node_name: str = ""
) -> NavSatConfig:
    """Validate the parameters of one navsat_transform node.

    Raises:
        ConfigError: naming the parameter, where it came from and what is wrong with it.
    """
    where = Where(source, node_name)
    if not isinstance(params, Mapping):
        raise where.error(
            f"The parameters must be a mapping of names to values. Got {v.describe(params)}."
        )
    _check_keys(where, params)
    p = params

    def flag(key: str, default: bool = False) -> bool:
        return v.flag(where, key, p.get(key, default))

    def real(key: str, default: float, **limits: float | bool) -> float:
        return v.number(where, key, p.get(key, default), **limits)  # type: ignore[arg-type]

    def either(new: str, old: str) -> bool:
        if new in p and old in p and flag(new) != flag(old):
            raise where.error(
                f"The '{new}' and '{old}' parameters (the same setting, by its ROS 2 and ROS 1 "
                f"names) disagree: {flag(new)} and {flag(old)}."
            )
        return flag(new) if new in p else flag(old)

    inactive: dict[str, object] = {}
    wait_for_datum = flag("wait_for_datum")
    datum = _datum(where, p["datum"]) if "datum" in p else None
    if wait_for_datum and datum is None:
        raise where.error(
            "The 'wait_for_datum' parameter is true but no 'datum' is given; offline there is "
            "no SetDatum service to wait for. Give 'datum: [lat_deg, lon_deg, yaw_rad]'."
        )
    if datum is not None and not wait_for_datum:
        inactive["datum"] = datum  # the peer reads the datum only with wait_for_datum
        datum = None
    use_odometry_yaw = flag("use_odometry_yaw")
    use_gps_course = flag("use_gps_course")
    if use_gps_course and (use_odometry_yaw or wait_for_datum):
        other = "use_odometry_yaw" if use_odometry_yaw else "wait_for_datum"
        raise where.error(
            f"The 'use_gps_course' and '{other}' parameters are both true; the heading can come "
            "from only one of them."
        )
    live_only = {
        key: value
        for key, value in p.items()
        if key in LIVE_ONLY_KEYS or key.startswith("qos_overrides.")
    }
    earth_frame_id = v.text(where, "earth_frame_id", p.get("earth_frame_id", "earth"))
    return NavSatConfig(
        node_name=node_name,
        source=source,
        frequency=real(
            "frequency", 10.0, positive=True, minimum=MIN_FREQUENCY, maximum=MAX_FREQUENCY
        ),
        delay=real("delay", 0.0, minimum=0.0, maximum=MAX_DURATION),
        magnetic_declination_radians=real(
            "magnetic_declination_radians",
            0.0,
            minimum=-MAX_STATE_MAGNITUDE,
            maximum=MAX_STATE_MAGNITUDE,
        ),
        yaw_offset=real(
            "yaw_offset", 0.0, minimum=-MAX_STATE_MAGNITUDE, maximum=MAX_STATE_MAGNITUDE
        ),
        zero_altitude=flag("zero_altitude"),
        publish_filtered_gps=flag("publish_filtered_gps"),
        use_odometry_yaw=use_odometry_yaw,
        wait_for_datum=wait_for_datum,
        datum=datum,
        use_local_cartesian=flag("use_local_cartesian"),
        broadcast_cartesian_transform=either(
            "broadcast_cartesian_transform", "broadcast_utm_transform"
        ),
        broadcast_cartesian_transform_as_parent_frame=either(
            "broadcast_cartesian_transform_as_parent_frame",
            "broadcast_utm_transform_as_parent_frame",
        ),
        transform_timeout=real("transform_timeout", 0.0, minimum=0.0, maximum=MAX_DURATION),
        earth_frame_id=earth_frame_id,
        broadcast_earth_transform=flag("broadcast_earth_transform"),
        gps_topic=_topic(where, p, "gps_topic", "gps/fix"),
        imu_topic=_topic(where, p, "imu_topic", "imu/data"),
        gps_odometry_topic=_topic(where, p, "gps_odometry_topic", "odometry/gps"),
        filtered_gps_topic=_topic(where, p, "filtered_gps_topic", "gps/filtered"),
        use_gps_course=use_gps_course,
        gps_course_min_distance=real(
            "gps_course_min_distance", 10.0, positive=True, maximum=MAX_STATE_MAGNITUDE
        ),
        gps_jump_rejection_radius=real(
            "gps_jump_rejection_radius", math.inf, positive=True, allow_inf=True
        ),
        utm_zone=_utm_zone(where, p["utm_zone"]) if "utm_zone" in p else None,
        live_only=MappingProxyType(live_only),
        inactive=MappingProxyType(inactive),
    )


# -- files with several nodes -------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class ChainConfig:
    """The nodes of one parameter file that run together: filters, a navsat transform, and the
    static transforms given next to them."""

    source: str
    filters: tuple[FilterConfig, ...]
    navsat: NavSatConfig | None = None
    static_transforms: tuple[StaticTransformSpec, ...] = ()
    ignored_nodes: tuple[str, ...] = ()

    def filter(self, name: str) -> FilterConfig:
        """The filter node called ``name`` (its full name or last part)."""
        for config in self.filters:
            if config.node_name == name or config.node_name.rsplit("/", 1)[-1] == name:
                return config
        listed = ", ".join(c.node_name for c in self.filters) or "none"
        raise ConfigError(f"{self.source} has no filter node {name!r} (filters: {listed}).")


def _static_node(source: str, name: str, params: Mapping[str, object]) -> list[StaticTransformSpec]:
    where = Where(source, name)
    specs: list[StaticTransformSpec] = []
    for key, value in params.items():
        text = v.text(
            where, str(key), value, what="static_transform_publisher arguments (a string)"
        )
        try:
            parent, child, transform = parse_static_transform_args(text)
        except FrameError as err:
            raise where.error(f"The static transform '{key}': {err}") from err
        specs.append(StaticTransformSpec(parent, child, transform))
    return specs


def _chain_from_nodes(source: str, nodes: list[tuple[str, dict[str, object]]]) -> ChainConfig:
    filters: list[FilterConfig] = []
    navsats: list[NavSatConfig] = []
    statics: list[StaticTransformSpec] = []
    ignored: list[str] = []
    for name, params in nodes:
        if name.rsplit("/", 1)[-1] == STATIC_TRANSFORMS_NODE:
            statics.extend(_static_node(source, name, params))
        elif looks_like_navsat(name, params):
            navsats.append(parse_navsat_params(params, source=source, node_name=name))
        elif _looks_like_filter(params):
            filters.append(parse_filter_params(params, source=source, node_name=name))
        else:
            ignored.append(name)
    return _checked(source, filters, navsats, statics, ignored)


def _checked(
    source: str,
    filters: list[FilterConfig],
    navsats: list[NavSatConfig],
    statics: list[StaticTransformSpec],
    ignored: list[str],
) -> ChainConfig:
    if len(navsats) > 1:
        names = ", ".join(n.node_name for n in navsats)
        raise ConfigError(
            f"{source} holds several navsat_transform nodes ({names}); roboloc runs one."
        )
    if not filters:
        raise ConfigError(f"{source} holds no state-estimation (ekf/ukf) node.")
    return ChainConfig(
        source=source,
        filters=tuple(filters),
        navsat=navsats[0] if navsats else None,
        static_transforms=tuple(statics),
        ignored_nodes=tuple(ignored),
    )


def _yaml_nodes(source: str, data: object) -> list[tuple[str, dict[str, object]]]:
    if not isinstance(data, dict):
        raise ConfigError(f"{source} must hold a mapping of node names to their parameters.")
    if _has_ros2_sections(data):
        return _ros2_nodes(source, data)
    if data and all(isinstance(value, dict) for value in data.values()):
        return _ros1_nodes(data, "")
    return [("", cast(dict[str, object], data))]


def load_chain_config(path: str | os.PathLike[str]) -> ChainConfig:
    """Read every filter and navsat_transform node of a parameter file.

    Accepts what :func:`~roboloc.config.load_filter_config` accepts: ROS 2 parameter YAML, ROS 1
    rosparam YAML (one top-level key per node) and launch XML (its navsat_transform_node,
    ekf/ukf nodes and static_transform_publisher nodes).  Nodes that are neither (the peer's test
    checkers) are listed in :attr:`ChainConfig.ignored_nodes`.

    Raises:
        ConfigError: for an unreadable file, no filter node, several navsat nodes, or any
            invalid parameter (naming the node).
    """
    source = str(path)
    suffix = Path(path).suffix.lower()
    text = None if suffix in (".launch", ".test", ".xml") else read_text(path)
    if text is None or (suffix not in (".yaml", ".yml") and text.lstrip().startswith("<")):
        contents = read_launch_file(path)
        filters: list[FilterConfig] = []
        navsats: list[NavSatConfig] = []
        ignored: list[str] = []
        for node in contents.nodes:
            if node.filter_type is not None:
                filters.append(
                    parse_filter_params(
                        contents.params(node),
                        source=source,
                        node_name=node.name,
                        filter_type=node.filter_type,
                        static_transforms=contents.static_transforms,
                    )
                )
            elif node.pkg == "robot_localization" and node.type in _NAVSAT_NODE_TYPES:
                navsats.append(
                    parse_navsat_params(contents.params(node), source=source, node_name=node.name)
                )
            else:
                ignored.append(node.name)
        return _checked(source, filters, navsats, list(contents.static_transforms), ignored)
    data = load_yaml_text(text, source=source)
    if data is None:
        raise ConfigError(f"{source} is empty; it holds no parameters.")
    return _chain_from_nodes(source, _yaml_nodes(source, data))


def is_chain_file(path: str | os.PathLike[str]) -> bool:
    """Whether a parameter file holds a navsat_transform node next to filter nodes.

    Never raises: a file that cannot be read or parsed is "not a chain", so that the
    single-filter loader reports its problem in its own words.
    """
    try:
        suffix = Path(path).suffix.lower()
        text = read_text(path)
        if suffix in (".launch", ".test", ".xml") or (
            suffix not in (".yaml", ".yml") and text.lstrip().startswith("<")
        ):
            contents = read_launch_file(path)
            has_navsat = any(
                n.pkg == "robot_localization" and n.type in _NAVSAT_NODE_TYPES
                for n in contents.nodes
            )
            return has_navsat and any(n.filter_type is not None for n in contents.nodes)
        data = load_yaml_text(text, source=str(path))
        nodes = _yaml_nodes(str(path), data)
    except ConfigError:
        return False
    has_navsat = any(looks_like_navsat(name, params) for name, params in nodes)
    has_filter = any(
        _looks_like_filter(params) and not looks_like_navsat(name, params) for name, params in nodes
    )
    return has_navsat and has_filter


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


def _pick(source: str, names: list[str], node: str | None) -> int:
    kind = "navsat_transform"
    return names.index(_choose(source, names, names, node, kind=kind, kind_detail=kind))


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
