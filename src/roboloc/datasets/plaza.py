"""CMU Plaza range-only data sets (Djugash, Hamner, Roth, JFR 2009), the ``.mat`` format.

A file holds ``GT`` (t, x, y, heading: GPS/INS truth), ``DR`` (t, distance step, heading step:
odometry increments since the previous row), ``DRp`` (the dead reckoning shipped with the data,
not used), ``TD`` (t, antenna, beacon, range: UWB ranges) and ``TL`` (beacon, x, y).

What the loader does (docs/datasets.md has the figures):

* **Increments become velocities.**  Row ``i`` of ``DR`` covers ``t[i-1] .. t[i]``: it becomes a
  twist ``vx = distance / dt``, ``vyaw = heading step / dt`` (``vy = 0``) stamped at the end of
  the interval, the row's own time (which is also a truth time, so estimates and truth pair up
  exactly).  The first row's interval starts at the truth's first time.  A row whose time
  does not increase is dropped (``odometry stamp not increasing``).
* **Measured heading steps.**  The increments are measured, not commanded, so the heading is
  what they integrate to: its own process noise is small (1e-4 rad^2/s; the turn-rate noise of
  the twist carries the rest).  With 1e-3 the heading's variance grew to a standard deviation of
  0.36 rad over the file's 70 s without ranges, and the UKF, whose mean accounts for that spread
  (the mean of ``cos(yaw)`` shrinks by ``exp(-var / 2)``), fell 2.7 m short along the path.
* **Ranges out of order.**  ``TD`` is not sorted by time; the log is (every message is written
  in stamp order).  Ranges at the same stamp to the same beacon after the first are dropped
  (``repeated range``).
* **Ranges read long** (about 2.8 m, median, in Plaza 1), and the excess grows with the range
  (about 7 % of it; an offset alone fits the ranges much worse).  The configuration *estimates*
  a range offset and a range scale error as bias states of the EKF, from generic priors (offset
  0 m, std 2 m; scale 0, std 10 %), and a yaw-rate bias of the odometry (0, std 0.01 rad/s),
  which the issue says the heading may carry.  No value measured on a file is written.
  The odometry's speed scale is not estimated (``twist0_estimate_scale`` stays off): on Plaza 1
  it trades off against the range offset and scale and the ATE triples (docs/datasets.md).
"""

from __future__ import annotations

import math
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np

from roboloc.config.maps import Landmark
from roboloc.datasets._common import NS_PER_S, Conversion, FloatArray, Item, write_conversion
from roboloc.errors import DataError
from roboloc.sensing.messages import RangeObservationMsg, TwistMsg, TwistWithCovariance

__all__ = ["RANGE_STD_M", "convert_plaza", "read_plaza"]

RANGE_STD_M = 1.0
V_STD_MPS = 0.1
VY_STD_MPS = 0.05
W_STD_RADPS = 0.05
_ARRAYS = {"GT": 4, "DR": 3, "TD": 4, "TL": 3}

PARAMS: dict[str, object] = {
    "frequency": 10.0,
    "sensor_timeout": 0.5,
    "two_d_mode": True,
    "map_frame": "map",
    "odom_frame": "odom",
    "base_link_frame": "base_link",
    "world_frame": "map",
    "twist0": "/odom",
    "twist0_config": [False] * 6 + [True, True, False, False, False, True] + [False] * 3,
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
    "twist0_estimate_yaw_rate_bias": True,
    "twist0_yaw_rate_bias_variance": 1e-4,
    # the heading follows the measured heading steps (through vyaw); it needs little noise of
    # its own (see the module docstring)
    "process_noise_covariance": [
        *(0.01, 0.01, 1e-6, 1e-6, 1e-6, 1e-4),
        *(0.5, 0.5, 1e-6, 1e-6, 1e-6, 0.1),
        *(1e-3, 1e-3, 1e-6),
    ],
}


