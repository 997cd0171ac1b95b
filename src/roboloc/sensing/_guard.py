"""The default protections of measurement preparation: plausibility limits and the default gate.

* :class:`Plausibility`: a measured linear velocity, angular velocity or linear acceleration of
  a magnitude beyond its limit (``max_plausible_linear_speed``, ``_angular_rate``,
  ``_linear_acceleration``) is not a reading any real sensor gives: a bit flip, an
  uninitialised field.  The part is dropped as "implausible value" before it reaches the filter.
* :class:`DefaultGate`: the innovation gate of a part whose ``*_rejection_threshold`` was not
  configured: the Mahalanobis distance (in sigmas) that a measurement consistent with its
  covariance exceeds with the configured probability, ``sqrt(chi2.isf(p, m))`` for its ``m``
  measured variables.

docs/reliability.md lists both with their defaults and what they count.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np
import numpy.typing as npt
from scipy.special import chdtri

from roboloc.core import _prep_kernels as _prep
from roboloc.core.layout import StateLayout

__all__ = ["PLAUSIBILITY_VARIABLES", "DefaultGate", "Plausibility", "gate_sigmas"]

FloatArray = npt.NDArray[np.float64]

#: The state variables each plausibility limit bounds (by the limit's name).
PLAUSIBILITY_VARIABLES: Mapping[str, tuple[str, ...]] = {
    "linear_speed": ("vx", "vy", "vz"),
    "angular_rate": ("vroll", "vpitch", "vyaw"),
    "linear_acceleration": ("ax", "ay", "az"),
}


def gate_sigmas(probability: float, size: int) -> float:
    """The gate (in sigmas) that a consistent measurement of ``size`` variables exceeds with
    ``probability``: ``sqrt`` of the chi-square quantile; ``inf`` for a probability of 0."""
    if probability <= 0.0:
        return math.inf
    return math.sqrt(float(chdtri(size, probability)))


class Plausibility:
    """The plausibility limits over a layout's state variables.

    Args:
        layout: the filter's state layout (the packed indices are its indices).
        limits: the limit of each name of :data:`PLAUSIBILITY_VARIABLES` (inf: no limit).
    """

    def __init__(self, layout: StateLayout, limits: Mapping[str, float]) -> None:
        self._limit = np.full(layout.size, math.inf)
        #: the limit of each state variable (inf: none), for :func:`~roboloc.core.
        #: _prep_kernels.first_beyond`
        self.limits = self._limit
        self._key: list[str] = [""] * layout.size
        self._names = layout.names
        self._by_key = {key: float(limits[key]) for key in PLAUSIBILITY_VARIABLES}
        for key, names in PLAUSIBILITY_VARIABLES.items():
            for name in names:
                i = layout.find(name)
                if i >= 0:
                    self._limit[i] = float(limits[key])
                    self._key[i] = f"max_plausible_{key}"
        self.active = bool(np.any(self._limit < math.inf))

    def limit_of(self, index: int) -> float:
        """The limit on the state variable at ``index`` (inf: none)."""
        return float(self._limit[index])

    def problem(self, packed: FloatArray) -> str | None:
        """What is implausible in a packed measurement ``[m, indices, z, R]``, or None."""
        if not self.active:
            return None
        k = _prep.first_beyond(packed, self._limit)
        if k < 0:
            return None
        m = int(packed[0])
        i = int(packed[1 + k])
        return (
            f"{self._names[i]} = {float(packed[1 + m + k]):.6g} is beyond the plausible "
            f"magnitude {self._limit[i]:g} ({self._key[i]})"
        )

    def problem_in(self, key: str, values: tuple[float, ...]) -> str | None:
        """What is implausible among ``values`` bounded by the limit ``key`` (wheel speeds by
        ``linear_speed``), or None."""
        limit = self._by_key[key]
        for value in values:
            if abs(value) > limit:
                return (
                    f"{value:.6g} is beyond the plausible magnitude {limit:g} (max_plausible_{key})"
                )
        return None


class DefaultGate:
    """The default gate of each part (``pose``, ``twist``, ``linear_acceleration``) for each
    measurement size up to ``max_size``, in sigmas (computed once)."""

    def __init__(self, probabilities: Mapping[str, float], max_size: int) -> None:
        self._probability = dict(probabilities)
        self._table = {
            part: [math.inf] + [gate_sigmas(p, m) for m in range(1, max_size + 1)]
            for part, p in probabilities.items()
        }

    def threshold(self, part: str, size: int) -> float:
        """The gate for a measurement of ``size`` variables of ``part`` (inf: no gate)."""
        table = self._table[part]
        if size < len(table):
            return table[size]
        return gate_sigmas(self._probability[part], size)
