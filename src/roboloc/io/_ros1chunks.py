"""The messages of an indexed ROS 1 bag, read faster than rosbags' ``Reader.messages``.

The same messages in the same order (the bag's index entries merged by time, as rosbags does),
but each message's record header is read with a few ``struct`` calls instead of rosbags' general
header parser, and the chunks are decompressed in a background thread one chunk ahead (bz2 and
lz4 release the GIL), so that decompressing the next chunk overlaps the filtering of this one.
The chunk guessed next is the following one in the file; when the index asks for another, it is
decompressed at once.  Tests check that both readers yield the same messages.

The record layout (the ROS bag format 2.0): a record is a ``uint32`` header length, the header
(fields, each a ``uint32`` length and ``name=value``), a ``uint32`` data length and the data.
Inside a chunk, a message record (``op`` 2) may be preceded by connection records (``op`` 7).
"""

from __future__ import annotations

import heapq
import struct
from collections.abc import Callable, Collection, Iterator
from concurrent.futures import Future, ThreadPoolExecutor
from typing import TYPE_CHECKING

from rosbags.rosbag1 import Reader as Rosbag1Reader
from rosbags.rosbag1 import ReaderError

if TYPE_CHECKING:
    from rosbags.interfaces import Connection

__all__ = ["ros1_messages"]

_U32 = struct.Struct("<I")
_OP_MESSAGE = 2
_OP_CONNECTION = 7


def _read_chunk(path: str, position: int, size: int, decompress: Callable[[bytes], bytes]) -> bytes:
    with open(path, "rb") as f:
        f.seek(position)
        raw = f.read(size)
    if len(raw) != size:
        raise ReaderError(f"Chunk data at {position} is cut short: {len(raw)} of {size} bytes.")
    return decompress(raw)


def _op_and_connection(chunk: bytes, start: int, end: int) -> tuple[int, int]:
    """The ``op`` and ``conn`` fields of a record header spanning ``chunk[start:end]``
    (-1 for one that is absent)."""
    op = conn = -1
    unpack = _U32.unpack_from
    pos = start
    while pos < end:
        (size,) = unpack(chunk, pos)
        pos += 4
        field = chunk[pos : pos + size]
        pos += size
        if field.startswith(b"op="):
            op = field[3]
        elif field.startswith(b"conn="):
            (conn,) = unpack(field, 5)
    if pos != end:
        raise ReaderError("Header field size could not be read.")
    return op, conn


def ros1_messages(
    reader: Rosbag1Reader, connections: Collection[Connection]
) -> Iterator[tuple[Connection, int, bytes]]:
    """``reader.messages(connections)`` (``connections`` non-empty, no time bounds): each
    message's connection, log time (ns) and serialized bytes, in the same order.

    Raises:
        ReaderError, OSError, struct.error, IndexError: a damaged chunk or record, as rosbags
            would (the caller's read errors).
    """
    path = str(reader.path)
    chunks = reader.chunks
    order = sorted(chunks)
    following = {pos: order[i + 1] for i, pos in enumerate(order[:-1])}
    connection_of = {c.id: c for c in reader.connections}
    indexes = [reader.indexes[c.id] for c in connections]
    unpack = _U32.unpack_from
    pending: dict[int, Future[bytes]] = {}
    with ThreadPoolExecutor(max_workers=1, thread_name_prefix="roboloc-bag") as pool:

        def submit(pos: int) -> Future[bytes]:
            chunk = chunks[pos]
            return pool.submit(_read_chunk, path, chunk.datapos, chunk.datasize, chunk.decompressor)

        current_pos = -1
        data = b""
        for entry in heapq.merge(*indexes):
            if entry.chunk_pos != current_pos:
                current_pos = entry.chunk_pos
                future = pending.pop(current_pos, None)
                for stale in pending.values():  # a guess the index did not follow
                    stale.cancel()
                pending.clear()
                if future is None:
                    future = submit(current_pos)
                nxt = following.get(current_pos)
                if nxt is not None:
                    pending[nxt] = submit(nxt)
                data = future.result()
            pos = entry.offset
            while True:
                (header_size,) = unpack(data, pos)
                start = pos + 4
                end = start + header_size
                op, conn = _op_and_connection(data, start, end)
                (size,) = unpack(data, end)
                pos = end + 4
                if op != _OP_CONNECTION:
                    break
                pos += size
            if op != _OP_MESSAGE:
                raise ReaderError("Expected to find message data.")
            if pos + size > len(data):
                raise ReaderError(f"Message data at {pos} is cut short.")
            yield connection_of[conn], entry.time, data[pos : pos + size]
        for stale in pending.values():
            stale.cancel()
