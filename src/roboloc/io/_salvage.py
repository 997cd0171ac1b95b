"""Reading what is left of a damaged log: a bag, MCAP or ``.db3`` cut short or with bad bytes.

:func:`salvage_log` is what :class:`~roboloc.io.LogReader` falls back to (with ``salvage=True``)
when rosbags cannot open a log.  ROS 1 bags and MCAP files are walked record by record by
:mod:`roboloc.io._scan`; a ROS 2 ``.db3`` is asked, through sqlite itself (by apsw, seeing the
file up to its last whole page), for every row it can still give, in row order, up to the first
page it cannot read.  The result,
:class:`SalvagedLog`, offers the part of rosbags' ``AnyReader`` interface the reader uses
(connections, topics, typestore, ``messages``) plus a :class:`SalvageReport` of what was lost.

Messages come out in log-time order (ties in file order), as rosbags yields them.
"""

from __future__ import annotations

import mmap
import struct
from collections import Counter
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import apsw
import yaml
from rosbags.interfaces import (
    Connection,
    ConnectionExtRosbag1,
    ConnectionExtRosbag2,
    MessageDefinition,
    MessageDefinitionFormat,
    TopicInfo,
)
from rosbags.typesys import Stores, get_types_from_idl, get_types_from_msg, get_typestore
from rosbags.typesys.msg import normalize_msgtype

from roboloc.io._scan import Buffer, Channel, Scan, scan_mcap, scan_ros1

if TYPE_CHECKING:
    from rosbags.typesys.store import Typestore

__all__ = ["SalvageReport", "SalvagedLog", "salvage_log"]

_FORMATS = {
    "msg": MessageDefinitionFormat.MSG,
    "idl": MessageDefinitionFormat.IDL,
    "": MessageDefinitionFormat.NONE,
}
_IDL_SEPARATOR = "=" * 80 + "\n"


@dataclass(frozen=True)
class SalvageReport:
    """What a salvage read kept and lost.

    Attributes:
        path: the storage file that was scanned.
        size_bytes: its size.
        used_bytes: where the last whole record ends (None for a ``.db3``: sqlite pages are
            not records in file order).
        messages: whole messages recovered.
        messages_lost: messages known to be lost (a ``.db3`` whose row count is still
            readable), else None: a bag or MCAP cut short does not say how much is missing.
        skipped_chunks: chunks whose bytes could not be decompressed (bit errors) and were
            skipped whole.
        problem: what stopped the scan, e.g. "it ends inside a record (cut short)".
    """

    path: Path
    size_bytes: int
    used_bytes: int | None
    messages: int
    messages_lost: int | None
    skipped_chunks: int
    problem: str

    @property
    def lost_bytes(self) -> int | None:
        """Bytes after the last whole record (None for a ``.db3``)."""
        return None if self.used_bytes is None else self.size_bytes - self.used_bytes

    def describe(self) -> str:
        """One sentence for a warning and the run summary."""
        lost = (
            f"{self.messages_lost} messages lost"
            if self.messages_lost is not None
            else "an unknown number of messages lost"
        )
        skipped = (
            f", {self.skipped_chunks} unreadable chunks skipped" if self.skipped_chunks else ""
        )
        tail = (
            ""
            if self.lost_bytes is None
            else f"{self.lost_bytes} of {self.size_bytes} bytes after the last whole record, "
        )
        return (
            f"{self.path.name} is damaged ({self.problem}): salvaged {self.messages} whole "
            f"messages; {tail}{lost}{skipped}"
        )


def _register(typestore: Typestore, channels: Iterable[tuple[str, MessageDefinition]]) -> None:
    """Put the definitions the log carries into ``typestore`` (as rosbags' AnyReader does)."""
    types = {}
    for msgtype, msgdef in channels:
        if msgdef.format == MessageDefinitionFormat.MSG:
            types.update(get_types_from_msg(msgdef.data, msgtype))
        elif msgdef.format == MessageDefinitionFormat.IDL:
            if msgdef.data.startswith(f"{_IDL_SEPARATOR}IDL: "):
                for part in msgdef.data.split(_IDL_SEPARATOR)[1:]:
                    types.update(get_types_from_idl(part.split("\n", 1)[1]))
            else:
                types.update(get_types_from_idl(msgdef.data))
    typestore.register(types)


