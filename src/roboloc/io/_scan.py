"""Index-free scans of ROS 1 bags (format 2.0) and MCAP files, for logs cut short or damaged.

A bag or MCAP file written up to a power cut has no index and no summary: rosbags refuses it.
Both formats are a plain sequence of self-delimiting records, so the data can still be found by
walking the records from the start, as ``rosbag reindex`` does, until one is torn or unreadable.

ROS 1 bag 2.0: ``#ROSBAG V2.0\\n``, then records ``uint32 header_len, header, uint32 data_len,
data``; a header is a run of ``uint32 len, name=value`` fields, ``op`` names the record kind.
Chunks (op 5) hold connection (op 7) and message (op 2) records, compressed as named by their
``compression`` field.  MCAP: 8 magic bytes, then records ``uint8 opcode, uint64 length,
content``; schemas (3), channels (4) and messages (5) stand at top level or inside chunks (6).

A scan returns a :class:`Scan`: the connections found, an entry per whole message
(``log_ns, order, connection id, locator``) and what was lost.  Payloads are not kept: a
locator names the block (``-1`` for the file itself, else a compressed chunk) and the byte range
in it, and :meth:`Scan.payload` reads it again on demand, so memory grows with the number of
messages, not with their size.
"""

from __future__ import annotations

import bz2
import mmap
import struct
from collections.abc import Callable
from dataclasses import dataclass, field

import lz4.frame  # type: ignore[import-untyped]

try:  # Python 3.14 has zstd in the standard library; rosbags depends on the backport before
    from compression import zstd  # type: ignore[import-not-found,unused-ignore]
except ImportError:  # pragma: no cover - depends on the Python version
    from backports import zstd  # type: ignore[no-redef,unused-ignore]

__all__ = [
    "MCAP_MAGIC",
    "ROS1_MAGIC",
    "Buffer",
    "Channel",
    "Scan",
    "inflate",
    "scan_mcap",
    "scan_ros1",
]

ROS1_MAGIC = b"#ROSBAG V2.0\n"
MCAP_MAGIC = b"\x89MCAP0\r\n"

_U16 = struct.Struct("<H")
_U32 = struct.Struct("<I")
_U64 = struct.Struct("<Q")
_ROS1_TIME = struct.Struct("<II")
_MCAP_MESSAGE = struct.Struct("<HIQQ")  # channel, sequence, log time, publish time
_MCAP_CHUNK = struct.Struct("<QQQI")  # start, end, uncompressed size, crc

#: The bytes of a log: read into memory, or mapped
Buffer = bytes | mmap.mmap

# ROS 1 record kinds (the header's ``op`` byte)
_OP_MESSAGE, _OP_CHUNK, _OP_CONNECTION = 0x02, 0x05, 0x07
# MCAP opcodes
_MC_SCHEMA, _MC_CHANNEL, _MC_MESSAGE, _MC_CHUNK, _MC_DATA_END = 0x03, 0x04, 0x05, 0x06, 0x0F


class TornError(Exception):
    """A record runs past the end of the bytes it should lie in (internal to the scans)."""


@dataclass(frozen=True)
class Channel:
    """One connection (ROS 1) or channel (MCAP) as found in the file."""

    id: int
    topic: str
    msgtype: str
    msgdef: str
    definition_format: str  # "msg", "idl" or "" (none in the file)
    digest: str
    extra: dict[str, str] = field(default_factory=dict)


@dataclass(frozen=True)
class _Block:
    """A compressed chunk: where its bytes lie in the file and how to inflate them."""

    start: int
    end: int
    compression: str


