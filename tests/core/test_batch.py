"""The full-log optimisation: equal to RTS on a linear-Gaussian case, below RTS's cost on a
nonlinear one, its compiled block solver against dense numpy, and its bad input."""

from __future__ import annotations

import math

import numpy as np
import pytest

from roboloc.core import _batch_kernels
from roboloc.core.batch import BatchProblem, batch_smooth
from roboloc.core.ekf import Ekf
from roboloc.core.layout import PLANAR, BiasState, StateLayout
from roboloc.core.measurement import Measurement
from roboloc.core.models import ModelMeasurement, RangeToBeacon
from roboloc.core.process import Omnidirectional
from roboloc.core.smoother import Segment, SmoothedState, StepRecorder, rts_smooth
from roboloc.errors import DataError

LINEAR = StateLayout.create(["x", "y", "vx", "vy"])


def _linear_forward(seed: int) -> tuple[StepRecorder, np.ndarray]:
    rng = np.random.default_rng(seed)
    Q = np.diag([0.01, 0.02, 0.3, 0.2])
    ekf = Ekf(process_noise=Q, initial_covariance=np.diag([1.0, 1.0, 0.5, 0.7]), layout=LINEAR)
    recorder = StepRecorder()
    ekf.observer = recorder
    R = np.array([[0.04, 0.01], [0.01, 0.09]])
    for t in np.cumsum(rng.uniform(0.05, 0.4, 30)) + 10.0:
        z = rng.normal(size=2) + np.array([t, 0.5 * t])
        ekf.process(Measurement.create("pos", "/pos", float(t), [0, 1], z, R))
        if rng.uniform() < 0.3:  # a second reading at the same stamp: fused at the same node
            ekf.process(Measurement.create("vel", "/vel", float(t), [2], [1.0], [[0.5]]))
    recorder.finish(ekf.last_measurement_time, ekf.x, ekf.P)
    return recorder, Q


@pytest.mark.parametrize("seed", [4, 5])
def test_batch_equals_rts_on_a_linear_gaussian_case(seed: int) -> None:
    recorder, Q = _linear_forward(seed)
    segment = recorder.segments[0]
    model = Omnidirectional(LINEAR)
    rts = rts_smooth(segment, model)
    # start away from the answer: one Gauss-Newton step must land on it
    start = [SmoothedState(s.stamp, s.x + 0.5, s.P) for s in rts]
    result = batch_smooth(segment, model, model.noise_density(Q, np.zeros(0)), start)
    assert [s.stamp for s in result.states] == [s.stamp for s in rts]
    for a, b in zip(result.states, rts, strict=True):
        np.testing.assert_allclose(a.x, b.x, rtol=0, atol=1e-6)
        np.testing.assert_allclose(a.P, b.P, rtol=0, atol=1e-6)
    assert result.final_cost < result.initial_cost


