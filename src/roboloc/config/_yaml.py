"""YAML reading as ROS reads parameter files, with errors translated to :class:`ConfigError`.

PyYAML follows YAML 1.1, where ``1e-9`` (an exponent without a decimal point) is a string.  The
peer's own templates write covariances that way, and both ROS readers end up with numbers (the
ROS 2 parser is YAML 1.2; the ROS 1 peer converts each entry through a string stream), so the
loader here also reads such scalars as floats.  Everything else is ``yaml.SafeLoader``.
"""

from __future__ import annotations

import os
import re
from pathlib import Path

import yaml

from roboloc.errors import ConfigError

__all__ = ["exponent_floats", "load_yaml_file", "load_yaml_text", "read_text"]


class _RosLoader(yaml.SafeLoader):
    """SafeLoader that also reads ``1e-9``, ``+2E5``, ``.5e3`` as floats."""


_EXPONENT_FLOAT = re.compile(r"^[-+]?(?:[0-9][0-9_]*(?:\.[0-9_]*)?|\.[0-9_]+)[eE][-+]?[0-9]+$")
_RosLoader.add_implicit_resolver("tag:yaml.org,2002:float", _EXPONENT_FLOAT, list("-+0123456789."))


def exponent_floats(value: object) -> object:
    """``value`` with strings such as ``"1e-9"`` (also list entries) read as floats.

    YAML 1.1 reads an exponent without a dot as a string; ROS parameter servers hand such values
    over as strings.  roboloc's file reader reads them as numbers, and this does the same for
    values that come from elsewhere.
    """
    if isinstance(value, str) and _EXPONENT_FLOAT.match(value):
        return float(value)
    if isinstance(value, list):
        return [exponent_floats(entry) for entry in value]
    return value


def read_text(path: str | os.PathLike[str], *, what: str = "parameter file") -> str:
    """The text of a file, or a :class:`ConfigError` naming it."""
    try:
        return Path(path).read_text(encoding="utf-8")
    except FileNotFoundError as err:
        raise ConfigError(f"Cannot read the {what} '{path}': no such file.") from err
    except IsADirectoryError as err:
        raise ConfigError(f"Cannot read the {what} '{path}': it is a directory.") from err
    except UnicodeDecodeError as err:
        raise ConfigError(f"Cannot read the {what} '{path}': it is not UTF-8 text.") from err
    except OSError as err:
        raise ConfigError(f"Cannot read the {what} '{path}': {err.strerror or err}.") from err


def load_yaml_text(text: str, *, source: str, first_line: int = 1) -> object:
    """Parse YAML; a syntax error names ``source`` and the line (counted from ``first_line``)."""
    try:
        return yaml.load(text, Loader=_RosLoader)
    except yaml.MarkedYAMLError as err:
        mark = err.problem_mark or err.context_mark
        where = f" at line {mark.line + first_line}, column {mark.column + 1}" if mark else ""
        problem = err.problem or err.context or "syntax error"
        raise ConfigError(f"{source} is not valid YAML: {problem}{where}.") from err
    except yaml.YAMLError as err:
        raise ConfigError(f"{source} is not valid YAML: {err}.") from err


def load_yaml_file(path: str | os.PathLike[str]) -> object:
    """Read and parse a YAML parameter file."""
    return load_yaml_text(read_text(path), source=str(path))
