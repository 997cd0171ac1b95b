"""The BROAD inertial orientation benchmark (Laidig, Caruso, Cereatti, Seel; Data 6(7), 2021).

One HDF5 file per trial (read with h5py, the ``datasets`` extra): ``imu_gyr`` (rad/s),
``imu_acc`` (m/s^2) and ``imu_mag`` (uT) at the attribute ``sampling_rate`` (285.714 Hz);
``opt_quat`` (w first: the IMU's orientation in ENU, from optical motion capture, already
aligned to the IMU) and ``opt_pos`` (m), NaN where tracking was lost; ``movement`` (bool), the
samples BROAD scores.

What the loader writes (docs/datasets.md has the figures):

* ``log.mcap`` -- per sample one sensor_msgs/Imu on ``/imu/data`` (raw rates and accelerations;
  no orientation: ``orientation_covariance[0] = -1``, ROS's "not provided") and one
  sensor_msgs/MagneticField on ``/imu/mag`` (tesla), both in ``base_link`` (the IMU is the
  body).  The file has no clock: sample ``k`` is stamped ``START_S + k / sampling_rate``.  A
  sample with a NaN or infinite IMU value is left out ("IMU sample not finite").
* The covariances of rates, accelerations and field are their variances over the trial's
  first second, when the sensor lies still (BROAD trials start at rest); the trial's bias is
  in the rates, not removed (about 0.45 deg/s).
* ``truth.tum`` -- the optical orientation and position of every tracked sample (samples with a
  NaN in ``opt_quat`` or ``opt_pos`` left out); ``truth_movement.tum`` -- the tracked samples that
  ``movement`` marks: evaluated against it, ``roboloc eval`` scores what BROAD's
  ``calculateRMSE`` scores (its RMSE skips the NaN samples too).
* ``config.yaml`` -- the IMU-driven error-state EKF (``process_model: imu``, docs/imu.md): the
  gyro and accelerometer of ``imu0`` drive the attitude, with the gyro bias states
  (``imu0_gyro_bias``, the data-sheet defaults of docs/config.md) and the accelerometer fused
  as the direction of gravity (``imu0_gravity``, its defaults: low-passed over 3 s in the frame
  the bias-corrected gyro keeps inertial), which holds the tilt; ``mag0`` the heading (a turn
  about the vertical: it leaves the tilt alone), with the disturbance check's defaults,
  declination 0 (BROAD's ENU is the magnetometer's).  It starts at the orientation of the
  first accelerometer and magnetometer sample (not the truth) and publishes one estimate per
  sample.  Nothing in it is taken from the truth or tuned to a trial.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from roboloc.core.state import Gaussian
from roboloc.datasets._common import (
    NOISE_FLOOR,
    NS_PER_S,
    Conversion,
    FloatArray,
    Item,
    prepare_output,
    write_config_and_info,
)
from roboloc.errors import DataError
from roboloc.frames import matrix_from_rpy, rpy_from_quaternion
from roboloc.io import write_estimates, write_records
from roboloc.peer import PEER_INDEX, PEER_SIZE
from roboloc.sensing.messages import ImuMsg, MagneticFieldMsg

__all__ = [
    "IMU_TOPIC",
    "MAG_TOPIC",
    "START_S",
    "BroadTrial",
    "convert_broad",
    "initial_orientation",
    "read_broad",
]

IMU_TOPIC = "/imu/data"
MAG_TOPIC = "/imu/mag"
#: the stamp of sample 0 (the files have no clock; ROS stamps must be positive)
START_S = 1.0
OUTPUT_NAMES = ("log.mcap", "truth.tum", "truth_movement.tum", "config.yaml", "conversion.yaml")
_VECTORS = {"imu_gyr": 3, "imu_acc": 3, "imu_mag": 3, "opt_quat": 4, "opt_pos": 3}
_TESLA_PER_UT = 1e-6
#: the smallest variance written for a reading (one that did not vary in the first second)
_MIN_VARIANCE = {"imu_gyr": 1e-8, "imu_acc": 1e-6, "imu_mag": 1e-16}


@dataclass(frozen=True)
class BroadTrial:
    """The arrays of one BROAD file (N samples), as stored; ``mag_ut`` in microtesla."""

    name: str
    rate_hz: float
    gyr: FloatArray
    acc: FloatArray
    mag_ut: FloatArray
    q_wxyz: FloatArray
    position: FloatArray
    movement: np.ndarray

    @property
    def stamps(self) -> FloatArray:
        """The stamp of every sample, seconds (:data:`START_S` + k / rate)."""
        return np.asarray(START_S + np.arange(self.gyr.shape[0]) / self.rate_hz)

    @property
    def tracked(self) -> np.ndarray:
        """Samples with a finite optical orientation and position."""
        finite = np.isfinite(self.q_wxyz).all(axis=1) & np.isfinite(self.position).all(axis=1)
        return np.asarray(finite & (np.linalg.norm(np.nan_to_num(self.q_wxyz), axis=1) > 0.0))


def read_broad(path: str | Path) -> BroadTrial:
    """The arrays of a BROAD HDF5 file, checked.

    Raises:
        DataError: naming the file when it is missing, not HDF5, lacks an array or the
            sampling rate, or has arrays of the wrong shape.
    """
    source = Path(path)
    if not source.is_file():
        raise DataError(f"The BROAD file {source} does not exist.")
    try:
        import h5py
    except ImportError as err:  # pragma: no cover - h5py is in the datasets and test extras
        raise DataError(
            "Reading a BROAD .hdf5 file needs h5py (pip install 'roboloc[datasets]')."
        ) from err
    try:
        with h5py.File(source, "r") as f:
            arrays = _arrays(f, source)
            rate = f.attrs.get("sampling_rate")
    except OSError as err:
        raise DataError(f"Cannot read {source} as an HDF5 file: {err}") from err
    if rate is None:
        raise DataError(f"{source} has no 'sampling_rate' attribute.")
    rate_hz = float(np.asarray(rate).reshape(-1)[0])
    if not (math.isfinite(rate_hz) and rate_hz > 0.0):
        raise DataError(f"{source}: the sampling rate must be a number > 0. Got {rate_hz!r}.")
    return BroadTrial(
        name=source.stem,
        rate_hz=rate_hz,
        gyr=arrays["imu_gyr"],
        acc=arrays["imu_acc"],
        mag_ut=arrays["imu_mag"],
        q_wxyz=arrays["opt_quat"],
        position=arrays["opt_pos"],
        movement=arrays["movement"].astype(bool),
    )


def _arrays(f: Any, source: Path) -> dict[str, FloatArray]:
    out: dict[str, FloatArray] = {}
    for name in (*_VECTORS, "movement"):
        if name not in f:
            have = ", ".join(sorted(f.keys())) or "none"
            raise DataError(f"{source} has no '{name}' array (it has: {have}).")
        out[name] = np.asarray(f[name][()], dtype=np.float64)
    n = out["imu_gyr"].shape[0] if out["imu_gyr"].ndim == 2 else -1
    for name, columns in _VECTORS.items():
        if out[name].shape != (n, columns) or n < 2:
            raise DataError(
                f"{source}: '{name}' must be a table of {columns} columns and as many rows as "
                f"imu_gyr (at least 2). Got shape {out[name].shape}."
            )
    if out["movement"].shape != (n,):
        raise DataError(
            f"{source}: 'movement' must hold one flag per sample ({n}). Got shape "
            f"{out['movement'].shape}."
        )
    return out


def initial_orientation(acc: FloatArray, mag_ut: FloatArray) -> tuple[float, float, float]:
    """Roll, pitch (from the accelerometer at rest) and yaw (from the levelled field, ENU,
    declination 0) of one sample: where the filter starts."""
    ax, ay, az = (float(v) for v in acc)
    roll = math.atan2(ay, az)
    pitch = math.atan2(-ax, math.hypot(ay, az))
    # Rz(0) Ry(pitch) Rx(roll): the field in the frame that turns with the heading only
    h = matrix_from_rpy(roll, pitch, 0.0) @ np.asarray(mag_ut, dtype=np.float64)
    yaw = math.remainder(0.5 * math.pi - math.atan2(float(h[1]), float(h[0])), 2.0 * math.pi)
    return roll, pitch, yaw


def _variances(trial: BroadTrial, good: np.ndarray) -> dict[str, FloatArray]:
    first = np.flatnonzero(good)[: max(2, round(trial.rate_hz))]
    found = {}
    for name, values in (("imu_gyr", trial.gyr), ("imu_acc", trial.acc), ("imu_mag", trial.mag_ut)):
        scale = _TESLA_PER_UT**2 if name == "imu_mag" else 1.0
        var = np.var(values[first], axis=0) * scale
        found[name] = np.maximum(var, _MIN_VARIANCE[name])
    return found


def _estimates(trial: BroadTrial, keep: np.ndarray) -> list[Gaussian]:
    zeros = np.zeros((PEER_SIZE, PEER_SIZE))
    stamps = trial.stamps
    out = []
    for k in np.flatnonzero(keep):
        w, x, y, z = (float(v) for v in trial.q_wxyz[k])
        state = np.zeros(PEER_SIZE)
        state[0:3] = trial.position[k]
        state[3:6] = rpy_from_quaternion(np.array([x, y, z, w]))
        out.append(Gaussian(float(stamps[k]), state, zeros))
    return out


def _params(trial: BroadTrial, good: np.ndarray) -> dict[str, object]:
    """The default configuration: the IMU-driven EKF, gyro bias states, the accelerometer as
    gravity, the magnetometer's heading (docs/datasets.md, "BROAD", says why)."""
    i0 = int(np.flatnonzero(good)[0])
    roll, pitch, yaw = initial_orientation(trial.acc[i0], trial.mag_ut[i0])
    # driven by the IMU, only the position and velocity entries act (what the IMU does not
    # model); the rest drive the fallback motion model if the IMU stops
    process = [1e-4] * 3 + [1e-4] * 3 + [1e-2] * 3 + [1.0] * 3 + [10.0] * 3
    initial = [1e-4] * 3 + [0.01] * 3 + [1e-4] * 3 + [0.01] * 3 + [1.0] * 3
    state = [0.0] * PEER_SIZE
    state[PEER_INDEX["roll"]], state[PEER_INDEX["pitch"]], state[PEER_INDEX["yaw"]] = (
        roll,
        pitch,
        yaw,
    )
    return {
        # one estimate per IMU sample: the benchmark scores every sample
        "frequency": float(trial.rate_hz),
        "sensor_timeout": 0.1,
        "two_d_mode": False,
        "map_frame": "map",
        "odom_frame": "odom",
        "base_link_frame": "base_link",
        "world_frame": "map",
        "process_model": "imu",
        "process_model_imu": "imu0",
        # BROAD's convention (its example code, VQF): sample k's rate turns the body over the
        # interval that ends at its stamp
        "process_model_imu_sample": "interval",
        "imu0": IMU_TOPIC,
        "imu0_config": [False] * PEER_SIZE,
        "imu0_gyro_bias": True,
        "imu0_gravity": True,
        "mag0": MAG_TOPIC,
        "mag0_magnetic_declination_radians": 0.0,
        "initial_state": state,
        "initial_estimate_covariance": initial,
        "process_noise_covariance": [max(float(q), NOISE_FLOOR) for q in process],
    }


