"""Reading ROS logs: ROS 1 ``.bag``, ROS 2 bag directories, ``.db3`` and ``.mcap`` files.

:func:`open_log` opens any of them through rosbags and returns a :class:`LogReader`, which lists
the topics and yields the messages of chosen topics in log (receive) order, converted into the
plain records of :mod:`roboloc.sensing.messages` by :func:`~roboloc.io.to_record`.

Accepted paths:

* ``x.bag`` -- a ROS 1 bag (format 2.0);
* a ROS 2 bag directory (it holds ``metadata.yaml``), sqlite3 or MCAP storage;
* ``x.db3`` or ``x.mcap`` -- if the folder it lies in is a ROS 2 bag listing that file, the whole
  bag is read; otherwise the file is read on its own (a bare MCAP file carries its own schemas and
  statistics; a bare ``.db3`` of ROS 2 Humble or older carries no message definitions, and its
  types are then taken from ROS 2 Humble).

Message types come out in ROS 2 spelling (``nav_msgs/msg/Odometry``) for ROS 1 bags too.

Damaged logs: by default a log rosbags cannot open is an error.  With ``salvage=True`` a ROS 1
bag, MCAP file or ``.db3`` that is cut short (a power cut) or has bad bytes is read up to the
last whole message instead (:mod:`roboloc.io._salvage`: the records are walked without the
index, as ``rosbag reindex`` does), a warning says what was lost, and :attr:`LogReader.salvage`
holds the :class:`~roboloc.io.SalvageReport`.  A single message that cannot be decoded is
skipped and reported to the ``on_undecodable`` callback of :meth:`LogReader.messages`.
"""

from __future__ import annotations

import functools
import logging
import os
import struct
from collections.abc import Callable, Iterable, Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from types import MappingProxyType, TracebackType
from typing import TYPE_CHECKING

import apsw
import yaml
from rosbags.highlevel import AnyReader, AnyReaderError
from rosbags.rosbag1 import Reader as Rosbag1Reader
from rosbags.rosbag1 import ReaderError as Rosbag1ReaderError
from rosbags.rosbag2 import ReaderError as Rosbag2ReaderError
from rosbags.serde import SerdeError
from rosbags.typesys import Stores, TypesysError, get_typestore

from roboloc.errors import DataError
from roboloc.io._cdrfast import CDR_DECODERS
from roboloc.io._convert import converter_for
from roboloc.io._ros1chunks import ros1_messages
from roboloc.io._ros1fast import ROS1_DECODERS
from roboloc.io._salvage import SalvagedLog, SalvageReport, salvage_log

if TYPE_CHECKING:
    from rosbags.interfaces import Connection
    from rosbags.typesys.store import Typestore

__all__ = ["TF_TOPICS", "LogReader", "TopicInfo", "UndecodableCallback", "open_log"]

_LOG = logging.getLogger("roboloc")

#: ``on_undecodable(topic, index, reason)``: a message that cannot be decoded, skipped.
UndecodableCallback = Callable[[str, int, str], None]

#: Topics that :meth:`LogReader.messages` always includes when the log has them.
TF_TOPICS: tuple[str, ...] = ("/tf", "/tf_static")

# what rosbags and the standard library raise on a damaged or foreign file
_READ_ERRORS = (
    AnyReaderError,
    Rosbag1ReaderError,
    Rosbag2ReaderError,
    SerdeError,
    TypesysError,
    OSError,
    EOFError,
    struct.error,
    KeyError,
    IndexError,
    ValueError,
)
# what a generated rosbags deserializer raises on bytes that do not fit the type
_DESERIALIZE_ERRORS = (SerdeError, struct.error, IndexError, ValueError, TypeError, KeyError)
_CONVERT_ERRORS = (AttributeError, TypeError, ValueError)
_DIRECT_ERRORS = (struct.error, ValueError)  # UnicodeDecodeError is a ValueError
# what a salvage read of a file that is no log at all raises
_SALVAGE_ERRORS = (*_READ_ERRORS, apsw.Error, TypesysError)


