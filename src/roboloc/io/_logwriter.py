"""Writing roboloc records into ROS logs: the reverse of :func:`roboloc.io.to_record`.

Kinds of log, chosen by the target path:

* ``x.bag`` -- ROS 1 bag (format 2.0), ROS Noetic definitions; ``/tf_static`` is latched;
* ``x.mcap`` -- one ROS 2 MCAP file (rosbag2 format 8, ROS 2 Humble definitions).  rosbags writes
  a bag directory; its single ``.mcap`` is moved onto the target and the ``metadata.yaml`` beside
  it dropped -- the file embeds schemas, statistics and that metadata, so it is complete alone;
* ``x.db3`` -- one ROS 2 sqlite3 storage file, obtained the same way;
* a path without extension -- a ROS 2 bag directory with sqlite3 storage (``x/x.db3`` and
  ``x/metadata.yaml``), the layout ``ros2 bag record -o x`` makes.

Every write goes to a temporary name next to the target and is renamed onto it only on success.
"""

from __future__ import annotations

import functools
import os
import shutil
import tempfile
from collections.abc import Iterable, Iterator
from contextlib import ExitStack, contextmanager, suppress
from pathlib import Path
from types import TracebackType
from typing import Any

import numpy as np
from rosbags.interfaces import (
    Qos,
    QosDurability,
    QosHistory,
    QosLiveliness,
    QosReliability,
    QosTime,
)
from rosbags.rosbag1 import Writer as Rosbag1Writer
from rosbags.rosbag1 import WriterError as Rosbag1WriterError
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Rosbag2Writer
from rosbags.rosbag2 import WriterError as Rosbag2WriterError
from rosbags.serde import SerdeError
from rosbags.typesys import Stores, TypesysError, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

from roboloc.errors import DataError
from roboloc.msg import LANDMARK_OBSERVATION, RANGE_OBSERVATION, WHEEL_SPEEDS, register_types
from roboloc.sensing.messages import (
    ImuMsg,
    LandmarkObservationMsg,
    MagneticFieldMsg,
    NavSatFixMsg,
    OdometryMsg,
    PoseMsg,
    PoseWithCovariance,
    RangeObservationMsg,
    TransformMsg,
    TwistMsg,
    TwistWithCovariance,
    VelocityCommandMsg,
    WheelSpeedsMsg,
)

__all__ = ["LOG_SUFFIXES", "LogFileWriter", "staged_output", "write_records"]

#: Target kinds of :func:`write_records`; ``""`` is a ROS 2 bag directory.
LOG_SUFFIXES: tuple[str, ...] = (".bag", ".mcap", ".db3", "")

_NS_PER_S = 1_000_000_000
_ROS1_MAX_NS = (2**32) * _NS_PER_S - 1  # ROS 1 time is uint32 seconds
_ROS2_MAX_NS = (2**31) * _NS_PER_S - 1  # ROS 2 time is int32 seconds
_ODOMETRY = "nav_msgs/msg/Odometry"
_IMU = "sensor_msgs/msg/Imu"
_MAGNETIC_FIELD = "sensor_msgs/msg/MagneticField"
_NAVSAT_FIX = "sensor_msgs/msg/NavSatFix"
_POSE = "geometry_msgs/msg/PoseWithCovarianceStamped"
_TWIST = "geometry_msgs/msg/TwistWithCovarianceStamped"
_TF = "tf2_msgs/msg/TFMessage"
_COMMAND = "geometry_msgs/msg/Twist"
_COMMAND_STAMPED = "geometry_msgs/msg/TwistStamped"
_WRITE_ERRORS = (
    Rosbag1WriterError,
    Rosbag2WriterError,
    SerdeError,
    TypesysError,
    OSError,
)
# /tf_static as tf2's static broadcaster offers it: reliable, transient local, depth 1
_STATIC_QOS = Qos(
    history=QosHistory.KEEP_LAST,
    depth=1,
    reliability=QosReliability.RELIABLE,
    durability=QosDurability.TRANSIENT_LOCAL,
    deadline=QosTime(sec=0, nsec=0),
    lifespan=QosTime(sec=0, nsec=0),
    liveliness=QosLiveliness.AUTOMATIC,
    liveliness_lease_duration=QosTime(sec=0, nsec=0),
    avoid_ros_namespace_conventions=False,
)


