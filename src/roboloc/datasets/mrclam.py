"""UTIAS MRCLAM (Leung et al., IJRR 2011): one robot's odometry commands, landmark sightings, Vicon.

A dataset folder holds, for robots ``N`` = 1..5, ``RobotN_Odometry.dat`` (t, v, omega: the
*commanded* forward and turn rates), ``RobotN_Measurement.dat`` (t, barcode, range, bearing: camera
detections), ``RobotN_Groundtruth.dat`` (t, x, y, theta from Vicon), and for all robots
``Landmark_Groundtruth.dat`` (subject, x, y, std x, std y) and ``Barcodes.dat`` (subject, barcode).

What the loader does with the data's quirks (docs/datasets.md has the figures):

* **Odometry commands lead the motion.**  The robot executes a command some time after it is
  logged.  The lag is estimated per robot from the data: the commanded turn rate, delayed by
  ``lag``, is compared with the turn rate of the Vicon truth, and the ``lag`` in 0..1 s with the
  least squared difference is used to re-stamp the commands (``notes.odometry_lag_s``).  When the
  truth and the odometry overlap by less than 30 s, :data:`DEFAULT_LAG_S` is used.
* **Barcodes, not landmarks.**  Detections carry barcodes; ``Barcodes.dat`` maps them to subjects.
  Subjects with a ``Landmark_Groundtruth.dat`` entry are landmarks; the others are the robots
  (subjects 1-5), and their detections are dropped (counted as ``other robot``), as are barcodes
  that ``Barcodes.dat`` does not list (``unknown barcode``).
* **Range noise differs between robots.**  The messages carry one nominal noise for every robot;
  the configuration fuses them with a robust (Huber) update so that a robot whose ranges are
  worse, and the occasional wrong detection, are down-weighted instead of needing a per-robot
  variance or a tight gate.  A range offset is not estimated (``landmark0_estimate_bias``
  stays off): on robot 1 it makes the ATE 20 % worse (docs/datasets.md).
* **Motion noise from the commands.**  The process noise of ``vx`` and ``vyaw`` is how fast
  the robot's own commands change (:func:`~roboloc.datasets._common.velocity_noise`, written
  to ``notes``); the unmeasured accelerations get almost none.  The position's own random
  walk (:data:`POSITION_NOISE`) is small beside it: the commands describe the motion well
  enough that a looser one left the filter underconfident and the smoother's motion prior
  slack (docs/datasets.md).
* Odometry stamps that repeat or go back are dropped (``odometry stamp not increasing``).

Messages: ``/odom_cmd`` geometry_msgs/TwistWithCovarianceStamped (vx, and vy = 0 for a
differential drive, vyaw) and ``/landmarks`` roboloc_msgs/LandmarkObservation (id = landmark
subject).  The filter starts from the truth pose at the first odometry command.
"""

from __future__ import annotations

import math
from collections import Counter
from pathlib import Path

import numpy as np

from roboloc.config.maps import Landmark
from roboloc.datasets._common import (
    NS_PER_S,
    Conversion,
    FloatArray,
    Item,
    load_table,
    planar_process_noise,
    truth_at,
    velocity_noise,
    write_conversion,
)
from roboloc.errors import DataError
from roboloc.sensing.messages import LandmarkObservationMsg, TwistMsg, TwistWithCovariance

__all__ = [
    "BEARING_STD_RAD",
    "DEFAULT_LAG_S",
    "POSITION_NOISE",
    "RANGE_STD_M",
    "convert_mrclam",
    "estimate_command_lag",
]

DEFAULT_LAG_S = 0.2
#: Nominal noise written into every message (one value for every robot).
RANGE_STD_M = 0.1
#: The range noise grows with the range (a camera ranges by apparent size): std = this * range.
RANGE_STD_PER_M = 0.08
BEARING_STD_RAD = 0.02
V_STD_MPS = 0.03
VY_STD_MPS = 0.01
W_STD_RADPS = 0.1
#: The process noise density of x and y (m^2/s): the position's own random walk beside the
#: velocity's, for motion the commands do not describe (docs/datasets.md).
POSITION_NOISE = 3e-4
_MAX_LAG_S = 1.0
_MIN_OVERLAP_S = 30.0

