"""The default protections of measurement preparation: plausibility limits and the default gate.

* :class:`Plausibility`: a measured linear velocity, angular velocity or linear acceleration of
  a magnitude beyond its limit (``max_plausible_linear_speed``, ``_angular_rate``,
  ``_linear_acceleration``) is not a reading any real sensor gives: a bit flip, an
  uninitialised field.  The part is dropped as "implausible value" before it reaches the filter.
* :class:`DefaultGate`: the innovation gate of a part whose ``*_rejection_threshold`` was not
  configured: the Mahalanobis distance (in sigmas) that a measurement consistent with its
  covariance exceeds with the configured probability, ``sqrt(chi2.isf(p, m))`` for its ``m``
  measured variables.  The quantile is computed here (closed forms of the chi-square survival
  function for a whole number of degrees of freedom, solved by Newton's method to the last
  bit), so that preparing measurements imports no scipy (``roboloc run`` starts faster).

docs/reliability.md lists both with their defaults and what they count.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from statistics import NormalDist

import numpy as np
import numpy.typing as npt

from roboloc.core import _prep_kernels as _prep
from roboloc.core.layout import StateLayout
from roboloc.errors import ConfigError

__all__ = [
    "PLAUSIBILITY_VARIABLES",
    "DefaultGate",
    "Plausibility",
    "chi_square_isf",
    "gate_sigmas",
]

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
    if _OWN_PROBABILITIES[0] <= probability <= _OWN_PROBABILITIES[1] and size <= _OWN_SIZES:
        return math.sqrt(chi_square_isf(probability, size))
    from scipy.special import chdtri  # beyond the range checked against it (rare settings)

    return math.sqrt(float(chdtri(size, probability)))


#: where :func:`chi_square_isf` is used (checked against scipy to 1e-13 relative there)
_OWN_PROBABILITIES = (1e-100, 0.9)
_OWN_SIZES = 100


def _log_survival(x: float, k: int) -> float:
    """``log P(X > x)`` for ``X`` chi-square with ``k`` (a whole number) degrees of freedom:
    with ``h = x / 2``, ``exp(-h) sum_{j < k/2} h^j / j!`` for an even ``k``, and
    ``erfc(sqrt(h)) + exp(-h) sum_{j < (k-1)/2} h^(j+1/2) / Gamma(j + 3/2)`` for an odd one
    (sums of positive terms: no cancellation)."""
    h = 0.5 * x
    if k % 2 == 0:
        term = total = 1.0
        for j in range(1, k // 2):
            term *= h / j
            total += term
        return -h + math.log(total)
    root = math.sqrt(h)
    term = root / _GAMMA_3_2
    total = 0.0
    for j in range((k - 1) // 2):
        if j:
            term *= h / (j + 0.5)
        total += term
    return math.log(math.erfc(root) + math.exp(-h) * total)


_GAMMA_3_2 = math.sqrt(math.pi) / 2.0


def chi_square_isf(probability: float, size: int) -> float:
    """The ``x`` that a chi-square variable of ``size`` degrees of freedom exceeds with
    ``probability`` (0 < probability < 1): Newton's method on ``log P(X > x)`` from the
    Wilson-Hilferty approximation, within a few ulps of scipy's ``chi2.isf`` for
    probabilities from 1e-100 to 0.9 and up to 100 degrees of freedom (less accurate for a
    probability near 1, where ``log P`` is near 0).

    Raises:
        ConfigError: for a probability outside (0, 1) or a size below 1.
    """
    if not 0.0 < probability < 1.0:
        raise ConfigError(f"The 'probability' parameter must be in (0, 1). Got {probability!r}.")
    if size < 1:
        raise ConfigError(f"The 'size' parameter must be at least 1. Got {size!r}.")
    target = math.log(probability)
    a = 0.5 * size
    log_norm = a * math.log(2.0) + math.lgamma(a)
    z = -NormalDist().inv_cdf(probability)
    c = 2.0 / (9.0 * size)
    x = max(size * max(1.0 - c + z * math.sqrt(c), 0.0) ** 3, 1e-3)
    for _ in range(200):
        log_q = _log_survival(x, size)
        # d/dx log Q = -f(x) / Q(x), f the density
        slope = -math.exp((a - 1.0) * math.log(x) - 0.5 * x - log_norm - log_q)
        following = x - (log_q - target) / slope
        if following <= 0.0:
            following = 0.5 * x
        if abs(following - x) <= 1e-16 * x:
            return following
        x = following
    return x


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
