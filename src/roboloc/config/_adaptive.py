"""The adaptive-noise and divergence-recovery keys (docs/adaptive.md), checked once here.

Per sensor: ``<name>_adaptive_noise`` (false), ``<name>_adaptive_noise_window`` (50
measurements), ``<name>_adaptive_noise_bounds`` ([0.1, 100]) and
``<name>_adaptive_noise_estimator`` ("nis": one scale per source, or "rows": one per row).
Per filter: ``adaptive_process_noise`` (false), ``adaptive_process_noise_window`` (200),
``adaptive_process_noise_bounds`` ([0.1, 10]), ``adaptive_process_noise_estimator`` ("nis",
"whiteness" or "position"); ``divergence_recovery`` (false),
``divergence_window`` (10 measurements), ``divergence_probability`` (1e-4).
"""

from __future__ import annotations

from collections.abc import Mapping

from roboloc.core.adaptive import ESTIMATORS, SENSOR_ESTIMATORS, AdaptiveNoise, DivergenceSettings

from . import _values as v
from ._values import Where

__all__ = [
    "ADAPTIVE_FILTER_KEYS",
    "DEFAULT_ADAPTIVE_NOISE",
    "DEFAULT_ADAPTIVE_PROCESS_NOISE",
    "DEFAULT_DIVERGENCE",
    "adaptive_noise_of_sensor",
    "adaptive_process_noise",
    "divergence_settings",
]

#: A sensor's measurement-noise scale: memory of 50 measurements, bounds [0.1, 100].
DEFAULT_ADAPTIVE_NOISE = AdaptiveNoise()
#: The process-noise scale: memory of 200 measurements (it pools every trusted sensor), bounds
#: [0.1, 10].
DEFAULT_ADAPTIVE_PROCESS_NOISE = AdaptiveNoise(window=200, lower=0.1, upper=10.0)
#: The divergence monitor: the last 10 measurements of a source, a chi-square test at 1e-4.
DEFAULT_DIVERGENCE = DivergenceSettings()

#: The node-wide keys (the sensors' suffixes are in ``sensor_kinds.ADAPTIVE_NOISE_SUFFIXES``).
ADAPTIVE_FILTER_KEYS: tuple[str, ...] = (
    "adaptive_process_noise",
    "adaptive_process_noise_window",
    "adaptive_process_noise_bounds",
    "adaptive_process_noise_estimator",
    "divergence_recovery",
    "divergence_window",
    "divergence_probability",
)


def _estimator(
    where: Where,
    params: Mapping[str, object],
    prefix: str,
    default: AdaptiveNoise,
    estimators: tuple[str, ...] = ("nis",),
) -> AdaptiveNoise | None:
    """``<prefix>``, ``<prefix>_window``, ``<prefix>_bounds`` and (where ``estimators`` offers
    more than one) ``<prefix>_estimator``: the estimator, or None when ``<prefix>`` is false
    (its other keys are still checked)."""
    on = v.flag(where, prefix, params.get(prefix, False))
    key = f"{prefix}_window"
    window = v.integer(where, key, params.get(key, default.window), minimum=2)
    key = f"{prefix}_bounds"
    lower, upper = default.lower, default.upper
    if key in params:
        bounds = v.number_vector(
            where, key, params[key], (2,), "a list of 2 numbers [lower, upper]"
        )
        lower, upper = float(bounds[0]), float(bounds[1])
        if not (0.0 < lower <= upper):
            raise where.error(
                f"The '{key}' parameter must be two numbers 0 < lower <= upper. "
                f"Got [{lower:g}, {upper:g}]."
            )
    estimator = default.estimator
    key = f"{prefix}_estimator"
    if key in params:
        value = params[key]
        if not isinstance(value, str) or value not in estimators:
            raise where.error(
                f"The '{key}' parameter must be one of {', '.join(estimators)}. Got {value!r}."
            )
        estimator = value
    if not on:
        return None
    return AdaptiveNoise(
        window=window, lower=lower, upper=upper, outlier=default.outlier, estimator=estimator
    )


def adaptive_noise_of_sensor(
    where: Where, params: Mapping[str, object], name: str
) -> AdaptiveNoise | None:
    """The sensor's measurement-noise estimator (``<name>_adaptive_noise``), or None."""
    return _estimator(
        where, params, f"{name}_adaptive_noise", DEFAULT_ADAPTIVE_NOISE, SENSOR_ESTIMATORS
    )


def adaptive_process_noise(where: Where, params: Mapping[str, object]) -> AdaptiveNoise | None:
    """The process-noise estimator (``adaptive_process_noise``), or None."""
    return _estimator(
        where, params, "adaptive_process_noise", DEFAULT_ADAPTIVE_PROCESS_NOISE, ESTIMATORS
    )


def divergence_settings(where: Where, params: Mapping[str, object]) -> DivergenceSettings | None:
    """The divergence monitor (``divergence_recovery``), or None."""
    on = v.flag(where, "divergence_recovery", params.get("divergence_recovery", False))
    default = DEFAULT_DIVERGENCE
    window = v.integer(
        where, "divergence_window", params.get("divergence_window", default.window), minimum=1
    )
    probability = v.number(
        where,
        "divergence_probability",
        params.get("divergence_probability", default.probability),
        positive=True,
        maximum=0.1,
    )
    if not on:
        return None
    return DivergenceSettings(
        window=window, probability=probability, max_inflation=default.max_inflation
    )
