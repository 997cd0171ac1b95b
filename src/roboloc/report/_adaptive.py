"""The demo's adaptive setting: one for every scenario, applied to its shipped config.

``roboloc demo`` fuses every scenario twice: with its configuration as shipped (the fixed-noise
figures of the README's table) and with :func:`with_adaptive_noise` applied to it, the same
for every scenario (no per-scenario tuning); docs/adaptive.md shows both side by side.
"""

from __future__ import annotations

import dataclasses
from typing import Any

from roboloc.config import FilterConfig
from roboloc.config._adaptive import DEFAULT_ADAPTIVE_NOISE, DEFAULT_DIVERGENCE
from roboloc.core.adaptive import AdaptiveNoise
from roboloc.eval.evaluate import Evaluation
from roboloc.localize.runner import RunResult

__all__ = [
    "ADAPTIVE_PROCESS_NOISE",
    "ADAPTIVE_SENSOR_KINDS",
    "adaptive_figures",
    "with_adaptive_noise",
]

#: The sensor kinds whose measurement noise the demo's setting adapts: none.  Measured on the
#: eight scenarios (docs/adaptive.md, "In the demo"), adapting the wheel odometry's noise takes
#: it out of the divergence monitor and gave back the figures of the fixed noise.
ADAPTIVE_SENSOR_KINDS: frozenset[str] = frozenset()
#: The demo's process-noise scale: the position estimator over 15 fixes, bounds [0.01, 10]
#: (docs/adaptive.md, "In the demo"): a scale on the position block of ``Q`` only, learnt from
#: the fused fixes' NIS.  The NIS estimator over every trusted sensor fell to its lower bound,
#: after which the filter followed neither the kidnap nor the slip (the IMU's and the
#: odometry's unmodelled errors); the whiteness estimator's fixed point is biased by the
#: odometry's scale error (a drift that reads as too little process noise).  A window of 10
#: fixes makes the kidnap's NEES worse than the fixed noise's on seeds 1-3; of 5, 10, 15, 20
#: and 50 fixes, 15 is the shortest that did not.
ADAPTIVE_PROCESS_NOISE: AdaptiveNoise | None = AdaptiveNoise(
    window=15, lower=0.01, upper=10.0, estimator="position"
)


def with_adaptive_noise(config: FilterConfig) -> FilterConfig:
    """``config`` with the demo's adaptive setting: the documented defaults of
    ``<sensor>_adaptive_noise`` on each sensor of :data:`ADAPTIVE_SENSOR_KINDS`, the process
    noise scale :data:`ADAPTIVE_PROCESS_NOISE`, and ``divergence_recovery``."""
    sensors = tuple(
        dataclasses.replace(s, adaptive_noise=DEFAULT_ADAPTIVE_NOISE)
        if s.kind in ADAPTIVE_SENSOR_KINDS
        else s
        for s in config.sensors
    )
    return dataclasses.replace(
        config,
        sensors=sensors,
        adaptive_process_noise=ADAPTIVE_PROCESS_NOISE,
        divergence=DEFAULT_DIVERGENCE,
    )


def adaptive_figures(
    evaluation: Evaluation, result: RunResult, kidnap: dict[str, Any] | None
) -> dict[str, Any]:
    """What the demo reports of the adaptive run: ATE, NEES against its bounds, the kidnap
    recovery, the divergences recovered and the scales at the end."""
    test = evaluation.nees_position_test
    scales = result.extra.get("noise_scales", {})
    return {
        "ate_rmse_m": evaluation.ate.rmse,
        "ate_max_m": float(evaluation.ate.errors.max()) if evaluation.ate.errors.size else None,
        "nees_position_mean": None if test is None else test.mean,
        "nees_position_bounds": None if test is None else [test.lower, test.upper],
        "nees_position_within": None if test is None else test.within,
        "kidnap_recovery_time_s": None if kidnap is None else kidnap["recovery_time_s"],
        "divergences": result.fusion.divergences,
        "noise_scales": {
            source: value
            for source, (_, value) in (scales.items() if isinstance(scales, dict) else ())
        },
        "process_noise_scale": result.extra.get("process_noise_scale"),
    }