class SalvagedLog:
    """The readable part of a damaged log, with the interface :class:`LogReader` reads through.

    ``entries`` hold ``(log_ns, order, connection id, key)``; ``fetch(key)`` gives the payload.
    """

    def __init__(
        self,
        *,
        is2: bool,
        connections: list[Connection],
        entries: list[tuple[int, int, int, object]],
        fetch: Scan | apsw.Connection,
        report: SalvageReport,
        closers: Iterable[object] = (),
    ) -> None:
        self.is2 = is2
        self.report = report
        entries.sort(key=lambda e: (e[0], e[1]))
        self._entries = entries
        self._fetch = fetch
        self._closers = list(closers)
        counts = Counter(e[2] for e in entries)
        self.connections = [c._replace(msgcount=counts[c.id], owner=self) for c in connections]
        self.typestore: Typestore = get_typestore(Stores.EMPTY)
        definitions = [(c.msgtype, c.msgdef) for c in self.connections]
        if any(d.format != MessageDefinitionFormat.NONE for _, d in definitions):
            _register(self.typestore, definitions)
        else:
            # ROS 2 logs of Humble and older carry no definitions
            self.typestore = get_typestore(Stores.ROS2_HUMBLE)
        self.message_count = len(entries)
        self.start_time = entries[0][0] if entries else 2**63 - 1
        self.end_time = entries[-1][0] + 1 if entries else 0

    @property
    def topics(self) -> dict[str, TopicInfo]:
        by_topic: dict[str, list[Connection]] = {}
        for c in self.connections:
            by_topic.setdefault(c.topic, []).append(c)
        out: dict[str, TopicInfo] = {}
        for topic, conns in by_topic.items():
            types = {c.msgtype for c in conns}
            msgtype = conns[0].msgtype if len(types) == 1 else None
            out[topic] = TopicInfo(msgtype, conns[0].msgdef, sum(c.msgcount for c in conns), conns)
        return out

    def messages(
        self, connections: Iterable[Connection]
    ) -> Iterator[tuple[Connection, int, bytes]]:
        by_id = {c.id: c for c in connections}
        fetch = self._fetch
        for log_ns, _order, conn_id, key in self._entries:
            connection = by_id.get(conn_id)
            if connection is None:
                continue
            if isinstance(fetch, Scan):
                raw = fetch.payload(key)  # type: ignore[arg-type]
            else:
                row = fetch.execute("SELECT data FROM messages WHERE id = ?", (key,)).fetchone()
                if row is None or not isinstance(row[0], bytes):
                    raise ValueError(f"row {key} of the messages table cannot be read")
                raw = row[0]
            yield connection, log_ns, raw

    def close(self) -> None:
        closers, self._closers = self._closers, []
        for item in reversed(closers):
            close = getattr(item, "close", None)
            if close is not None:
                close()


def _connection(channel: Channel, *, is2: bool) -> Connection:
    msgdef = MessageDefinition(_FORMATS[channel.definition_format], channel.msgdef)
    ext: ConnectionExtRosbag1 | ConnectionExtRosbag2
    if is2:
        ext = ConnectionExtRosbag2(channel.extra.get("message_encoding", "cdr"), [])
        msgtype = channel.msgtype
    else:
        latching = channel.extra.get("latching", "")
        ext = ConnectionExtRosbag1(
            channel.extra.get("callerid"), int(latching) if latching.isdigit() else None
        )
        msgtype = normalize_msgtype(channel.msgtype)
    return Connection(channel.id, channel.topic, msgtype, msgdef, channel.digest, 0, ext, None)


