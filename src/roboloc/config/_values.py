"""Checks for single parameter values, each raising :class:`ConfigError` with one clear message.

Every check names the parameter, states what was expected and shows what came, in the form
"The 'odom0_config' parameter must be a list of 15 booleans. Got 14 values."  The message is
prefixed with where the parameter came from (file and node) when that is known.

Type rules, the same for every parameter:

* booleans are only ``true``/``false``; the numbers 0 and 1 are not booleans;
* numbers are ints or floats; ``true``/``false`` are not numbers;
* strings are only strings (a number is not a topic name).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from roboloc.errors import ConfigError
from roboloc.peer import PEER_SIZE

__all__ = [
    "Where",
    "bool_vector",
    "covariance",
    "describe",
    "flag",
    "integer",
    "number",
    "number_vector",
    "positive_numbers",
    "text",
]

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class Where:
    """The origin of a set of parameters, for messages: a file (or ``<params>``) and a node."""

    source: str
    node: str = ""

    def __str__(self) -> str:
        return f"{self.source} (node {self.node})" if self.node else self.source

    def error(self, message: str) -> ConfigError:
        """A :class:`ConfigError` whose message starts with this origin."""
        return ConfigError(f"{self}: {message}")


def describe(value: object) -> str:
    """A short description of a value of the wrong kind: "the int 1", "the str 'yes'"."""
    if value is None:
        return "no value (null)"
    if isinstance(value, (list, tuple)):
        return f"a list of {len(value)} values"
    if isinstance(value, dict):
        return "a mapping"
    shown = repr(value)
    if len(shown) > 40:
        shown = shown[:37] + "..."
    return f"the {type(value).__name__} {shown}"


def _is_number(value: object) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def flag(where: Where, key: str, value: object) -> bool:
    """A boolean parameter (``true`` or ``false``)."""
    if not isinstance(value, bool):
        raise where.error(
            f"The '{key}' parameter must be a boolean (true or false). Got {describe(value)}."
        )
    return value


def number(
    where: Where,
    key: str,
    value: object,
    *,
    minimum: float | None = None,
    maximum: float | None = None,
    positive: bool = False,
    allow_inf: bool = False,
) -> float:
    """A real parameter; ints are accepted.  ``minimum`` and ``maximum`` are inclusive,
    ``positive`` means > 0."""
    if not _is_number(value):
        raise where.error(f"The '{key}' parameter must be a number. Got {describe(value)}.")
    result = _to_float(value)
    if math.isnan(result) or (math.isinf(result) and not (allow_inf and result > 0)):
        raise where.error(f"The '{key}' parameter must be a finite number. Got {result}.")
    if positive and not result > 0.0:
        raise where.error(f"The '{key}' parameter must be greater than 0. Got {result:g}.")
    if minimum is not None and result < minimum:
        raise where.error(f"The '{key}' parameter must be at least {minimum:g}. Got {result:g}.")
    if maximum is not None and result > maximum:
        raise where.error(f"The '{key}' parameter must be at most {maximum:g}. Got {result:g}.")
    return result


def positive_numbers(
    where: Where, params: Mapping[str, object], prefix: str, maxima: Mapping[str, float]
) -> dict[str, float]:
    """The given ones of the positive parameters ``<prefix>_<name>`` (at most ``maxima[name]``),
    by name."""
    values: dict[str, float] = {}
    for name, maximum in maxima.items():
        key = f"{prefix}_{name}"
        if key in params:
            values[name] = number(where, key, params[key], positive=True, maximum=maximum)
    return values


def _to_float(value: object) -> float:
    """``float(value)`` for a number; an int beyond the float range becomes infinity."""
    try:
        return float(value)  # type: ignore[arg-type]
    except OverflowError:  # an int of more than 308 digits
        return math.inf if value > 0 else -math.inf  # type: ignore[operator]


def integer(where: Where, key: str, value: object, *, minimum: int = 0) -> int:
    """An integer parameter (a float such as ``10.0`` is not accepted)."""
    if not isinstance(value, int) or isinstance(value, bool):
        raise where.error(f"The '{key}' parameter must be an integer. Got {describe(value)}.")
    if value < minimum:
        raise where.error(f"The '{key}' parameter must be at least {minimum}. Got {value}.")
    return value


def text(where: Where, key: str, value: object, *, what: str = "a string") -> str:
    """A non-empty string parameter (surrounding blanks are removed)."""
    if not isinstance(value, str):
        raise where.error(f"The '{key}' parameter must be {what}. Got {describe(value)}.")
    result = value.strip()
    if not result:
        raise where.error(f"The '{key}' parameter must be {what}. Got an empty string.")
    return result


def _sequence(where: Where, key: str, value: object, expected: str) -> Sequence[object]:
    if not isinstance(value, (list, tuple)):
        raise where.error(f"The '{key}' parameter must be {expected}. Got {describe(value)}.")
    return value


def bool_vector(where: Where, key: str, value: object, size: int) -> tuple[bool, ...]:
    """A list of exactly ``size`` booleans."""
    expected = f"a list of {size} booleans"
    items = _sequence(where, key, value, expected)
    if len(items) != size:
        raise where.error(f"The '{key}' parameter must be {expected}. Got {len(items)} values.")
    for index, item in enumerate(items):
        if not isinstance(item, bool):
            raise where.error(
                f"The '{key}' parameter must be {expected}; entry {index} is {describe(item)}."
            )
    return tuple(bool(item) for item in items)


def number_vector(
    where: Where,
    key: str,
    value: object,
    sizes: Sequence[int],
    expected: str,
    *,
    magnitude: float | None = None,
) -> FloatArray:
    """A list of finite numbers whose length is one of ``sizes``; ``expected`` words it.

    With ``magnitude``, no entry may be larger than it in absolute value.
    """
    items = _sequence(where, key, value, expected)
    if len(items) not in sizes:
        raise where.error(f"The '{key}' parameter must be {expected}. Got {len(items)} values.")
    for index, item in enumerate(items):
        if not _is_number(item):
            raise where.error(
                f"The '{key}' parameter must be {expected}; entry {index} is {describe(item)}."
            )
        number = _to_float(item)
        if not math.isfinite(number):
            shown = item if isinstance(item, float) else describe(item).removeprefix("the ")
            raise where.error(
                f"The '{key}' parameter must be {expected}; entry {index} is {shown}, "
                "which is not finite."
            )
        if magnitude is not None and abs(number) > magnitude:
            raise where.error(
                f"The '{key}' parameter must be {expected}, each at most {magnitude:g} in "
                f"magnitude; entry {index} is {number:g}."
            )
    return np.array([_to_float(item) for item in items], dtype=np.float64)


def covariance(
    where: Where, key: str, value: object, *, magnitude: float | None = None
) -> FloatArray:
    """A 15x15 covariance given as 15 numbers (its diagonal) or 225 (row-major).

    The matrix must be symmetric (to 1e-9 of its largest entry) and positive semi-definite
    (smallest eigenvalue at least -1e-9 times the largest); with ``magnitude``, no entry may be
    larger than it.  The result is made exactly symmetric and read-only.
    """
    n = PEER_SIZE
    expected = f"a list of {n} (the diagonal) or {n * n} (a full {n}x{n} matrix, row-major) numbers"
    flat = number_vector(where, key, value, (n, n * n), expected, magnitude=magnitude)
    matrix = np.diag(flat) if flat.size == n else flat.reshape(n, n)
    scale = float(np.max(np.abs(matrix)))
    tolerance = 1e-9 * scale
    asymmetry = np.abs(matrix - matrix.T)
    if float(np.max(asymmetry)) > tolerance:
        i, j = np.unravel_index(int(np.argmax(asymmetry)), asymmetry.shape)
        first, second = (int(i), int(j)) if i < j else (int(j), int(i))
        raise where.error(
            f"The '{key}' parameter must be symmetric; entry ({first}, {second}) is "
            f"{matrix[first, second]:g} but ({second}, {first}) is {matrix[second, first]:g}."
        )
    matrix = 0.5 * (matrix + matrix.T)
    eigenvalues = np.linalg.eigvalsh(matrix)
    smallest, largest = float(eigenvalues[0]), float(np.max(np.abs(eigenvalues)))
    if smallest < -1e-9 * largest:
        raise where.error(
            f"The '{key}' parameter must be positive semi-definite; its smallest eigenvalue "
            f"is {smallest:g} (largest magnitude {largest:g})."
        )
    matrix.setflags(write=False)
    return matrix