PARAMS: dict[str, object] = {
    "frequency": 20.0,
    "sensor_timeout": 0.1,
    "two_d_mode": True,
    "map_frame": "map",
    "odom_frame": "odom",
    "base_link_frame": "base_link",
    "world_frame": "map",
    "twist0": "/odom_cmd",
    "twist0_config": [False] * 6 + [True, True, False, False, False, True] + [False] * 3,
    "landmark0": "/landmarks",
    "landmark0_map": "landmarks.yaml",
    "landmark0_robust_threshold": 2.0,
    "landmark0_rejection_threshold": 20.0,
}


def _check_folder(folder: Path, robot: int) -> dict[str, Path]:
    if not folder.is_dir():
        raise DataError(f"The MRCLAM folder {folder} does not exist.")
    if robot < 1:
        raise DataError(f"MRCLAM robots are numbered from 1. Got --robot {robot}.")
    files = {
        "odometry": folder / f"Robot{robot}_Odometry.dat",
        "measurements": folder / f"Robot{robot}_Measurement.dat",
        "truth": folder / f"Robot{robot}_Groundtruth.dat",
        "landmarks": folder / "Landmark_Groundtruth.dat",
        "barcodes": folder / "Barcodes.dat",
    }
    missing = [p.name for p in files.values() if not p.is_file()]
    if missing:
        robots = sorted(p.name.split("_")[0] for p in folder.glob("Robot*_Odometry.dat"))
        have = ", ".join(robots) or "none"
        raise DataError(
            f"{folder} is not an MRCLAM folder for robot {robot}: {', '.join(missing)} "
            f"missing (robots present: {have})."
        )
    return files


def _increasing(table: FloatArray, what: str, path: Path) -> tuple[FloatArray, int]:
    """Rows whose time is after every earlier kept row; the number dropped."""
    keep = np.ones(len(table), dtype=bool)
    last = -math.inf
    for i, t in enumerate(table[:, 0]):
        if t <= last:
            keep[i] = False
        else:
            last = t
    if keep.sum() < 2:
        raise DataError(f"{path}: the {what} needs at least two rows with increasing times.")
    return table[keep], int((~keep).sum())


def estimate_command_lag(odometry: FloatArray, truth: FloatArray) -> float | None:
    """Seconds by which the commanded turn rate leads the truth's (None: too little overlap).

    ``odometry`` rows are (t, v, omega), ``truth`` rows (t, x, y, theta).  The command is held
    between its samples; the truth's turn rate is the central difference of its unwrapped
    heading on a 50 Hz grid, smoothed over 0.2 s.
    """
    start = max(odometry[0, 0], truth[0, 0]) + _MAX_LAG_S
    end = min(odometry[-1, 0], truth[-1, 0])
    if end - start < _MIN_OVERLAP_S:
        return None
    grid = np.arange(start, end, 0.02)
    heading = np.interp(grid, truth[:, 0], np.unwrap(truth[:, 3]))
    rate = np.convolve(np.gradient(heading, grid), np.ones(10) / 10.0, mode="same")
    best, best_cost = 0.0, math.inf
    for lag in np.arange(0.0, _MAX_LAG_S + 1e-9, 0.01):
        index = np.searchsorted(odometry[:, 0], grid - lag, side="right") - 1
        commanded = odometry[np.clip(index, 0, len(odometry) - 1), 2]
        cost = float(np.mean((commanded - rate) ** 2))
        if cost < best_cost:
            best, best_cost = float(lag), cost
    return round(best, 2)


def _landmarks(files: dict[str, Path]) -> tuple[list[Landmark], dict[int, int]]:
    table = load_table(files["landmarks"], columns=5, what="landmark truth")
    landmarks = [
        Landmark(str(int(s)), (float(x), float(y), 0.0), (float(sx), float(sy), 0.0))
        for s, x, y, sx, sy in table
    ]
    barcodes = load_table(files["barcodes"], columns=2, what="barcode")
    return landmarks, {int(b): int(s) for s, b in barcodes}


#: The parameters that fuse the landmark sightings; an odometry-only configuration leaves them out.
_LANDMARK_KEYS = tuple(key for key in PARAMS if key.startswith("landmark0"))


