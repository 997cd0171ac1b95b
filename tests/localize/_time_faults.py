"""Time faults of issue 13 made on a log's messages: a stamp moved, messages moved, a nanosec
field out of range.  Each works on ``(topic, log_ns, record)`` items and writes a ROS 1 bag."""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from rosbags.highlevel import AnyReader

from roboloc.io import open_log, write_records

Item = tuple[str, int, object]
NS = 1_000_000_000


def read_items(path: Path) -> list[Item]:
    """Every message of a log, in log order."""
    with open_log(path) as log:
        return list(log.messages(list(log.topics)))


def nth_of(items: Sequence[Item], topic: str, n: int) -> int:
    """The index in ``items`` of the ``n``-th message of ``topic``."""
    return [i for i, item in enumerate(items) if item[0] == topic][n]


def shift_stamp(items: Sequence[Item], index: int, delta_ns: int) -> list[Item]:
    """The items with the header stamp of ``items[index]`` moved by ``delta_ns`` (its log time
    kept: a sensor that stamped one message wrongly)."""
    out = list(items)
    topic, log_ns, record = out[index]
    stamp_ns = getattr(record, "stamp_ns")  # noqa: B009 - any record with a stamp
    out[index] = (topic, log_ns, dataclasses.replace(record, stamp_ns=stamp_ns + delta_ns))  # type: ignore[type-var]
    return out


def shift_from(items: Sequence[Item], topic: str, start: int, delta_ns: int) -> list[Item]:
    """Every message of ``topic`` from its ``start``-th on stamped ``delta_ns`` later: a
    sensor whose clock jumped."""
    out = list(items)
    for index in [i for i, item in enumerate(items) if item[0] == topic][start:]:
        out = shift_stamp(out, index, delta_ns)
    return out


def move_messages(items: Sequence[Item], count: int, rng: np.random.Generator) -> list[Item]:
    """``count`` messages moved, each to a random other place in the file: the records change
    places, the log times stay in file order (as a log rewritten in its new order)."""
    records = [(topic, record) for topic, _, record in items]
    for source in rng.choice(len(records), size=count, replace=False):
        moved = records.pop(int(source))
        records.insert(int(rng.integers(0, len(records) + 1)), moved)
    return [(topic, items[k][1], record) for k, (topic, record) in enumerate(records)]


def write(path: Path, items: Sequence[Item]) -> Path:
    write_records(path, list(items))
    return path


def break_nanosec(path: Path, topic: str, indices: Sequence[int]) -> None:
    """Set the header nanosec field of messages ``indices`` of ``topic`` in the ROS 1 bag at
    ``path`` to 4294967295 (an uninitialised uint32), in place."""
    with AnyReader([path]) as reader:
        raws = [bytes(raw) for c, _, raw in reader.messages() if c.topic == topic]
    data = bytearray(path.read_bytes())
    for k in indices:
        at = data.find(raws[k])
        data[at + 8 : at + 12] = b"\xff\xff\xff\xff"  # Header: seq, sec, nsec, frame_id
    path.write_bytes(bytes(data))
