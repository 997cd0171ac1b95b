"""Figures on the real datasets: convert, run EKF / UKF / dead reckoning, evaluate against truth.

Prints one table (dataset, filter, ATE RMSE, max error, RPE over 1 s, mean NEES of x, y, wall
time of the run, the bias states' final estimates).  Each dataset is converted with its loader's
default configuration into a temporary folder; the ATE is roboloc.eval's, without alignment,
over the span the truth covers.  "Dead reckoning" is the same configuration with only the
odometry / wheel sensor; "no bias states" the configuration with its bias estimation turned off;
"+ RTS smoother" the same filter with ``roboloc smooth``'s backward pass, "+ batch" with its
full-log optimisation (``--method batch``).

With ``--variants`` it prints instead the table of issue 18, item 5: each recording and its
perturbed variants (:mod:`roboloc.datasets.perturb`: start heading +-30 and +-90 degrees off
with a matching variance, range bias +0.5 m, odometry scale +-5 %, every other landmark or
beacon removed), each run with the loader's unchanged default configuration (its filter); columns:
ATE RMSE, ATE over the unperturbed one, the largest position error after the first 60 s, the
settled heading error (median absolute error over the last 60 s, or the second half of a
shorter run; against the truth's heading,
or, for a truth of positions only, against its direction of travel where it moves), and
whether the variant meets the acceptance (ATE at most 2x, no error above 5 m after 60 s,
settled heading error at most 30 degrees).
Nothing is asserted.
Run: ``.venv/bin/python benchmarks/bench_datasets.py [--variants [RECORDING ...]]`` (a word of
a recording's name selects it, e.g. ``plaza``).
"""

from __future__ import annotations

import dataclasses
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import yaml

from roboloc.config import FilterConfig, FilterType, load_filter_config
from roboloc.datasets import Conversion, convert_labyrinth, convert_mrclam, convert_plaza
from roboloc.datasets.perturb import (
    STANDARD_VARIANTS,
    Perturbation,
    every_other,
    perturb_conversion,
)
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


#: the acceptance of issue 18, item 5
ATE_RATIO_LIMIT, LATE_ERROR_LIMIT_M, HEADING_LIMIT_DEG, SETTLE_S = 2.0, 5.0, 30.0, 60.0


def _yaw_of(q_xyzw: np.ndarray) -> np.ndarray:
    return np.asarray(
        2.0 * np.arctan2(q_xyzw[:, 2], q_xyzw[:, 3]), dtype=np.float64
    )  # planar rotations


def _truth_heading(truth: Trajectory) -> tuple[np.ndarray, np.ndarray]:
    """(stamps, heading) of the truth: its own, or its direction of travel over 0.3 m."""
    if truth.orientation:
        return truth.stamps, _yaw_of(truth.q_xyzw)
    p = truth.positions
    stamps, heading = [], []
    j = 0
    for i in range(len(p)):
        j = max(j, i)
        while j < len(p) - 1 and np.hypot(*(p[j, :2] - p[i, :2])) < 0.3:
            j += 1
        step = p[j, :2] - p[i, :2]
        if np.hypot(*step) >= 0.3 and truth.stamps[j] - truth.stamps[i] < 3.0:
            stamps.append(truth.stamps[i])
            heading.append(np.arctan2(step[1], step[0]))
    return np.array(stamps), np.array(heading)


def _variant_row(
    label: str, conv: Conversion, max_dt: float, unperturbed: float | None
) -> tuple[str, float | None]:
    config = load_filter_config(conv.config)
    try:
        run = run_log(config, conv.log)
    except RobolocError as err:
        return f"| {label} | failed: {err} | | | | |", None
    estimate = _trajectory(run)
    truth = read_trajectory(conv.truth)
    result = evaluate(estimate, truth, max_dt=max_dt)
    ate = result.ate
    late = ate.stamps >= ate.stamps[0] + SETTLE_S
    late_max = float(ate.errors[late].max()) if np.any(late) else float("nan")
    late_text = f"{late_max:.2f}" if np.any(late) else "- (run < 60 s)"
    t_heading, heading = _truth_heading(truth)
    at = np.clip(np.searchsorted(estimate.stamps, t_heading), 0, len(estimate.stamps) - 1)
    error = np.degrees(np.abs(np.angle(np.exp(1j * (_yaw_of(estimate.q_xyzw)[at] - heading)))))
    # the last 60 s, or the second half of a shorter run
    window = min(SETTLE_S, 0.5 * (t_heading[-1] - t_heading[0]))
    settled = error[t_heading >= t_heading[-1] - window]
    heading_err = float(np.median(settled)) if settled.size else float("nan")
    ratio = ate.rmse / unperturbed if unperturbed else 1.0
    ok = ratio <= ATE_RATIO_LIMIT and not late_max > LATE_ERROR_LIMIT_M
    ok = ok and heading_err <= HEADING_LIMIT_DEG
    row = (
        f"| {label} | {ate.rmse:.3f} | {ratio:.2f} | {late_text} | {heading_err:.1f} | "
        f"{'yes' if ok else 'NO'} |"
    )
    return row, ate.rmse


def _landmark_ids(conv: Conversion) -> list[str]:
    if conv.map is None:
        return []
    document = yaml.safe_load(conv.map.read_text(encoding="utf-8"))
    return [str(k) for k in document] if isinstance(document, dict) else []


def _variants_of(name: str, convert: Callable[[Path], Conversion], max_dt: float) -> None:
    """The rows of one recording: as recorded, then each variant (in a temporary folder)."""
    with tempfile.TemporaryDirectory() as tmp:
        conv = convert(Path(tmp) / "out")
        row, base = _variant_row(f"{name}, as recorded", conv, max_dt, None)
        print(row, flush=True)
        ids = _landmark_ids(conv)
        removed = every_other(ids)
        chosen: list[Perturbation] = list(STANDARD_VARIANTS)
        if removed:
            what = f"{len(removed)} of {len(ids)} landmarks removed"
            chosen.append(Perturbation(name=what, removed_landmarks=removed))
        for perturbation in chosen:
            variant = perturb_conversion(conv, perturbation)
            row, _ = _variant_row(f"{name}, {perturbation.name}", variant, max_dt, base)
            print(row, flush=True)


def variants(only: list[str]) -> int:
    """The perturbed-variants table (see the module docstring); ``only``: the recordings whose
    name holds one of these words (all when empty)."""
    print(
        "| recording / variant | ATE RMSE (m) | ATE / unperturbed | max error after 60 s (m) "
        "| settled heading error (deg) | meets |"
    )
    print("|---|---|---|---|---|---|")
    for name, source, convert, max_dt in DATASETS:
        if only and not any(word.lower() in name.lower() for word in only):
            continue
        if source.exists():
            _variants_of(name, convert, max_dt)
        else:
            print(f"| {name}: skipped, {source} not found | | | | | |")
    return 0


def main() -> int:
    if sys.argv[1:2] == ["--variants"]:
        return variants(sys.argv[2:])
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
