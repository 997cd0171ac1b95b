"""Reading trajectories to evaluate: TUM, CSV, KITTI, EuRoC ground truth, and ROS log topics.

:func:`read_trajectory` picks the reader by the file (see its docstring).  Formats:

* **TUM** -- ``t x y z qx qy qz qw`` per line (:func:`roboloc.io.read_tum`); a comment line
  :data:`POSITIONS_ONLY` before the first pose says the quaternions are placeholders (a truth
  without heading, as the dataset loaders write it): the trajectory has no orientation;
* **CSV** -- a header line naming the columns.  roboloc's own CSV output
  (``t,x,...,yaw,...,var_x,...``) gives the pose and the diagonal of its covariance; other CSV
  files need a time column (``t``, ``time``, ``timestamp``, ``stamp``), ``x`` and ``y`` (``z``
  optional) and optionally ``qx qy qz qw``, ``roll pitch yaw`` or ``yaw``/``theta`` (without
  any of them the trajectory has no orientation);
* **EuRoC** ground truth (``state_groundtruth_estimate0/data.csv``): ``#timestamp [ns]``,
  ``p_RS_R_x [m]`` ..., ``q_RS_w []`` ... (note the w-first quaternion and nanoseconds);
* **KITTI** -- 12 numbers per line, the row-major 3x4 matrix ``[R | t]``; KITTI poses have no
  time, so the stamps come from a times file (one number per line) or are the line index;
* **a ROS log** (``.bag``, ``.mcap``, ``.db3``, a bag directory) -- one ``topic`` of
  nav_msgs/Odometry, geometry_msgs/PoseWithCovarianceStamped (both with covariance),
  geometry_msgs/PoseStamped, or tf2_msgs/TFMessage (``/tf``: give the parent and child frame).
  Stamps are the header stamps.
"""

from __future__ import annotations

import csv
import io
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any, Literal

import numpy as np
import numpy.typing as npt

from roboloc.errors import DataError
from roboloc.eval.trajectory import Trajectory
from roboloc.frames import normalize_frame_id, quaternion_from_matrix, quaternion_from_rpy
from roboloc.io import TUM_POSITIONS_ONLY, open_log, read_tum
from roboloc.sensing.messages import OdometryMsg, PoseMsg, TransformMsg

__all__ = [
    "FORMATS",
    "POSITIONS_ONLY",
    "TrajectoryFormat",
    "read_csv",
    "read_euroc",
    "read_kitti",
    "read_log_topic",
    "read_log_topics",
    "read_trajectory",
    "read_tum_trajectory",
]

FloatArray = npt.NDArray[np.float64]
TrajectoryFormat = Literal["auto", "tum", "csv", "euroc", "kitti", "log"]
FORMATS: tuple[TrajectoryFormat, ...] = ("auto", "tum", "csv", "euroc", "kitti", "log")
_LOG_SUFFIXES = (".bag", ".mcap", ".db3")
_POSE_TYPES = (
    "nav_msgs/msg/Odometry",
    "geometry_msgs/msg/PoseWithCovarianceStamped",
    "geometry_msgs/msg/PoseStamped",
    "tf2_msgs/msg/TFMessage",
)
_TIME_COLUMNS = ("t", "time", "timestamp", "stamp", "%time")
#: The TUM comment line that marks a trajectory of positions only (what the writers write).
POSITIONS_ONLY = TUM_POSITIONS_ONLY


def _read_text(path: Path) -> str:
    try:
        return path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as err:
        raise DataError(f"Cannot read the trajectory {path}: {err}") from err


def read_tum_trajectory(path: str | os.PathLike[str]) -> Trajectory:
    times, poses = read_tum(path)
    if times.shape[0] == 0:
        raise DataError(f"The trajectory {path} has no poses.")
    return Trajectory.create(
        times, poses[:, :3], poses[:, 3:], name=str(path), orientation=not _positions_only(path)
    )


def _positions_only(path: str | os.PathLike[str]) -> bool:
    """Whether the comment lines before a TUM file's first pose hold :data:`POSITIONS_ONLY`."""
    for line in _read_text(Path(path)).splitlines():
        text = line.strip()
        if text and not text.startswith("#"):
            return False
        if text == POSITIONS_ONLY:
            return True
    return False


