"""The indoor UWB "Labyrinth" dataset (T. Pfeifer, TU Chemnitz; libRSF text format).

``Indoor_UWB_Input.txt`` holds one measurement per line, the first word naming its type:
``range2 t range variance anchor_x anchor_y anchor_id snr`` (UWB ranges to 4 anchors) and
``odom2diff t v_a v_b v_y d var_a var_b var_y`` (wheel speeds of a differential drive);
``Indoor_UWB_GT.txt`` holds ``point2 t x y`` and four zero covariance entries (2D truth).

Quirks, and what the loader does (docs/datasets.md has the figures):

* **The wheel convention.**  The readme calls column 3 the right wheel and column 4 the left,
  and ``d`` (0.0785 m) the distance between the wheels.  Dead reckoning that way drifts off the
  truth (ATE 1.89 m); with column 3 as the *left* wheel and ``d`` as *half* the track
  (track 0.157 m) it follows it (ATE 0.28 m).  The loader writes ``WheelSpeeds.left`` = column 3,
  ``right`` = column 4 and ``wheels0_track`` = 2 d.  :func:`dead_reckoning` integrates the log
  either way, so the check can be repeated.
* **No heading in the truth.**  The filter starts at the first truth position with the heading
  of the first 0.1 m the truth moves (``notes.initial_heading_rad``), and a wide heading
  uncertainty.  A real recording of this kind (wheels and ranges, no heading sensor) starts
  from a heading known only roughly, and ranges observe the heading only through the motion:
  the configuration is the UKF's, whose sigma points carry a wide heading spread through the
  motion, where the EKF, linearised at a heading 90 degrees off, drove the first seconds the
  wrong way (docs/datasets.md, "Perturbed variants").
* **Anchors come with every range.**  The map (``beacons.yaml``) is collected from the range
  lines; an anchor whose position changes between lines is an error.
* **Motion noise from the wheels.**  The robot turns in place at up to 6.6 rad/s and
  stops and starts; the process noise of ``vx`` and ``vyaw`` is how fast the wheel speeds
  themselves change in the log (:func:`~roboloc.datasets._common.velocity_noise`; written to
  ``notes``), the lateral velocity gets almost none (a differential drive does not slide, and
  the wheels do not report it) and neither do the unmeasured accelerations; the heading, which
  the measured wheel speeds integrate to, gets little (1e-4 rad^2/s).
* **UWB ranges read long** (median +0.10 m against the truth).  The loader does not measure
  this against the truth: the configuration has the EKF estimate a range offset and a range
  scale error as bias states, from the same generic priors as the Plaza loader (offset 0 m, std
  2 m; scale 0, std 10 %), and fuses ranges with a robust (Huber) update.
"""

from __future__ import annotations

import itertools
import math
from pathlib import Path

import numpy as np

from roboloc.config.maps import Landmark
from roboloc.datasets._common import (
    NOISE_FLOOR,
    NS_PER_S,
    Conversion,
    FloatArray,
    Item,
    planar_process_noise,
    velocity_noise,
    write_conversion,
)
from roboloc.errors import DataError
from roboloc.sensing.messages import RangeObservationMsg, WheelSpeedsMsg

__all__ = ["convert_labyrinth", "dead_reckoning", "read_labyrinth"]

INPUT_NAME = "Indoor_UWB_Input.txt"
TRUTH_NAME = "Indoor_UWB_GT.txt"
_FIELDS = {"range2": 8, "odom2diff": 9, "point2": 8}