@dataclass
class Scan:
    """What an index-free scan found (see the module docstring)."""

    data: Buffer
    channels: dict[int, Channel] = field(default_factory=dict)
    entries: list[tuple[int, int, int, tuple[int, int, int]]] = field(default_factory=list)
    blocks: list[_Block] = field(default_factory=list)
    used_bytes: int = 0
    skipped_chunks: int = 0
    problem: str = ""
    _cache: tuple[int, bytes] = (-2, b"")

    def add(self, log_ns: int, channel: int, locator: tuple[int, int, int]) -> None:
        self.entries.append((log_ns, len(self.entries), channel, locator))

    def payload(self, locator: tuple[int, int, int]) -> bytes:
        """The serialized message at ``locator``."""
        block, start, end = locator
        if block < 0:
            return self.data[start:end]
        if self._cache[0] != block:
            b = self.blocks[block]
            self._cache = (block, inflate(self.data[b.start : b.end], b.compression))
        return self._cache[1][start:end]


def inflate(data: Buffer, compression: str) -> bytes:
    """As much of ``data`` as can be decompressed (all of it unless it is cut short).

    Raises:
        ValueError: for an unknown compression; OSError / ValueError / EOFError from the
            decompressors for bytes that are not what they claim.
    """
    if compression in ("", "none"):
        return bytes(data)
    decompress: Callable[[bytes], bytes]
    if compression == "bz2":
        decompress = bz2.BZ2Decompressor().decompress
    elif compression == "lz4":
        decompress = lz4.frame.LZ4FrameDecompressor().decompress
    elif compression == "zstd":
        decompress = zstd.ZstdDecompressor().decompress
    else:
        raise ValueError(f"unknown compression {compression!r}")
    return decompress(bytes(data))


def _ros1_header(data: Buffer, start: int, end: int) -> dict[str, bytes]:
    fields: dict[str, bytes] = {}
    pos = start
    while pos < end:
        if pos + 4 > end:
            raise ValueError("a header field length runs past its header")
        (length,) = _U32.unpack_from(data, pos)
        pos += 4
        if pos + length > end:
            raise ValueError("a header field runs past its header")
        name, sep, value = data[pos : pos + length].partition(b"=")
        if not sep:
            raise ValueError("a header field has no '='")
        fields[name.decode("ascii")] = value
        pos += length
    return fields


def _ros1_record(data: Buffer, pos: int, end: int) -> tuple[dict[str, bytes], int, int]:
    """The header fields, data start and data end of the ROS 1 record at ``pos``."""
    if pos + 4 > end:
        raise TornError
    (header_len,) = _U32.unpack_from(data, pos)
    header_end = pos + 4 + header_len
    if header_end + 4 > end:
        raise TornError
    fields = _ros1_header(data, pos + 4, header_end)
    (data_len,) = _U32.unpack_from(data, header_end)
    data_start = header_end + 4
    if data_start + data_len > end:
        raise TornError
    if "op" not in fields or len(fields["op"]) != 1:
        raise ValueError("a record without an 'op' field")
    return fields, data_start, data_start + data_len


def _ros1_connection(fields: dict[str, bytes], body: dict[str, bytes]) -> Channel:
    def text(name: str) -> str:
        return body.get(name, b"").decode()

    (conn,) = _U32.unpack(fields["conn"])
    topic = fields["topic"].decode()
    extra: dict[str, str] = {k: text(k) for k in ("callerid", "latching") if k in body}
    return Channel(
        id=conn,
        topic=topic,
        msgtype=text("type"),
        msgdef=text("message_definition"),
        definition_format="msg",
        digest=text("md5sum"),
        extra=extra,
    )


def _ros1_records(scan: Scan, buf: Buffer, start: int, end: int, block: int) -> int:
    """Connection and message records of ``buf[start:end]`` into ``scan``; where parsing stopped.

    Stops quietly at a torn record (the end of what is there); raises ValueError for a record
    that is not one.
    """
    pos = start
    while pos < end:
        try:
            fields, data_start, data_end = _ros1_record(buf, pos, end)
        except TornError:
            return pos
        op = fields["op"][0]
        if op == _OP_CONNECTION:
            body = _ros1_header(buf, data_start, data_end)
            channel = _ros1_connection(fields, body)
            scan.channels.setdefault(channel.id, channel)
        elif op == _OP_MESSAGE:
            (conn,) = _U32.unpack(fields["conn"])
            sec, nsec = _ROS1_TIME.unpack(fields["time"])
            scan.add(sec * 1_000_000_000 + nsec, conn, (block, data_start, data_end))
        pos = data_end
    return pos