def _beacon_forward(seed: int) -> tuple[StepRecorder, Ekf, np.ndarray]:
    """A planar robot driving a circle, with odometry (vx, vyaw) and ranges to four beacons,
    started far off: the EKF's linearisations are poor at first."""
    rng = np.random.default_rng(seed)
    Q = np.diag([1e-4, 1e-4, 1e-4, 0.05, 0.05, 0.05])
    ekf = Ekf(process_noise=Q, initial_covariance=np.diag([4.0, 4.0, 1.0, 1, 1, 1]), layout=PLANAR)
    recorder = StepRecorder()
    ekf.observer = recorder
    ekf.set_state(np.array([1.5, -1.0, 0.6, 0.0, 0.0, 0.0]), np.diag([4.0, 4.0, 1.0, 1, 1, 1]), 0.0)
    beacons = [np.array(b) for b in ([5.0, 5.0, 0.0], [-5, 5, 0], [-5, -5, 0], [5, -5, 0])]
    for k in range(1, 200):
        t = 0.1 * k
        angle = 0.2 * t
        truth = np.array([3.0 * math.cos(angle), 3.0 * math.sin(angle), 0.0])
        odom = np.array([0.6, 0.0, 0.2]) + rng.normal(scale=[0.05, 0.01, 0.02])
        R = np.diag([0.05, 0.01, 0.02]) ** 2
        ekf.process(Measurement.create("odom", "/odom", t, [3, 4, 5], odom, R))
        if k % 5 == 0:
            beacon = beacons[(k // 5) % 4]
            z = np.array([np.linalg.norm(truth - beacon) + rng.normal(scale=0.1)])
            model = RangeToBeacon(beacon, planar=True, layout=PLANAR)
            reading = ModelMeasurement("range", "/range", t, model, z, np.array([[0.01]]))
            ekf.process(reading)
    return recorder, ekf, Q


def test_batch_lowers_the_cost_below_rts_on_a_nonlinear_case() -> None:
    recorder, ekf, Q = _beacon_forward(2)
    segment = recorder.segments[0]
    assert segment.start_mean is not None and any(
        isinstance(m, ModelMeasurement) for _, m in segment.fused
    )
    model = ekf.model
    density = model.noise_density(Q, np.zeros(0))
    rts = rts_smooth(segment, model)
    problem = BatchProblem(segment, model, density)
    result = problem.solve(np.array([s.x for s in rts]))
    rts_cost = problem.cost(np.array([s.x for s in rts]))
    assert result.initial_cost == pytest.approx(rts_cost, rel=1e-12)
    assert result.final_cost < rts_cost - 1.0
    assert problem.cost(np.array([s.x for s in result.states])) == pytest.approx(
        result.final_cost, rel=1e-9
    )  # the angles wrapped on output change nothing
    # the marginal covariances are symmetric and positive definite
    for state in result.states[::20]:
        np.testing.assert_array_equal(state.P, state.P.T)
        assert np.all(np.linalg.eigvalsh(state.P) > 0.0)


class _NoDescent(BatchProblem):
    """A problem whose line search finds no lower cost: every trial point costs more."""

    def cost(self, X: np.ndarray) -> float:
        return math.inf


def test_a_failed_line_search_returns_the_start_with_its_marginals() -> None:
    # the Gauss-Newton step factors the normal equations in place; when no step lowers the
    # cost the solver must not take the marginals from that factor
    recorder, ekf, Q = _beacon_forward(2)
    segment = recorder.segments[0]
    density = ekf.model.noise_density(Q, np.zeros(0))
    start = np.array([s.x for s in rts_smooth(segment, ekf.model)])
    result = _NoDescent(segment, ekf.model, density).solve(start)
    assert result.iterations == 1
    assert result.final_cost == result.initial_cost
    np.testing.assert_array_equal(result.states[5].x, start[5])
    reference = BatchProblem(segment, ekf.model, density)
    _, D, B, g = reference._normal_equations(start)
    assert _batch_kernels.block_solve(D, B, g, np.zeros_like(start))
    marginals = np.empty((reference.N, reference.n, reference.n))
    _batch_kernels.block_marginals(D, B, marginals)
    for k in (0, 5, reference.N - 1):
        np.testing.assert_allclose(result.states[k].P, marginals[k], rtol=1e-12, atol=0.0)


def test_a_huber_loss_bounds_an_outlier_s_pull() -> None:
    recorder, ekf, Q = _beacon_forward(3)
    segment = recorder.segments[0]
    node, reading = next((k, m) for k, m in segment.fused if isinstance(m, ModelMeasurement))
    outlier = ModelMeasurement(
        "range", "/range", reading.stamp, reading.model, reading.z + 5.0, reading.R
    )
    model = ekf.model
    density = model.noise_density(Q, np.zeros(0))
    moved = {}
    for robust in (math.inf, 1.0):
        bad = ModelMeasurement(
            outlier.source, outlier.topic, outlier.stamp, outlier.model, outlier.z, outlier.R,
            robust_threshold=robust,
        )  # fmt: skip
        changed = Segment(
            steps=segment.steps,
            start_stamp=segment.start_stamp,
            start_mean=segment.start_mean,
            start_covariance=segment.start_covariance,
            fused=[(k, bad if m is reading else m) for k, m in segment.fused],
        )
        clean = BatchProblem(segment, model, density)
        rts = np.array([s.x for s in rts_smooth(segment, model)])
        reference = clean.solve(rts).states[node].x
        solved = BatchProblem(changed, model, density).solve(rts).states[node].x
        moved[robust] = float(np.hypot(*(solved[:2] - reference[:2])))
    assert moved[1.0] < 0.5 * moved[math.inf]


def test_block_solver_and_marginals_match_dense_numpy() -> None:
    rng = np.random.default_rng(6)
    N, n = 5, 3
    A = rng.normal(size=(N * n + 4, N * n))
    dense = A.T @ A
    for i in range(N):  # keep only the block tridiagonal part, made dominant
        for j in range(N):
            if abs(i - j) > 1:
                dense[i * n : i * n + n, j * n : j * n + n] = 0.0
    dense += np.eye(N * n) * 20.0
    D = np.array([dense[k * n : k * n + n, k * n : k * n + n] for k in range(N)])
    B = np.array([dense[k * n + n : k * n + 2 * n, k * n : k * n + n] for k in range(N - 1)])
    g = rng.normal(size=(N, n))
    step = np.zeros((N, n))
    assert _batch_kernels.block_solve(D, B, g, step)
    np.testing.assert_allclose(step.ravel(), -np.linalg.solve(dense, g.ravel()), atol=1e-12)
    marginals = np.zeros((N, n, n))
    _batch_kernels.block_marginals(D, B, marginals)
    inverse = np.linalg.inv(dense)
    for k in range(N):
        np.testing.assert_allclose(
            marginals[k], inverse[k * n : k * n + n, k * n : k * n + n], atol=1e-12
        )


def test_a_direct_reading_with_a_bias_state_is_read_as_the_filter_reads_it() -> None:
    layout = LINEAR.with_biases([BiasState("b", initial=0.0, variance=1.0, noise=0.0)])
    model = Omnidirectional(layout)
    reading = Measurement("p", "/p", 1.0, Measurement.create("p", "/p", 1.0, [0], [2.0],
                          [[0.25]]).packed, biases=((0, 4, 1.0),))  # fmt: skip
    segment = Segment(
        start_stamp=1.0,
        start_mean=np.zeros(5),
        start_covariance=np.eye(5) * 1e6,
        fused=[(0, reading)],
    )
    problem = BatchProblem(segment, model, np.eye(5))
    x = np.array([[1.5, 0.0, 0.0, 0.0, 0.25]])
    expected = 0.5 * (1.5 + 0.25 - 2.0) ** 2 / 0.25 + 0.5 * float(x[0] @ x[0]) / 1e6
    assert problem.cost(x) == pytest.approx(expected, rel=1e-12)


def test_bad_input_is_refused() -> None:
    model = Omnidirectional(LINEAR)
    with pytest.raises(DataError, match="without steps or a start state"):
        BatchProblem(Segment(), model, np.eye(4))
    recorder, _ = _linear_forward(4)
    segment = recorder.segments[0]
    with pytest.raises(DataError, match=r"has \d+ nodes; the initial trajectory has 2 states"):
        batch_smooth(segment, model, np.eye(4), rts_smooth(segment, model)[:2])
    problem = BatchProblem(segment, model, np.eye(4))
    with pytest.raises(DataError, match=r"initial states must be of shape"):
        problem.solve(np.zeros((3, 4)))
