"""The IMU's bias blocks (and zero-velocity updates) against the peer's 15 variables, on the
simulator's imu_bias and parked scenarios.

Each scenario runs with its shipped configuration (``examples/sim/imu_bias.yaml``: the bias
blocks; ``examples/sim/parked.yaml``: the bias blocks and zero-velocity updates), with its
peer-equivalent one (``examples/sim/<name>_peer.yaml``) and, for imu_bias, with the IMU-driven
model and the bias states (``examples/sim/imu_bias_imu.yaml``), on the same messages, through the
demo's code path (:func:`roboloc.report.demo.evaluate_scenario`), for a few seeds.  The table
prints the map-frame ATE (m), the heading RMSE (deg), the mean position NEES with its 95 %
bounds, and for the bias rows the final gyro z bias estimate against the simulator's truth
(deg/s, +- one sigma), whether it is within 3 sigma, and the share of all estimates whose gyro
z bias is within 3 sigma of the truth at that time.  Nothing is asserted.
Run: ``.venv/bin/python benchmarks/bench_imu_bias.py``.
"""

from __future__ import annotations

import math
import tempfile
from pathlib import Path

import numpy as np

from roboloc.report.demo import ScenarioReport, evaluate_scenario

SEEDS = (1, 2, 3)
SCENARIOS = ("imu_bias", "parked")
_BIAS = "imu0_gyro_bias_z"


def _bias_columns(report: ScenarioReport) -> str:
    truth = report.run.imu_bias
    estimates = report.result.estimates
    if truth is None or not estimates or not estimates[-1].layout.has(_BIAS):
        return "- | - | -"
    at = estimates[-1].layout.index(_BIAS)
    t = np.array([e.stamp for e in estimates]) - report.run.start_ns * 1e-9
    b = np.array([e.x[at] for e in estimates])
    sigma = np.sqrt(np.array([e.P[at, at] for e in estimates]))
    true_b = np.interp(t, truth.t_s, truth.gyro_radps[:, 2])
    inside = np.abs(b - true_b) <= 3.0 * sigma
    final = (
        f"{math.degrees(b[-1]):.3f} +- {math.degrees(sigma[-1]):.3f} "
        f"(truth {math.degrees(true_b[-1]):.3f})"
    )
    return f"{final} | {'yes' if inside[-1] else 'no'} | {100.0 * float(np.mean(inside)):.0f} %"


def _row(name: str, seed: int, folder: Path) -> str:
    report = evaluate_scenario(name, folder / f"{name}_{seed}", seed=seed, plots=False)
    nees = report.fused.nees_position_test
    nees_text = "-" if nees is None else f"{nees.mean:.2f} [{nees.lower:.2f}, {nees.upper:.2f}]"
    return (
        f"| {name} | {seed} | {report.fused.ate.rmse:.3f} | {report.fused.heading_rmse_deg:.2f} "
        f"| {nees_text} | {_bias_columns(report)} |"
    )


def main() -> None:
    print(
        "| scenario | seed | ATE (m) | heading RMSE (deg) | NEES x,y [95 %] | final gyro z bias "
        "(deg/s) | within 3 sigma | estimates within 3 sigma |"
    )
    print("|---|---|---|---|---|---|---|---|")
    with tempfile.TemporaryDirectory() as tmp:
        for base in SCENARIOS:
            for seed in SEEDS:
                driven = ("imu_bias_imu",) if base == "imu_bias" else ()  # process_model: imu
                for name in (base, f"{base}_peer", *driven):
                    print(_row(name, seed, Path(tmp)), flush=True)


if __name__ == "__main__":
    main()
