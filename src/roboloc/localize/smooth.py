"""Offline smoothing: the filter's forward pass over a log, then a backward pass.

:func:`smooth_log` runs :func:`~roboloc.localize.runner.run_log` with a
:class:`~roboloc.core.smoother.StepRecorder` on the filter, then the Rauch-Tung-Striebel backward
pass (:func:`~roboloc.core.smoother.rts_smooth`) over every segment between resets, and, with
``method="batch"``, the full-log optimisation (:func:`~roboloc.core.batch.batch_smooth`) of
every segment from its RTS result.  It returns the run's estimates with their smoothed means and
covariances: the same stamps, layout, summary counts and outputs as ``roboloc run``.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Iterable
from typing import Literal

from roboloc.config import FilterConfig
from roboloc.core.batch import batch_smooth
from roboloc.core.fusion import OutcomeCallback
from roboloc.core.process import Omnidirectional
from roboloc.core.smoother import SmoothedState, StepRecorder, rts_smooth
from roboloc.core.state import Gaussian
from roboloc.errors import ConfigError, DataError
from roboloc.localize.runner import RunResult, StaticTf, build_filter, run_log

__all__ = ["SMOOTHING_METHODS", "SmoothingMethod", "smooth_log"]

SmoothingMethod = Literal["rts", "batch"]
SMOOTHING_METHODS: tuple[SmoothingMethod, ...] = ("rts", "batch")


def smooth_log(
    config: FilterConfig,
    log_path: str | os.PathLike[str],
    *,
    method: str = "rts",
    static_transforms: Iterable[StaticTf] = (),
    progress: Callable[[int, int], None] | None = None,
    on_outcome: OutcomeCallback | None = None,
) -> RunResult:
    """Fuse a log forward and smooth it backward; the run's estimates, smoothed.

    ``method`` is ``"rts"`` (the backward pass) or ``"batch"`` (the full-log optimisation,
    started from the RTS result).  ``extra["smoothing"]`` of the result holds the method, the
    number of recorded steps and segments, the wall time of the backward pass (for ``batch``:
    RTS and optimisation), how many estimates had no recorded state to smooth (they keep their
    filtered values; 0 unless a replay rewound past them), and for ``batch`` the solver's
    iterations and its cost (negative log posterior) before and after, summed over segments.
    ``on_outcome`` sees the forward pass's measurements, as with :func:`run_log`.

    Raises:
        ConfigError: for a method other than those of :data:`SMOOTHING_METHODS`, or a
            configuration with ``process_model: imu``.
        DataError: as :func:`run_log`, and when no measurement could be fused.
        NumericalError: when a backward pass or the batch problem cannot be solved.
    """
    if method not in SMOOTHING_METHODS:
        raise ConfigError(
            f"The smoothing method must be one of {', '.join(SMOOTHING_METHODS)}. Got {method!r}."
        )
    if config.process_model != "omni":
        raise ConfigError(
            f"Smoothing needs the omni process model ({config.source} has process_model "
            f"{config.process_model!r}): the backward pass re-linearises the omnidirectional "
            "kinematics, not the IMU-driven error state."
        )
    recorder = StepRecorder(measurements=method == "batch")
    result = run_log(
        config,
        log_path,
        static_transforms=static_transforms,
        progress=progress,
        on_outcome=on_outcome,
        observer=recorder,
    )
    final = result.final
    if final is None:
        raise DataError(
            f"No measurement of {log_path} could be fused, so there is nothing to smooth."
        )
    started = time.perf_counter()
    recorder.finish(final.stamp, final.x, final.P)
    model = Omnidirectional(final.layout)
    smoothed: dict[float, SmoothedState] = {}
    solver = {"iterations": 0, "initial_cost": 0.0, "final_cost": 0.0}
    density = None
    if method == "batch":
        filt = build_filter(config)
        density = model.noise_density(filt.Q, filt.bias_noise)
    wanted = {e.stamp for e in result.estimates}
    wanted.add(final.stamp)
    keep = None if density is not None else wanted.__contains__
    for segment in recorder.segments:
        states = rts_smooth(segment, model, keep=keep)
        if density is not None and states:
            batch = batch_smooth(
                segment, model, density, states, dynamic=config.dynamic_process_noise_covariance
            )
            states = batch.states
            solver["iterations"] += batch.iterations
            solver["initial_cost"] += batch.initial_cost
            solver["final_cost"] += batch.final_cost
        for state in states:
            smoothed[state.stamp] = state
    estimates: list[Gaussian] = []
    unsmoothed = 0
    for estimate in result.estimates:
        found = smoothed.get(estimate.stamp)
        if found is None:
            unsmoothed += 1
            estimates.append(estimate)
            continue
        estimates.append(Gaussian(estimate.stamp, found.x, found.P, estimate.layout))
    last = smoothed.get(final.stamp)
    smoothed_final = final if last is None else Gaussian(final.stamp, last.x, last.P, final.layout)
    backward_s = time.perf_counter() - started
    extra = dict(result.extra)
    info: dict[str, object] = {
        "method": method,
        "steps": recorder.steps,
        "segments": sum(1 for s in recorder.segments if s.steps),
        "backward_s": backward_s,
        "unsmoothed_estimates": unsmoothed,
    }
    if method == "batch":
        info.update(solver)
    extra["smoothing"] = info
    return RunResult(
        estimates=estimates,
        final=smoothed_final,
        topics=result.topics,
        fusion=result.fusion,
        log_duration_s=result.log_duration_s,
        data_duration_s=result.data_duration_s,
        wall_s=result.wall_s + backward_s,
        messages=result.messages,
        extra=extra,
    )
