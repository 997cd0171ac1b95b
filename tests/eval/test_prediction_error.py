"""The innovation an outcome records (the one-step prediction error) and what the collector and
``roboloc tune``'s objective make of it."""

from __future__ import annotations

import math

import numpy as np
import pytest

from roboloc.core.ekf import Ekf
from roboloc.core.measurement import Measurement, Outcome
from roboloc.core.models import Heading, ModelMeasurement
from roboloc.core.state import wrap_angle
from roboloc.core.ukf import Ukf
from roboloc.eval.nis import OutcomeCollector

N = 15


def _filters(x: np.ndarray) -> list[Ekf | Ukf]:
    out: list[Ekf | Ukf] = []
    for kind in (Ekf, Ukf):
        f = kind(process_noise=np.eye(N) * 0.01, initial_covariance=np.eye(N) * 0.1,
                 initial_state=x)  # fmt: skip
        f.initialized = True
        out.append(f)
    return out


@pytest.mark.parametrize("index", [0, 1])
def test_a_direct_update_records_z_minus_the_predicted_state(index: int) -> None:
    rng = np.random.default_rng(11)
    x = rng.normal(size=N) * 0.3
    x[5] = 3.0
    f = _filters(x)[index]
    z = np.array([1.5, -0.5, -3.0])  # yaw across the seam: the innovation is wrapped
    m = Measurement.create("p", "/p", 1.0, [0, 1, 5], z, np.eye(3) * 0.5)
    outcome = f.correct(m)
    assert outcome.status == "fused" and outcome.innovation is not None
    expected = [1.5 - x[0], -0.5 - x[1], wrap_angle(-3.0 - 3.0)]
    np.testing.assert_allclose(outcome.innovation, expected, rtol=0, atol=1e-12)
    assert outcome.nis > 0.0
    # a rejected measurement records it too; the state is untouched
    before = f.x.copy()
    far = Measurement.create("p", "/p", 1.0, [0], [f.x[0] + 100.0], np.eye(1) * 0.01, 3.0)
    rejected = f.correct(far)
    assert rejected.status == "rejected" and rejected.innovation is not None
    assert rejected.innovation[0] == pytest.approx(100.0)
    np.testing.assert_array_equal(f.x, before)


def test_a_model_update_records_its_residual() -> None:
    x = np.zeros(N)
    x[5] = 0.2
    for f in _filters(x):
        m = ModelMeasurement("h", "/h", 1.0, Heading(), np.array([0.5]), np.eye(1) * 0.1)
        outcome = f.correct(m)
        assert outcome.innovation is not None
        assert outcome.innovation[0] == pytest.approx(0.3, abs=0.01)


def test_outcomes_compare_without_their_innovation() -> None:
    assert Outcome("fused", 1.0, np.array([1.0])) == Outcome("fused", 1.0, np.array([2.0]))


def test_the_collector_gives_the_rms_per_topic_and_variable_without_pinned_rows() -> None:
    collector = OutcomeCollector(pinned=[2])
    m = Measurement.create("o", "/o", 1.0, [0, 2, 6], [0.0, 0.0, 0.0], np.eye(3))
    collector(m, Outcome("fused", 1.0, np.array([3.0, 9.0, 0.1])))
    collector(m, Outcome("fused", 1.0, np.array([4.0, 9.0, 0.1])))
    collector(m, Outcome("rejected", 50.0, np.array([100.0, 0.0, 100.0])))  # not counted
    collector(m, Outcome("fused", 1.0))  # no innovation recorded: not counted
    error = collector.prediction_error()
    assert set(error) == {"/o"}
    assert error["/o"] == pytest.approx({"0": math.sqrt(12.5), "6": 0.1})


def test_the_tune_objective_term_is_the_mean_log_rms() -> None:
    from roboloc.fleet.tune import prediction_term

    assert prediction_term({"/a": {"0": math.e, "1": 1.0}, "/b": {"6": math.e**3}}) == (
        pytest.approx(4.0 / 3.0)
    )
    assert prediction_term({}) == 0.0
    # halving every error lowers it by ln 2, whatever the units
    base = {"/a": {"0": 0.4, "6": 0.02}}
    half = {"/a": {"0": 0.2, "6": 0.01}}
    assert prediction_term(base) - prediction_term(half) == pytest.approx(math.log(2.0))
