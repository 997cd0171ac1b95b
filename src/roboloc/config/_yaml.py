"""YAML reading as ROS reads parameter files, with errors translated to :class:`ConfigError`.

PyYAML follows YAML 1.1, where ``1e-9`` (an exponent without a decimal point) is a string.  The
peer's own templates write covariances that way, and both ROS readers end up with numbers (the
ROS 2 parser is YAML 1.2; the ROS 1 peer converts each entry through a string stream), so the
loader here also reads such scalars as floats.  Everything else is ``yaml.SafeLoader``.

Every input is bounded (see :mod:`roboloc.config._limits`): files are read only when they are
regular files of at most :data:`MAX_FILE_BYTES`, a document may hold at most
:data:`MAX_YAML_NODES` nodes after alias expansion and nest at most :data:`MAX_NESTING_DEPTH`
deep, and an alias may not refer to a node that contains it.  Scalars that match a YAML type
but cannot be built (``0x_``, ``2001-13-45``, ``!!int foo``) are errors with their line.
"""

from __future__ import annotations

import os
import re
import stat
from typing import cast

import yaml
from yaml.composer import ComposerError
from yaml.constructor import ConstructorError
from yaml.error import Mark
from yaml.nodes import Node

from roboloc.errors import ConfigError

from ._limits import MAX_FILE_BYTES, MAX_NESTING_DEPTH, MAX_YAML_NODES

__all__ = ["exponent_floats", "load_yaml_file", "load_yaml_text", "read_text"]

# Python errors a constructor of PyYAML raises for a scalar it cannot convert (int("") for
# "0x_", datetime(2001, 13, 45), a dict lookup for "!!bool x", int() past 4,300 digits, a failed
# regular-expression match for "!!timestamp x").
_CONVERSION_ERRORS = (ValueError, TypeError, KeyError, OverflowError, IndexError, AttributeError)


class _LimitError(ComposerError):
    """A document beyond one of the reading bounds."""


class _RosLoader(yaml.SafeLoader):
    """SafeLoader that also reads ``1e-9``, ``+2E5``, ``.5e3`` as floats, within the bounds."""

    def __init__(self, stream: str) -> None:
        super().__init__(stream)
        self._depth = 0
        self._nodes = 0  # nodes so far, aliases counted as what they expand to
        self._sizes: dict[str, int] = {}  # expanded size of each finished anchored node
        self._open: set[str] = set()  # anchors of the collections being composed

    def _count(self, nodes: int, event: yaml.Event) -> None:
        self._nodes += nodes
        if self._nodes > MAX_YAML_NODES:
            raise _LimitError(
                None,
                None,
                f"it holds more than {MAX_YAML_NODES} nodes (aliases counted as what they repeat)",
                _mark(event),
            )

    def fetch_flow_collection_start(self, TokenClass: type[yaml.Token]) -> None:
        # The scanner keeps every open "[" or "{" as a possible simple key and walks them all
        # at each token, which is quadratic in the depth: 4,000 levels took 7 s, and
        # "[" * 100_000 would take over an hour before the composer could see its depth.
        if self.flow_level >= MAX_NESTING_DEPTH:
            raise _LimitError(
                None,
                None,
                f"it nests deeper than {MAX_NESTING_DEPTH} levels",
                self.get_mark(),
            )
        super().fetch_flow_collection_start(TokenClass)

    def compose_node(self, parent: Node | None, index: int) -> Node | None:
        event: yaml.Event = self.peek_event()  # type: ignore[no-untyped-call]
        if isinstance(event, yaml.AliasEvent):
            anchor = event.anchor or ""
            if anchor in self._open:
                raise _LimitError(
                    None,
                    None,
                    f"the alias *{anchor} refers to a node that contains it (a recursive alias)",
                    _mark(event),
                )
            self._count(self._sizes.get(anchor, 1), event)
            return super().compose_node(parent, index)
        if self._depth >= MAX_NESTING_DEPTH:
            raise _LimitError(
                None, None, f"it nests deeper than {MAX_NESTING_DEPTH} levels", _mark(event)
            )
        self._count(1, event)
        opened: str | None = getattr(event, "anchor", None)
        before = self._nodes
        self._depth += 1
        if opened is not None:
            self._open.add(opened)
        try:
            node = super().compose_node(parent, index)
        finally:
            self._depth -= 1
            self._open.discard(opened)
        if opened is not None:
            self._sizes[opened] = self._nodes - before + 1
        return node

    def construct_object(self, node: Node, deep: bool = False) -> object:
        try:
            return super().construct_object(node, deep)
        except _CONVERSION_ERRORS as err:
            raise ConstructorError(
                None,
                None,
                f"the value {str(node.value)[:40]!r} cannot be read as {_tag_name(node.tag)} "
                f"({err})",
                node.start_mark,
            ) from err


def _mark(event: yaml.Event) -> Mark | None:
    return cast(Mark | None, event.start_mark)