def scan_ros1(data: Buffer) -> Scan:
    """Every whole message of a ROS 1 bag, read chunk by chunk without its index.

    Raises:
        ValueError: when ``data`` does not start like a ROS 1 bag of format 2.0.
    """
    if data[: len(ROS1_MAGIC)] != ROS1_MAGIC:
        raise ValueError("it does not start with '#ROSBAG V2.0' (not a ROS 1 bag of format 2.0)")
    scan = Scan(data)
    pos = len(ROS1_MAGIC)
    end = len(data)
    scan.used_bytes = pos
    while pos < end:
        try:
            fields, data_start, data_end = _ros1_record(data, pos, end)
        except TornError:
            # a chunk cut short still holds the whole records before the cut
            scan.used_bytes = _torn_ros1_chunk(scan, data, pos, end)
            scan.problem = "it ends inside a record (cut short)"
            break
        except (ValueError, UnicodeDecodeError, struct.error) as err:
            scan.problem = f"the record at byte {pos} cannot be read ({err})"
            break
        op = fields["op"][0]
        if op == _OP_CHUNK:
            _ros1_chunk(scan, data, fields, data_start, data_end)
        elif op in (_OP_CONNECTION, _OP_MESSAGE):
            _ros1_records(scan, data, pos, data_end, -1)
        # the bag header, index data and chunk infos hold nothing a scan needs
        pos = data_end
        scan.used_bytes = pos
    return scan


def _ros1_chunk(
    scan: Scan, data: Buffer, fields: dict[str, bytes], start: int, end: int, *, torn: bool = False
) -> int:
    """The records of one chunk into ``scan``; where its last whole record ends in the file
    (its start when that is not known: a compressed chunk cut short, or one that cannot be
    read and is skipped)."""
    compression = fields.get("compression", b"none").decode(errors="replace")
    try:
        if compression == "none":
            return _ros1_records(scan, data, start, end, -1)
        scan.blocks.append(_Block(start, end, compression))
        inner = inflate(data[start:end], compression)
        stop = _ros1_records(scan, inner, 0, len(inner), len(scan.blocks) - 1)
    except (ValueError, OSError, EOFError, KeyError, UnicodeDecodeError, struct.error):
        scan.skipped_chunks += 1
        return start
    return end if stop == len(inner) and not torn else start


def _torn_ros1_chunk(scan: Scan, data: Buffer, pos: int, end: int) -> int:
    """The whole records of a chunk whose end is cut off; where the last one ends."""
    try:
        (header_len,) = _U32.unpack_from(data, pos)
        header_end = pos + 4 + header_len
        if header_end + 4 > end:
            return pos
        fields = _ros1_header(data, pos + 4, header_end)
        if fields.get("op") != bytes([_OP_CHUNK]):
            return pos
        return max(pos, _ros1_chunk(scan, data, fields, header_end + 4, end, torn=True))
    except (ValueError, UnicodeDecodeError, struct.error):
        return pos


# -- MCAP ----------------------------------------------------------------------------------------


def _string(buf: Buffer, pos: int) -> tuple[str, int]:
    (length,) = _U32.unpack_from(buf, pos)
    start = pos + 4
    if start + length > len(buf):
        raise ValueError("a string runs past its record")
    return buf[start : start + length].decode(), start + length


def _mcap_schema(content: bytes) -> tuple[int, str, str, str]:
    (schema_id,) = _U16.unpack_from(content, 0)
    name, pos = _string(content, 2)
    encoding, pos = _string(content, pos)
    definition, _ = _string(content, pos)
    return schema_id, name, encoding, definition