@functools.cache
def _typestore(ros1: bool) -> Typestore:
    if not ros1:
        store = get_typestore(Stores.ROS2_HUMBLE)
        register_types(store)
        return store
    store = get_typestore(Stores.ROS1_NOETIC)
    # rosbags' Noetic store lacks tf2_msgs; its definition is one line
    store.register(get_types_from_msg("geometry_msgs/TransformStamped[] transforms", _TF))
    register_types(store)
    return store


class _MessageFactory:
    """Builds rosbags message objects of one typestore from roboloc records."""

    def __init__(self, *, ros1: bool) -> None:
        self.ros1 = ros1
        self.store = _typestore(ros1)
        types: dict[str, Any] = dict(self.store.types)
        self._time = types["builtin_interfaces/msg/Time"]
        self._header = types["std_msgs/msg/Header"]
        self._point = types["geometry_msgs/msg/Point"]
        self._vector3 = types["geometry_msgs/msg/Vector3"]
        self._quaternion = types["geometry_msgs/msg/Quaternion"]
        self._pose = types["geometry_msgs/msg/Pose"]
        self._pose_cov = types["geometry_msgs/msg/PoseWithCovariance"]
        self._twist = types["geometry_msgs/msg/Twist"]
        self._twist_cov = types["geometry_msgs/msg/TwistWithCovariance"]
        self._transform = types["geometry_msgs/msg/Transform"]
        self._transform_stamped = types["geometry_msgs/msg/TransformStamped"]
        self._types = types
        self._seq: dict[str, int] = {}

    def serialize(self, msg: object, msgtype: str) -> memoryview:
        if self.ros1:
            return self.store.serialize_ros1(msg, msgtype)
        return self.store.serialize_cdr(msg, msgtype)

    def _stamped_header(self, stamp_ns: int, frame_id: str, topic: str) -> object:
        sec, nanosec = divmod(int(stamp_ns), _NS_PER_S)
        stamp = self._time(sec=sec, nanosec=nanosec)
        if not self.ros1:
            return self._header(stamp=stamp, frame_id=frame_id)
        seq = self._seq.get(topic, 0)
        self._seq[topic] = seq + 1
        return self._header(seq=seq, stamp=stamp, frame_id=frame_id)

    def _vec(self, values: Any) -> object:
        x, y, z = (float(v) for v in np.asarray(values, dtype=np.float64).reshape(3))
        return self._vector3(x=x, y=y, z=z)

    def _quat(self, q_xyzw: Any) -> object:
        x, y, z, w = (float(v) for v in np.asarray(q_xyzw, dtype=np.float64).reshape(4))
        return self._quaternion(x=x, y=y, z=z, w=w)

    @staticmethod
    def _flat(covariance: Any, n: int) -> np.ndarray:
        return np.array(covariance, dtype=np.float64).reshape(n * n)

    def _pose_with_covariance(self, p: PoseWithCovariance) -> object:
        x, y, z = (float(v) for v in np.asarray(p.position, dtype=np.float64).reshape(3))
        pose = self._pose(position=self._point(x=x, y=y, z=z), orientation=self._quat(p.q_xyzw))
        return self._pose_cov(pose=pose, covariance=self._flat(p.covariance, 6))

    def _twist_with_covariance(self, t: TwistWithCovariance) -> object:
        twist = self._twist(linear=self._vec(t.linear), angular=self._vec(t.angular))
        return self._twist_cov(twist=twist, covariance=self._flat(t.covariance, 6))

    def message(self, record: object, topic: str) -> tuple[str, object]:
        """``(msgtype, message)`` of a record.

        Raises:
            TypeError: for an object that is not one of the records.
            ValueError: for an array of the wrong size.
        """
        if isinstance(record, OdometryMsg):
            return _ODOMETRY, self._types[_ODOMETRY](
                header=self._stamped_header(record.stamp_ns, record.frame_id, topic),
                child_frame_id=record.child_frame_id,
                pose=self._pose_with_covariance(record.pose),
                twist=self._twist_with_covariance(record.twist),
            )
        if isinstance(record, ImuMsg):
            return _IMU, self._types[_IMU](
                header=self._stamped_header(record.stamp_ns, record.frame_id, topic),
                orientation=self._quat(record.q_xyzw),
                orientation_covariance=self._flat(record.orientation_covariance, 3),
                angular_velocity=self._vec(record.angular_velocity),
                angular_velocity_covariance=self._flat(record.angular_velocity_covariance, 3),
                linear_acceleration=self._vec(record.linear_acceleration),
                linear_acceleration_covariance=self._flat(record.linear_acceleration_covariance, 3),
            )
        if isinstance(record, MagneticFieldMsg):
            return _MAGNETIC_FIELD, self._types[_MAGNETIC_FIELD](
                header=self._stamped_header(record.stamp_ns, record.frame_id, topic),
                magnetic_field=self._vec(record.field_tesla),
                magnetic_field_covariance=self._flat(record.covariance, 3),
            )
        if isinstance(record, PoseMsg):
            return _POSE, self._types[_POSE](
                header=self._stamped_header(record.stamp_ns, record.frame_id, topic),
                pose=self._pose_with_covariance(record.pose),
            )
        if isinstance(record, TwistMsg):
            return _TWIST, self._types[_TWIST](
                header=self._stamped_header(record.stamp_ns, record.frame_id, topic),
                twist=self._twist_with_covariance(record.twist),
            )
        if isinstance(record, VelocityCommandMsg):
            twist = self._twist(linear=self._vec(record.linear), angular=self._vec(record.angular))
            if not record.stamped:
                return _COMMAND, twist
            header = self._stamped_header(record.stamp_ns, record.frame_id, topic)
            return _COMMAND_STAMPED, self._types[_COMMAND_STAMPED](header=header, twist=twist)
        if isinstance(record, NavSatFixMsg):
            return _NAVSAT_FIX, self._navsat_fix(record, topic)
        if isinstance(record, RangeObservationMsg | LandmarkObservationMsg | WheelSpeedsMsg):
            return self._observation(record, topic)
        if isinstance(record, list | tuple) and all(isinstance(t, TransformMsg) for t in record):
            transforms = [
                self._transform_stamped(
                    header=self._stamped_header(t.stamp_ns, t.parent_frame, topic),
                    child_frame_id=t.child_frame,
                    transform=self._transform(
                        translation=self._vec(t.translation), rotation=self._quat(t.q_xyzw)
                    ),
                )
                for t in record
            ]
            return _TF, self._types[_TF](transforms=transforms)
        raise TypeError(
            f"{type(record).__name__} is not a record roboloc can write; expected OdometryMsg, "
            "ImuMsg, MagneticFieldMsg, PoseMsg, TwistMsg, VelocityCommandMsg, NavSatFixMsg, "
            "RangeObservationMsg, "
            "LandmarkObservationMsg, WheelSpeedsMsg or a list of TransformMsg"
        )

    def _navsat_fix(self, record: NavSatFixMsg, topic: str) -> object:
        """sensor_msgs/NavSatFix with its NavSatStatus."""
        status = self._types["sensor_msgs/msg/NavSatStatus"](
            status=int(record.status), service=int(record.service)
        )
        return self._types[_NAVSAT_FIX](
            header=self._stamped_header(record.stamp_ns, record.frame_id, topic),
            status=status,
            latitude=float(record.latitude_deg),
            longitude=float(record.longitude_deg),
            altitude=float(record.altitude_m),
            position_covariance=self._flat(record.position_covariance, 3),
            position_covariance_type=int(record.covariance_type),
        )

    def _observation(
        self, record: RangeObservationMsg | LandmarkObservationMsg | WheelSpeedsMsg, topic: str
    ) -> tuple[str, object]:
        """roboloc_msgs messages (see :mod:`roboloc.msg`)."""
        header = self._stamped_header(record.stamp_ns, record.frame_id, topic)
        if isinstance(record, RangeObservationMsg):
            return RANGE_OBSERVATION, self._types[RANGE_OBSERVATION](
                header=header,
                id=str(record.id),
                range=float(record.range),
                variance=float(record.variance),
            )
        if isinstance(record, LandmarkObservationMsg):
            return LANDMARK_OBSERVATION, self._types[LANDMARK_OBSERVATION](
                header=header,
                id=str(record.id),
                range=float(record.range),
                bearing=float(record.bearing),
                range_variance=float(record.range_variance),
                bearing_variance=float(record.bearing_variance),
            )
        return WHEEL_SPEEDS, self._types[WHEEL_SPEEDS](
            header=header,
            left=float(record.left),
            right=float(record.right),
            left_variance=float(record.left_variance),
            right_variance=float(record.right_variance),
        )


