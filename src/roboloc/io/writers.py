"""Writing state estimates: TUM and CSV trajectories, ROS 1 bags and ROS 2 MCAP files.

:func:`write_estimates` picks the format by the extension of the target:

* ``.tum`` -- one line ``t x y z qx qy qz qw`` per estimate after a ``#`` comment line, space
  separated, the format of the TUM RGB-D benchmark that ``evo`` reads;
* ``.csv`` -- a header ``t,x,y,z,roll,...,az,var_x,...,var_az`` naming every variable of the
  estimates' state layout (:class:`~roboloc.core.layout.StateLayout`: the peer's 15 by default,
  a planar layout's 6 or 8, bias states by their names), then their values and the diagonal of
  their covariance per estimate;
* ``.bag`` / ``.mcap`` -- ``nav_msgs/Odometry`` on ``/odometry/filtered`` and the transform
  ``world_frame -> base_link_frame`` on ``/tf``, as robot_localization publishes them.  An
  ``.mcap`` target becomes one self-contained MCAP file (see :mod:`roboloc.io._logwriter`).

Times are written with 9 decimals (nanoseconds) and values with the shortest decimal that reads
back as the same float64.  Every write is all or nothing.
"""

from __future__ import annotations

import math
import os
from collections.abc import Iterator, Sequence
from pathlib import Path

import numpy as np
import numpy.typing as npt

from roboloc.core.state import Gaussian
from roboloc.errors import DataError
from roboloc.frames import estimate_pose
from roboloc.io._logwriter import staged_output, write_log_file, write_records
from roboloc.peer import PEER_VARIABLES
from roboloc.sensing.messages import (
    OdometryMsg,
    PoseWithCovariance,
    TransformMsg,
    TwistWithCovariance,
)

__all__ = [
    "ESTIMATE_SUFFIXES",
    "ODOMETRY_TOPIC",
    "TUM_HEADER",
    "TUM_POSITIONS_ONLY",
    "read_tum",
    "write_estimates",
    "write_records",
]

FloatArray = npt.NDArray[np.float64]

#: Extensions :func:`write_estimates` understands.
ESTIMATE_SUFFIXES: tuple[str, ...] = (".tum", ".csv", ".bag", ".mcap")
#: Topic of the filtered odometry in written logs, as robot_localization names it.
ODOMETRY_TOPIC = "/odometry/filtered"
TUM_HEADER = "# timestamp tx ty tz qx qy qz qw"
#: The TUM comment line that marks a trajectory of positions only (a truth without heading).
TUM_POSITIONS_ONLY = "# roboloc: positions only, the quaternions are placeholders"
_POSE_VARIABLES = PEER_VARIABLES  # what TUM and Odometry carry: a layout's missing ones are 0


def _csv_header(names: Sequence[str]) -> str:
    return ",".join(["t", *names, *(f"var_{name}" for name in names)])


def _csv_columns(target: Path, estimates: Sequence[Gaussian]) -> tuple[str, ...]:
    """The variables a CSV names: those of the estimates' layout (the peer's 15 for estimates
    made without one, whatever follows them unnamed and not written)."""
    if not estimates:
        return _POSE_VARIABLES
    layout = estimates[0].layout
    for index, estimate in enumerate(estimates):
        if estimate.layout != layout:
            raise DataError(
                f"Cannot write {target}: estimate {index} has the state "
                f"{estimate.layout.describe()}, estimate 0 {layout.describe()}; one file holds "
                "one state layout."
            )
    if layout.size == np.asarray(estimates[0].x).shape[0]:
        return layout.names
    return layout.motion


def _stamp_ns(stamp: float) -> int:
    """Seconds to the nearest integer nanosecond, without the rounding of ``stamp * 1e9``."""
    whole = math.floor(stamp)
    return int(whole) * 1_000_000_000 + round((stamp - whole) * 1e9)


def _number(value: float) -> str:
    return repr(float(value))


def _check_estimates(target: Path, estimates: Sequence[Gaussian]) -> None:
    for index, estimate in enumerate(estimates):
        x = np.asarray(estimate.x)
        P = np.asarray(estimate.P)
        n = x.shape[0] if x.ndim == 1 else -1
        m = estimate.layout.motion_size
        if n < m or P.shape != (n, n):
            raise DataError(
                f"Cannot write {target}: estimate {index} must have x of shape (n,) and P of "
                f"shape (n, n), n >= {m} ({m} motion variables plus any bias states). "
                f"Got {x.shape} and {P.shape}."
            )
        if not math.isfinite(estimate.stamp):
            raise DataError(
                f"Cannot write {target}: estimate {index} has the stamp {estimate.stamp}."
            )


def _write_tum(staged: Path, estimates: Sequence[Gaussian], positions_only: bool) -> None:
    with staged.open("w", encoding="utf-8", newline="\n") as out:
        out.write(TUM_HEADER + "\n")
        if positions_only:
            out.write(TUM_POSITIONS_ONLY + "\n")
        for estimate in estimates:
            pose = estimate_pose(estimate)
            values = [*pose.position.tolist(), *pose.q_xyzw.tolist()]
            out.write(f"{estimate.stamp:.9f} " + " ".join(map(_number, values)) + "\n")


