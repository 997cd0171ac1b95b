"""NIS per sensor and the rejected percentage from the runner's per-measurement outcomes."""

from __future__ import annotations

import numpy as np
import pytest

from roboloc.core.measurement import Measurement, Outcome
from roboloc.core.models import ModelMeasurement, RangeBearingToLandmark
from roboloc.errors import DataError
from roboloc.eval.nis import OutcomeCollector
from roboloc.sensing.sensors import TWO_D_VARIABLES


def _measurement(topic: str, indices: list[int], stamp: float = 1.0) -> Measurement:
    m = len(indices)
    return Measurement.create("s", topic, stamp, indices, np.zeros(m), np.eye(m))


def test_degrees_of_freedom_leave_out_the_two_d_mode_variables() -> None:
    gps_2d = _measurement("/gps", sorted([0, 1, *TWO_D_VARIABLES]))
    assert gps_2d.size == 2 + len(TWO_D_VARIABLES)
    assert OutcomeCollector(pinned=TWO_D_VARIABLES).dof_of(gps_2d) == 2
    assert OutcomeCollector().dof_of(gps_2d) == gps_2d.size
    landmark = ModelMeasurement(
        "lm", "/landmarks", 1.0, RangeBearingToLandmark(np.zeros(3)), np.ones(2), np.eye(2)
    )
    assert OutcomeCollector(pinned=TWO_D_VARIABLES).dof_of(landmark) == 2


def test_chi_square_nis_is_consistent_and_scaled_nis_is_not() -> None:
    rng = np.random.default_rng(3)
    honest, bold, shy = OutcomeCollector(), OutcomeCollector(), OutcomeCollector()
    m = _measurement("/odom", [6, 7, 11])
    for value in rng.chisquare(3, 2000):
        honest(m, Outcome("fused", float(value)))
        bold(m, Outcome("fused", 2.0 * float(value)))
        shy(m, Outcome("fused", 0.5 * float(value)))
    (group,) = honest.summary()["/odom"].nis
    assert group.dof == 3 and group.test is not None
    assert group.test.verdict == "consistent", group.test
    assert bold.summary()["/odom"].nis[0].test.verdict == "overconfident"  # type: ignore[union-attr]
    assert shy.summary()["/odom"].nis[0].test.verdict == "underconfident"  # type: ignore[union-attr]


def test_counts_rejected_percent_and_groups_by_dof() -> None:
    c = OutcomeCollector()
    pose, twist = _measurement("/a", [0, 1]), _measurement("/a", [6])
    c(pose, Outcome("initialized"))
    for _ in range(6):
        c(pose, Outcome("fused", 1.0))
    c(twist, Outcome("fused", 2.0))
    c(pose, Outcome("rejected", 99.0))
    c(pose, Outcome("lagged"))
    c(_measurement("/b", [0]), Outcome("failed"))
    summary = c.summary()
    a = summary["/a"]
    assert a.counts == {"fused": 7, "initialized": 1, "rejected": 1, "lagged": 1}
    assert a.total == 10 and a.rejected_percent == pytest.approx(10.0)
    # the rejected reading's NIS is not in the mean; the groups are by dof
    assert [(g.dof, g.values.size) for g in a.nis] == [(1, 1), (2, 6)]
    assert a.nis[1].to_dict()["mean"] == pytest.approx(1.0)
    assert summary["/b"].rejected_percent == 0.0 and summary["/b"].nis == ()
    assert len(c) == 11
    assert c.summary(topics=["/missing"])["/missing"].total == 0


def test_non_finite_nis_of_a_fused_measurement_is_left_out() -> None:
    c = OutcomeCollector()
    m = _measurement("/a", [0])
    c(m, Outcome("fused", float("nan")))
    assert c.summary()["/a"].nis == ()
    c(m, Outcome("fused", float("inf")))
    assert c.summary()["/a"].nis == ()


def test_consistency_test_rejects_bad_series() -> None:
    from roboloc.eval import consistency_test

    with pytest.raises(DataError, match="finite"):
        consistency_test([1.0, float("nan")], 1)
