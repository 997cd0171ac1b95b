"""Damaged logs: cut short at any byte, or with flipped bits, read up to the last whole message."""

from __future__ import annotations

import logging
import struct
from collections import defaultdict
from pathlib import Path

import numpy as np
import pytest
from rosbags.highlevel import AnyReader
from rosbags.rosbag1 import Reader as Rosbag1Reader

from roboloc.errors import DataError
from roboloc.io import open_log, write_records
from roboloc.sim import get_scenario, simulate
from tests.io.test_reader import assert_same_record

DATA = Path(__file__).resolve().parents[2].parent / "shared" / "data" / "robot_localization"
CUTS = (0.1, 0.37, 0.5, 0.83, 0.999)

PerTopic = dict[str, list[tuple[int, object]]]


def _real_bag(name: str) -> Path:
    path = DATA / name
    if not path.is_file():
        pytest.skip(f"real data {path} is absent (../shared/data is not next to the repository)")
    return path


def _simulated_log(tmp_path: Path, suffix: str, count: int = 1500) -> Path:
    """The first ``count`` messages of a simulated run (odometry, IMU, pose, /tf_static)."""
    run = simulate(get_scenario("straight_sharp_turns"), np.random.default_rng(7))
    path = tmp_path / f"clean{suffix}"
    write_records(path, list(run.items[:count]))
    return path


def _read(path: Path, *, salvage: bool) -> PerTopic:
    out: PerTopic = defaultdict(list)
    with open_log(path, salvage=salvage) as log:
        for topic, log_ns, record in log.messages(list(log.topics)):
            out[topic].append((log_ns, record))
    return out


def _raw_per_topic(path: Path) -> dict[str, list[bytes]]:
    out: dict[str, list[bytes]] = defaultdict(list)
    with AnyReader([path]) as reader:
        for connection, _, raw in reader.messages():
            out[connection.topic].append(bytes(raw))
    return out


def _assert_prefix(got: PerTopic, clean: PerTopic) -> None:
    """Every topic's salvaged messages are the first ones of its clean read, equal."""
    assert set(got) <= set(clean)
    for topic, items in got.items():
        want = clean[topic][: len(items)]
        assert len(items) == len(want), topic
        for (g_ns, g), (w_ns, w) in zip(items, want, strict=True):
            assert g_ns == w_ns, topic
            assert_same_record(g, w)


def _cut(source: Path, tmp_path: Path, fraction: float) -> tuple[Path, bytes]:
    data = source.read_bytes()
    cut = tmp_path / f"cut{source.suffix}"
    kept = data[: int(len(data) * fraction)]
    cut.write_bytes(kept)
    return cut, kept


@pytest.mark.parametrize("suffix", [".bag", ".mcap"])
def test_truncated_log_yields_every_whole_message_before_the_cut(
    tmp_path: Path, suffix: str, caplog: pytest.LogCaptureFixture
) -> None:
    source = _simulated_log(tmp_path, suffix)
    clean = _read(source, salvage=False)
    raws = _raw_per_topic(source)
    total = sum(len(v) for v in clean.values())
    counts = []
    for fraction in CUTS:
        cut, kept = _cut(source, tmp_path, fraction)
        with pytest.raises(DataError, match="Cannot read the log"):
            open_log(cut)  # without salvage a damaged log stays an error
        caplog.clear()
        with caplog.at_level(logging.WARNING, logger="roboloc"):
            got = _read(cut, salvage=True)
        assert "is damaged" in caplog.text and cut.name in caplog.text
        _assert_prefix(got, clean)
        # the first message of each topic that was not salvaged is not wholly in the kept bytes
        for topic, topic_raws in raws.items():
            n = len(got.get(topic, []))
            if n < len(topic_raws):
                assert kept.find(topic_raws[n]) == -1, (fraction, topic, n)
        counts.append(sum(len(v) for v in got.values()))
    assert counts == sorted(counts) and 0 < counts[0] < total
    assert counts[-1] >= total - 2


def test_salvage_report(tmp_path: Path) -> None:
    source = _simulated_log(tmp_path, ".bag")
    cut, kept = _cut(source, tmp_path, 0.5)
    with open_log(cut, salvage=True) as log:
        report = log.salvage
        n = sum(1 for _ in log.messages(list(log.topics)))
    assert report is not None
    assert report.messages == n > 0
    assert report.size_bytes == len(kept)
    assert report.lost_bytes is not None and 0 <= report.lost_bytes < 2000
    assert report.messages_lost is None
    assert "cut short" in report.problem
    assert f"salvaged {n} whole messages" in report.describe()
    with open_log(source, salvage=True) as log:
        assert log.salvage is None  # an intact log is read as always