PARAMS: dict[str, object] = {
    # the unscented filter: the start heading is not known (see the module docstring)
    "filter_type": "ukf",
    "frequency": 20.0,
    "sensor_timeout": 0.2,
    "two_d_mode": True,
    "map_frame": "map",
    "odom_frame": "odom",
    "base_link_frame": "base_link",
    "world_frame": "map",
    "wheels0": "/wheels",
    "range0": "/uwb",
    "range0_map": "beacons.yaml",
    "range0_planar": True,
    "range0_robust_threshold": 2.0,
    "range0_rejection_threshold": 20.0,
    "range0_estimate_bias": True,
    "range0_bias": 0.0,
    "range0_bias_variance": 4.0,
    "range0_estimate_scale": True,
    "range0_scale_variance": 0.01,
}


def _lines(path: Path, kinds: tuple[str, ...]) -> dict[str, list[list[float]]]:
    if not path.is_file():
        raise DataError(f"The Labyrinth file {path} does not exist.")
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as err:
        raise DataError(f"Cannot read {path}: {err}") from err
    rows: dict[str, list[list[float]]] = {kind: [] for kind in kinds}
    for number, line in enumerate(text.splitlines(), start=1):
        fields = line.split()
        if not fields or fields[0].startswith("#"):
            continue
        kind = fields[0]
        if kind not in kinds:
            raise DataError(
                f"{path}, line {number}: unknown measurement type {kind!r}; "
                f"expected {' or '.join(kinds)}."
            )
        if len(fields) != _FIELDS[kind]:
            raise DataError(
                f"{path}, line {number}: a {kind} line has {_FIELDS[kind]} fields, "
                f"got {len(fields)} (a truncated file?)."
            )
        try:
            values = [float(f) for f in fields[1:]]
        except ValueError as err:
            raise DataError(f"{path}, line {number}: {err}.") from err
        if not all(math.isfinite(v) for v in values):
            raise DataError(f"{path}, line {number}: a value is NaN or infinite.")
        rows[kind].append(values)
    return rows


def read_labyrinth(folder: str | Path) -> tuple[FloatArray, FloatArray, FloatArray]:
    """``(ranges, wheels, truth)`` arrays: the lines' numbers after the type word.

    Raises:
        DataError: naming the file and line of anything malformed.
    """
    root = Path(folder)
    if not root.is_dir():
        raise DataError(f"The Labyrinth folder {root} does not exist.")
    data = _lines(root / INPUT_NAME, ("range2", "odom2diff"))
    truth = _lines(root / TRUTH_NAME, ("point2",))["point2"]
    for kind, rows in (("range2", data["range2"]), ("odom2diff", data["odom2diff"])):
        if not rows:
            raise DataError(f"{root / INPUT_NAME} holds no {kind} lines.")
    if len(truth) < 2:
        raise DataError(f"{root / TRUTH_NAME} holds fewer than two truth points.")
    return np.array(data["range2"]), np.array(data["odom2diff"]), np.array(truth)


def dead_reckoning(
    wheels: FloatArray, start: tuple[float, float, float], *, swap: bool, half_track: bool
) -> FloatArray:
    """Integrate odom2diff rows (unicycle, held speeds) from ``start``: rows (t, x, y, yaw).

    ``swap`` reads column 3 as the left wheel (the loader's convention); ``half_track`` reads
    ``d`` as half the track.
    """
    x, y, yaw = start
    out = [(float(wheels[0, 0]), x, y, yaw)]
    for prev, row in itertools.pairwise(wheels):
        a, b, d = float(prev[1]), float(prev[2]), float(prev[4])
        left, right = (a, b) if swap else (b, a)
        track = 2.0 * d if half_track else d
        v, w = 0.5 * (left + right), (right - left) / track
        dt = float(row[0] - prev[0])
        x += v * math.cos(yaw) * dt
        y += v * math.sin(yaw) * dt
        yaw += w * dt
        out.append((float(row[0]), x, y, yaw))
    return np.array(out)


def _initial_heading(truth: FloatArray) -> float:
    moved = np.hypot(truth[:, 1] - truth[0, 1], truth[:, 2] - truth[0, 2]) >= 0.1
    if not moved.any():
        return 0.0
    i = int(np.argmax(moved))
    return math.atan2(truth[i, 2] - truth[0, 2], truth[i, 1] - truth[0, 1])