def convert_mrclam(
    folder: str | Path, robot: int, output: str | Path, *, odometry_only: bool = False
) -> Conversion:
    """Convert one robot of an MRCLAM dataset into ``output`` (see :mod:`_common`).

    With ``odometry_only`` the configuration fuses only the odometry commands (dead reckoning
    from the true start pose); the log and the map are the same.

    Raises:
        DataError: naming the file when one is missing, truncated or malformed.
    """
    files = _check_folder(Path(folder), robot)
    dropped: Counter[str] = Counter()
    odometry, n = _increasing(
        load_table(files["odometry"], columns=3, what="odometry"), "odometry", files["odometry"]
    )
    dropped["odometry stamp not increasing"] += n
    truth, n = _increasing(
        load_table(files["truth"], columns=4, what="ground truth"), "truth", files["truth"]
    )
    dropped["truth stamp not increasing"] += n
    measurements = load_table(files["measurements"], columns=4, what="measurement")
    landmarks, subject_of = _landmarks(files)
    landmark_ids = {lm.id for lm in landmarks}

    estimated = estimate_command_lag(odometry, truth)
    lag = DEFAULT_LAG_S if estimated is None else estimated
    items: list[Item] = []
    cov = np.diag([V_STD_MPS**2, VY_STD_MPS**2, 1e-6, 1e-6, 1e-6, W_STD_RADPS**2])
    for t, v, w in odometry:
        stamp = round((t + lag) * NS_PER_S)
        twist = TwistWithCovariance(np.array([v, 0.0, 0.0]), np.array([0.0, 0.0, w]), cov)
        items.append(("/odom_cmd", stamp, TwistMsg(stamp, "base_link", twist)))
    seen: set[tuple[int, str]] = set()
    for t, barcode, rng, bearing in measurements:
        subject = subject_of.get(int(barcode))
        if subject is None:
            dropped["unknown barcode"] += 1
            continue
        lid = str(subject)
        if lid not in landmark_ids:
            dropped["other robot"] += 1
            continue
        stamp = round(t * NS_PER_S)
        if (stamp, lid) in seen:
            dropped["repeated detection"] += 1
            continue
        seen.add((stamp, lid))
        msg = LandmarkObservationMsg(
            stamp,
            "camera",
            lid,
            float(rng),
            float(bearing),
            max(RANGE_STD_M, RANGE_STD_PER_M * float(rng)) ** 2,
            BEARING_STD_RAD**2,
        )
        items.append(("/landmarks", stamp, msg))

    start = odometry[0, 0] + lag
    x0, y0, yaw0 = truth_at(truth, start)
    params = dict(PARAMS)
    if odometry_only:
        for key in _LANDMARK_KEYS:
            del params[key]
    q_v = velocity_noise(odometry[:, 0], odometry[:, 1])
    q_w = velocity_noise(odometry[:, 0], odometry[:, 2])
    params["process_noise_covariance"] = planar_process_noise(
        position=POSITION_NOISE, yaw=2e-3, vx=q_v, vy=0.5, vyaw=q_w
    )
    params["initial_state"] = [x0, y0, 0.0, 0.0, 0.0, yaw0] + [0.0] * 9
    params["initial_estimate_covariance"] = [0.01, 0.01, 1e-9, 1e-9, 1e-9, 0.01] + [1e-4] * 9
    notes = {
        "robot": robot,
        "configuration": "odometry only (dead reckoning)"
        if odometry_only
        else "odometry + landmarks",
        "odometry_lag_s": lag,
        "odometry_lag_estimated": estimated is not None,
        "process_noise_vx": round(q_v, 6),
        "process_noise_vyaw": round(q_w, 6),
        "start_from_truth_at_s": round(float(start), 3),
        "truth_span_s": [round(float(truth[0, 0]), 3), round(float(truth[-1, 0]), 3)],
    }
    flag = " --odometry-only" if odometry_only else ""
    header = (
        f"roboloc EKF for MRCLAM robot {robot} (written by roboloc dataset convert mrclam{flag}).\n"
        + ("Dead reckoning: only the odometry commands are fused.\n" if odometry_only else "")
        + "The same settings for every robot; only initial_state (the truth pose at the\n"
        "first command) differs."
    )
    return write_conversion(
        output,
        items=items,
        truth=truth,
        landmarks=landmarks,
        map_name="landmarks.yaml",
        map_header=f"MRCLAM landmarks from {files['landmarks']} (subject -> x, y; Vicon std)",
        params=params,
        config_header=header,
        dropped={k: v for k, v in dropped.items() if v},
        notes=notes,
    )