def _salvage_scan(path: Path, *, is2: bool) -> SalvagedLog:
    with path.open("rb") as handle:
        size = path.stat().st_size
        data: Buffer = mmap.mmap(handle.fileno(), 0, access=mmap.ACCESS_READ) if size else b""
    scan = (scan_mcap if is2 else scan_ros1)(data)
    known = [e for e in scan.entries if e[2] in scan.channels]
    report = SalvageReport(
        path=path,
        size_bytes=size,
        used_bytes=scan.used_bytes,
        messages=len(known),
        messages_lost=None,
        skipped_chunks=scan.skipped_chunks,
        problem=scan.problem or "its index or summary is missing or unreadable",
    )
    connections = [_connection(c, is2=is2) for c in scan.channels.values()]
    return SalvagedLog(
        is2=is2,
        connections=connections,
        entries=list(known),
        fetch=scan,
        report=report,
        closers=[data] if isinstance(data, mmap.mmap) else [],
    )


class _WholePages(apsw.VFS):
    """A read-only view of one sqlite file that ends at its last whole page.

    sqlite reads a page cut off by a power cut as if its missing bytes were zeros, which
    yields rows with wrong values; with the file ending before that page, sqlite reports the
    page as missing instead and the rows in it are lost, not garbled.
    """

    def __init__(self, path: Path, limit: int) -> None:
        self.path = path
        self.limit = limit
        self.vfs_name = f"roboloc-whole-pages-{id(self)}"
        super().__init__(self.vfs_name, "")

    def xOpen(self, name: str | apsw.URIFilename | None, flags: list[int]) -> apsw.VFSFile:  # noqa: N802 (apsw names)
        return _WholePagesFile(self, name, flags)


class _WholePagesFile(apsw.VFSFile):
    def __init__(
        self, vfs: _WholePages, name: str | apsw.URIFilename | None, flags: list[int]
    ) -> None:
        self._limit = vfs.limit
        self._file = vfs.path.open("rb")

    def xRead(self, amount: int, offset: int) -> bytes:  # noqa: N802 (apsw names)
        if offset >= self._limit:
            return b""
        self._file.seek(offset)
        return self._file.read(min(amount, self._limit - offset))

    def xFileSize(self) -> int:  # noqa: N802 (apsw names)
        return self._limit

    def xClose(self) -> None:  # noqa: N802 (apsw names)
        self._file.close()

    def xDeviceCharacteristics(self) -> int:  # noqa: N802 (apsw names)
        return 0

    def xSectorSize(self) -> int:  # noqa: N802 (apsw names)
        return 0

    def xFileControl(self, op: int, ptr: int) -> bool:  # noqa: N802 (apsw names)
        return False

    def xLock(self, level: int) -> None:  # noqa: N802 (apsw names)
        return None

    def xUnlock(self, level: int) -> None:  # noqa: N802 (apsw names)
        return None

    def xCheckReservedLock(self) -> bool:  # noqa: N802 (apsw names)
        return False


def _page_size(path: Path) -> int:
    with path.open("rb") as handle:
        header = handle.read(18)
    if len(header) < 18 or not header.startswith(b"SQLite format 3\x00"):
        raise ValueError(f"{path.name} is not an sqlite database")
    (size,) = struct.unpack_from(">H", header, 16)
    return 65536 if size == 1 else size