def _numbers(path: Path, line: int, fields: list[str]) -> list[float]:
    try:
        return [float(f) for f in fields]
    except ValueError as err:
        raise DataError(f"{path}, line {line}: {err}.") from err


def read_kitti(
    path: str | os.PathLike[str], *, times: str | os.PathLike[str] | None = None
) -> Trajectory:
    """A KITTI pose file; stamps from ``times`` (one per line) or the line index (seconds)."""
    source = Path(path)
    rows: list[list[float]] = []
    for number, line in enumerate(_read_text(source).splitlines(), start=1):
        fields = line.split()
        if not fields or fields[0].startswith("#"):
            continue
        if len(fields) != 12:
            raise DataError(
                f"{source}, line {number}: a KITTI pose is 12 numbers (a 3x4 matrix), "
                f"got {len(fields)}."
            )
        rows.append(_numbers(source, number, fields))
    if not rows:
        raise DataError(f"The trajectory {source} has no poses.")
    matrices = np.array(rows).reshape(-1, 3, 4)
    if times is None:
        stamps = np.arange(matrices.shape[0], dtype=np.float64)
    else:
        time_path = Path(times)
        values = [
            _numbers(time_path, k, line.split()[:1])[0]
            for k, line in enumerate(_read_text(time_path).splitlines(), start=1)
            if line.strip() and not line.lstrip().startswith("#")
        ]
        stamps = np.array(values)
        if stamps.shape[0] != matrices.shape[0]:
            raise DataError(
                f"{time_path} has {stamps.shape[0]} times but {source} has "
                f"{matrices.shape[0]} poses."
            )
    q = np.array([quaternion_from_matrix(m[:, :3]) for m in matrices])
    return Trajectory.create(stamps, matrices[:, :, 3], q, name=str(source))


def _columns(header: list[str]) -> dict[str, int]:
    """Lower-case column names without units (``p_RS_R_x [m]`` -> ``p_rs_r_x``)."""
    out: dict[str, int] = {}
    for index, name in enumerate(header):
        key = name.strip().lstrip("#").split("[")[0].strip().lower()
        out.setdefault(key, index)
    return out


def _table(source: Path) -> tuple[dict[str, int], FloatArray]:
    text = _read_text(source)
    reader = csv.reader(io.StringIO(text))
    try:
        header = next(reader)
    except StopIteration:
        raise DataError(f"The CSV file {source} is empty.") from None
    columns = _columns(header)
    rows: list[list[float]] = []
    for number, row in enumerate(reader, start=2):
        if not row or not "".join(row).strip():
            continue
        if len(row) != len(header):
            raise DataError(
                f"{source}, line {number}: expected {len(header)} values like the header, "
                f"got {len(row)}."
            )
        rows.append(_numbers(source, number, row))
    if not rows:
        raise DataError(f"The trajectory {source} has no poses.")
    return columns, np.array(rows)


def read_euroc(path: str | os.PathLike[str]) -> Trajectory:
    """EuRoC ground truth (``#timestamp [ns], p_RS_R_x [m], ..., q_RS_w [], q_RS_x [], ...``)."""
    source = Path(path)
    columns, data = _table(source)
    needed = ("timestamp", "p_rs_r_x", "p_rs_r_y", "p_rs_r_z", "q_rs_w", "q_rs_x", "q_rs_y")
    missing = [c for c in (*needed, "q_rs_z") if c not in columns]
    if missing:
        raise DataError(f"{source} is not EuRoC ground truth: no column {missing[0]!r}.")
    col = [columns[c] for c in ("p_rs_r_x", "p_rs_r_y", "p_rs_r_z")]
    qcol = [columns[c] for c in ("q_rs_x", "q_rs_y", "q_rs_z", "q_rs_w")]
    stamps = data[:, columns["timestamp"]] * 1e-9
    return Trajectory.create(stamps, data[:, col], data[:, qcol], name=str(source))


