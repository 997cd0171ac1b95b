"""What ``roboloc tune`` may change, and how a change is written back into the file's text.

A ``--params`` SPEC is a comma-separated list of ``NAME`` or ``NAME=LOW:HIGH`` (a log-scale
range; without one, a tenth to ten times the configured value).  The names:

* ``process_noise_covariance.<variable>``: a diagonal entry of the process noise, by the
  peer's variable name (``x`` ... ``az``);
* ``<sensor>_<threshold>``: a sensor's rejection threshold, by the key the peer's file uses
  (``pose0_rejection_threshold``, ``odom0_twist_rejection_threshold``, ...);
* ``<sensor>_covariance_scale``: roboloc's factor on the covariance a sensor's messages report
  (odom, imu, pose and twist sensors; 1 when the file does not set it).

The tuned file is the input's text with only those values' characters replaced (PyYAML's node
marks say where each value stands); a key the file does not set is added as one line after the
node's last key.  Comments, layout and every other value stay as they were.
"""

from __future__ import annotations

import difflib
import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import yaml

from roboloc.config import FilterConfig
from roboloc.config.sensor_kinds import COVARIANCE_SCALE_SUFFIX, SENSOR_TABLE
from roboloc.errors import ConfigError
from roboloc.peer import PEER_INDEX, PEER_SIZE, PEER_VARIABLES

__all__ = [
    "PROCESS_NOISE",
    "TunedParameter",
    "edit_yaml_text",
    "is_yaml_file",
    "parse_spec",
    "valid_names",
]

PROCESS_NOISE = "process_noise_covariance"
_THRESHOLD_FIELDS = ("pose_threshold", "twist_threshold", "acceleration_threshold")
_SENSOR_FIELDS = {
    "pose_threshold": "pose_rejection_threshold",
    "twist_threshold": "twist_rejection_threshold",
    "acceleration_threshold": "linear_acceleration_rejection_threshold",
}


@dataclass(frozen=True, kw_only=True)
class TunedParameter:
    """One searched value: its name, its log-scale range and its value in the input."""

    name: str
    low: float
    high: float
    start: float


def _starts(config: FilterConfig) -> dict[str, float]:
    """Every tunable name with its configured value (inf: a threshold left unset)."""
    out: dict[str, float] = {}
    Q = config.process_noise_covariance
    for variable in PEER_VARIABLES:
        i = PEER_INDEX[variable]
        out[f"{PROCESS_NOISE}.{variable}"] = float(Q[i, i]) if i < Q.shape[0] else math.nan
    for sensor in config.sensors:
        spec = SENSOR_TABLE[sensor.kind]
        for attr in _THRESHOLD_FIELDS:
            suffix = getattr(spec, attr)
            if suffix is not None:
                out[f"{sensor.name}_{suffix}"] = float(getattr(sensor, _SENSOR_FIELDS[attr]))
        if COVARIANCE_SCALE_SUFFIX in spec.suffixes:
            out[f"{sensor.name}_{COVARIANCE_SCALE_SUFFIX}"] = sensor.covariance_scale
    return out


def valid_names(config: FilterConfig) -> list[str]:
    """The names a SPEC may use for ``config``."""
    return list(_starts(config))


def _number(text: str, item: str) -> float:
    try:
        value = float(text)
    except ValueError as err:
        raise ConfigError(
            f"The '--params' entry {item!r} must give its range as LOW:HIGH numbers. Got {text!r}."
        ) from err
    return value


def parse_spec(spec: str | Sequence[str], config: FilterConfig) -> tuple[TunedParameter, ...]:
    """The parameters a SPEC names, checked against ``config``.

    Raises:
        ConfigError: an unknown name (naming the closest valid one), a bad or non-positive
            range, a name given twice, or an unset threshold without a range.
    """
    items = [spec] if isinstance(spec, str) else list(spec)
    entries = [e.strip() for text in items for e in text.split(",") if e.strip()]
    if not entries:
        raise ConfigError("The '--params' parameter must name at least one parameter. Got none.")
    starts = _starts(config)
    out: list[TunedParameter] = []
    for entry in entries:
        name, _, span = entry.partition("=")
        name = name.strip()
        if name not in starts:
            close = difflib.get_close_matches(name, list(starts), n=1, cutoff=0.0)
            hint = f" The closest valid name is {close[0]!r}." if close else ""
            raise ConfigError(
                f"The '--params' name {name!r} is not a tunable parameter of {config.source}.{hint}"
            )
        if any(p.name == name for p in out):
            raise ConfigError(f"The '--params' name {name!r} must be given once. Got it twice.")
        start = starts[name]
        if span:
            low_text, sep, high_text = span.partition(":")
            if not sep:
                raise ConfigError(
                    f"The '--params' entry {entry!r} must give its range as LOW:HIGH. Got {span!r}."
                )
            low, high = _number(low_text, entry), _number(high_text, entry)
        elif math.isfinite(start) and start > 0.0:
            low, high = start / 10.0, start * 10.0
        else:
            raise ConfigError(
                f"The '--params' entry {name!r} must have a range (NAME=LOW:HIGH): its value in "
                f"{config.source} is {start:g}."
            )
        if not (0.0 < low < high < math.inf):
            raise ConfigError(
                f"The '--params' range of {name!r} must be 0 < LOW < HIGH (a log scale). "
                f"Got {low:g}:{high:g}."
            )
        out.append(TunedParameter(name=name, low=low, high=high, start=start))
    return tuple(out)


