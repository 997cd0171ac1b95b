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
from collections.abc import Iterable, Sequence
from contextlib import ExitStack
from pathlib import Path
from types import TracebackType
from typing import TextIO

import numpy as np
import numpy.typing as npt

from roboloc.core.layout import StateLayout
from roboloc.core.state import Gaussian
from roboloc.errors import DataError
from roboloc.frames import estimate_pose
from roboloc.io._logwriter import LogFileWriter, staged_output, write_records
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
    "EstimateWriter",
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


def _stamp_ns(stamp: float) -> int:
    """Seconds to the nearest integer nanosecond, without the rounding of ``stamp * 1e9``."""
    whole = math.floor(stamp)
    return int(whole) * 1_000_000_000 + round((stamp - whole) * 1e9)


def _number(value: float) -> str:
    return repr(float(value))


def _check_estimate(target: Path, index: int, estimate: Gaussian, *, log: bool) -> None:
    """An estimate a file can hold: x (n,) and P (n, n) with n no smaller than its layout's
    motion variables, a finite stamp (not negative in a ``log``)."""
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
        raise DataError(f"Cannot write {target}: estimate {index} has the stamp {estimate.stamp}.")
    if log and estimate.stamp < 0.0:
        raise DataError(
            f"Cannot write {target}: estimate {index} has the negative stamp "
            f"{estimate.stamp}; ROS logs start at 0."
        )


def _tum_line(estimate: Gaussian) -> str:
    pose = estimate_pose(estimate)
    values = [*pose.position.tolist(), *pose.q_xyzw.tolist()]
    return f"{estimate.stamp:.9f} " + " ".join(map(_number, values)) + "\n"


def _csv_line(estimate: Gaussian, count: int) -> str:
    values = [  # the layout's first ``count`` variables, in its order
        *np.asarray(estimate.x, dtype=np.float64)[:count].tolist(),
        *np.diag(np.asarray(estimate.P, dtype=np.float64))[:count].tolist(),
    ]
    return f"{estimate.stamp:.9f}," + ",".join(map(_number, values)) + "\n"


def _log_messages(
    estimate: Gaussian, world_frame: str, base_link_frame: str
) -> tuple[tuple[str, int, object], tuple[str, int, object]]:
    """The filtered odometry and the ``world_frame -> base_link_frame`` transform of one
    estimate, as ``(topic, log_ns, record)``."""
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
    return (ODOMETRY_TOPIC, stamp_ns, odometry), ("/tf", stamp_ns, [transform])


