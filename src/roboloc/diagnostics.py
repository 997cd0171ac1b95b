"""Counting what happened to every message: read, fused, rejected, dropped (and why).

Warnings go to the ``roboloc`` logger, the first few of each kind per topic in full, then only
counted, so a bad sensor cannot flood the terminal; the totals appear in the run summary.
"""

from __future__ import annotations

import logging
from collections import Counter
from dataclasses import dataclass, field

__all__ = ["Diagnostics", "TopicStats"]

_LOG = logging.getLogger("roboloc")


@dataclass
class TopicStats:
    """Per-topic tallies.  ``dropped`` maps a reason to a count; ``events`` counts what the
    protections did besides dropping ("readmitted", "rolled back", "estimate jump"; see
    docs/reliability.md)."""

    read: int = 0
    measurements: int = 0
    fused: int = 0
    rejected: int = 0
    failed: int = 0
    dropped: Counter[str] = field(default_factory=Counter)
    events: Counter[str] = field(default_factory=Counter)

    @property
    def dropped_total(self) -> int:
        return sum(self.dropped.values())


class Diagnostics:
    """Tallies per topic and rate-limited warnings."""

    def __init__(self, *, warnings_per_kind: int = 3) -> None:
        self.topics: dict[str, TopicStats] = {}
        self._warned: Counter[tuple[str, str]] = Counter()
        self.warnings_per_kind = warnings_per_kind
        self.lagged_dropped = 0

    def stats(self, topic: str) -> TopicStats:
        stats = self.topics.get(topic)
        if stats is None:
            stats = self.topics[topic] = TopicStats()
        return stats

    def warn(self, topic: str, kind: str, message: str) -> None:
        key = (topic, kind)
        self._warned[key] += 1
        n = self._warned[key]
        if n <= self.warnings_per_kind:
            suffix = (
                " (further warnings of this kind are only counted)"
                if (n == self.warnings_per_kind)
                else ""
            )
            _LOG.warning("%s: %s%s", topic, message, suffix)

    def drop(self, topic: str, reason: str, message: str) -> None:
        """Count a dropped message (or part of one) and warn, naming the topic and the reason."""
        self.stats(topic).dropped[reason] += 1
        self.warn(topic, reason, f"dropped: {message}")
