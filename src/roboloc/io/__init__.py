"""Log I/O: ROS 1 bags, ROS 2 bags (sqlite3 and MCAP) and TUM / CSV trajectories, via rosbags.

Reading: :func:`open_log` returns a :class:`LogReader` whose ``messages(topics)`` yields
``(topic, log_time_ns, record)`` with the records of :mod:`roboloc.sensing.messages`;
:func:`to_record` is the converter it uses, public for the live node; ``open_log(path,
salvage=True)`` reads a damaged log up to its last whole message (:class:`SalvageReport`).  Writing:
:func:`write_estimates` (TUM, CSV, bag, MCAP; :class:`EstimateWriter` writes them as they come),
:func:`write_records` (records into a bag, MCAP, ``.db3`` or bag directory) and :func:`read_tum`.
"""

from __future__ import annotations

from roboloc.io._convert import CONVERTED_TYPES, to_record
from roboloc.io._salvage import SalvageReport
from roboloc.io.reader import TF_TOPICS, LogReader, TopicInfo, UndecodableCallback, open_log
from roboloc.io.writers import (
    ESTIMATE_SUFFIXES,
    ODOMETRY_TOPIC,
    TUM_POSITIONS_ONLY,
    EstimateWriter,
    read_tum,
    write_estimates,
    write_records,
)

__all__ = [
    "CONVERTED_TYPES",
    "ESTIMATE_SUFFIXES",
    "ODOMETRY_TOPIC",
    "TF_TOPICS",
    "TUM_POSITIONS_ONLY",
    "EstimateWriter",
    "LogReader",
    "SalvageReport",
    "TopicInfo",
    "UndecodableCallback",
    "open_log",
    "read_tum",
    "to_record",
    "write_estimates",
    "write_records",
]
