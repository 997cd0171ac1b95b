"""Yaw-rate tracking with and without angular acceleration in the state, on spin_up logs.

The spin_up scenario ramps the yaw rate (up to 1.5 rad/s, over to -1.5 and down) with 10 Hz
wheel odometry as the only rate sensor.  Each log runs twice: with
``examples/angular_acceleration/spin_up_peer.yaml`` (robot_localization's 15 variables,
two_d_mode) and with ``examples/sim/spin_up.yaml`` (the planar state plus ``ayaw``).  The
table prints the yaw-rate RMSE (rad/s) at every estimate against the simulated truth, and the
position ATE (m), over ramp rates and seeds that differ from the one the example's noise was
chosen on (0.25 rad/s^2, seed 1; marked).  Nothing is asserted.
Run: ``.venv/bin/python benchmarks/bench_angular_acceleration.py``.
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np

from roboloc.config import FilterConfig, load_filter_config
from roboloc.eval import signal_rmse
from roboloc.localize.runner import run_log
from roboloc.sim import SimulatedRun, simulate, write_log
from roboloc.sim.scenarios import spin_up_scenario

ROOT = Path(__file__).resolve().parents[1]
PEER = ROOT / "examples" / "angular_acceleration" / "spin_up_peer.yaml"
WITH_AYAW = ROOT / "examples" / "sim" / "spin_up.yaml"
CASES = [(0.25, 1), (0.1, 2), (0.1, 3), (0.25, 2), (0.25, 3), (0.6, 2), (0.6, 3), (1.0, 4)]


def tracking(config: FilterConfig, run: SimulatedRun, log: Path) -> tuple[float, float]:
    """Yaw-rate RMSE (rad/s) and position RMSE (m) of one run against the truth."""
    result = run_log(config, log)
    t = np.array([e.stamp for e in result.estimates]) - run.start_ns * 1e-9
    state = np.array([e.select(("x", "y", "vyaw"))[0] for e in result.estimates])
    truth = run.truth
    rate = signal_rmse(t, state[:, 2], truth.t, truth.wz)
    dx = state[:, 0] - np.interp(t, truth.t, truth.x)
    dy = state[:, 1] - np.interp(t, truth.t, truth.y)
    return rate, float(np.sqrt(np.mean(dx * dx + dy * dy)))


def main() -> None:
    peer, ayaw = load_filter_config(PEER), load_filter_config(WITH_AYAW)
    print("| ramp (rad/s^2) | seed | yaw-rate RMSE, 15 variables | with ayaw | ATE 15 | ATE ayaw |")
    print("|---|---|---|---|---|---|")
    with tempfile.TemporaryDirectory() as folder:
        for accel, seed in CASES:
            run = simulate(spin_up_scenario(accel), np.random.default_rng(seed))
            log = Path(folder) / f"spin_up_{accel}_{seed}.bag"
            write_log(log, run)
            r15, a15 = tracking(peer, run, log)
            r18, a18 = tracking(ayaw, run, log)
            mark = " (tuned on)" if (accel, seed) == CASES[0] else ""
            print(f"| {accel:g}{mark} | {seed} | {r15:.4f} | {r18:.4f} | {a15:.3f} | {a18:.3f} |")


if __name__ == "__main__":
    main()
