"""roboloc tune on a simulated fleet, and roboloc batch's speed-up from 1 to 2 workers.

The fleet: 12 logs, three seeds of each of four shipped scenarios that share one robot's
sensors (wheel odometry, IMU, 5 Hz position fixes with multipath): ``gradual_turns``,
``straight_sharp_turns``, ``wheel_slip`` and ``gps_outage``, each cut to its first
``--seconds`` of motion (default 45 s) to keep the benchmark's wall time modest.  The start
configuration is ``examples/sim/gradual_turns.yaml``, whose process noise is the peer's
default.  :func:`roboloc.fleet.tune` searches the process noise of x, y, yaw, vx and vyaw,
the fixes' gate and the covariance scales of the wheel odometry and the fixes (0.1-10) on 8
logs (``--trials``, TPE, seed 0) with the mean ATE RMSE against the logs' ground truth as the
objective; the 4 others (one per scenario) are held out.  The
issue's target: the held-out mean ATE at least 20 % below the start configuration's.

Then :func:`roboloc.fleet.batch` over 8 logs (seeds 1 and 2 of each scenario, as shipped unless
``--batch-seconds`` cuts them) with 1 and 2 local workers, ``--repeat`` times each; the median
wall times (each including the cluster's start) and the speed-up (target >= 1.7x on 2 cores).
The batch logs are full length because a 45 s log runs in about a second, and then the
workers' start, not the runs, is what is timed.

Nothing is asserted.  Run: ``.venv/bin/python benchmarks/bench_tune.py [--trials N]
[--twist-gate] [--skip-tune | --skip-batch]``.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import os
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from roboloc.fleet import batch, tune
from roboloc.sim import get_scenario, simulate, write_log
from roboloc.sim.trajectory import Kidnap, Motion

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "examples" / "sim" / "gradual_turns.yaml"
SCENARIOS = ("gradual_turns", "straight_sharp_turns", "wheel_slip", "gps_outage")
PNC = "process_noise_covariance"
SPEC = (
    f"{PNC}.x=1e-5:1,{PNC}.y=1e-5:1,{PNC}.yaw=1e-6:1,{PNC}.vx=1e-5:1,{PNC}.vyaw=1e-5:1,"
    "pose0_rejection_threshold=2:30,odom0_covariance_scale,pose0_covariance_scale"
)
#: ``--twist-gate``: also the wheel odometry's twist gate (unset in the start file) and the ax
#: process noise, the two values that let a filter reject a wheel slip (docs/fleet.md)
TWIST_GATE = f",{PNC}.ax=1e-6:1,odom0_twist_rejection_threshold=2:30"


def _cut(motion: tuple[Motion | Kidnap, ...], seconds: float) -> tuple[Motion | Kidnap, ...]:
    out: list[Motion | Kidnap] = []
    left = seconds
    for segment in motion:
        if left <= 0.0:
            break
        if isinstance(segment, Kidnap):
            out.append(segment)
            continue
        out.append(dataclasses.replace(segment, duration_s=min(segment.duration_s, left)))
        left -= segment.duration_s
    return tuple(out)


def fleet(folder: Path, seconds: float) -> tuple[list[str], list[str]]:
    """(tune logs, held-out logs): seeds 1, 2 of each scenario to tune on, seed 3 held out."""
    tune_logs: list[str] = []
    held: list[str] = []
    for name in SCENARIOS:
        base = get_scenario(name)
        motion = base.motion
        if not isinstance(motion, tuple):
            raise SystemExit(f"scenario {name} is not scripted")
        scenario = dataclasses.replace(base, motion=_cut(motion, seconds))
        for seed in (1, 2, 3):
            path = folder / f"{name}_{seed}.bag"
            write_log(path, simulate(scenario, np.random.default_rng(100 * seed + len(name))))
            (held if seed == 3 else tune_logs).append(str(path))
    return tune_logs, held


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=24)
    parser.add_argument("--seconds", type=float, default=45.0)
    parser.add_argument("--skip-batch", action="store_true")
    parser.add_argument("--skip-tune", action="store_true")
    parser.add_argument(
        "--twist-gate",
        action="store_true",
        help="also search ax's process noise and odom0's twist gate",
    )
    parser.add_argument(
        "--batch-seconds", type=float, default=math.inf,
        help="length of the batch logs (default: the scenarios as shipped, 60-120 s)",
    )  # fmt: skip
    parser.add_argument("--repeat", type=int, default=3, help="timed batch runs per worker count")
    args = parser.parse_args()
    print(f"machine load (1 min) at start: {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    with tempfile.TemporaryDirectory(prefix="bench_tune_") as tmp:
        folder = Path(tmp)
        if not args.skip_tune:
            spec = SPEC + TWIST_GATE if args.twist_gate else SPEC
            _tune_rows(folder / "tune", args.seconds, args.trials, spec)
        if not args.skip_batch:
            _batch_rows(folder / "batch", args.batch_seconds, args.repeat)
    print(f"machine load (1 min) at end: {os.getloadavg()[0]:.1f}")


def _tune_rows(folder: Path, seconds: float, trials: int, spec: str) -> None:
    folder.mkdir()
    tune_logs, held = fleet(folder, seconds)
    logs = tune_logs + held
    started = time.perf_counter()
    result = tune(
        CONFIG, logs, references=logs, params=spec, trials=trials, holdout=len(held),
        output=folder / "tuned.yaml", seed=0, workers=2, progress=False,
    )  # fmt: skip
    wall = time.perf_counter() - started
    assert result.holdout_original is not None and result.holdout_tuned is not None
    gain = 1.0 - result.holdout_tuned / result.holdout_original
    size = f"{len(tune_logs)} tune + {len(held)} held-out logs, {seconds:g} s each"
    print(f"| fleet | {size} |")
    print("| --- | --- |")
    print(f"| trials | {len(result.objectives)} (TPE, seed 0, 2 workers) |")
    start = "-" if result.start_objective is None else f"{result.start_objective:.4f}"
    print(f"| tune objective: start / best (mean ATE, m) | {start} / "
          f"{result.best_objective:.4f} |")  # fmt: skip
    done = [v for v in result.objectives if v is not None]
    best = [min(done[: k + 1]) for k in range(3, len(done), 4)]
    print(f"| best so far after every 4 completed trials | {', '.join(f'{v:.4f}' for v in best)} |")
    print(f"| held-out mean ATE: start / tuned (m) | {result.holdout_original:.4f} / "
          f"{result.holdout_tuned:.4f} ({100 * gain:.1f} % lower; target 20 %) |")  # fmt: skip
    print(f"| tune wall time | {wall:.0f} s |")
    for name, value in result.best_values.items():
        print(f"| tuned {name} | {value:.4g} |")
    for name, value in result.importances.items():
        print(f"| importance {name} | {value:.2f} |")


def _batch_rows(folder: Path, seconds: float, repeat: int) -> None:
    """8 logs (seeds 1 and 2 of each scenario), timed ``repeat`` times with 1 and 2 workers;
    each time includes the local cluster's start.  The median of each is compared."""
    folder.mkdir()
    tune_logs, _ = fleet(folder, seconds)
    eight = tune_logs[:8]
    times: dict[int, list[float]] = {1: [], 2: []}
    for attempt in range(repeat):
        for workers in (1, 2):
            started = time.perf_counter()
            run = batch(CONFIG, eight, out_dir=folder / f"batch{workers}_{attempt}",
                        workers=workers, progress=False, plots=False)  # fmt: skip
            times[workers].append(time.perf_counter() - started)
            if run.failed:
                raise SystemExit(f"batch failed: {[r.error for r in run.failed]}")
    length = "as shipped" if math.isinf(seconds) else f"{seconds:g} s each"
    one, two = statistics.median(times[1]), statistics.median(times[2])
    print(f"| batch, 8 logs ({length}) | median of {repeat} runs |")
    print("| --- | --- |")
    print(f"| 1 worker | {one:.1f} s ({', '.join(f'{t:.1f}' for t in times[1])}) |")
    print(f"| 2 workers | {two:.1f} s ({', '.join(f'{t:.1f}' for t in times[2])}) |")
    print(f"| speed-up | {one / two:.2f}x (target >= 1.7x) |")


if __name__ == "__main__":
    main()