def _check_parent(target: Path) -> None:
    parent = target.parent
    if not parent.is_dir():
        raise DataError(f"Cannot write {target}: the directory {parent} does not exist.")


@contextmanager
def staged_output(target: Path, *, directory: bool = False) -> Iterator[Path]:
    """Yield a temporary path next to ``target``; rename it onto ``target`` if the block succeeds.

    An existing file at ``target`` is replaced; an existing directory never is.  Whatever the
    block leaves is removed when it fails, so a failed write leaves no partial output.

    Raises:
        DataError: when the target's directory is missing, ``target`` is an existing directory,
            or the temporary path cannot be created or renamed.
    """
    _check_parent(target)
    if target.is_dir():
        raise DataError(f"Cannot write {target}: a directory of that name exists.")
    if directory and target.exists():
        raise DataError(f"Cannot write {target}: a file of that name exists.")
    try:
        workdir = Path(
            tempfile.mkdtemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent)
        )
    except OSError as err:
        raise DataError(f"Cannot write {target}: {err}") from err
    try:
        staged = workdir / target.name
        yield staged
        try:
            os.replace(staged, target)
        except OSError as err:
            raise DataError(f"Cannot write {target}: {err}") from err
    finally:
        shutil.rmtree(workdir, ignore_errors=True)


