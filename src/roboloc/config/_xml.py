"""Reading ROS 1 roslaunch XML (``.launch``, ``.test``, ``.xml``) for robot_localization nodes.

What is understood, in document order (a later value of a parameter replaces an earlier one):

* ``<arg name default|value>`` and the substitutions ``$(arg)``, ``$(env)``, ``$(optenv)``,
  ``$(dirname)`` and ``$(anon)``; ``$(find pkg)`` and ``$(eval)`` cannot be resolved without
  ROS and are an error, but only where the value is needed;
* ``if=`` / ``unless=`` on any element, ``<group ns>`` (searched inside);
* ``<node>`` with its ``<param>`` and ``<rosparam>`` children, and ``<param>`` / ``<rosparam>``
  outside nodes (global ones such as ``/use_sim_time`` do not reach a node and are ignored);
* ``static_transform_publisher`` nodes of ``tf`` and ``tf2_ros``.

``<include>`` is an error: roboloc reads one file.  ``<test>``, ``<remap>``, ``<env>``,
``<machine>`` do not affect the filter and are skipped.

The reading is bounded (:mod:`roboloc.config._limits`): the file, and every file it names, must
be a regular file of at most ``MAX_FILE_BYTES``; elements nest at most ``MAX_NESTING_DEPTH``
deep; a substituted attribute grows to at most ``MAX_SUBSTITUTED_LENGTH`` characters; and XML
entity declarations (``<!ENTITY``), which roslaunch files do not use and which can expand a
small file a hundredfold, are refused.
"""

from __future__ import annotations

import os
import re
import xml.etree.ElementTree as ET
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path

from roboloc.errors import ConfigError, FrameError
from roboloc.frames import parse_static_transform_args

from ._limits import MAX_NESTING_DEPTH, MAX_SUBSTITUTED_LENGTH
from ._yaml import load_yaml_text, read_text
from .schema import FilterType, StaticTransformSpec

__all__ = ["FILTER_NODE_TYPES", "LaunchContents", "LaunchNode", "read_launch_file"]

FILTER_NODE_TYPES: Mapping[str, FilterType] = {
    "ekf_localization_node": "ekf",
    "ekf_node": "ekf",
    "ukf_localization_node": "ukf",
    "ukf_node": "ukf",
}
"""Executables of the peer that run a filter, and which filter."""

_STATIC_TF_PACKAGES = frozenset({"tf", "tf2_ros"})
_SUBSTITUTION = re.compile(r"\$\((\w+)((?:\s+[^()\s]+)*)\s*\)")
_ENTITY_DECLARATION = re.compile(r"<!ENTITY\b")


@dataclass(frozen=True)
class LaunchNode:
    """A ``<node>`` of a launch file."""

    name: str  # full name without the leading "/": "ns/ekf_se"
    pkg: str
    type: str

    @property
    def filter_type(self) -> FilterType | None:
        """``"ekf"`` or ``"ukf"`` for the peer's filter nodes, else None."""
        if self.pkg != "robot_localization":
            return None
        return FILTER_NODE_TYPES.get(self.type)


class LaunchContents:
    """The nodes and static transforms of a launch file; parameters are read on request."""

    def __init__(self, reader: _Reader) -> None:
        self._reader = reader
        self.nodes = tuple(
            LaunchNode(full.lstrip("/"), pkg, kind) for full, pkg, kind in reader.nodes
        )
        self.static_transforms = tuple(reader.transforms)

    def params(self, node: LaunchNode) -> dict[str, object]:
        """The parameters that reach ``node``, with substitutions and files resolved only now.

        Raises:
            ConfigError: for a parameter source that cannot be read ($(find), bad YAML, ...).
        """
        return self._reader.params_of("/" + node.name)


@dataclass
class _Pending:
    """Parameters set somewhere in the file, loaded only if they can reach a chosen node."""

    target: str  # the parameter or namespace they are set under: "/ekf/frequency", "/"
    load: Callable[[], dict[str, object]]


