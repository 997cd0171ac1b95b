"""Landmark and beacon maps: which id is where, with what uncertainty.

A map file is YAML, one entry per landmark (or beacon), keyed by its id as the observations name
it (numbers are read as their decimal text, so ``7`` and ``"7"`` are the same id)::

    # positions in metres in the filter's world frame; z defaults to 0
    anchor_a: [0.0, 0.0, 1.2]
    anchor_b: {position: [5.0, 0.0], std: 0.02}          # one std for every axis
    "7":      {position: [2.1, -4.4], std: [0.01, 0.03]}  # one std per axis

``std`` (metres, >= 0, default 0) is the one-sigma uncertainty of the surveyed position; the
sensor pipeline adds it to the observation noise.  Any other key is an error.
"""

from __future__ import annotations

import math
import os
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path

from roboloc.errors import ConfigError

from ._limits import MAX_STATE_MAGNITUDE
from ._values import describe
from ._yaml import load_yaml_text, read_text

__all__ = ["Landmark", "LandmarkMap", "load_landmark_map", "parse_landmark_map"]

Vector3 = tuple[float, float, float]


@dataclass(frozen=True)
class Landmark:
    """One mapped point: ``position`` (x, y, z) and per-axis ``std``, metres."""

    id: str
    position: Vector3
    std: Vector3 = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class LandmarkMap(Mapping[str, Landmark]):
    """Landmarks by id; ``source`` names the file it came from."""

    landmarks: tuple[Landmark, ...]
    source: str = "<map>"

    def __post_init__(self) -> None:
        object.__setattr__(self, "_by_id", {lm.id: lm for lm in self.landmarks})

    def __getitem__(self, key: str) -> Landmark:
        by_id: dict[str, Landmark] = self.__dict__["_by_id"]
        return by_id[key]

    def __iter__(self) -> Iterator[str]:
        return iter(lm.id for lm in self.landmarks)

    def __len__(self) -> int:
        return len(self.landmarks)


def _numbers(where: str, value: object, sizes: tuple[int, ...], what: str) -> list[float]:
    if not isinstance(value, list | tuple) or len(value) not in sizes:
        raise ConfigError(f"{where}: the {what} must be a list of {' or '.join(map(str, sizes))} "
                          f"numbers. Got {describe(value)}.")  # fmt: skip
    result = []
    for item in value:
        if isinstance(item, bool) or not isinstance(item, int | float):
            raise ConfigError(f"{where}: the {what} must hold numbers. Got {item!r}.")
        try:
            number = float(item)
        except OverflowError:  # an int of more than 308 digits
            number = math.inf
        if not math.isfinite(number):
            raise ConfigError(f"{where}: the {what} must be finite. Got {str(item)[:40]}.")
        if abs(number) > MAX_STATE_MAGNITUDE:
            raise ConfigError(
                f"{where}: the {what} must be at most {MAX_STATE_MAGNITUDE:g} m in magnitude. "
                f"Got {number:g}."
            )
        result.append(number)
    return result


def _landmark(source: str, key: object, value: object) -> Landmark:
    if isinstance(key, bool) or not isinstance(key, str | int):
        raise ConfigError(
            f"{source}: landmark ids must be strings or integers. Got {describe(key)}."
        )
    lid = str(key).strip()
    if not lid:
        raise ConfigError(f"{source}: a landmark id is empty.")
    where = f"{source}, landmark {lid!r}"
    std = [0.0, 0.0, 0.0]
    if isinstance(value, Mapping):
        unknown = sorted(str(k) for k in value if k not in ("position", "std"))
        if unknown:
            raise ConfigError(
                f"{where}: unknown key {unknown[0]!r}; an entry takes 'position' and 'std'."
            )
        if "position" not in value:
            raise ConfigError(f"{where}: the entry has no 'position'.")
        position = _numbers(where, value["position"], (2, 3), "position")
        if "std" in value:
            raw = value["std"]
            if isinstance(raw, int | float) and not isinstance(raw, bool):
                std = _numbers(where, [raw], (1,), "std") * 3
            else:
                given = _numbers(where, raw, (2, 3), "std")
                std = given + [0.0] * (3 - len(given))
            if min(std) < 0.0:
                raise ConfigError(f"{where}: the std must not be negative. Got {raw!r}.")
    else:
        position = _numbers(where, value, (2, 3), "position")
    if len(position) == 2:
        position.append(0.0)
    return Landmark(lid, (position[0], position[1], position[2]), (std[0], std[1], std[2]))


def parse_landmark_map(data: object, *, source: str = "<map>") -> LandmarkMap:
    """A :class:`LandmarkMap` from parsed YAML (see the module docstring for the format).

    Raises:
        ConfigError: naming the file and the entry that is wrong.
    """
    if not isinstance(data, Mapping) or not data:
        raise ConfigError(
            f"{source}: a landmark map must be a non-empty mapping of ids to positions."
        )
    landmarks = [_landmark(source, key, value) for key, value in data.items()]
    seen: set[str] = set()
    for lm in landmarks:
        if lm.id in seen:
            raise ConfigError(f"{source}: the landmark id {lm.id!r} is given twice.")
        seen.add(lm.id)
    return LandmarkMap(tuple(landmarks), source)


def load_landmark_map(path: str | os.PathLike[str]) -> LandmarkMap:
    """Read a landmark map file.

    Raises:
        ConfigError: when the file cannot be read, is not YAML or is not a valid map.
    """
    source = str(Path(path))
    text = read_text(path, what="landmark map")
    return parse_landmark_map(load_yaml_text(text, source=source), source=source)