def _checked_stamp(index: int, topic: str, stamp_ns: object, limit: int) -> int:
    if isinstance(stamp_ns, bool) or not isinstance(stamp_ns, int | np.integer):
        raise DataError(
            f"Message {index} on '{topic}': the stamp must be integer nanoseconds. "
            f"Got {stamp_ns!r}."
        )
    value = int(stamp_ns)
    if not 0 <= value <= limit:
        raise DataError(
            f"Message {index} on '{topic}': the stamp {value} ns is outside 0 .. {limit} ns."
        )
    return value


class LogFileWriter:
    """Messages into one log as they come, all or nothing: a context manager.

    ``with LogFileWriter(target, suffix=".mcap") as out: out.write(topic, log_ns, record)``
    writes into a temporary name next to ``target`` (see :func:`staged_output`); a block that
    ends normally renames the finished log onto ``target``, one that raises leaves nothing.  Only
    the connections and the writer's buffers are held, so memory does not grow with the log.

    Raises:
        DataError: as :func:`write_records`, from the ``with`` (a missing directory), from
            :meth:`write` (a bad stamp or record) or from the close.
    """

    def __init__(self, target: Path, *, suffix: str) -> None:
        self.target = target
        self.suffix = suffix
        self.count = 0
        self._factory = _MessageFactory(ros1=suffix == ".bag")
        self._limit = _ROS1_MAX_NS if suffix == ".bag" else _ROS2_MAX_NS
        self._connections: dict[str, Any] = {}
        self._stack = ExitStack()
        self._writer: Rosbag1Writer | Rosbag2Writer | None = None
        self._bag_dir: Path | None = None
        self._staged: Path | None = None

    def __enter__(self) -> LogFileWriter:
        with ExitStack() as stack:
            staged = stack.enter_context(staged_output(self.target, directory=self.suffix == ""))
            self._staged = staged
            writer: Rosbag1Writer | Rosbag2Writer
            if self.suffix == ".bag":
                writer = Rosbag1Writer(staged)
            elif self.suffix == "":
                writer = Rosbag2Writer(staged, version=8)
            else:
                plugin = StoragePlugin.MCAP if self.suffix == ".mcap" else StoragePlugin.SQLITE3
                self._bag_dir = staged.parent / staged.stem
                writer = Rosbag2Writer(self._bag_dir, version=8, storage_plugin=plugin)
            try:
                writer.open()
            except _WRITE_ERRORS as err:
                raise DataError(f"Cannot write {self.target}: {err}") from err
            self._writer = writer
            self._stack = stack.pop_all()
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        traceback: TracebackType | None,
    ) -> None:
        writer, self._writer = self._writer, None
        if writer is None:
            return
        if exc_type is not None:  # the block failed: nothing is left behind
            with suppress(Exception):
                writer.abort()
            self._stack.__exit__(exc_type, exc, traceback)
            return
        with self._stack:  # renames the staged log onto the target
            try:
                writer.close()
                if self._bag_dir is not None and self._staged is not None:
                    (self._bag_dir / f"{self._bag_dir.name}{self.suffix}").replace(self._staged)
            except _WRITE_ERRORS as err:
                with suppress(Exception):
                    writer.abort()
                raise DataError(f"Cannot write {self.target}: {err}") from err

    def write(self, topic: str, stamp_ns: object, record: object) -> None:
        """Append one message: ``record`` on ``topic`` at log time ``stamp_ns`` (integer ns)."""
        writer = self._writer
        if writer is None:
            raise DataError(f"Cannot write {self.target}: the writer is not open.")
        index = self.count
        log_ns = _checked_stamp(index, topic, stamp_ns, self._limit)
        factory = self._factory
        try:
            msgtype, msg = factory.message(record, topic)
        except (TypeError, ValueError) as err:
            raise DataError(f"Message {index} on '{topic}' cannot be written: {err}.") from err
        connection = self._connections.get(topic)
        try:
            if connection is None:
                connection = self._connect(writer, topic, msgtype)
            elif connection.msgtype != msgtype:
                raise DataError(
                    f"Message {index} on '{topic}' is a {msgtype}, but the topic already has "
                    f"{connection.msgtype} messages."
                )
            writer.write(connection, log_ns, factory.serialize(msg, msgtype))
        except _WRITE_ERRORS as err:
            raise DataError(f"Cannot write {self.target}: {err}") from err
        self.count = index + 1

    def _connect(self, writer: Rosbag1Writer | Rosbag2Writer, topic: str, msgtype: str) -> Any:
        static = topic == "/tf_static"
        store = self._factory.store
        connection: Any
        if isinstance(writer, Rosbag1Writer):
            connection = writer.add_connection(
                topic, msgtype, typestore=store, latching=1 if static else None
            )
        else:
            connection = writer.add_connection(
                topic,
                msgtype,
                typestore=store,
                offered_qos_profiles=[_STATIC_QOS] if static else (),
            )
        self._connections[topic] = connection
        return connection