def test_truncated_db3_gives_what_sqlite_still_gives(tmp_path: Path) -> None:
    source = _simulated_log(tmp_path, ".db3", count=3000)
    clean = _read(source, salvage=False)
    counts = []
    for fraction in CUTS:
        cut, _ = _cut(source, tmp_path, fraction)
        got = _read(cut, salvage=True)
        _assert_prefix(got, clean)
        counts.append(sum(len(v) for v in got.values()))
    assert counts == sorted(counts)
    assert counts[-1] > 0.8 * sum(len(v) for v in clean.values())


@pytest.mark.integration
def test_truncated_real_bag_is_read_chunk_by_chunk(tmp_path: Path) -> None:
    """test2.bag has bz2 chunks: a chunk cut short cannot be inflated, the ones before can."""
    source = _real_bag("test2.bag")
    clean = _read(source, salvage=False)
    with Rosbag1Reader(source) as reader:
        chunks = sorted((c.pos, sum(c.connection_counts.values())) for c in reader.chunk_infos)
    size = source.stat().st_size
    for fraction in (0.05, 0.3, 0.61, 0.9, 0.9999):
        cut, kept = _cut(source, tmp_path, fraction)
        got = _read(cut, salvage=True)
        _assert_prefix(got, clean)
        n = sum(len(v) for v in got.values())
        ends = [*(pos for pos, _ in chunks[1:]), size]
        whole = sum(count for (_, count), end in zip(chunks, ends, strict=True) if end <= len(kept))
        started = sum(count for pos, count in chunks if pos < len(kept))
        assert whole <= n <= started, fraction


def _flip_frame_id_length(path: Path, raw: bytes) -> None:
    """Flip a high bit of the frame_id length of the serialized message ``raw`` in the file."""
    data = bytearray(path.read_bytes())
    at = data.find(raw)
    assert at > 0
    data[at + 12 + 2] ^= 0x10  # uint32 seq, sec, nsec, then the frame_id length
    path.write_bytes(bytes(data))


def test_undecodable_message_is_skipped_and_reported(tmp_path: Path) -> None:
    source = _simulated_log(tmp_path, ".bag")
    raws = _raw_per_topic(source)
    topic = "/wheel/odom"
    _flip_frame_id_length(source, raws[topic][5])
    seen: list[tuple[str, int, str]] = []
    got: PerTopic = defaultdict(list)
    with open_log(source) as log:
        for t, log_ns, record in log.messages(
            list(log.topics), on_undecodable=lambda *a: seen.append(a)
        ):
            got[t].append((log_ns, record))
        with pytest.raises(DataError, match=rf"Message 5 on topic '{topic}'"):
            list(log.messages([topic]))
    assert len(seen) == 1
    assert seen[0][:2] == (topic, 5)
    assert "cannot be read as nav_msgs/msg/Odometry" in seen[0][2]
    assert len(got[topic]) == len(raws[topic]) - 1
    assert {t: len(v) for t, v in got.items() if t != topic} == {
        t: len(v) for t, v in raws.items() if t != topic
    }


def test_salvage_of_a_file_that_is_no_log(tmp_path: Path) -> None:
    for name, text in (("junk.bag", b"#ROSBAG V1.2\n"), ("junk.mcap", b"\x00" * 64)):
        path = tmp_path / name
        path.write_bytes(text)
        with pytest.raises(DataError, match=r"Cannot read the log .*a salvage read failed too"):
            open_log(path, salvage=True)


def test_bag_torn_in_a_record_header(tmp_path: Path) -> None:
    """A cut inside the 4-byte length of a record loses nothing before it."""
    source = _simulated_log(tmp_path, ".bag", count=200)
    data = source.read_bytes()
    (header_len,) = struct.unpack_from("<I", data, 13)
    (data_len,) = struct.unpack_from("<I", data, 13 + 4 + header_len)
    first_record_end = 13 + 8 + header_len + data_len  # the bag header record
    cut = tmp_path / "cut.bag"
    cut.write_bytes(data[: first_record_end + 2])
    with open_log(cut, salvage=True) as log:
        assert log.salvage is not None
        assert log.salvage.messages == 0
        assert log.salvage.used_bytes == first_record_end
        assert list(log.messages(list(log.topics))) == []