def _salvage_sqlite(path: Path) -> SalvagedLog:
    """The rows a damaged ROS 2 ``.db3`` still gives, in row order up to the first bad page."""
    size = path.stat().st_size
    page = _page_size(path)
    vfs = _WholePages(path, size - size % page)
    # writable_schema lets sqlite open a file shorter than its header says (cut off); the
    # connection is read-only and the view never writes
    db = apsw.Connection(str(path), flags=apsw.SQLITE_OPEN_READONLY, vfs=vfs.vfs_name)
    try:
        db.execute("PRAGMA writable_schema=ON")
        connections = _sqlite_connections(db)
        entries: list[tuple[int, int, int, object]] = []
        problem = ""
        try:
            for row_id, topic_id, stamp in db.execute(
                "SELECT id, topic_id, timestamp FROM messages ORDER BY id"
            ):
                if not (isinstance(stamp, int) and isinstance(topic_id, int)):
                    problem = f"row {row_id} of the messages table is garbled"
                    break
                entries.append((stamp, int(row_id), topic_id, int(row_id)))
        except apsw.Error as err:
            problem = f"sqlite: {err}"
        try:
            (total,) = next(iter(db.execute("SELECT count(*) FROM messages")))
            lost: int | None = int(total) - len(entries)
        except apsw.Error:
            lost = None
    except BaseException:
        db.close()
        vfs.unregister()
        raise
    known_ids = {c.id for c in connections}
    entries = [e for e in entries if e[2] in known_ids]
    report = SalvageReport(
        path=path,
        size_bytes=size,
        used_bytes=None,
        messages=len(entries),
        messages_lost=lost,
        skipped_chunks=0,
        problem=problem or "sqlite cannot open it as a whole",
    )
    return SalvagedLog(
        is2=True,
        connections=connections,
        entries=entries,
        fetch=db,
        report=report,
        closers=[_Closer(db, vfs)],
    )


@dataclass(frozen=True)
class _Closer:
    db: apsw.Connection
    vfs: _WholePages

    def close(self) -> None:
        self.db.close()
        self.vfs.unregister()


def _sqlite_connections(db: apsw.Connection) -> list[Connection]:
    definitions: dict[str, tuple[str, str]] = {}
    tables = {row[0] for row in db.execute("SELECT name FROM sqlite_master WHERE type='table'")}
    if "message_definitions" in tables:
        for msgtype, encoding, text in db.execute(
            "SELECT topic_type, encoding, encoded_message_definition FROM message_definitions"
        ):
            definitions[str(msgtype)] = (str(encoding), str(text))
    connections = []
    for topic_id, name, msgtype, serialization in db.execute(
        "SELECT id, name, type, serialization_format FROM topics ORDER BY id"
    ):
        encoding, text = definitions.get(str(msgtype), ("", ""))
        fmt = {"ros2msg": "msg", "ros2idl": "idl"}.get(encoding, "")
        msgdef = MessageDefinition(_FORMATS[fmt], text if fmt else "")
        ext = ConnectionExtRosbag2(str(serialization), [])
        connections.append(
            Connection(int(topic_id), str(name), str(msgtype), msgdef, "", 0, ext, None)
        )
    return connections


def _storage_file(directory: Path) -> Path:
    """The one storage file of a ROS 2 bag directory (from metadata.yaml, else by suffix)."""
    names: list[str] = []
    try:
        info = yaml.safe_load((directory / "metadata.yaml").read_text(encoding="utf-8"))
        names = [str(f) for f in info["rosbag2_bagfile_information"]["relative_file_paths"]]
    except (OSError, UnicodeDecodeError, yaml.YAMLError, KeyError, TypeError):
        pass
    files = [directory / n for n in names if (directory / n).is_file()]
    if not files:
        files = sorted(p for p in directory.iterdir() if p.suffix in (".db3", ".mcap"))
    if len(files) != 1:
        found = ", ".join(p.name for p in files) or "none"
        raise ValueError(f"salvage reads a bag of exactly one storage file; found: {found}")
    return files[0]


def salvage_log(path: Path) -> SalvagedLog:
    """Read what is left of the damaged log at ``path`` (a file, or a ROS 2 bag directory).

    Raises:
        ValueError: the file is not a log of a kind salvage reads, or nothing in it is usable;
        OSError, apsw.Error: as opening it raises them.
    """
    target = _storage_file(path) if path.is_dir() else path
    if target.suffix == ".db3":
        return _salvage_sqlite(target)
    if target.suffix in (".bag", ".mcap"):
        return _salvage_scan(target, is2=target.suffix == ".mcap")
    raise ValueError(f"salvage reads .bag, .mcap and .db3 files, not {target.name}")