class EstimateWriter:
    """State estimates into a file as they are made, all or nothing: a context manager.

    ``with EstimateWriter(path, world_frame=..., base_link_frame=...) as out: out.add(estimate)``
    writes each estimate when it is added, in the format of the extension (see the module doc),
    to a temporary name next to ``path``; a block that ends normally puts the finished file at
    ``path`` (replacing one there), a block that raises leaves ``path`` as it was and nothing
    new behind.  Only the open file is held, so memory does not grow with the number of
    estimates: ``roboloc run`` streams its estimates through one (the ``sink`` of
    :func:`roboloc.localize.runner.run_log`), and :func:`write_estimates` writes a list with one.

    A CSV names the variables of the first estimate's layout; every later estimate must have
    that layout.  :attr:`count` is the number of estimates written.

    Raises:
        DataError: when made: an unsupported extension, or ``positions_only`` for a file that
            is not TUM; when opened: a missing output directory or a directory at ``path``;
            from :meth:`add`: an estimate of the wrong shape or layout, or with a stamp that is
            not finite (or negative, for a log); from any of them or the close: a failed write.
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        *,
        world_frame: str,
        base_link_frame: str,
        positions_only: bool = False,
    ) -> None:
        target = Path(path)
        suffix = target.suffix
        if suffix not in ESTIMATE_SUFFIXES:
            raise DataError(
                f"Cannot write {target}: unsupported extension {suffix!r}; "
                f"supported are {', '.join(ESTIMATE_SUFFIXES)}."
            )
        if positions_only and suffix != ".tum":
            raise DataError(f"Cannot write {target}: only a TUM file can be marked positions only.")
        self.target = target
        self.world_frame = world_frame
        self.base_link_frame = base_link_frame
        self.positions_only = positions_only
        self.count = 0
        self._suffix = suffix
        self._stack = ExitStack()
        self._text: TextIO | None = None
        self._log: LogFileWriter | None = None
        self._layout: StateLayout | None = None
        self._columns = 0  # how many variables a CSV line holds (0: no header written yet)

    def __enter__(self) -> EstimateWriter:
        with ExitStack() as stack:
            if self._suffix in (".bag", ".mcap"):
                self._log = stack.enter_context(LogFileWriter(self.target, suffix=self._suffix))
            else:
                staged = stack.enter_context(staged_output(self.target))
                try:
                    self._text = stack.enter_context(
                        staged.open("w", encoding="utf-8", newline="\n")
                    )
                    if self._suffix == ".tum":
                        self._text.write(TUM_HEADER + "\n")
                        if self.positions_only:
                            self._text.write(TUM_POSITIONS_ONLY + "\n")
                except OSError as err:
                    raise DataError(f"Cannot write {self.target}: {err}") from err
            self._stack = stack.pop_all()
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        traceback: TracebackType | None,
    ) -> None:
        if exc_type is None and self._suffix == ".csv" and not self._columns:
            self._put(_csv_header(_POSE_VARIABLES) + "\n")  # no estimate: the peer's names
        self._text = None
        self._log = None
        if exc_type is not None:  # the block failed: the target stays as it was
            self._stack.__exit__(exc_type, exc, traceback)
            return
        try:
            self._stack.close()  # closes the file, then renames it onto the target
        except OSError as err:
            raise DataError(f"Cannot write {self.target}: {err}") from err

    def add(self, estimate: Gaussian) -> None:
        """Write one estimate (the next line, or an odometry message and its transform)."""
        index = self.count
        log = self._log
        if log is None and self._text is None:
            raise DataError(f"Cannot write {self.target}: the writer is not open.")
        _check_estimate(self.target, index, estimate, log=log is not None)
        if log is not None:
            for topic, stamp_ns, record in _log_messages(
                estimate, self.world_frame, self.base_link_frame
            ):
                log.write(topic, stamp_ns, record)
        else:
            tum = self._suffix == ".tum"
            try:
                self._put(
                    _tum_line(estimate)
                    if tum
                    else _csv_line(estimate, self._csv_columns(index, estimate))
                )
            except OSError as err:
                raise DataError(f"Cannot write {self.target}: {err}") from err
        self.count = index + 1

    def _csv_columns(self, index: int, estimate: Gaussian) -> int:
        """How many variables the CSV holds: those of the first estimate's layout (the motion
        variables when its state is longer than the layout names), in a header written then."""
        layout = self._layout
        if layout is None:
            layout = self._layout = estimate.layout
            names = (
                layout.names if layout.size == np.asarray(estimate.x).shape[0] else layout.motion
            )
            self._put(_csv_header(names) + "\n")
            self._columns = len(names)
        elif estimate.layout != layout:
            raise DataError(
                f"Cannot write {self.target}: estimate {index} has the state "
                f"{estimate.layout.describe()}, estimate 0 {layout.describe()}; one file holds "
                "one state layout."
            )
        return self._columns

    def _put(self, text: str) -> None:
        if self._text is None:
            return
        try:
            self._text.write(text)
        except OSError as err:
            raise DataError(f"Cannot write {self.target}: {err}") from err


def write_estimates(
    path: str | os.PathLike[str],
    estimates: Iterable[Gaussian],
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
    behind.  The estimates go through an :class:`EstimateWriter` one by one, so ``estimates``
    may be a generator.

    Raises:
        DataError: for an unsupported extension (listing the supported ones), a missing output
            directory, an estimate of the wrong shape or with a stamp that is not finite (or
            negative, for a log), or a failed write.
    """
    with EstimateWriter(
        path,
        world_frame=world_frame,
        base_link_frame=base_link_frame,
        positions_only=positions_only,
    ) as out:
        for estimate in estimates:
            out.add(estimate)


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