def read_csv(path: str | os.PathLike[str]) -> Trajectory:
    """A CSV trajectory (roboloc's output, EuRoC ground truth, or named columns; see above)."""
    source = Path(path)
    columns, data = _table(source)
    if "p_rs_r_x" in columns:
        return read_euroc(source)
    time_col = next((columns[c] for c in _TIME_COLUMNS if c in columns), None)
    if time_col is None or "x" not in columns or "y" not in columns:
        raise DataError(
            f"{source}: a CSV trajectory needs a time column ({', '.join(_TIME_COLUMNS)}) and "
            f"columns x and y. Got: {', '.join(columns)}."
        )
    n = data.shape[0]
    positions = np.zeros((n, 3))
    positions[:, 0] = data[:, columns["x"]]
    positions[:, 1] = data[:, columns["y"]]
    if "z" in columns:
        positions[:, 2] = data[:, columns["z"]]
    q: FloatArray | None = None
    angles = ("yaw", "theta", "heading", "roll", "pitch")
    orientation = any(c in columns for c in (*angles, "qw"))
    if all(c in columns for c in ("qx", "qy", "qz", "qw")):
        q = data[:, [columns[c] for c in ("qx", "qy", "qz", "qw")]]
    else:
        yaw_col = next((columns[c] for c in ("yaw", "theta", "heading") if c in columns), None)
        roll = data[:, columns["roll"]] if "roll" in columns else np.zeros(n)
        pitch = data[:, columns["pitch"]] if "pitch" in columns else np.zeros(n)
        yaw = data[:, yaw_col] if yaw_col is not None else np.zeros(n)
        q = np.array(
            [quaternion_from_rpy(*map(float, v)) for v in zip(roll, pitch, yaw, strict=True)]
        )
    covariance = None
    variances = [f"var_{v}" for v in ("x", "y", "z", "roll", "pitch", "yaw")]
    if all(v in columns for v in variances):
        covariance = np.zeros((n, 6, 6))
        for k, v in enumerate(variances):
            covariance[:, k, k] = data[:, columns[v]]
    return Trajectory.create(
        data[:, time_col],
        positions,
        q,
        covariance=covariance,
        name=str(source),
        orientation=orientation,
    )


def _stamp(stamp: Any) -> int:
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


class _Collected:
    """Poses of one topic as they are read."""

    def __init__(self) -> None:
        self.stamps: list[int] = []
        self.rows: list[FloatArray] = []
        self.covariances: list[FloatArray] = []

    def add(self, record: object, parent: str, child: str) -> None:
        if isinstance(record, OdometryMsg | PoseMsg):
            self.stamps.append(record.stamp_ns)
            pose = record.pose
            self.rows.append(np.concatenate((pose.position, pose.q_xyzw)))
            self.covariances.append(pose.covariance)
        elif isinstance(record, list):
            for tf in record:
                if (
                    isinstance(tf, TransformMsg)
                    and normalize_frame_id(tf.parent_frame) == parent
                    and normalize_frame_id(tf.child_frame) == child
                ):
                    self.stamps.append(tf.stamp_ns)
                    self.rows.append(np.concatenate((tf.translation, tf.q_xyzw)))
        else:  # geometry_msgs/PoseStamped as rosbags deserialized it
            msg: Any = record
            p, o = msg.pose.position, msg.pose.orientation
            self.stamps.append(_stamp(msg.header.stamp))
            self.rows.append(np.array([p.x, p.y, p.z, o.x, o.y, o.z, o.w], dtype=np.float64))

    def trajectory(self, label: str) -> Trajectory:
        if not self.rows:
            raise DataError(f"{label}: no poses.")
        data = np.array(self.rows)
        covariance = np.array(self.covariances) if len(self.covariances) == len(self.rows) else None
        return Trajectory.create(
            np.array(self.stamps, dtype=np.int64) * 1e-9,
            data[:, :3],
            data[:, 3:],
            covariance=covariance,
            name=label,
        )


