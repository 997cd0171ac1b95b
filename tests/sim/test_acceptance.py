"""The issue's checks on every shipped scenario, through the demo's code path (no plots).

Simulate -> roboloc run's code path with the shipped config -> evaluation from the written logs:

* the fused ATE is at most half the raw wheel odometry's;
* after the kidnap the estimate is back within 1 m within 10 s of the first absolute fix;
* with the filter's noise equal to the simulator's, the mean position NEES is inside its 95 %
  chi-square bounds.

One scenario per test, with the demo's default seed.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from roboloc.report.demo import evaluate_scenario
from roboloc.sim import SCENARIOS


@pytest.mark.parametrize("name", list(SCENARIOS))
def test_scenario_checks(name: str, tmp_path: Path) -> None:
    report = evaluate_scenario(name, tmp_path, seed=1, plots=False)
    checks = report.checks
    assert checks["fused_ate_at_most_half_odometry"], (
        report.fused.ate.rmse,
        report.odometry.ate.rmse,
    )
    if name == "kidnap":
        assert report.kidnap is not None
        assert checks["kidnap_recovered_within_10s"], report.kidnap
    if name == "consistency":
        test = report.fused.nees_position_test
        assert test is not None
        assert checks["nees_position_within_95_bounds"], test
    summary = report.to_dict()
    for key in ("name", "ate_rmse_fused_m", "ate_rmse_odometry_m", "final_error_m",
                "nees_position_mean"):  # fmt: skip
        assert summary[key] is not None