def _write_csv(staged: Path, estimates: Sequence[Gaussian], names: Sequence[str]) -> None:
    with staged.open("w", encoding="utf-8", newline="\n") as out:
        out.write(_csv_header(names) + "\n")
        count = len(names)
        for estimate in estimates:
            values = [  # the layout's variables in its order
                *np.asarray(estimate.x, dtype=np.float64)[:count].tolist(),
                *np.diag(np.asarray(estimate.P, dtype=np.float64))[:count].tolist(),
            ]
            out.write(f"{estimate.stamp:.9f}," + ",".join(map(_number, values)) + "\n")


def _log_messages(
    estimates: Sequence[Gaussian], world_frame: str, base_link_frame: str
) -> Iterator[tuple[str, int, object]]:
    for estimate in estimates:
        stamp_ns = _stamp_ns(estimate.stamp)
        pose = estimate_pose(estimate)
        q_xyzw = pose.q_xyzw
        odometry = OdometryMsg(
            stamp_ns=stamp_ns,
            frame_id=world_frame,
            child_frame_id=base_link_frame,
            pose=PoseWithCovariance(
                position=pose.position, q_xyzw=q_xyzw, covariance=pose.pose_covariance
            ),
            twist=TwistWithCovariance(
                linear=pose.linear_velocity,
                angular=pose.angular_velocity,
                covariance=pose.twist_covariance,
            ),
        )
        transform = TransformMsg(
            stamp_ns=stamp_ns,
            parent_frame=world_frame,
            child_frame=base_link_frame,
            translation=pose.position.copy(),
            q_xyzw=q_xyzw,
            static=False,
        )
        yield ODOMETRY_TOPIC, stamp_ns, odometry
        yield "/tf", stamp_ns, [transform]


def write_estimates(
    path: str | os.PathLike[str],
    estimates: Sequence[Gaussian],
    *,
    world_frame: str,
    base_link_frame: str,
    positions_only: bool = False,
) -> None:
    """Write state estimates to ``path`` in the format of its extension (see the module doc).

    ``positions_only`` (TUM only) adds the :data:`TUM_POSITIONS_ONLY` comment: the orientations
    written are placeholders, and roboloc's readers treat the file as positions only.

    The pose (quaternion from roll, pitch, yaw), the twist and their covariance blocks come from
    :func:`roboloc.frames.estimate_pose`; stamps are rounded to the nearest nanosecond in logs.  An
    existing file at ``path`` is replaced; a failed write leaves it untouched and leaves nothing new
    behind.

    Raises:
        DataError: for an unsupported extension (listing the supported ones), a missing output
            directory, an estimate of the wrong shape or with a stamp that is not finite (or
            negative, for a log), or a failed write.
    """
    target = Path(path)
    suffix = target.suffix
    if suffix not in ESTIMATE_SUFFIXES:
        raise DataError(
            f"Cannot write {target}: unsupported extension {suffix!r}; "
            f"supported are {', '.join(ESTIMATE_SUFFIXES)}."
        )
    _check_estimates(target, estimates)
    if positions_only and suffix != ".tum":
        raise DataError(f"Cannot write {target}: only a TUM file can be marked positions only.")
    if suffix in (".bag", ".mcap"):
        for index, estimate in enumerate(estimates):
            if estimate.stamp < 0.0:
                raise DataError(
                    f"Cannot write {target}: estimate {index} has the negative stamp "
                    f"{estimate.stamp}; ROS logs start at 0."
                )
        write_log_file(
            target, _log_messages(estimates, world_frame, base_link_frame), suffix=suffix
        )
        return
    with staged_output(target) as staged:
        try:
            if suffix == ".tum":
                _write_tum(staged, estimates, positions_only)
            else:
                _write_csv(staged, estimates, _csv_columns(target, estimates))
        except OSError as err:
            raise DataError(f"Cannot write {target}: {err}") from err


def read_tum(path: str | os.PathLike[str]) -> tuple[FloatArray, FloatArray]:
    """Read a TUM trajectory: times (N,) in seconds and poses (N, 7) as ``x y z qx qy qz qw``.

    Blank lines and lines starting with ``#`` are skipped; fields may be separated by any
    whitespace.

    Raises:
        DataError: when the file cannot be read, or naming the line number of a line that is not
            eight numbers.
    """
    source = Path(path)
    try:
        text = source.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as err:
        raise DataError(f"Cannot read the trajectory {source}: {err}") from err
    rows: list[list[float]] = []
    for number, line in enumerate(text.splitlines(), start=1):
        stripped = line.strip()
        if not stripped or stripped.startswith("#"):
            continue
        fields = stripped.split()
        if len(fields) != 8:
            raise DataError(
                f"{source}, line {number}: expected 8 numbers (t x y z qx qy qz qw), "
                f"got {len(fields)} fields."
            )
        try:
            rows.append([float(f) for f in fields])
        except ValueError as err:
            raise DataError(f"{source}, line {number}: {err}.") from err
    data = np.array(rows, dtype=np.float64).reshape(len(rows), 8)
    return data[:, 0].copy(), data[:, 1:].copy()