def read_log_topics(
    path: str | os.PathLike[str],
    topics: Sequence[str],
    *,
    parent_frame: str | None = None,
    child_frame: str | None = None,
) -> dict[str, Trajectory]:
    """The poses of several topics of one log, in one pass (see :func:`read_log_topic`)."""
    source = Path(path)
    parent = normalize_frame_id(parent_frame or "")
    child = normalize_frame_id(child_frame or "")
    with open_log(source) as log:
        for topic in topics:
            info = log.topics.get(topic)
            if info is None:
                have = ", ".join(log.topics) or "no topics"
                raise DataError(f"Topic {topic!r} is not in {source}; it has: {have}.")
            if info.msgtype not in _POSE_TYPES:
                raise DataError(
                    f"Topic {topic!r} of {source} is {info.msgtype}; a trajectory is read from "
                    f"{', '.join(_POSE_TYPES)}."
                )
            if info.msgtype == _POSE_TYPES[3] and (parent_frame is None or child_frame is None):
                raise DataError(
                    f"Topic {topic!r} of {source} holds transforms: give the parent and the "
                    "child frame of the one to evaluate."
                )
        collected = {topic: _Collected() for topic in topics}
        for name, _, record in log.messages(list(topics)):
            target = collected.get(name)
            if target is not None:
                target.add(record, parent, child)
        labels = {
            topic: f"{source} {topic}"
            + (f" {parent} -> {child}" if log.topics[topic].msgtype == _POSE_TYPES[3] else "")
            for topic in topics
        }
    return {topic: collected[topic].trajectory(labels[topic]) for topic in topics}


def read_log_topic(
    path: str | os.PathLike[str],
    topic: str | None = None,
    *,
    parent_frame: str | None = None,
    child_frame: str | None = None,
) -> Trajectory:
    """The poses of one topic of a ROS log (see the module docstring for the types).

    Without ``topic`` the log must have exactly one topic of a pose type (``/tf`` excluded).
    For ``/tf`` (or any TFMessage topic) ``parent_frame`` and ``child_frame`` pick the
    transform.  Stamps that repeat are an error.

    Raises:
        DataError: naming the log and topic when the topic is missing or of another type, the
            frames are not given for TF, or the topic holds no matching pose.
    """
    source = Path(path)
    if topic is None:
        with open_log(source) as log:
            candidates = [t.name for t in log.topics.values() if t.msgtype in _POSE_TYPES[:3]]
        if len(candidates) != 1:
            listed = ", ".join(candidates) or "none"
            raise DataError(
                f"{source}: name the topic to evaluate; pose topics in the log: {listed}."
            )
        topic = candidates[0]
    return read_log_topics(source, [topic], parent_frame=parent_frame, child_frame=child_frame)[
        topic
    ]


def _detect(path: Path) -> TrajectoryFormat:
    if path.is_dir() or path.suffix in _LOG_SUFFIXES:
        return "log"
    if path.suffix == ".csv":
        return "csv"
    for line in _read_text(path).splitlines():
        fields = line.split()
        if fields and not fields[0].startswith("#"):
            return "kitti" if len(fields) == 12 else "tum"
    return "tum"


def read_trajectory(
    path: str | os.PathLike[str],
    *,
    fmt: TrajectoryFormat = "auto",
    topic: str | None = None,
    parent_frame: str | None = None,
    child_frame: str | None = None,
    kitti_times: str | os.PathLike[str] | None = None,
) -> Trajectory:
    """Read a trajectory; ``fmt="auto"`` decides by the file.

    Auto-detection: a directory or ``.bag``/``.mcap``/``.db3`` is a log; ``.csv`` is CSV
    (EuRoC when its header says so); any other file is KITTI when its first data line has 12
    fields, else TUM.

    Raises:
        DataError: when the file does not exist, the format is unknown, or the reader fails.
    """
    source = Path(path)
    if fmt not in FORMATS:
        raise DataError(f"The trajectory format must be one of {', '.join(FORMATS)}. Got {fmt!r}.")
    if not source.exists():
        raise DataError(f"The trajectory {source} does not exist.")
    kind = _detect(source) if fmt == "auto" else fmt
    if kind == "log":
        return read_log_topic(source, topic, parent_frame=parent_frame, child_frame=child_frame)
    if kind == "csv":
        return read_csv(source)
    if kind == "euroc":
        return read_euroc(source)
    if kind == "kitti":
        return read_kitti(source, times=kitti_times)
    return read_tum_trajectory(source)