def _mcap_channel(content: bytes, schemas: dict[int, tuple[str, str, str]]) -> Channel:
    channel_id, schema_id = struct.unpack_from("<HH", content, 0)
    topic, pos = _string(content, 4)
    encoding, pos = _string(content, pos)
    name, schema_encoding, definition = schemas.get(schema_id, ("", "", ""))
    formats = {"ros2msg": "msg", "ros2idl": "idl", "omgidl": "idl"}
    return Channel(
        id=channel_id,
        topic=topic,
        msgtype=name,
        msgdef=definition,
        definition_format=formats.get(schema_encoding, ""),
        digest="",
        extra={"message_encoding": encoding},
    )


class _McapState:
    def __init__(self, scan: Scan) -> None:
        self.scan = scan
        self.schemas: dict[int, tuple[str, str, str]] = {}

    def records(self, buf: Buffer, start: int, end: int, block: int) -> tuple[int, bool]:
        """Records of ``buf[start:end]`` into the scan; (where it stopped, data end seen)."""
        pos = start
        while pos < end:
            if pos + 9 > end:
                return pos, False
            opcode = buf[pos]
            (length,) = _U64.unpack_from(buf, pos + 1)
            content_start = pos + 9
            content_end = content_start + length
            if content_end > end:
                if opcode == _MC_CHUNK and block == -1:
                    return max(pos, self.chunk(buf, content_start, end)), False
                return pos, False
            if opcode == _MC_DATA_END:
                return content_end, True
            try:
                self.record(buf, opcode, content_start, content_end, block)
            except (ValueError, UnicodeDecodeError, struct.error) as err:
                if not self.scan.problem:
                    self.scan.problem = f"the record at byte {pos} cannot be read ({err})"
                return pos, False
            pos = content_end
        return pos, False

    def record(
        self, buf: Buffer, opcode: int, content_start: int, content_end: int, block: int
    ) -> None:
        """One whole record (a message, schema, channel or chunk; others are skipped)."""
        if opcode == _MC_MESSAGE:
            channel, _seq, log_ns, _pub = _MCAP_MESSAGE.unpack_from(buf, content_start)
            self.scan.add(log_ns, channel, (block, content_start + _MCAP_MESSAGE.size, content_end))
        elif opcode == _MC_SCHEMA:
            schema_id, name, encoding, definition = _mcap_schema(buf[content_start:content_end])
            self.schemas[schema_id] = (name, encoding, definition)
        elif opcode == _MC_CHANNEL:
            channel = _mcap_channel(buf[content_start:content_end], self.schemas)
            self.scan.channels.setdefault(channel.id, channel)
        elif opcode == _MC_CHUNK and block == -1:
            self.chunk(buf, content_start, content_end)

    def chunk(self, buf: Buffer, start: int, end: int) -> int:
        """The records of a chunk (whole, or cut short at ``end``); where the last whole one
        ends in the file (the chunk's start if none does, or it cannot be read)."""
        scan = self.scan
        try:
            compression, pos = _string(buf, start + _MCAP_CHUNK.size)
            (records_len,) = _U64.unpack_from(buf, pos)
            first = pos + 8
            last = min(first + records_len, end)
            if compression == "":
                return self.records(buf, first, last, -1)[0]
            scan.blocks.append(_Block(first, last, compression))
            inner = inflate(buf[first:last], compression)
            self.records(inner, 0, len(inner), len(scan.blocks) - 1)
        except (ValueError, OSError, EOFError, UnicodeDecodeError, struct.error):
            scan.skipped_chunks += 1
        return start


def scan_mcap(data: Buffer) -> Scan:
    """Every whole message of an MCAP file, in file order, without its summary.

    Raises:
        ValueError: when ``data`` does not start with the MCAP magic.
    """
    if data[: len(MCAP_MAGIC)] != MCAP_MAGIC:
        raise ValueError("it does not start with the MCAP magic bytes (not an MCAP file)")
    scan = Scan(data)
    state = _McapState(scan)
    stop, data_end = state.records(data, len(MCAP_MAGIC), len(data), -1)
    scan.used_bytes = len(data) if data_end else stop
    if not data_end and not scan.problem:
        scan.problem = "it ends inside a record (cut short)"
    return scan