def _tag_name(tag: str) -> str:
    name = tag.rsplit(":", 1)[-1]
    return {"int": "an integer", "float": "a number", "bool": "a boolean"}.get(name, f"a {name}")


_EXPONENT_FLOAT = re.compile(r"^[-+]?(?:[0-9][0-9_]*(?:\.[0-9_]*)?|\.[0-9_]+)[eE][-+]?[0-9]+$")
_RosLoader.add_implicit_resolver("tag:yaml.org,2002:float", _EXPONENT_FLOAT, list("-+0123456789."))


def exponent_floats(value: object) -> object:
    """``value`` with strings such as ``"1e-9"`` (also list entries) read as floats.

    YAML 1.1 reads an exponent without a dot as a string; ROS parameter servers hand such values
    over as strings.  roboloc's file reader reads them as numbers, and this does the same for
    values that come from elsewhere.
    """
    if isinstance(value, str) and _EXPONENT_FLOAT.match(value):
        try:
            return float(value.replace("_", ""))  # underscores as YAML 1.1 reads them
        except ValueError:  # "._e5": the pattern allows a mantissa of underscores only
            return value
    if isinstance(value, list):
        return [exponent_floats(entry) for entry in value]
    return value


def _read_bounded(path: str | os.PathLike[str], what: str) -> bytes:
    """The bytes of a regular file of at most :data:`MAX_FILE_BYTES`."""
    # O_NONBLOCK: opening a fifo must not wait for a writer; it is refused below anyway
    flags = os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_BINARY", 0)
    fd = os.open(path, flags)
    with os.fdopen(fd, "rb") as stream:
        info = os.fstat(stream.fileno())
        if stat.S_ISDIR(info.st_mode):
            raise IsADirectoryError(path)
        if not stat.S_ISREG(info.st_mode):
            raise ConfigError(
                f"Cannot read the {what} '{path}': it is not a regular file (a device, fifo or "
                "socket)."
            )
        data = stream.read(MAX_FILE_BYTES + 1)  # not st_size: a file may grow while read
    if len(data) > MAX_FILE_BYTES:
        raise ConfigError(
            f"Cannot read the {what} '{path}': it is larger than {MAX_FILE_BYTES} bytes "
            f"({MAX_FILE_BYTES // 1024} KiB), the limit for configuration files."
        )
    return data


def read_text(path: str | os.PathLike[str], *, what: str = "parameter file") -> str:
    """The text of a file, or a :class:`ConfigError` naming it.

    Only a regular file of at most :data:`~roboloc.config._limits.MAX_FILE_BYTES` is read.
    """
    try:
        return _read_bounded(path, what).decode("utf-8")
    except FileNotFoundError as err:
        raise ConfigError(f"Cannot read the {what} '{path}': no such file.") from err
    except IsADirectoryError as err:
        raise ConfigError(f"Cannot read the {what} '{path}': it is a directory.") from err
    except UnicodeDecodeError as err:
        raise ConfigError(f"Cannot read the {what} '{path}': it is not UTF-8 text.") from err
    except (OSError, ValueError) as err:  # ValueError: a path with a NUL byte
        if isinstance(err, ConfigError):
            raise
        reason = err.strerror if isinstance(err, OSError) and err.strerror else err
        raise ConfigError(f"Cannot read the {what} '{path}': {reason}.") from err


def load_yaml_text(text: str, *, source: str, first_line: int = 1) -> object:
    """Parse YAML; a syntax error names ``source`` and the line (counted from ``first_line``).

    Raises:
        ConfigError: for invalid YAML, a scalar that cannot be built as its type, and a document
            beyond the bounds (too many nodes after alias expansion, too deep, a recursive
            alias).
    """
    loader = None
    try:
        loader = _RosLoader(text)  # checks the characters: a ReaderError for "\x1f"
        return loader.get_single_data()
    except yaml.MarkedYAMLError as err:
        mark = err.problem_mark or err.context_mark
        where = f" at line {mark.line + first_line}, column {mark.column + 1}" if mark else ""
        problem = err.problem or err.context or "syntax error"
        if isinstance(err, _LimitError):
            raise ConfigError(f"{source} cannot be read: {problem}{where}.") from err
        raise ConfigError(f"{source} is not valid YAML: {problem}{where}.") from err
    except yaml.YAMLError as err:  # a ReaderError: a character YAML does not allow
        raise ConfigError(f"{source} is not valid YAML: {' '.join(str(err).split())}.") from err
    except _CONVERSION_ERRORS as err:  # from the constructor's loop over nested collections
        raise ConfigError(f"{source} is not valid YAML: {err}.") from err
    finally:
        if loader is not None:
            loader.dispose()


def load_yaml_file(path: str | os.PathLike[str]) -> object:
    """Read and parse a YAML parameter file."""
    return load_yaml_text(read_text(path), source=str(path))