@dataclass
class _Reader:
    path: Path
    args: dict[str, str | None] = field(default_factory=dict)
    pending: list[_Pending] = field(default_factory=list)
    nodes: list[tuple[str, str, str]] = field(default_factory=list)  # full name, pkg, type
    transforms: list[StaticTransformSpec] = field(default_factory=list)

    def error(self, message: str) -> ConfigError:
        return ConfigError(f"{self.path}: {message}")

    # -- substitutions ----------------------------------------------------------------------
    def subst(self, text: str, what: str) -> str:
        grown = [len(text)]  # the length of the result so far, checked at each replacement

        def replace(match: re.Match[str]) -> str:
            value = substitute(match)
            grown[0] += len(value) - len(match.group(0))
            if grown[0] > MAX_SUBSTITUTED_LENGTH:
                raise self.error(
                    f"{what[:80]} grows to more than {MAX_SUBSTITUTED_LENGTH} characters "
                    "through its substitutions (args that repeat other args)."
                )
            return value

        def substitute(match: re.Match[str]) -> str:
            command, rest = match.group(1), match.group(2).split()
            if command == "arg" and len(rest) == 1:
                if rest[0] not in self.args:
                    raise self.error(
                        f'{what} uses $(arg {rest[0]}), but no <arg name="{rest[0]}"> is '
                        "declared before it."
                    )
                value = self.args[rest[0]]
                if value is None:
                    raise self.error(
                        f"{what} uses $(arg {rest[0]}), which has no default or value."
                    )
                return value
            if command == "find":
                raise self.error(
                    f"{what} uses $(find {' '.join(rest)}), which roboloc cannot resolve "
                    "(it has no ROS package path). Use a path relative to the launch file."
                )
            if command == "env" and len(rest) == 1:
                if rest[0] not in os.environ:
                    raise self.error(f"{what} uses $(env {rest[0]}), which is not set.")
                return os.environ[rest[0]]
            if command == "optenv" and rest:
                return os.environ.get(rest[0], " ".join(rest[1:]))
            if command == "dirname" and not rest:
                return str(self.path.resolve().parent)
            if command == "anon" and len(rest) == 1:
                return rest[0]
            raise self.error(
                f"{what} uses the substitution {match.group(0)!r}, which roboloc does not support."
            )

        return _SUBSTITUTION.sub(replace, text)

    def attr(self, element: ET.Element, name: str, default: str | None = None) -> str | None:
        value = element.get(name)
        if value is None:
            return default
        return self.subst(value, f'<{element.tag} {name}="{value}">')

    def required(self, element: ET.Element, name: str) -> str:
        value = self.attr(element, name)
        if value is None:
            raise self.error(f"a <{element.tag}> element has no '{name}' attribute.")
        return value

    def enabled(self, element: ET.Element) -> bool:
        for name, wanted in (("if", True), ("unless", False)):
            value = self.attr(element, name)
            if value is None:
                continue
            word = value.strip().lower()
            if word not in ("true", "false", "1", "0"):
                raise self.error(
                    f"the {name}= attribute of a <{element.tag}> must be true or false. "
                    f"Got {value!r}."
                )
            if (word in ("true", "1")) != wanted:
                return False
        return True

    # -- elements ---------------------------------------------------------------------------
    def walk(self, parent: ET.Element, ns: str) -> None:
        for element in parent:
            if not isinstance(element.tag, str) or not self.enabled(element):
                continue  # comments and processing instructions; disabled elements
            if element.tag == "arg":
                name = self.required(element, "name")
                self.args[name] = self.attr(element, "value", self.attr(element, "default"))
            elif element.tag == "group":
                self.walk(element, _join(ns, self.attr(element, "ns", "") or ""))
            elif element.tag == "include":
                raise self.error(
                    f'<include file="{element.get("file", "")}"> is not supported; roboloc '
                    "reads a single launch file. Copy the included nodes into this file."
                )
            elif element.tag == "node":
                self.node(element, ns)
            elif element.tag == "param":
                self.param(element, ns)
            elif element.tag == "rosparam":
                self.rosparam(element, ns)

    def node(self, element: ET.Element, ns: str) -> None:
        pkg, kind = self.required(element, "pkg"), self.required(element, "type")
        if pkg in _STATIC_TF_PACKAGES and kind == "static_transform_publisher":
            self.static_transform(element)
        node_ns = _join(ns, self.attr(element, "ns", "") or "")
        full = _join(node_ns, self.attr(element, "name", kind) or kind)
        self.nodes.append((full, pkg, kind))
        for child in element:
            if not isinstance(child.tag, str) or not self.enabled(child):
                continue
            if child.tag == "param":
                self.param(child, full)
            elif child.tag == "rosparam":
                self.rosparam(child, full)

    def static_transform(self, element: ET.Element) -> None:
        name = element.get("name", "static_transform_publisher")
        args = self.attr(element, "args", "") or ""
        try:
            parent, child, transform = parse_static_transform_args(args)
        except FrameError as err:
            raise self.error(f"the static_transform_publisher node '{name}': {err}") from err
        self.transforms.append(StaticTransformSpec(parent, child, transform))

    def param(self, element: ET.Element, ns: str) -> None:
        raw_name = element.get("name")
        if raw_name is None:
            raise self.error("a <param> element has no 'name' attribute.")
        target = _resolve(ns, raw_name)

        def load() -> dict[str, object]:
            what = f'<param name="{raw_name}">'
            if element.get("command") is not None or element.get("binfile") is not None:
                raise self.error(f"{what} runs a command or reads a binary file; not supported.")
            textfile = self.attr(element, "textfile")
            if textfile is not None:
                return {target: read_text(self._relative(textfile), what="text file")}
            value = self.attr(element, "value")
            if value is None:
                raise self.error(f"{what} has no 'value' attribute.")
            return _flatten(target, self._convert(value, element.get("type"), what))

        self.pending.append(_Pending(target, load))

    def rosparam(self, element: ET.Element, ns: str) -> None:
        command = element.get("command", "load")
        scope = _join(ns, element.get("ns", ""))
        param = element.get("param")
        target = _resolve(scope, param) if param else scope

        def load() -> dict[str, object]:
            what = f'<rosparam param="{param}">' if param else "<rosparam>"
            if command != "load":
                raise self.error(f'{what} with command="{command}" is not supported.')
            file_name = self.attr(element, "file")
            if file_name is not None:
                path = self._relative(file_name)
                value = load_yaml_text(read_text(path), source=str(path))
            else:
                body = element.text or ""
                if element.get("subst_value", "false").lower() == "true":
                    body = self.subst(body, what)
                value = load_yaml_text(body, source=f"{self.path}: the YAML text of {what}")
            if value is None:
                return {}
            if param is None and not isinstance(value, dict):
                raise self.error(
                    f"{what} without param= must hold a mapping of names to values. "
                    f"Got {type(value).__name__}."
                )
            return _flatten(target, value)

        self.pending.append(_Pending(target, load))

    # -- helpers ----------------------------------------------------------------------------
    def _relative(self, name: str) -> Path:
        path = Path(name)
        return path if path.is_absolute() else self.path.parent / path

    def _convert(self, value: str, kind: str | None, what: str) -> object:
        word = value.strip()
        try:
            if kind in (None, "auto"):
                if word.lower() in ("true", "false"):
                    return word.lower() == "true"
                for number in (int, float):
                    try:
                        return number(word)
                    except ValueError:
                        pass
                return value
            if kind in ("str", "string"):
                return value
            if kind == "int":
                return int(word)
            if kind == "double":
                return float(word)
            if kind == "bool":
                if word.lower() not in ("true", "false", "1", "0"):
                    raise ValueError(word)
                return word.lower() in ("true", "1")
            if kind == "yaml":
                return load_yaml_text(value, source=f"{self.path}: the value of {what}")
        except ValueError as err:
            raise self.error(f'{what} has type="{kind}" but the value {value!r}.') from err
        raise self.error(f'{what} has an unknown type="{kind}".')

    def params_of(self, full: str) -> dict[str, object]:
        """The parameters that end up in the private namespace of node ``full``."""
        values: dict[str, object] = {}
        for pending in self.pending:
            if _overlaps(pending.target, full):
                values.update(pending.load())
        prefix = full.rstrip("/") + "/"
        return {
            name[len(prefix) :]: value for name, value in values.items() if name.startswith(prefix)
        }


