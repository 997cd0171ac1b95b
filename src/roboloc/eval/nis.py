"""NIS per sensor and the share of rejected measurements, from the fusion loop's outcomes.

The runner reports what the filter did with every measurement (``on_outcome`` of
:func:`roboloc.localize.runner.run_log` and :class:`roboloc.localize.runner.Localizer`): fused,
rejected by the Mahalanobis gate, failed, or dropped as lagged, with the NIS (normalised innovation
squared, ``y^T S^-1 y``).  :class:`OutcomeCollector` records them; :meth:`OutcomeCollector.summary`
gives per topic the counts, the rejected percentage and, per number of degrees of freedom, the mean
NIS of the fused measurements against its chi-square bounds
(:func:`roboloc.eval.stats.consistency_test`, with the effective sample size of the series).

Degrees of freedom: a measurement's NIS has as many as the measurement has values
(``Measurement.size``, ``ModelMeasurement.model.size``), **minus** the variables a
``two_d_mode`` filter adds to every measurement as exact zeros (z, roll, pitch and their rates,
az; pass them as ``pinned``): the state holds those at zero, so they add nothing to the NIS, and
counting them would make every 2D filter look underconfident.

Only fused measurements enter the mean: the gate truncates the distribution, and what it cut off
is reported as the rejected percentage instead.

The one-step prediction error (:meth:`OutcomeCollector.prediction_error`): the RMS of the fused
measurements' innovations (``Outcome.innovation``, ``z - h(x)`` of the predicted state), per
topic and measured variable (a model measurement's rows by position), in that variable's own
units; the pinned variables are left out.  A filter that records no innovation adds nothing.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from roboloc.core.fusion import AnyMeasurement
from roboloc.core.measurement import Measurement, Outcome
from roboloc.core.strapdown import ImuSample
from roboloc.eval.stats import ConsistencyTest, consistency_test

__all__ = ["NisGroup", "OutcomeCollector", "TopicOutcomes"]

_STATUSES = ("fused", "initialized", "rejected", "failed", "lagged")


@dataclass(frozen=True)
class NisGroup:
    """The NIS of one topic's fused measurements with ``dof`` degrees of freedom."""

    dof: int
    values: np.ndarray
    test: ConsistencyTest | None

    @property
    def median(self) -> float:
        return float(np.median(self.values)) if self.values.size else math.nan

    def to_dict(self) -> dict[str, Any]:
        t = self.test
        return {
            "dof": self.dof,
            "samples": int(self.values.size),
            "mean": None if t is None else t.mean,
            "median": None if not self.values.size else self.median,
            "bounds": None if t is None else [t.lower, t.upper],
            "effective_samples": None if t is None else t.effective_samples,
            "verdict": None if t is None else t.verdict,
        }


@dataclass(frozen=True)
class TopicOutcomes:
    """What became of one topic's measurements: counts by status and the NIS by dof."""

    topic: str
    counts: dict[str, int]
    nis: tuple[NisGroup, ...] = field(default=())

    @property
    def total(self) -> int:
        return sum(self.counts.values())

    @property
    def rejected_percent(self) -> float:
        """Gate rejections among all of the topic's measurements (each counted once)."""
        total = self.total
        return 100.0 * self.counts.get("rejected", 0) / total if total else 0.0

    def to_dict(self) -> dict[str, Any]:
        return {
            "outcomes": dict(self.counts),
            "rejected_percent": self.rejected_percent,
            "nis": [group.to_dict() for group in self.nis],
        }


class OutcomeCollector:
    """An ``on_outcome`` callback that keeps (topic, stamp, status, NIS, dof) per measurement.

    Args:
        pinned: state indices that a ``two_d_mode`` filter adds to every measurement (see
            the module documentation); they are not counted as degrees of freedom.
    """

    def __init__(self, *, pinned: Iterable[int] = ()) -> None:
        self.pinned = frozenset(int(i) for i in pinned)
        self.topics: list[str] = []
        self.stamps: list[float] = []
        self.statuses: list[str] = []
        self.nis: list[float] = []
        self.dofs: list[int] = []
        #: (topic, row key) -> [sum of squared innovations, count], fused measurements only
        self._squares: dict[tuple[str, str], list[float]] = {}

    def __len__(self) -> int:
        return len(self.topics)

    def dof_of(self, measurement: AnyMeasurement) -> int:
        """Degrees of freedom of a measurement's NIS (its size without pinned variables)."""
        if isinstance(measurement, Measurement):
            if not self.pinned:
                return measurement.size
            return sum(1 for i in measurement.indices if int(i) not in self.pinned)
        if isinstance(measurement, ImuSample):  # a prediction input (its gyro: 3 rows)
            return 3
        return int(measurement.model.size)

    def __call__(self, measurement: AnyMeasurement, outcome: Outcome) -> None:
        self.topics.append(measurement.topic)
        self.stamps.append(measurement.stamp)
        self.statuses.append(outcome.status)
        self.nis.append(outcome.nis)
        self.dofs.append(self.dof_of(measurement))
        if outcome.status == "fused" and outcome.innovation is not None:
            self._add_innovation(measurement, outcome.innovation)

    def _add_innovation(self, measurement: AnyMeasurement, innovation: np.ndarray) -> None:
        if isinstance(measurement, ImuSample):
            return  # a prediction input, not a measurement of the state
        if isinstance(measurement, Measurement):
            keys = [str(int(i)) for i in measurement.indices]
            rows = [a for a, i in enumerate(measurement.indices) if int(i) not in self.pinned]
        else:
            keys = [f"{measurement.source}[{a}]" for a in range(innovation.shape[0])]
            rows = list(range(innovation.shape[0]))
        for a in rows:
            if a < innovation.shape[0]:
                entry = self._squares.setdefault((measurement.topic, keys[a]), [0.0, 0.0])
                entry[0] += float(innovation[a]) ** 2
                entry[1] += 1.0

    def prediction_error(self) -> dict[str, dict[str, float]]:
        """Per topic, per measured variable (its state index; a model's rows as
        ``source[row]``): the RMS of the fused measurements' innovations."""
        out: dict[str, dict[str, float]] = {}
        for (topic, key), (total, count) in sorted(self._squares.items()):
            out.setdefault(topic, {})[key] = math.sqrt(total / count)
        return out

    def summary(
        self, *, confidence: float = 0.95, topics: Sequence[str] | None = None
    ) -> dict[str, TopicOutcomes]:
        """Per topic (all seen, or ``topics``): counts, rejected %, NIS groups by dof."""
        out: dict[str, TopicOutcomes] = {}
        names = sorted(set(self.topics)) if topics is None else list(topics)
        topic_arr = np.array(self.topics, dtype=object)
        status_arr = np.array(self.statuses, dtype=object)
        nis_arr = np.array(self.nis, dtype=np.float64)
        dof_arr = np.array(self.dofs, dtype=np.int64)
        for name in names:
            mine = topic_arr == name
            counts = {s: int(np.sum(mine & (status_arr == s))) for s in _STATUSES}
            counts = {s: n for s, n in counts.items() if n}
            fused = mine & (status_arr == "fused") & np.isfinite(nis_arr)
            groups = []
            for dof in sorted(set(dof_arr[fused].tolist())):
                values = nis_arr[fused & (dof_arr == dof)]
                test = (
                    consistency_test(values, int(dof), confidence=confidence)
                    if dof >= 1 and values.size
                    else None
                )
                groups.append(NisGroup(int(dof), values, test))
            out[name] = TopicOutcomes(name, counts, tuple(groups))
        return out
