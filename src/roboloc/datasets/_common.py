"""What every dataset loader shares: the output folder, the truth file, the map, the config.

A conversion writes into one folder ``OUT``:

* ``log.mcap`` -- the sensor messages (ROS 2 MCAP; roboloc's own message types are embedded);
* ``truth.tum`` -- the ground truth, TUM format (planar truth: z = 0, yaw as a quaternion; a
  truth without heading starts with the comment :data:`roboloc.io.TUM_POSITIONS_ONLY`
  and has identity quaternions);
* ``landmarks.yaml`` (or ``beacons.yaml``) -- the map, :mod:`roboloc.config.maps` format;
* ``config.yaml`` -- a ROS 2 parameter file for ``roboloc run`` (map path relative to it);
* ``conversion.yaml`` -- what the loader did: counts of dropped records, estimated constants.

Every file is written all or nothing; a folder that already holds any of them is refused.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import numpy.typing as npt
import yaml

from roboloc.config.maps import Landmark
from roboloc.core.state import Gaussian
from roboloc.errors import DataError
from roboloc.io import write_estimates, write_records
from roboloc.peer import PEER_INDEX, PEER_SIZE, PEER_VARIABLES

__all__ = [
    "NOISE_FLOOR",
    "Conversion",
    "load_table",
    "planar_process_noise",
    "prepare_output",
    "truth_at",
    "velocity_noise",
    "write_config_and_info",
    "write_conversion",
]

FloatArray = npt.NDArray[np.float64]
Item = tuple[str, int, object]
NS_PER_S = 1_000_000_000
OUTPUT_NAMES = ("log.mcap", "truth.tum", "config.yaml", "conversion.yaml")


@dataclass(frozen=True)
class Conversion:
    """The files a loader wrote and what it counted.

    ``map`` is ``None`` for a dataset without landmarks or beacons (BROAD); ``scored_truth``
    is the truth of only the samples a benchmark scores, when it has such a subset (BROAD's
    movement phases).
    """

    folder: Path
    log: Path
    truth: Path
    map: Path | None
    config: Path
    messages: int
    dropped: Mapping[str, int] = field(default_factory=dict)
    notes: Mapping[str, object] = field(default_factory=dict)
    scored_truth: Path | None = None


def load_table(path: Path, *, columns: int, what: str) -> FloatArray:
    """A whitespace-separated numeric table with ``#`` comments, as (N, columns) floats.

    Raises:
        DataError: naming the file when it is missing, empty, ragged or not numeric.
    """
    if not path.is_file():
        raise DataError(f"The {what} file {path} does not exist.")
    rows: list[list[float]] = []
    try:
        lines = path.read_text(encoding="utf-8", errors="strict").splitlines()
    except (OSError, UnicodeDecodeError) as err:
        raise DataError(f"Cannot read the {what} file {path}: {err}") from err
    for number, line in enumerate(lines, start=1):
        text = line.split("#", 1)[0].strip()
        if not text:
            continue
        fields = text.split()
        if len(fields) != columns:
            raise DataError(
                f"{path}, line {number}: expected {columns} columns, got {len(fields)} "
                "(a truncated or foreign file?)."
            )
        try:
            rows.append([float(f) for f in fields])
        except ValueError as err:
            raise DataError(f"{path}, line {number}: {err}.") from err
    if not rows:
        raise DataError(f"The {what} file {path} holds no data.")
    table = np.array(rows, dtype=np.float64)
    if not np.all(np.isfinite(table)):
        bad = int(np.argwhere(~np.isfinite(table))[0][0])
        raise DataError(f"{path}: row {bad + 1} of the data holds a NaN or infinite value.")
    return table


#: The smallest process noise density written (out-of-plane and unmeasured variables).
NOISE_FLOOR = 1e-6


def velocity_noise(stamps: FloatArray, values: FloatArray) -> float:
    """The random-walk density (variance per second) of a velocity, from its own readings.

    The mean of ``(v[i+1] - v[i])^2 / (t[i+1] - t[i])`` over consecutive readings whose time
    increases: how fast the robot's velocity actually changes in this log (its acceleration
    spectrum).  It includes the readings' own noise, so it errs on the wide side; it is never
    below :data:`NOISE_FLOOR`.  Derived from the odometry alone, never from the truth.

    Raises:
        DataError: if fewer than two readings have increasing times.
    """
    t = np.asarray(stamps, dtype=np.float64)
    v = np.asarray(values, dtype=np.float64)
    dt = np.diff(t)
    ok = dt > 0.0
    if t.shape != v.shape or not np.any(ok):
        raise DataError(
            f"Cannot derive a velocity noise from {v.shape} readings at {t.shape} times: at "
            "least two readings with increasing times are needed."
        )
    density = float(np.mean(np.diff(v)[ok] ** 2 / dt[ok]))
    return max(density, NOISE_FLOOR)


def planar_process_noise(
    *, position: float, yaw: float, vx: float, vy: float, vyaw: float
) -> list[float]:
    """The 15 diagonal entries of ``process_noise_covariance`` for a planar robot.

    Out-of-plane variables get :data:`NOISE_FLOOR`, and so do the three accelerations: no
    sensor of the datasets measures acceleration, so the velocity noise (from
    :func:`velocity_noise`) carries the robot's acceleration and the acceleration states stay
    near zero instead of wandering.
    """
    planar = {"x": position, "y": position, "yaw": yaw, "vx": vx, "vy": vy, "vyaw": vyaw}
    return [planar.get(name, NOISE_FLOOR) for name in PEER_VARIABLES]


def truth_at(truth: FloatArray, t: float) -> tuple[float, float, float]:
    """Truth (t, x, y, yaw rows) interpolated at ``t`` (yaw unwrapped, then wrapped)."""
    yaw = np.unwrap(truth[:, 3])
    x = float(np.interp(t, truth[:, 0], truth[:, 1]))
    y = float(np.interp(t, truth[:, 0], truth[:, 2]))
    a = float(np.interp(t, truth[:, 0], yaw))
    return x, y, math.remainder(a, 2.0 * math.pi)


def _map_text(landmarks: Sequence[Landmark], header: str) -> str:
    lines = [f"# {line}" if line else "#" for line in header.splitlines()]
    for lm in landmarks:
        x, y, z = lm.position
        entry = f"[{x:.6f}, {y:.6f}, {z:.6f}]"
        if any(s > 0.0 for s in lm.std):
            sx, sy, sz = lm.std
            entry = f"{{position: {entry}, std: [{sx:.6g}, {sy:.6g}, {sz:.6g}]}}"
        lines.append(f'"{lm.id}": {entry}')
    return "\n".join(lines) + "\n"


def _truth_estimates(truth: FloatArray) -> list[Gaussian]:
    zeros = np.zeros((PEER_SIZE, PEER_SIZE))
    out = []
    ix, iy, iyaw = (PEER_INDEX[n] for n in ("x", "y", "yaw"))
    for t, x, y, yaw in truth:
        state = np.zeros(PEER_SIZE)
        state[ix], state[iy], state[iyaw] = x, y, math.remainder(float(yaw), 2.0 * math.pi)
        out.append(Gaussian(float(t), state, zeros))
    return out


def prepare_output(folder: str | Path, names: Sequence[str]) -> Path:
    """The output folder, created if needed, after checking it holds none of ``names``.

    Raises:
        DataError: if it is a file, its parent is missing, or it already holds one of them.
    """
    out = Path(folder)
    if out.exists() and not out.is_dir():
        raise DataError(f"Cannot write into {out}: it is a file.")
    if not out.parent.is_dir():
        raise DataError(f"Cannot write into {out}: the folder {out.parent} does not exist.")
    existing = [n for n in names if (out / n).exists()]
    if existing:
        raise DataError(
            f"{out} already holds {', '.join(existing)}; choose an empty or new output folder."
        )
    out.mkdir(exist_ok=True)
    return out


def write_config_and_info(
    out: Path,
    *,
    params: Mapping[str, object],
    config_header: str,
    messages: int,
    dropped: Mapping[str, int],
    notes: Mapping[str, object],
) -> None:
    """``out/config.yaml`` (a ROS 2 parameter file, ``config_header`` as comments) and
    ``out/conversion.yaml`` (the message count, the drops and the notes)."""
    node = {"roboloc_ekf": {"ros__parameters": dict(params)}}
    body = yaml.safe_dump(node, sort_keys=False, default_flow_style=None, width=100)
    header = "".join(f"# {line}\n" if line else "#\n" for line in config_header.splitlines())
    (out / "config.yaml").write_text(header + body, encoding="utf-8")
    info = {"messages": messages, "dropped": dict(dropped), "notes": dict(notes)}
    (out / "conversion.yaml").write_text(
        yaml.safe_dump(info, sort_keys=False, width=100), encoding="utf-8"
    )


def write_conversion(
    folder: str | Path,
    *,
    items: Sequence[Item],
    truth: FloatArray,
    landmarks: Sequence[Landmark],
    map_name: str,
    map_header: str,
    params: Mapping[str, object],
    config_header: str,
    dropped: Mapping[str, int],
    notes: Mapping[str, object],
    truth_has_heading: bool = True,
) -> Conversion:
    """Write the output folder of a conversion (see the module docstring).

    ``items`` are ``(topic, stamp_ns, record)`` (sorted here by stamp); ``truth`` rows are
    ``t, x, y, yaw``; ``params`` the filter parameters (``<kind>N_map`` set to ``map_name``).

    Raises:
        DataError: if the folder's parent is missing or it already holds converted files.
    """
    out = prepare_output(folder, (*OUTPUT_NAMES, map_name))
    ordered = sorted(items, key=lambda item: item[1])
    write_records(out / "log.mcap", ordered)
    write_estimates(
        out / "truth.tum",
        _truth_estimates(truth),
        world_frame="map",
        base_link_frame="base_link",
        positions_only=not truth_has_heading,
    )
    (out / map_name).write_text(_map_text(landmarks, map_header), encoding="utf-8")
    write_config_and_info(
        out,
        params=params,
        config_header=config_header,
        messages=len(ordered),
        dropped=dropped,
        notes=notes,
    )
    return Conversion(
        folder=out,
        log=out / "log.mcap",
        truth=out / "truth.tum",
        map=out / map_name,
        config=out / "config.yaml",
        messages=len(ordered),
        dropped=dict(dropped),
        notes=dict(notes),
    )