def _join(ns: str, name: str) -> str:
    if name.startswith("/"):
        return "/" + name.strip("/")
    parts = [part for part in (ns.strip("/") + "/" + name.strip("/")).split("/") if part]
    return "/" + "/".join(parts)


def _resolve(ns: str, name: str) -> str:
    """The full name of a parameter declared in ``ns`` (``~x`` is private to ``ns``)."""
    return _join(ns, name.removeprefix("~"))


def _overlaps(target: str, node: str) -> bool:
    target, node = target.rstrip("/") or "/", node.rstrip("/")
    return (
        target == "/"
        or target == node
        or target.startswith(node + "/")
        or node.startswith(target + "/")
    )


def _flatten(prefix: str, value: object) -> dict[str, object]:
    if not isinstance(value, dict):
        return {prefix: value}
    result: dict[str, object] = {}
    for key, item in value.items():
        result.update(_flatten(_join(prefix, str(key)), item))
    return result


def read_launch_file(path: str | os.PathLike[str]) -> LaunchContents:
    """Read a roslaunch XML file: its nodes (with parameters) and static transforms.

    Raises:
        ConfigError: naming the file for unreadable files, XML syntax errors, unsupported
            elements or substitutions, and bad static transforms.
    """
    reader = _Reader(Path(path))
    text = read_text(path, what="launch file")
    if _ENTITY_DECLARATION.search(text):
        raise reader.error(
            "it declares XML entities (<!ENTITY ...>), which roslaunch files do not need and "
            "roboloc does not read."
        )
    try:
        root = ET.fromstring(text)
    except ET.ParseError as err:
        raise ConfigError(f"{path} is not valid XML: {err}.") from err
    if root.tag != "launch":
        raise reader.error(f"the root element must be <launch>. Got <{root.tag}>.")
    _check_depth(reader, root)
    reader.walk(root, "/")
    return LaunchContents(reader)


def _check_depth(reader: _Reader, root: ET.Element) -> None:
    """Refuse elements nested deeper than :data:`MAX_NESTING_DEPTH` (walked without recursion,
    before :meth:`_Reader.walk` recurses)."""
    stack = [(root, 1)]
    while stack:
        element, depth = stack.pop()
        if depth > MAX_NESTING_DEPTH:
            raise reader.error(
                f"its elements nest deeper than {MAX_NESTING_DEPTH} levels (<{element.tag}>)."
            )
        stack.extend((child, depth + 1) for child in element)