@dataclass(frozen=True)
class TopicInfo:
    """One topic of a log: its name, message type (ROS 2 spelling) and message count."""

    name: str
    msgtype: str
    count: int


@functools.cache
def _ros2_default_typestore() -> Typestore:
    """Definitions for ROS 2 logs that carry none (``.db3`` of Humble and older)."""
    return get_typestore(Stores.ROS2_HUMBLE)


def _lists_file(metadata: Path, name: str) -> bool:
    """Whether the ROS 2 ``metadata.yaml`` lists the storage file ``name``."""
    try:
        info = yaml.safe_load(metadata.read_text(encoding="utf-8"))
        files = info["rosbag2_bagfile_information"]["relative_file_paths"]
        return any(Path(str(f)).name == name for f in files)
    except (OSError, UnicodeDecodeError, yaml.YAMLError, KeyError, TypeError):
        return False


def _resolve(path: Path) -> Path:
    """The path to hand to rosbags, after checking that it names a log roboloc can read."""
    if not path.exists():
        raise DataError(f"The log {path} does not exist.")
    if path.is_dir():
        if not (path / "metadata.yaml").is_file():
            raise DataError(f"The directory {path} is not a ROS 2 bag: it has no metadata.yaml.")
        return path
    suffix = path.suffix
    if suffix == ".bag":
        return path
    if suffix in (".db3", ".mcap"):
        metadata = path.parent / "metadata.yaml"
        if metadata.is_file() and _lists_file(metadata, path.name):
            return path.parent
        return path
    raise DataError(
        f"The log {path} has an unsupported extension {suffix!r}; roboloc reads ROS 1 '.bag' "
        "files, ROS 2 bag directories, '.db3' and '.mcap' files."
    )