def _format(value: float) -> str:
    """Six significant digits, always read back as a float (``4.0``, not ``4``)."""
    text = f"{value:.6g}"
    return text if any(c in text for c in ".en") else f"{text}.0"


def _replace(node: yaml.Node, value: float) -> tuple[int, int, str] | None:
    """The edit writing ``value`` over the scalar ``node``; None when it already says so."""
    try:
        if isinstance(node, yaml.ScalarNode) and float(node.value) == float(_format(value)):
            return None
    except ValueError:
        pass
    return node.start_mark.index, node.end_mark.index, _format(value)


def _parameter_mapping(root: yaml.Node, sensor: str) -> yaml.MappingNode:
    """The mapping that holds the filter's keys: the first one with the key ``sensor``."""
    stack = [root]
    while stack:
        node = stack.pop(0)
        if isinstance(node, yaml.MappingNode):
            if any(isinstance(k, yaml.ScalarNode) and k.value == sensor for k, _ in node.value):
                return node
            stack.extend(v for _, v in node.value)
    raise ConfigError(f"No mapping of the file holds the key {sensor!r}.")


def edit_yaml_text(
    text: str, values: Mapping[str, float], config: FilterConfig, *, source: str
) -> str:
    """``text`` with the tuned ``values`` written in place (module docstring).

    Raises:
        ConfigError: the text is not YAML, or a process-noise list is neither 15 nor 225 long.
    """
    if not config.sensors:
        raise ConfigError(f"{source} configures no sensor; there is nothing to tune.")
    try:
        root = yaml.compose(text, Loader=yaml.SafeLoader)
    except yaml.YAMLError as err:
        raise ConfigError(f"{source} is not YAML: {err}") from err
    if root is None:
        raise ConfigError(f"{source} is empty.")
    mapping = _parameter_mapping(root, config.sensors[0].name)
    by_key = {k.value: v for k, v in mapping.value if isinstance(k, yaml.ScalarNode)}
    edits: list[tuple[int, int, str]] = []  # (start, end, replacement) in the text
    additions: list[str] = []
    diagonal: dict[int, float] = {}
    for name, value in values.items():
        if name.startswith(f"{PROCESS_NOISE}."):
            diagonal[PEER_INDEX[name.split(".", 1)[1]]] = value
            continue
        node = by_key.get(name)
        if isinstance(node, yaml.ScalarNode):
            edits.extend(e for e in [_replace(node, value)] if e is not None)
        else:
            additions.append(f"{name}: {_format(value)}")
    if diagonal:
        node = by_key.get(PROCESS_NOISE)
        if isinstance(node, yaml.SequenceNode):
            items = node.value
            if len(items) not in (PEER_SIZE, PEER_SIZE * PEER_SIZE):
                raise ConfigError(
                    f"The '{PROCESS_NOISE}' parameter of {source} must have {PEER_SIZE} or "
                    f"{PEER_SIZE * PEER_SIZE} entries to be tuned. Got {len(items)}."
                )
            step = 1 if len(items) == PEER_SIZE else PEER_SIZE + 1
            for i, value in diagonal.items():
                edit = _replace(items[i * step], value)
                if edit is not None:
                    edits.append(edit)
        else:
            Q = config.process_noise_covariance
            entries = [diagonal.get(i, float(Q[i, i])) for i in range(PEER_SIZE)]
            additions.append(f"{PROCESS_NOISE}: [{', '.join(_format(v) for v in entries)}]")
    out = text
    for start, end, replacement in sorted(edits, reverse=True):
        out = out[:start] + replacement + out[end:]
    if additions:
        out = _append(out, text, mapping, additions)
    return out


def _append(out: str, text: str, mapping: yaml.MappingNode, lines: list[str]) -> str:
    """``lines`` added after the mapping's last value (its end lies past every edit)."""
    indent = " " * mapping.value[0][0].start_mark.column
    end = mapping.value[-1][1].end_mark.index + (len(out) - len(text))
    block = "".join(f"{indent}{line}\n" for line in lines)
    if end > 0 and out[end - 1] != "\n":
        # after the rest of the value's line (a comment there stays with its value)
        newline = out.find("\n", end)
        if newline < 0:
            return out + "\n" + block
        end = newline + 1
    return out[:end] + block + out[end:]


def is_yaml_file(path: str | os.PathLike[str]) -> bool:
    return Path(path).suffix.lower() in (".yaml", ".yml")
