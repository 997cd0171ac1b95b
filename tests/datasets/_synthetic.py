"""Tiny synthetic datasets in the real files' layouts, for the loader tests."""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import numpy.typing as npt

from roboloc.core.state import Gaussian
from roboloc.eval import Trajectory, evaluate, read_trajectory

__all__ = ["ate_against", "write_mrclam"]

FloatArray = npt.NDArray[np.float64]
MRCLAM_HEADER = "# synthetic\n# for tests\n# format as MRCLAM\n# columns\n"
#: (subject, x, y): landmarks 6..9 on a square around the origin
MRCLAM_LANDMARKS = [(6, 3.0, 0.0), (7, 0.0, 3.0), (8, -3.0, 0.0), (9, 0.0, -3.0)]
#: subject -> barcode; 1..5 are robots, as in the real dataset
MRCLAM_BARCODES = {1: 5, 2: 14, 3: 41, 4: 32, 5: 23, 6: 63, 7: 81, 8: 7, 9: 70}


def _write(path: Path, rows: Sequence[Sequence[float]] | FloatArray, fmt: str) -> None:
    lines = [fmt.format(*row) for row in rows]
    path.write_text(MRCLAM_HEADER + "\n".join(lines) + "\n", encoding="utf-8")


def write_mrclam(
    folder: Path,
    *,
    robot: int,
    lag_s: float,
    duration_s: float = 60.0,
    seed: int = 0,
) -> FloatArray:
    """An MRCLAM-like folder for ``robot``: commands lead the truth by ``lag_s``.

    Returns the truth rows (t, x, y, theta).  Measurements include one sighting of another
    robot (subject 2) and one of a barcode that Barcodes.dat does not list (99).
    """
    rng = np.random.default_rng(seed)
    t0 = 1_248_444_000.0
    dt = 0.01
    n = int(duration_s / dt)
    t = t0 + dt * np.arange(n)
    v = 0.25 + 0.05 * np.sin(0.3 * (t - t0))
    w = 0.4 * np.sin(0.5 * (t - t0)) + 0.2 * np.sin(1.3 * (t - t0))
    # the robot does at time t what was commanded at t - lag
    k = round(lag_s / dt)
    v_true = np.concatenate((np.full(k, v[0]), v[: n - k]))
    w_true = np.concatenate((np.full(k, w[0]), w[: n - k]))
    x, y, th = np.empty(n), np.empty(n), np.empty(n)
    x[0], y[0], th[0] = 0.5, -0.5, 0.3
    for i in range(1, n):
        th[i] = th[i - 1] + w_true[i - 1] * dt
        x[i] = x[i - 1] + v_true[i - 1] * math.cos(th[i - 1]) * dt
        y[i] = y[i - 1] + v_true[i - 1] * math.sin(th[i - 1]) * dt
    truth = np.column_stack((t, x, y, np.remainder(th + math.pi, 2 * math.pi) - math.pi))
    odometry = np.column_stack((t, v + rng.normal(0, 0.01, n), w + rng.normal(0, 0.02, n)))
    measurements: list[tuple[float, int, float, float]] = []
    for i in range(0, n, 20):
        for subject, lx, ly in MRCLAM_LANDMARKS:
            dx, dy = lx - x[i], ly - y[i]
            bearing = math.remainder(math.atan2(dy, dx) - th[i], 2 * math.pi)
            if abs(bearing) < 0.5:
                r = math.hypot(dx, dy) + rng.normal(0, 0.03)
                measurements.append((t[i], MRCLAM_BARCODES[subject], r, bearing))
    measurements.append((t[n // 3] + 0.001, MRCLAM_BARCODES[2], 2.0, 0.1))
    measurements.append((t[n // 2] + 0.001, 99, 2.0, 0.1))
    measurements.sort()
    _write(folder / f"Robot{robot}_Odometry.dat", odometry, "{:.3f}\t{:.3f}\t{:.3f}")
    _write(folder / f"Robot{robot}_Groundtruth.dat", truth[::2], "{:.3f}\t{:.6f}\t{:.6f}\t{:.5f}")
    _write(folder / f"Robot{robot}_Measurement.dat", measurements, "{:.3f}\t{:d}\t{:.3f}\t{:.3f}")
    _write(
        folder / "Landmark_Groundtruth.dat",
        [(s, lx, ly, 1e-4, 2e-4) for s, lx, ly in MRCLAM_LANDMARKS],
        "{:d}\t{:.6f}\t{:.6f}\t{:.6f}\t{:.6f}",
    )
    _write(folder / "Barcodes.dat", sorted(MRCLAM_BARCODES.items()), "{:d}\t{:d}")
    return truth


def ate_against(
    estimates: Sequence[Gaussian], truth_path: Path, *, max_dt: float, statistic: str = "rmse"
) -> float:
    """ATE RMSE (or ``statistic="max"``: the largest error) in m, no alignment, by roboloc.eval."""
    stamps = np.array([g.stamp for g in estimates])
    positions = np.array([g.x[0:3] for g in estimates])
    yaw = np.array([g.x[5] for g in estimates])
    q = np.column_stack((np.zeros_like(yaw), np.zeros_like(yaw), np.sin(yaw / 2), np.cos(yaw / 2)))
    estimate = Trajectory.create(stamps, positions, q, name="estimate")
    result = evaluate(estimate, read_trajectory(truth_path), max_dt=max_dt)
    return float(result.ate.max if statistic == "max" else result.ate.rmse)
