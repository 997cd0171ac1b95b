"""Figures on the real datasets: convert, run EKF / UKF / dead reckoning, evaluate against truth.

Prints one table (dataset, filter, ATE RMSE, max error, RPE over 1 s, mean NEES of x, y, wall
time of the run, the bias states' final estimates).  Each dataset is converted with its loader's
default configuration into a temporary folder; the ATE is roboloc.eval's, without alignment,
over the span the truth covers.  "Dead reckoning" is the same configuration with only the
odometry / wheel sensor; "no bias states" the configuration with its bias estimation turned off;
"+ RTS smoother" the same filter with ``roboloc smooth``'s backward pass, "+ batch" with its
full-log optimisation (``--method batch``).
Nothing is asserted.
Run: ``.venv/bin/python benchmarks/bench_datasets.py``.
"""

from __future__ import annotations

import dataclasses
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from roboloc.config import FilterConfig, FilterType, load_filter_config
from roboloc.datasets import Conversion, convert_labyrinth, convert_mrclam, convert_plaza
from roboloc.errors import RobolocError
from roboloc.eval import Trajectory, evaluate, read_trajectory
from roboloc.localize.runner import RunResult, run_log
from roboloc.localize.smooth import smooth_log

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"
#: name, source, converter, truth association tolerance (s)
DATASETS: list[tuple[str, Path, Callable[[Path], Conversion], float]] = [
    (
        "MRCLAM ds6 robot 1",
        DATA / "mrclam_ds6",
        lambda out: convert_mrclam(DATA / "mrclam_ds6", 1, out),
        0.01,
    ),
    (
        "Labyrinth UWB",
        DATA / "labyrinth_uwb",
        lambda out: convert_labyrinth(DATA / "labyrinth_uwb", out),
        0.03,
    ),
    (
        "CMU Plaza 1",
        DATA / "cmu_plaza" / "Plaza1_.mat",
        lambda out: convert_plaza(DATA / "cmu_plaza" / "Plaza1_.mat", out),
        0.01,
    ),
]
_ODOMETRY_KINDS = ("twist", "odom", "wheels")


def _without_bias_states(config: FilterConfig) -> FilterConfig:
    sensors = tuple(
        dataclasses.replace(
            s, bias_state=None, beacon_bias_states=(), scale_state=None, yaw_rate_bias_state=None
        )
        for s in config.sensors
    )
    return dataclasses.replace(config, sensors=sensors)


_POSE = ("x", "y", "z", "roll", "pitch", "yaw")


def _trajectory(run: RunResult) -> Trajectory:
    stamps = np.array([g.stamp for g in run.estimates])
    poses = [g.select(_POSE) for g in run.estimates]
    positions = np.array([x[0:3] for x, _ in poses])
    yaw = np.array([x[5] for x, _ in poses])
    zero = np.zeros_like(yaw)
    q = np.column_stack((zero, zero, np.sin(yaw / 2), np.cos(yaw / 2)))
    cov = np.array([P for _, P in poses])
    return Trajectory.create(stamps, positions, q, covariance=cov, name="estimate")


def _row(
    name: str,
    label: str,
    config: FilterConfig,
    conv: Conversion,
    max_dt: float,
    *,
    smooth: str | None = None,
) -> str:
    started = time.perf_counter()
    try:
        if smooth is None:
            run = run_log(config, conv.log)
        else:
            run = smooth_log(config, conv.log, method=smooth)
    except RobolocError as err:
        return f"| {name} | {label} | failed: {err} | | | | | |"
    wall = time.perf_counter() - started
    result = evaluate(_trajectory(run), read_trajectory(conv.truth), max_dt=max_dt)
    rpe = next((r for r in result.rpe if r.unit == "s"), None)
    rpe_text = f"{rpe.translation_rmse:.3f}" if rpe is not None else "-"
    nees = result.nees_position
    nees_text = f"{float(np.mean(nees)):.2f}" if nees is not None else "-"
    biases = "-"
    if run.final is not None and config.bias_states:
        final = run.final
        biases = ", ".join(
            f"{b.name} {final.x[final.layout.index(b.name)]:.4f}" for b in config.bias_states
        )
    return (
        f"| {name} | {label} | {result.ate.rmse:.3f} | {result.ate.max:.3f} | {rpe_text} | "
        f"{nees_text} | {wall:.2f} s | {biases} |"
    )


def main() -> int:
    print(
        "| dataset | filter | ATE RMSE (m) | max error (m) | RPE 1 s (m) | NEES x,y | wall "
        "| estimated biases |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for name, source, convert, max_dt in DATASETS:
        if not source.exists():
            print(f"| {name} | skipped: {source} not found | | | | | | |")
            continue
        with tempfile.TemporaryDirectory() as tmp:
            conv = convert(Path(tmp) / "out")
            config = load_filter_config(conv.config)
            types: list[FilterType] = [config.filter_type]
            types += [t for t in ("ekf", "ukf") if t != config.filter_type]
            plain = _without_bias_states(config)
            for filter_type in types:
                chosen = dataclasses.replace(config, filter_type=filter_type)
                print(_row(name, filter_type.upper(), chosen, conv, max_dt), flush=True)
                label = f"{filter_type.upper()} + RTS smoother"
                print(_row(name, label, chosen, conv, max_dt, smooth="rts"), flush=True)
                label = f"{filter_type.upper()} + batch"
                print(_row(name, label, chosen, conv, max_dt, smooth="batch"), flush=True)
            if config.bias_states:
                for filter_type in types:
                    label = f"{filter_type.upper()}, no bias states"
                    chosen = dataclasses.replace(plain, filter_type=filter_type)
                    print(_row(name, label, chosen, conv, max_dt), flush=True)
            odometry = tuple(s for s in plain.sensors if s.kind in _ODOMETRY_KINDS)
            dead = dataclasses.replace(plain, sensors=odometry, filter_type="ekf")
            print(_row(name, "dead reckoning (EKF)", dead, conv, max_dt), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