def read_plaza(path: str | Path) -> dict[str, FloatArray]:
    """The ``GT``, ``DR``, ``TD`` and ``TL`` arrays of a Plaza ``.mat`` file, checked.

    Raises:
        DataError: naming the file when it is missing, not a MATLAB file, or lacks an array or
            has one of the wrong shape or with NaN values.
    """
    source = Path(path)
    if not source.is_file():
        raise DataError(f"The Plaza file {source} does not exist.")
    try:
        from scipy.io import loadmat
    except ImportError as err:  # pragma: no cover - scipy is a dependency
        raise DataError("Reading a Plaza .mat file needs scipy (pip install scipy).") from err
    try:
        content: dict[str, Any] = loadmat(str(source))
    except (OSError, ValueError, TypeError, NotImplementedError) as err:
        raise DataError(f"Cannot read {source} as a MATLAB file: {err}") from err
    arrays: dict[str, FloatArray] = {}
    for name, columns in _ARRAYS.items():
        if name not in content:
            have = ", ".join(sorted(k for k in content if not k.startswith("__"))) or "none"
            raise DataError(f"{source} has no {name} array (it has: {have}).")
        array = np.asarray(content[name], dtype=np.float64)
        if array.ndim != 2 or array.shape[1] != columns or array.shape[0] < 2:
            raise DataError(
                f"{source}: {name} must be a table of {columns} columns and at least 2 rows. "
                f"Got shape {array.shape}."
            )
        if not np.all(np.isfinite(array)):
            raise DataError(f"{source}: {name} holds NaN or infinite values.")
        arrays[name] = array
    return arrays


def convert_plaza(path: str | Path, output: str | Path) -> Conversion:
    """Convert a Plaza ``.mat`` file into ``output`` (see :mod:`roboloc.datasets._common`)."""
    arrays = read_plaza(path)
    truth, dr, td, tl = arrays["GT"], arrays["DR"], arrays["TD"], arrays["TL"]
    dropped: Counter[str] = Counter()
    items: list[Item] = []
    cov = np.diag([V_STD_MPS**2, VY_STD_MPS**2, 1e-6, 1e-6, 1e-6, W_STD_RADPS**2])
    previous = float(truth[0, 0])
    for t, step, turn in dr:
        dt = float(t) - previous
        if not dt > 0.0:
            dropped["odometry stamp not increasing"] += 1
            continue
        stamp = round(float(t) * NS_PER_S)
        previous = float(t)
        twist = TwistWithCovariance(
            np.array([step / dt, 0.0, 0.0]), np.array([0.0, 0.0, turn / dt]), cov
        )
        items.append(("/odom", stamp, TwistMsg(stamp, "base_link", twist)))
    beacons = {str(int(b)): (float(x), float(y)) for b, x, y in tl}
    seen: set[tuple[int, str]] = set()
    out_of_order = int(np.sum(np.diff(td[:, 0]) < 0))
    for t, _antenna, beacon, rng in td:
        bid = str(int(beacon))
        stamp = round(float(t) * NS_PER_S)
        if (stamp, bid) in seen:
            dropped["repeated range"] += 1
            continue
        seen.add((stamp, bid))
        msg = RangeObservationMsg(stamp, "uwb", bid, float(rng), RANGE_STD_M**2)
        items.append(("/uwb", stamp, msg))
    unknown = sorted({str(int(b)) for b in td[:, 2]} - set(beacons))
    params = dict(PARAMS)
    x0, y0, h0 = (float(v) for v in truth[0, 1:4])
    yaw0 = math.remainder(h0, 2 * math.pi)
    params["initial_state"] = [x0, y0, 0.0, 0.0, 0.0, yaw0] + [0.0] * 9
    params["initial_estimate_covariance"] = [0.25, 0.25, 1e-9, 1e-9, 1e-9, 0.01] + [1e-2] * 9
    notes: dict[str, object] = {
        "ranges_out_of_order": out_of_order,
        "beacons_without_position": unknown,
        "range_bias": "estimated by the filter (offset and scale states; see docs/datasets.md)",
    }
    return write_conversion(
        output,
        items=items,
        truth=truth,
        landmarks=[Landmark(b, (x, y, 0.0)) for b, (x, y) in sorted(beacons.items())],
        map_name="beacons.yaml",
        map_header=f"CMU Plaza beacons from the TL array of {Path(path).name} (id -> x, y)",
        params=params,
        config_header=(
            "roboloc EKF for a CMU Plaza file (written by roboloc dataset convert plaza):\n"
            "odometry increments as velocities + UWB ranges; starts at the first truth pose."
        ),
        dropped={k: v for k, v in dropped.items() if v},
        notes=notes,
    )
