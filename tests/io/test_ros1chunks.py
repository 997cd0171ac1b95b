"""The direct ROS 1 chunk reader (:mod:`roboloc.io._ros1chunks`) against rosbags' own."""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np
import pytest
from rosbags.highlevel import AnyReader
from rosbags.interfaces import Connection
from rosbags.rosbag1 import Reader, ReaderError
from rosbags.rosbag1 import Writer as Rosbag1Writer
from rosbags.typesys import Stores, get_typestore

from roboloc.io._ros1chunks import ros1_messages

#: a message as the readers yield it: connection, log time (ns), serialized bytes
Raw = tuple[Connection, int, bytes]

DATA = Path(__file__).resolve().parents[2].parent / "shared" / "data" / "robot_localization"


def _both(path: Path, topics: set[str] | None = None) -> tuple[list[Raw], list[Raw]]:
    with AnyReader([path]) as reader:
        connections = [c for c in reader.connections if topics is None or c.topic in topics]
        (inner,) = reader.readers
        assert isinstance(inner, Reader)
        theirs = list(reader.messages(connections))
        ours = list(ros1_messages(inner, connections))
    return theirs, ours


@pytest.mark.parametrize("name", ["test1.bag", "test2.bag"])
def test_the_peer_bags_read_the_same_as_through_rosbags(name: str) -> None:
    theirs, ours = _both(DATA / name)
    assert len(ours) == len(theirs) > 6000
    assert ours == theirs
    theirs, ours = _both(DATA / name, {"/imu/data"})
    assert ours == theirs and len(ours) > 1000


@pytest.mark.parametrize("compression", [None, Rosbag1Writer.CompressionFormat.BZ2,
                                         Rosbag1Writer.CompressionFormat.LZ4])  # fmt: skip
def test_many_small_chunks_out_of_order_read_the_same(
    tmp_path: Path, compression: Rosbag1Writer.CompressionFormat | None
) -> None:
    """Tiny chunks, two topics written with stamps out of order (so that the index sends the
    reader back to earlier chunks): the same messages in the same order."""
    store = get_typestore(Stores.ROS1_NOETIC)
    path = tmp_path / "small.bag"
    rng = np.random.default_rng(3)
    writer = Rosbag1Writer(path)
    if compression is not None:
        writer.set_compression(compression)
    writer.chunk_threshold = 200
    with writer:
        a = writer.add_connection("/a", "std_msgs/msg/String", typestore=store)
        b = writer.add_connection("/b", "std_msgs/msg/String", typestore=store)
        for k, stamp in enumerate(rng.permutation(300)):
            data = store.serialize_ros1(store.types["std_msgs/msg/String"](data=f"m{k}"),
                                        "std_msgs/msg/String")  # fmt: skip
            writer.write(a if k % 3 else b, int(stamp) * 1000 + 1, data)
    theirs, ours = _both(path)
    assert len(ours) == 300
    assert ours == theirs
    theirs, ours = _both(path, {"/b"})
    assert ours == theirs and len(ours) == 100


def test_a_damaged_chunk_raises_a_read_error(tmp_path: Path) -> None:
    store = get_typestore(Stores.ROS1_NOETIC)
    path = tmp_path / "damaged.bag"
    with Rosbag1Writer(path) as writer:
        a = writer.add_connection("/a", "std_msgs/msg/String", typestore=store)
        for k in range(20):
            data = store.serialize_ros1(store.types["std_msgs/msg/String"](data=f"m{k}"),
                                        "std_msgs/msg/String")  # fmt: skip
            writer.write(a, k + 1, data)
    with AnyReader([path]) as reader:
        (inner,) = reader.readers
        assert isinstance(inner, Reader)
        (chunk,) = inner.chunks.values()
        first = min(entry.offset for entry in inner.indexes[reader.connections[0].id])
        raw = bytearray(path.read_bytes())
        # the first message's record header claims more bytes than the chunk holds
        raw[chunk.datapos + first : chunk.datapos + first + 4] = (10**6).to_bytes(4, "little")
        path.write_bytes(bytes(raw))
        with pytest.raises((ReaderError, IndexError, ValueError, struct.error)):
            list(ros1_messages(inner, reader.connections))
