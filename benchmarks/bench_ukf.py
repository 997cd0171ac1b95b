"""Per-step cost of the UKF beside the EKF, and the 100,000-step robustness run.

Prints tables; nothing here is asserted.  Run: ``.venv/bin/python benchmarks/bench_ukf.py``.
The robustness case is the one where the peer's UKF turns NaN after 431 steps: 3D mode, a circle
at 1 m/s, x y yaw vx vy vyaw measured at 50 Hz, roll and pitch never measured.
"""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Callable

import numpy as np
from bench_core import measurement, median_us  # the same timing as the EKF's benchmark

from roboloc.config.schema import (
    DEFAULT_INITIAL_ESTIMATE_COVARIANCE,
    DEFAULT_PROCESS_NOISE_COVARIANCE,
)
from roboloc.core.ekf import Ekf
from roboloc.core.filter_base import KalmanFilter
from roboloc.core.layout import BiasState
from roboloc.core.measurement import Measurement, pack_measurement
from roboloc.core.state import STATE_SIZE, wrap_angle
from roboloc.core.ukf import Ukf

DT = 0.02
CIRCLE_STEPS = 100_000


def bench_step(make: Callable[[], KalmanFilter], m: int) -> float:
    filt = make()
    filt.initialized = True
    meas = measurement(m)

    def step() -> None:
        filt.predict(DT)
        filt.correct(meas)

    return median_us(step)


def bench_circle(steps: int) -> tuple[float, float, float, Ukf]:
    """Returns (wall s, smallest eigenvalue of P seen every 1000 steps, final one, filter)."""
    ukf = Ukf(process_noise=DEFAULT_PROCESS_NOISE_COVARIANCE,
              initial_covariance=DEFAULT_INITIAL_ESTIMATE_COVARIANCE)  # fmt: skip
    rng = np.random.default_rng(1)
    v, yaw_rate = 1.0, 0.2
    radius = v / yaw_rate
    idx = np.array([0, 1, 5, 6, 7, 11])
    sd = np.array([0.05, 0.05, 0.01, 0.02, 0.02, 0.01])
    R = np.diag(sd**2)
    noise = rng.normal(size=(steps, 6)) * sd
    smallest = math.inf
    t0 = time.perf_counter()
    for k in range(steps):
        yaw = yaw_rate * k * DT
        z = np.array([radius * math.sin(yaw), radius * (1 - math.cos(yaw)), yaw, v, 0.0,
                      yaw_rate]) + noise[k]  # fmt: skip
        z[2] = wrap_angle(float(z[2]))
        ukf.process(Measurement("circle", "/circle", k * DT, pack_measurement(idx, z, R)))
        if k % 1000 == 0:
            smallest = min(smallest, float(np.linalg.eigvalsh(ukf.P).min()))
    wall = time.perf_counter() - t0
    final = float(np.linalg.eigvalsh(ukf.P).min())
    return wall, min(smallest, final), final, ukf


def _print(rows: list[tuple[str, ...]]) -> None:
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    for k, r in enumerate(rows):
        print("  ".join(c.ljust(w) if i == 0 else c.rjust(w) for i, (c, w) in
                        enumerate(zip(r, widths, strict=True))))  # fmt: skip
        if k == 0:
            print("  ".join("-" * w for w in widths))


def main() -> int:
    Q = np.eye(STATE_SIZE) * 0.01
    P0 = np.eye(STATE_SIZE)
    rows: list[tuple[str, ...]] = [("predict + correct (median us)", "UKF", "EKF", "peer's UKF")]
    for m in (6, 15):
        ukf = bench_step(lambda: Ukf(process_noise=Q, initial_covariance=P0), m)
        ekf = bench_step(lambda: Ekf(process_noise=Q, initial_covariance=P0), m)
        rows.append((f"{m}-variable measurement", f"{ukf:.2f}", f"{ekf:.2f}", "17-31"))
    # with 3 bias states (n = 18) that the measurement does not read
    biases = tuple(BiasState(f"b{i}", noise=1e-6) for i in range(3))
    for m in (6, 15):
        ukf = bench_step(lambda: Ukf(process_noise=Q, initial_covariance=P0, biases=biases), m)
        ekf = bench_step(lambda: Ekf(process_noise=Q, initial_covariance=P0, biases=biases), m)
        rows.append((f"{m}-variable measurement, 3 bias states", f"{ukf:.2f}", f"{ekf:.2f}", "-"))
    _print(rows)
    print()
    wall, smallest, final, circle = bench_circle(CIRCLE_STEPS)
    finite = circle.is_finite()
    symmetric = bool(np.array_equal(circle.P, circle.P.T))
    _print([
        ("robustness: circle, roll/pitch unobserved", "value"),
        ("steps", f"{CIRCLE_STEPS:,}"),
        ("wall time (s, incl. building measurements)", f"{wall:.2f}"),
        ("us per step", f"{wall / CIRCLE_STEPS * 1e6:.1f}"),
        ("state and P finite", str(finite)),
        ("P symmetric", str(symmetric)),
        ("min eigenvalue of P (every 1000 steps)", f"{smallest:.3g}"),
        ("min eigenvalue of P at the end", f"{final:.3g}"),
        ("covariance repairs / angle caps / non-finite steps",
         f"{circle.stats.repairs} / {circle.stats.angle_caps} / {circle.stats.non_finite}"),
    ])  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