def write_log_file(
    target: Path, messages: Iterable[tuple[str, int, object]], *, suffix: str
) -> None:
    """Write ``messages`` into a log of kind ``suffix`` (one of :data:`LOG_SUFFIXES`)."""
    with LogFileWriter(target, suffix=suffix) as out:
        for topic, stamp_ns, record in messages:
            out.write(topic, stamp_ns, record)


def write_records(
    path: str | os.PathLike[str], messages: Iterable[tuple[str, int, object]]
) -> None:
    """Write ``(topic, log_time_ns, record)`` items into a ROS log, all or nothing.

    Records are those of :mod:`roboloc.sensing.messages` -- OdometryMsg, ImuMsg, MagneticFieldMsg,
    PoseMsg, TwistMsg,
    VelocityCommandMsg (a Twist, or a TwistStamped when ``stamped``), ... -- or a
    ``list[TransformMsg]`` (one TFMessage).  The log time is the receive time; each message's
    header stamp comes from its record.  The kind of log follows the path: ``.bag`` (ROS 1),
    ``.mcap`` or ``.db3`` (one ROS 2 storage file), or no extension (a ROS 2 bag directory).
    :func:`~roboloc.io.open_log` reads all of them back.  ``messages`` may be a generator:
    each item is written as it comes, so a long log is written in constant memory.

    Raises:
        DataError: for an unsupported extension, a missing output directory, an existing
            directory at ``path``, a stamp that is not integer nanoseconds in range, an object
            that is not a record, or two message types on one topic.  Nothing is left at
            ``path`` then.
    """
    target = Path(path)
    suffix = target.suffix
    if suffix not in LOG_SUFFIXES:
        raise DataError(
            f"Cannot write {target}: unsupported extension {suffix!r}; use .bag (ROS 1), "
            ".mcap or .db3 (ROS 2 file) or no extension (ROS 2 bag directory)."
        )
    write_log_file(target, messages, suffix=suffix)
