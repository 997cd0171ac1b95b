"""BROAD trials 07 and 15: roboloc against published orientation estimators, BROAD's metric.

Prints one table: trial, estimator, 9D (with magnetometer) or 6D (without), the total,
heading and inclination RMSE (degrees) over the samples BROAD scores (``movement`` and
tracked), the number of scored samples and the wall time.  Every row is scored by the same
code, :func:`roboloc.eval.orientation.quaternion_errors` (``q_est * q_ref^-1`` in the global
frame, split as BROAD's ``calculateRMSE`` splits it; docs/evaluation.md).

The peers (test extras of pyproject.toml; rows are skipped when a package is missing):

* **VQF** (``vqf``, Laidig and Seel 2023), default parameters, its ``quat9D`` / ``quat6D``;
  **offline VQF** (``vqf.offlineVQF``, the same filter run forwards and backwards);
* **Madgwick** and **Mahony** (``ahrs``), default parameters (Madgwick beta 0.1; Mahony
  k_P 1, k_I 0.3), started from the first accelerometer / magnetometer sample as ``ahrs``
  does.  ahrs' Madgwick keeps the magnetic field in its x-z plane (x = north, a north-west-up
  frame), so its quaternions are turned by +90 degrees about the vertical into ENU, as BROAD's
  own example code does; ahrs' Mahony references the field along +y (north) already, i.e.
  ENU, and is used as it comes.

**roboloc** is the loader's default configuration (``roboloc dataset convert broad``): the
IMU-driven error-state EKF (``process_model: imu``: the gyro and accelerometer drive the
attitude, gyro bias states, the accelerometer fused as the direction of gravity) and the
magnetometer heading (``mag0``, with its disturbance check); "6D" is the same without
``mag0``.  It publishes one estimate per IMU sample, scored at the same samples as the peers
(the nearest reference within 10 ms: the same stamp).

Nothing is asserted.  Run: ``.venv/bin/python benchmarks/bench_broad.py`` (``--trial 07`` for
one trial, ``--no-ahrs`` without the slow pure-Python ahrs filters; the full run takes tens of
minutes on a loaded machine: each roboloc run fuses 52,000 IMU samples, 52,000 gravity
directions and 52,000 fields).
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from roboloc.config import load_filter_config
from roboloc.datasets import convert_broad
from roboloc.datasets.broad import BroadTrial, read_broad
from roboloc.eval import evaluate, read_trajectory
from roboloc.eval.orientation import OrientationErrors, quaternion_errors, quaternion_product_xyzw
from roboloc.io import write_estimates
from roboloc.localize.runner import run_log

FloatArray = npt.NDArray[np.float64]
DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "broad"
TRIALS = ("07_undisturbed_fast_rotation_B", "15_undisturbed_fast_translation_A")
#: the figures issue 11 quotes (total RMSE, deg; 6D: inclination), for the last column
QUOTED: dict[tuple[str, str], tuple[float, float]] = {
    ("VQF", "9D"): (1.75, 2.31),
    ("offline VQF", "9D"): (1.71, 2.80),
    ("Madgwick", "9D"): (7.4, 19.9),
    ("Mahony", "9D"): (14.8, 81.4),
    ("VQF", "6D"): (1.02, 0.47),
}
#: +90 degrees about z (x, y, z, w): a north-west-up frame into ENU
_NWU_TO_ENU = np.array([0.0, 0.0, math.sqrt(0.5), math.sqrt(0.5)])
Estimator = Callable[[BroadTrial, bool], FloatArray]


def _xyzw(q_wxyz: Any) -> FloatArray:
    q = np.asarray(q_wxyz, dtype=np.float64)
    return np.ascontiguousarray(q[:, [1, 2, 3, 0]])


def _vqf(trial: BroadTrial, nine_d: bool) -> FloatArray:
    from vqf import VQF

    gyr, acc, mag = (np.ascontiguousarray(a) for a in (trial.gyr, trial.acc, trial.mag_ut))
    out = VQF(1.0 / trial.rate_hz).updateBatch(gyr, acc, mag if nine_d else None)
    return _xyzw(out["quat9D" if nine_d else "quat6D"])


def _offline_vqf(trial: BroadTrial, nine_d: bool) -> FloatArray:
    from vqf import offlineVQF

    gyr, acc, mag = (np.ascontiguousarray(a) for a in (trial.gyr, trial.acc, trial.mag_ut))
    out = offlineVQF(gyr, acc, mag if nine_d else None, 1.0 / trial.rate_hz)
    return _xyzw(out["quat9D" if nine_d else "quat6D"])


def _madgwick(trial: BroadTrial, nine_d: bool) -> FloatArray:
    from ahrs.filters import Madgwick

    mag = trial.mag_ut if nine_d else None
    q = _xyzw(Madgwick(gyr=trial.gyr, acc=trial.acc, mag=mag, frequency=trial.rate_hz).Q)
    turn = np.tile(_NWU_TO_ENU, (q.shape[0], 1))
    return quaternion_product_xyzw(turn, q)


def _mahony(trial: BroadTrial, nine_d: bool) -> FloatArray:
    from ahrs.filters import Mahony

    mag = trial.mag_ut if nine_d else None
    return _xyzw(Mahony(gyr=trial.gyr, acc=trial.acc, mag=mag, frequency=trial.rate_hz).Q)


PEERS: list[tuple[str, str, Estimator]] = [
    ("VQF", "vqf", _vqf),
    ("offline VQF", "vqf", _offline_vqf),
    ("Madgwick", "ahrs", _madgwick),
    ("Mahony", "ahrs", _mahony),
]


def _scored(trial: BroadTrial) -> np.ndarray:
    return np.asarray(trial.tracked & trial.movement)


def _peer_errors(trial: BroadTrial, q_xyzw: FloatArray) -> OrientationErrors:
    keep = _scored(trial)
    return quaternion_errors(q_xyzw[keep], _xyzw(trial.q_wxyz[keep]))


def _roboloc(folder: Path, nine_d: bool, work: Path) -> OrientationErrors:
    config = load_filter_config(folder / "config.yaml")
    if not nine_d:
        config = dataclasses.replace(
            config, sensors=tuple(s for s in config.sensors if s.kind != "mag")
        )
    run = run_log(config, folder / "log.mcap")
    estimate = work / f"est_{'9d' if nine_d else '6d'}.tum"
    write_estimates(estimate, run.estimates, world_frame="map", base_link_frame="base_link")
    evaluation = evaluate(read_trajectory(estimate), read_trajectory(folder / "truth_movement.tum"))
    if evaluation.orientation is None:  # pragma: no cover - both files have orientations
        raise RuntimeError("the BROAD truth lost its orientation")
    return evaluation.orientation


def _row(trial: str, name: str, mode: str, e: OrientationErrors, wall: float) -> list[str]:
    quoted = QUOTED.get((name, mode))
    index = TRIALS.index(trial)
    return [
        trial[:2],
        name,
        mode,
        f"{e.rotation_rmse_deg:.2f}",
        f"{e.heading_rmse_deg:.2f}",
        f"{e.inclination_rmse_deg:.2f}",
        str(e.pairs),
        f"{wall:.1f}",
        "-" if quoted is None else f"{quoted[index]:g}",
    ]


def _print(rows: list[list[str]]) -> None:
    header = [
        "trial", "estimator", "mode", "total [deg]", "heading [deg]", "inclination [deg]",
        "scored", "wall [s]", "issue 11",
    ]  # fmt: skip
    widths = [max(len(r[k]) for r in [header, *rows]) for k in range(len(header))]
    for r in [header, ["-" * w for w in widths], *rows]:
        print("  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)), flush=True)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0])
    parser.add_argument("--trial", choices=[t[:2] for t in TRIALS], help="only this trial")
    parser.add_argument(
        "--no-ahrs", action="store_true", help="leave out Madgwick and Mahony (pure Python, slow)"
    )
    args = parser.parse_args(argv)
    trials = [t for t in TRIALS if args.trial is None or t.startswith(args.trial)]
    missing = [t for t in trials if not (DATA / f"{t}.hdf5").is_file()]
    if missing:
        print(f"BROAD trials missing under {DATA}: {', '.join(missing)}", file=sys.stderr)
        return 1
    rows: list[list[str]] = []
    for trial_name in trials:
        path = DATA / f"{trial_name}.hdf5"
        trial = read_broad(path)
        for name, package, estimator in PEERS:
            if args.no_ahrs and package == "ahrs":
                continue
            try:
                __import__(package)
            except ImportError:
                print(f"skipping {name}: pip install {package}", file=sys.stderr)
                continue
            for nine_d in (True, False):
                start = time.perf_counter()
                q = estimator(trial, nine_d)
                wall = time.perf_counter() - start
                errors = _peer_errors(trial, q)
                rows.append(_row(trial_name, name, "9D" if nine_d else "6D", errors, wall))
                print("  ".join(rows[-1]), file=sys.stderr, flush=True)
        with tempfile.TemporaryDirectory() as tmp:
            folder = Path(tmp) / "out"
            convert_broad(path, folder)
            for nine_d in (True, False):
                start = time.perf_counter()
                errors = _roboloc(folder, nine_d, Path(tmp))
                wall = time.perf_counter() - start
                mode = "9D" if nine_d else "6D"
                rows.append(_row(trial_name, "roboloc IMU EKF", mode, errors, wall))
                print("  ".join(rows[-1]), file=sys.stderr, flush=True)
    _print(rows)
    return 0


if __name__ == "__main__":
    sys.exit(main())
