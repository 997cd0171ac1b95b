"""The smoothed covariance is the error's: a Monte-Carlo check over many seeds.

One run of the ``consistency`` scenario (the filter's noise is the simulator's) gives one mean
NEES, whose errors are correlated over seconds, more so after smoothing: on the demo's 300 s
run the filter's and the RTS mean NEES scatter over seeds with a standard deviation of about
0.5 around 2, so which of the two is nearer 2 on one seed says nothing about the smoother.
Averaged over independent seeds it does: if the smoothed covariance is right, the seeds' mean
of the RTS mean NEES is 2 within its standard error (docs/smoothing.md, "Figures").  The check
has the power to see a wrong covariance: the same errors against the covariance doubled or
halved fall outside.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from roboloc.config import load_filter_config
from roboloc.core.state import Gaussian
from roboloc.localize.runner import run_log
from roboloc.localize.smooth import smooth_log
from roboloc.sim import RandomWalk, SimulatedRun, get_scenario, simulate, write_log

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"
SEEDS = range(20)
DURATION_S = 20.0
#: how many standard errors of the seeds' mean the mean NEES may be from its dof (2)
WIDTH = 3.0


def _mean_nees(estimates: list[Gaussian], run: SimulatedRun, scale: float) -> float:
    """The mean position NEES of ``estimates`` against the truth, with the covariance
    multiplied by ``scale``."""
    t = np.array([e.stamp for e in estimates]) - run.start_ns * 1e-9
    truth_x = np.interp(t, run.truth.t, run.truth.x)
    truth_y = np.interp(t, run.truth.t, run.truth.y)
    values = []
    for k, estimate in enumerate(estimates):
        if not run.truth.t[0] <= t[k] <= run.truth.t[-1]:
            continue
        mean, cov = estimate.select(("x", "y"))
        error = mean - np.array([truth_x[k], truth_y[k]])
        values.append(float(error @ np.linalg.solve(scale * cov, error)))
    assert values
    return float(np.mean(values))


@pytest.fixture(scope="module")
def nees(tmp_path_factory: pytest.TempPathFactory) -> dict[str, np.ndarray]:
    """Per seed: the filter's and the RTS mean NEES (and RTS's with its covariance doubled
    and halved) on a 20 s run of the consistency scenario."""
    scenario = get_scenario("consistency")
    if not isinstance(scenario.motion, RandomWalk):
        raise TypeError(f"The consistency scenario is a random walk. Got {scenario.motion!r}.")
    short = dataclasses.replace(
        scenario, motion=dataclasses.replace(scenario.motion, duration_s=DURATION_S)
    )
    config = load_filter_config(EXAMPLES / "sim" / "consistency.yaml")
    folder = tmp_path_factory.mktemp("consistency")
    out: dict[str, list[float]] = {"filter": [], "rts": [], "rts_x2": [], "rts_x0.5": []}
    for seed in SEEDS:
        run = simulate(short, np.random.default_rng(seed))
        log = folder / f"seed{seed}.bag"
        write_log(log, run)
        out["filter"].append(_mean_nees(run_log(config, log).estimates, run, 1.0))
        smoothed = smooth_log(config, log, method="rts").estimates
        out["rts"].append(_mean_nees(smoothed, run, 1.0))
        out["rts_x2"].append(_mean_nees(smoothed, run, 2.0))
        out["rts_x0.5"].append(_mean_nees(smoothed, run, 0.5))
    return {key: np.array(values) for key, values in out.items()}


def _off_by(values: np.ndarray) -> float:
    """How many standard errors the seeds' mean is from the position NEES's dof, 2."""
    standard_error = float(np.std(values, ddof=1)) / math.sqrt(values.shape[0])
    return abs(float(np.mean(values)) - 2.0) / standard_error


def test_the_smoothed_nees_averaged_over_seeds_is_its_dof(nees: dict[str, np.ndarray]) -> None:
    assert _off_by(nees["rts"]) <= WIDTH, nees["rts"]
    assert _off_by(nees["filter"]) <= WIDTH, nees["filter"]  # the filter too: the setup is right


def test_a_wrong_smoothed_covariance_would_be_seen(nees: dict[str, np.ndarray]) -> None:
    assert _off_by(nees["rts_x2"]) > WIDTH, nees["rts_x2"]
    assert _off_by(nees["rts_x0.5"]) > WIDTH, nees["rts_x0.5"]