class LogReader:
    """An open ROS log.  Use :func:`open_log`, or ``with LogReader(path) as log: ...``.

    Attributes:
        path: the path as given.
        topics: every topic of the log by name.
        start_ns, end_ns: log time (ns) of the first and the last message (0 for an empty log).
        duration_s: ``end_ns - start_ns`` in seconds.
        salvage: with ``salvage=True``, what a damaged log lost (None for an intact log).
        read_error: with ``salvage=True``, why reading stopped early, if it did ("" if not).
    """

    def __init__(self, path: str | os.PathLike[str], *, salvage: bool = False) -> None:
        self.path = Path(path)
        self.topics: Mapping[str, TopicInfo] = MappingProxyType({})
        self.start_ns = 0
        self.end_ns = 0
        self.duration_s = 0.0
        self.salvage_damaged = salvage
        self.salvage: SalvageReport | None = None
        self.read_error = ""
        self._reader: AnyReader | SalvagedLog | None = None

    @property
    def is_open(self) -> bool:
        return self._reader is not None

    def open(self) -> None:
        """Open the log and read its topic list.  Nothing stays open if this fails.

        Raises:
            DataError: naming the path when it is missing, of an unknown kind, or not a readable
                log (damaged, truncated, or some other file; with ``salvage=True``: when not
                even a salvage read finds its start).
        """
        if self._reader is not None:
            return
        target = _resolve(self.path)
        try:
            reader = self._open_intact(target)
        except DataError as err:
            if not self.salvage_damaged:
                raise
            self._reader = self._open_salvaged(target, err)
            return
        try:
            self._load_summary(reader)
        except _READ_ERRORS as err:
            reader.close()
            raise DataError(f"Cannot read the log {self.path}: {err}") from err
        except BaseException:
            reader.close()
            raise
        self._reader = reader

    def _open_intact(self, target: Path) -> AnyReader:
        try:
            # ROS 2 logs without definitions (.db3 of Humble and older) get Humble's; a ROS 1
            # bag always carries its definitions
            default = None if target.suffix == ".bag" else _ros2_default_typestore()
            reader = AnyReader([target], default_typestore=default)
        except _READ_ERRORS as err:
            raise DataError(f"Cannot read the log {self.path}: {err}") from err
        try:
            reader.open()
        except _READ_ERRORS as err:
            raise DataError(f"Cannot read the log {self.path}: {err}") from err
        return reader

    def _open_salvaged(self, target: Path, cause: DataError) -> SalvagedLog:
        try:
            salvaged = salvage_log(target)
        except _SALVAGE_ERRORS as err:
            raise DataError(f"{cause} (a salvage read failed too: {err})") from err
        try:
            self._load_summary(salvaged)
        except BaseException:
            salvaged.close()
            raise
        self.salvage = salvaged.report
        _LOG.warning("%s (rosbags: %s)", salvaged.report.describe(), cause.__cause__ or cause)
        return salvaged

    def _load_summary(self, reader: AnyReader | SalvagedLog) -> None:
        topics: dict[str, TopicInfo] = {}
        for name, info in sorted(reader.topics.items()):
            msgtype = info.msgtype
            if msgtype is None:  # several types on one topic
                msgtype = "|".join(sorted({c.msgtype for c in info.connections}))
            topics[name] = TopicInfo(name=name, msgtype=msgtype, count=info.msgcount)
        self.topics = MappingProxyType(topics)
        if reader.message_count == 0:
            self.start_ns = self.end_ns = 0
        else:
            self.start_ns = reader.start_time
            # rosbags reports the end as one nanosecond after the last message
            self.end_ns = reader.end_time - 1
        self.duration_s = (self.end_ns - self.start_ns) / 1e9

    def close(self) -> None:
        """Close the log (closing a closed log does nothing)."""
        reader, self._reader = self._reader, None
        if reader is not None:
            reader.close()

    def __enter__(self) -> LogReader:
        self.open()
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc_val: BaseException | None,
        exc_tb: TracebackType | None,
    ) -> None:
        self.close()

    def __repr__(self) -> str:
        state = "open" if self.is_open else "closed"
        return f"LogReader({str(self.path)!r}, {state}, {len(self.topics)} topics)"

    def messages(
        self, topics: Iterable[str], *, on_undecodable: UndecodableCallback | None = None
    ) -> Iterator[tuple[str, int, object]]:
        """Yield ``(topic, log_time_ns, record)`` in log (receive) order.

        The requested topics are read together with ``/tf`` and ``/tf_static`` when the log has
        them.  Each message becomes a record by :func:`~roboloc.io.to_record`: Odometry, Imu,
        PoseWithCovarianceStamped and TwistWithCovarianceStamped become their records, a
        TFMessage a ``list[TransformMsg]`` (``static=True`` on ``/tf_static``), and any other type
        stays the deserialized rosbags object.

        ``on_undecodable(topic, index, reason)``, when given, is called for each message that
        cannot be deserialized or converted (flipped bits, a wrong length), and the message is
        skipped; without it such a message is an error.  With ``salvage=True`` a log whose
        reading fails part way (a chunk that no longer decompresses) ends there, with a warning
        and :attr:`read_error` set, instead of raising.

        Raises:
            DataError: at once when a requested topic is not in the log or the log is closed;
                during iteration, naming the topic and the message's index in it, when a message
                cannot be deserialized or converted and there is no ``on_undecodable``.
        """
        reader = self._reader
        if reader is None:
            raise DataError(f"The log {self.path} is not open.")
        requested = [topics] if isinstance(topics, str) else list(dict.fromkeys(topics))
        missing = [t for t in requested if t not in self.topics]
        if missing:
            names = ", ".join(f"'{t}'" for t in missing)
            subject = f"Topic {names} is" if len(missing) == 1 else f"Topics {names} are"
            have = ", ".join(self.topics) or "no topics"
            raise DataError(f"{subject} not in {self.path}; it has: {have}")
        selected = set(requested).union(t for t in TF_TOPICS if t in self.topics)
        connections = [c for c in reader.connections if c.topic in selected]
        return self._iterate(reader, connections, on_undecodable)

    def _bad_message(self, index: int, topic: str, msgtype: str, err: Exception) -> DataError:
        return DataError(
            f"Message {index} on topic '{topic}' in {self.path} cannot be read as {msgtype}: {err}"
        )

    def _undecodable(
        self,
        on_undecodable: UndecodableCallback | None,
        error: tuple[int, str, str, Exception],
    ) -> None:
        """Report a message that cannot be decoded, or raise when nobody takes the report."""
        index, topic, msgtype, err = error
        if on_undecodable is None:
            raise self._bad_message(index, topic, msgtype, err) from err
        on_undecodable(topic, index, f"cannot be read as {msgtype}: {err}")

    def _iterate(
        self,
        reader: AnyReader | SalvagedLog,
        connections: list[Connection],
        on_undecodable: UndecodableCallback | None,
    ) -> Iterator[tuple[str, int, object]]:
        if not connections:
            return
        typestore = reader.typestore
        deserialize = typestore.deserialize_cdr if reader.is2 else typestore.deserialize_ros1
        # Imu, Odometry, and (ROS 2) the stamped pose and twist with covariance skip rosbags'
        # message objects; a ROS 2 message the direct decoder does not parse (None) takes
        # rosbags' path, which reports it if it is damaged
        direct: dict[int, Callable[[bytes], object | None]] = {
            c.id: decoder
            for c in connections
            if (
                decoder := (
                    CDR_DECODERS.get(c.msgtype)
                    if reader.is2
                    else ROS1_DECODERS.get((c.msgtype, c.digest))
                )
            )
            is not None
        }
        counts: dict[str, int] = dict.fromkeys({c.topic for c in connections}, 0)
        try:
            for connection, log_ns, raw in _raw_messages(reader, connections):
                topic = connection.topic
                index = counts[topic]
                counts[topic] = index + 1
                decode = direct.get(connection.id)
                msgtype = connection.msgtype
                if decode is not None:
                    try:
                        record = decode(raw)
                    except _DIRECT_ERRORS as err:
                        self._undecodable(on_undecodable, (index, topic, msgtype, err))
                        continue
                    if record is not None:
                        yield topic, log_ns, record
                        continue
                try:
                    msg = deserialize(raw, msgtype)
                except _DESERIALIZE_ERRORS as err:
                    self._undecodable(on_undecodable, (index, topic, msgtype, err))
                    continue
                converter = converter_for(msgtype)
                if converter is None:
                    yield topic, log_ns, msg
                    continue
                try:
                    record = converter(msg, topic == "/tf_static")
                except _CONVERT_ERRORS as err:
                    self._undecodable(on_undecodable, (index, topic, msgtype, err))
                    continue
                yield topic, log_ns, record
        except (*_READ_ERRORS, apsw.Error) as err:
            if not self.salvage_damaged:
                raise DataError(f"Cannot read the log {self.path}: {err}") from err
            self.read_error = str(err)
            _LOG.warning(
                "%s: reading stopped part way, the rest of the log is lost: %s", self.path, err
            )


def _raw_messages(
    reader: AnyReader | SalvagedLog, connections: list[Connection]
) -> Iterator[tuple[Connection, int, bytes]]:
    """``reader.messages(connections)``; an intact ROS 1 bag through
    :func:`~roboloc.io._ros1chunks.ros1_messages` (the same messages, faster)."""
    if isinstance(reader, AnyReader) and len(reader.readers) == 1:
        (inner,) = reader.readers
        if isinstance(inner, Rosbag1Reader):
            return ros1_messages(inner, connections)
    return reader.messages(connections)


def open_log(path: str | os.PathLike[str], *, salvage: bool = False) -> LogReader:
    """Open a ROS log (see the module docstring for the accepted paths) and return its reader.

    Use it as a context manager: ``with open_log(path) as log: ...``.  With ``salvage=True`` a
    damaged log (cut short, bad bytes) is read up to its last whole message (see
    :class:`LogReader`).

    Raises:
        DataError: naming the path when it cannot be opened.
    """
    reader = LogReader(path, salvage=salvage)
    reader.open()
    return reader