def convert_broad(path: str | Path, output: str | Path) -> Conversion:
    """Convert a BROAD ``.hdf5`` trial into ``output`` (see the module docstring).

    Raises:
        DataError: for a bad file (:func:`read_broad`), an output folder that already holds
            converted files, or a trial without one finite IMU sample or tracked sample.
    """
    trial = read_broad(path)
    good = np.asarray(
        np.isfinite(np.hstack((trial.gyr, trial.acc, trial.mag_ut))).all(axis=1), dtype=bool
    )
    tracked = trial.tracked
    if not good.any() or not tracked.any():
        raise DataError(
            f"{path}: no sample has finite IMU values and an optical orientation "
            f"({int(good.sum())} finite IMU samples, {int(tracked.sum())} tracked)."
        )
    out = prepare_output(output, OUTPUT_NAMES)
    var = _variances(trial, good)
    gyr_cov, acc_cov, mag_cov = (np.diag(var[k]) for k in ("imu_gyr", "imu_acc", "imu_mag"))
    no_orientation = np.zeros((3, 3))
    no_orientation[0, 0] = -1.0
    identity = np.array([0.0, 0.0, 0.0, 1.0])
    items: list[Item] = []
    for k, t in zip(np.flatnonzero(good), trial.stamps[good], strict=True):
        stamp = round(float(t) * NS_PER_S)
        imu = ImuMsg(
            stamp, "base_link", identity, no_orientation,
            trial.gyr[k].copy(), gyr_cov, trial.acc[k].copy(), acc_cov,
        )  # fmt: skip
        field = MagneticFieldMsg(stamp, "base_link", trial.mag_ut[k] * _TESLA_PER_UT, mag_cov)
        items += [(IMU_TOPIC, stamp, imu), (MAG_TOPIC, stamp, field)]
    write_records(out / "log.mcap", items)
    for name, keep in (("truth.tum", tracked), ("truth_movement.tum", tracked & trial.movement)):
        write_estimates(
            out / name, _estimates(trial, keep), world_frame="map", base_link_frame="base_link"
        )
    dropped = {"IMU sample not finite": int((~good).sum())}
    notes: dict[str, object] = {
        "trial": trial.name,
        "sampling_rate_hz": trial.rate_hz,
        "samples": int(good.size),
        "untracked_samples": int((~tracked).sum()),
        "movement_samples": int(trial.movement.sum()),
        "scored_samples": int((tracked & trial.movement).sum()),
        "gyro_std_radps": [round(math.sqrt(v), 6) for v in var["imu_gyr"]],
        "accel_std_mps2": [round(math.sqrt(v), 6) for v in var["imu_acc"]],
        "mag_std_ut": [round(math.sqrt(v) / _TESLA_PER_UT, 4) for v in var["imu_mag"]],
        "score_against": "truth_movement.tum",
    }
    params = _params(trial, good)
    write_config_and_info(
        out,
        params=params,
        config_header=(
            f"roboloc EKF for the BROAD trial {trial.name} (written by roboloc dataset convert\n"
            "broad): the IMU-driven model (imu0's gyro and accelerometer drive it; gyro bias\n"
            "states; the accelerometer as gravity) + magnetometer heading (mag0); starts at\n"
            "the orientation of the first accelerometer and magnetometer sample."
        ),
        messages=len(items),
        dropped={k: v for k, v in dropped.items() if v},
        notes=notes,
    )
    return Conversion(
        folder=out,
        log=out / "log.mcap",
        truth=out / "truth.tum",
        map=None,
        config=out / "config.yaml",
        messages=len(items),
        dropped={k: v for k, v in dropped.items() if v},
        notes=notes,
        scored_truth=out / "truth_movement.tum",
    )