def convert_labyrinth(folder: str | Path, output: str | Path) -> Conversion:
    """Convert the Labyrinth folder into ``output`` (see :mod:`roboloc.datasets._common`)."""
    ranges, wheels, truth_rows = read_labyrinth(folder)
    anchors: dict[str, tuple[float, float]] = {}
    items: list[Item] = []
    dropped: dict[str, int] = {}
    for t, rng, var, ax, ay, aid, _snr in ranges:
        lid = str(int(aid))
        known = anchors.setdefault(lid, (float(ax), float(ay)))
        if math.hypot(known[0] - ax, known[1] - ay) > 1e-6:
            raise DataError(
                f"{Path(folder) / INPUT_NAME}: anchor {lid} is at {known} and at ({ax}, {ay})."
            )
        stamp = round(t * NS_PER_S)
        items.append(("/uwb", stamp, RangeObservationMsg(stamp, "uwb", lid, rng, var)))
    tracks = set(np.round(wheels[:, 4], 9).tolist())
    if len(tracks) != 1 or not next(iter(tracks)) > 0.0:
        raise DataError(
            f"The odom2diff lines give several or non-positive wheel distances: {tracks}."
        )
    for t, a, b, _vy, _d, var_a, var_b, _var_y in wheels:
        stamp = round(t * NS_PER_S)
        msg = WheelSpeedsMsg(stamp, "base_link", float(a), float(b), float(var_a), float(var_b))
        items.append(("/wheels", stamp, msg))
    truth = np.column_stack((truth_rows[:, 0:3], np.full(len(truth_rows), math.nan)))
    heading = _initial_heading(truth)
    truth[:, 3] = 0.0  # the truth has no heading; TUM gets the identity rotation
    params = dict(PARAMS)
    track = 2.0 * float(next(iter(tracks)))
    params["wheels0_track"] = track
    q_v = velocity_noise(wheels[:, 0], 0.5 * (wheels[:, 1] + wheels[:, 2]))
    q_w = velocity_noise(wheels[:, 0], (wheels[:, 2] - wheels[:, 1]) / track)
    params["process_noise_covariance"] = planar_process_noise(
        position=1e-3, yaw=1e-4, vx=q_v, vy=NOISE_FLOOR, vyaw=q_w
    )
    x0, y0 = float(truth[0, 1]), float(truth[0, 2])
    params["initial_state"] = [x0, y0, 0.0, 0.0, 0.0, heading] + [0.0] * 9
    # the start speed is not known (the wheels tell it at once); a differential drive does
    # not slide sideways, and no sensor measures the accelerations
    initial = [0.01, 0.01, 1e-9, 1e-9, 1e-9, 0.1, 1.0, 1e-4, 1e-9, 1e-9, 1e-9, 1.0]
    params["initial_estimate_covariance"] = initial + [1e-4] * 3
    landmarks = [Landmark(lid, (x, y, 0.0)) for lid, (x, y) in sorted(anchors.items())]
    notes = {
        "wheel_columns": "column 3 = left, column 4 = right",
        "track_m": track,
        "process_noise_vx": round(q_v, 6),
        "process_noise_vyaw": round(q_w, 6),
        "initial_heading_rad": round(heading, 4),
        "truth_has_heading": False,
    }
    return write_conversion(
        output,
        items=items,
        truth=truth,
        landmarks=landmarks,
        map_name="beacons.yaml",
        map_header="Labyrinth UWB anchors (id -> x, y), collected from the range2 lines",
        params=params,
        config_header=(
            "roboloc UKF for the Labyrinth UWB dataset (written by roboloc dataset convert\n"
            "labyrinth): wheel speeds + UWB ranges; starts at the first truth position."
        ),
        dropped=dropped,
        notes=notes,
        truth_has_heading=False,
    )
