"""The RTS smoother: the textbook result on a linear-Gaussian case, the compiled backward step
against its reference, and the recorder's bookkeeping of replays and resets."""

from __future__ import annotations

import numpy as np
import pytest

from roboloc.core import _smoother_kernels
from roboloc.core.ekf import Ekf
from roboloc.core.layout import PLANAR, StateLayout
from roboloc.core.measurement import Measurement
from roboloc.core.process import Omnidirectional, ProcessModel
from roboloc.core.smoother import (
    Segment,
    Step,
    StepRecorder,
    StepStore,
    _step_by_least_squares,
    rts_smooth,
)
from roboloc.errors import DataError

#: No heading: the omnidirectional model is linear (constant velocity in the plane).
LINEAR = StateLayout.create(["x", "y", "vx", "vy"])


def _forward(
    rng: np.random.Generator, steps: int
) -> tuple[Ekf, StepRecorder, list[float], list[np.ndarray], np.ndarray, np.ndarray]:
    Q = np.diag([0.01, 0.02, 0.3, 0.2])
    P0 = np.diag([1.0, 1.0, 0.5, 0.7])
    ekf = Ekf(process_noise=Q, initial_covariance=P0, layout=LINEAR)
    recorder = StepRecorder()
    ekf.observer = recorder
    times = list(np.cumsum(rng.uniform(0.05, 0.4, steps)) + 10.0)
    R = np.array([[0.04, 0.01], [0.01, 0.09]])
    zs = [rng.normal(size=2) + np.array([t, 0.5 * t]) for t in times]
    for t, z in zip(times, zs, strict=True):
        ekf.process(Measurement.create("pos", "/pos", t, [0, 1], z, R))
    recorder.finish(ekf.last_measurement_time, ekf.x, ekf.P)
    return ekf, recorder, times, zs, Q, R


def test_rts_equals_the_full_information_solution_on_a_linear_gaussian_case() -> None:
    rng = np.random.default_rng(4)
    ekf, recorder, times, zs, Q, R = _forward(rng, 25)
    smoothed = rts_smooth(recorder.segments[0], Omnidirectional(LINEAR))
    assert [s.stamp for s in smoothed] == times
    # the joint posterior of all states: prior at t0 (the first reading sets x, y with R; vx, vy
    # keep their initial mean 0 and variance), motion factors, position readings
    n, K = 4, len(times)
    info = np.zeros((n * K, n * K))
    vec = np.zeros(n * K)
    H = np.zeros((2, n))
    H[0, 0] = H[1, 1] = 1.0
    prior_cov = np.diag([R[0, 0], R[1, 1], 0.5, 0.7])
    prior_cov[0, 1] = prior_cov[1, 0] = R[0, 1]
    prior_mean = np.array([zs[0][0], zs[0][1], 0.0, 0.0])
    info[:n, :n] += np.linalg.inv(prior_cov)
    vec[:n] += np.linalg.solve(prior_cov, prior_mean)
    Ri = np.linalg.inv(R)
    for k in range(1, K):
        dt = times[k] - times[k - 1]
        F = np.eye(n)
        F[0, 2] = F[1, 3] = dt
        A = np.zeros((n, n * K))  # s_k - F s_{k-1} ~ N(0, Q dt)
        A[:, n * k : n * k + n] = np.eye(n)
        A[:, n * (k - 1) : n * k] = -F
        info += A.T @ np.linalg.inv(Q * dt) @ A
        Hk = np.zeros((2, n * K))
        Hk[:, n * k : n * k + n] = H
        info += Hk.T @ Ri @ Hk
        vec += Hk.T @ Ri @ zs[k]
    cov = np.linalg.inv(info)
    mean = cov @ vec
    for k, state in enumerate(smoothed):
        block = slice(n * k, n * k + n)
        np.testing.assert_allclose(state.x, mean[block], rtol=0, atol=1e-9)
        np.testing.assert_allclose(state.P, cov[block, block], rtol=0, atol=1e-9)
    # the last smoothed state is the filter's
    np.testing.assert_array_equal(smoothed[-1].x, ekf.x)


def test_compiled_step_matches_its_reference() -> None:
    rng = np.random.default_rng(8)
    n = PLANAR.size
    A = rng.normal(size=(n, n))
    P0 = A @ A.T + np.eye(n)
    x0 = rng.normal(size=n)
    model = Omnidirectional(PLANAR)
    F = np.zeros((n, n))
    model.jacobian_into(x0, 0.1, F)
    np.testing.assert_allclose(F, model.jacobian(x0, 0.1), rtol=0, atol=1e-15)
    x1 = model.transition(x0, 0.1)
    P1 = F @ P0 @ F.T + 0.01 * np.eye(n)
    B = rng.normal(size=(n, n)) * 0.3
    xs_next, Ps_next = x1 + 0.05 * rng.normal(size=n), P1 - 0.1 * (B @ B.T) / n
    step = Step(1.0, 0.1, x0, P0, x1, P1)
    expected_x, expected_P = _step_by_least_squares(step, F, x1, xs_next, Ps_next, PLANAR.angles)
    for kernel in (_smoother_kernels.rts_step, _smoother_kernels.rts_step.py_func):
        x, P = np.empty(n), np.empty((n, n))
        assert kernel(x0, P0, x1, P1, F, xs_next, Ps_next, PLANAR.angles, x, P, np.zeros((4, n, n)))
        np.testing.assert_allclose(x, expected_x, rtol=0, atol=1e-12)
        np.testing.assert_allclose(P, expected_P, rtol=0, atol=1e-12)


def test_the_backward_pass_predicts_with_its_own_linearisation() -> None:
    # a UKF's recorded predicted mean carries the sigma points' second-order term (over a long
    # gap of readings it shortens the dead reckoning); the backward pass linearises the motion at
    # the filtered state, so its predicted mean is f(x0): a filtered end state that equals f(x0)
    # brings nothing new, whatever the recorded mean
    n = PLANAR.size
    model = Omnidirectional(PLANAR)
    x0 = np.array([1.0, 2.0, 0.4, 1.5, 0.2, 0.1])[:n]
    P0 = np.eye(n) * 0.2
    F = model.jacobian(x0, 0.5)
    P1 = F @ P0 @ F.T + 0.01 * np.eye(n)
    end = model.transition(x0, 0.5)
    recorded = end - 0.05  # as a sigma-point mean differs from f(x0)
    segment = Segment(
        steps=StepStore([Step(0.0, 0.5, x0, P0, recorded, P1)]),
        final_stamp=0.5,
        final_mean=end,
        final_covariance=P1,
    )
    out = rts_smooth(segment, model)
    np.testing.assert_allclose(out[0].x, x0, rtol=0, atol=1e-12)


def test_a_singular_predicted_covariance_takes_the_least_squares_path() -> None:
    n = LINEAR.size
    P0 = np.diag([1.0, 1.0, 0.0, 0.0])  # velocities known exactly: P1 singular
    x0 = np.array([0.0, 0.0, 1.0, 0.0])
    model = Omnidirectional(LINEAR)
    x1 = model.transition(x0, 1.0)
    P1 = model.jacobian(x0, 1.0) @ P0 @ model.jacobian(x0, 1.0).T
    x, P = np.empty(n), np.empty((n, n))
    ok = _smoother_kernels.rts_step(
        x0, P0, x1, P1, model.jacobian(x0, 1.0), x1, P1, LINEAR.angles, x, P,
        np.zeros((4, n, n)),
    )  # fmt: skip
    assert not ok
    segment = Segment(steps=StepStore([Step(0.0, 1.0, x0, P0, x1, P1)]))
    out = rts_smooth(segment, model)
    np.testing.assert_allclose(out[0].x, x0, atol=1e-12)  # nothing new from the future


def test_a_replay_forgets_the_steps_after_its_snapshot_and_a_reset_starts_a_segment() -> None:
    ekf = Ekf(process_noise=np.eye(4) * 0.1, initial_covariance=np.eye(4), layout=LINEAR)
    recorder = StepRecorder()
    ekf.observer = recorder
    R = np.eye(2) * 0.1
    for t in (1.0, 2.0, 3.0):
        ekf.process(Measurement.create("p", "/p", t, [0, 1], [t, 0.0], R))
        if t == 2.0:
            snapshot = ekf.snapshot()
    assert [s.t0 for s in recorder.segments[0].steps] == [1.0, 2.0]
    ekf.restore(snapshot)
    assert [s.t0 for s in recorder.segments[0].steps] == [1.0]
    ekf.process(Measurement.create("p", "/p", 2.5, [0, 1], [2.5, 0.0], R))
    assert [s.t0 for s in recorder.segments[0].steps] == [1.0, 2.0]
    ekf.reset()
    ekf.process(Measurement.create("p", "/p", 5.0, [0, 1], [5.0, 0.0], R))
    ekf.process(Measurement.create("p", "/p", 6.0, [0, 1], [6.0, 0.0], R))
    assert len(recorder.segments) == 2 and recorder.steps == 3


def test_without_an_observer_nothing_is_recorded() -> None:
    ekf = Ekf(process_noise=np.eye(4), initial_covariance=np.eye(4), layout=LINEAR)
    assert ekf.observer is None
    ekf.process(Measurement.create("p", "/p", 1.0, [0], [0.0], np.eye(1)))
    ekf.process(Measurement.create("p", "/p", 2.0, [0], [1.0], np.eye(1)))
    assert ekf.prediction_applied


@pytest.mark.parametrize("seed", [1, 2])
def test_smoothing_never_raises_the_variance(seed: int) -> None:
    _, recorder, _, _, _, _ = _forward(np.random.default_rng(seed), 40)
    smoothed = rts_smooth(recorder.segments[0], Omnidirectional(LINEAR))
    for state, step in zip(smoothed, recorder.segments[0].steps, strict=False):
        assert np.all(np.diag(state.P) <= np.diag(step.P0) + 1e-12)


def test_the_step_store_packs_steps_and_gives_them_back() -> None:
    rng = np.random.default_rng(9)
    n = 5
    store = StepStore()
    StepStore.CHUNK, chunk = 3, StepStore.CHUNK  # small chunks: appends and pops cross them
    try:
        steps = []
        for k in range(8):
            A, B = rng.normal(size=(n, n)), rng.normal(size=(n, n))
            step = Step(float(k), 0.1, rng.normal(size=n), A @ A.T, rng.normal(size=n), B @ B.T)
            steps.append(step)
            store.append(step.t0, step.dt, step.x0, step.P0, step.x1, step.P1)
        assert len(store) == 8 and store.nbytes == 3 * 3 * store.bytes_per_step
        for got, want in zip(store, steps, strict=True):
            assert (got.t0, got.dt) == (want.t0, want.dt)
            for a, b in ((got.x0, want.x0), (got.P0, want.P0), (got.x1, want.x1)):
                np.testing.assert_array_equal(a, b)
            np.testing.assert_array_equal(got.P1, want.P1)
        for _ in range(3):
            store.pop()
        assert len(store) == 5 and store.t0(-1) == 4.0 and store.nbytes == 2 * 3 * 8 * 42
        assert [s.t0 for s in reversed(store)] == [4.0, 3.0, 2.0, 1.0, 0.0]
        np.testing.assert_array_equal(store.column(1), np.full(5, 0.1))
        with pytest.raises(IndexError, match="step 5 of 5"):
            store[5]
    finally:
        StepStore.CHUNK = chunk
    with pytest.raises(IndexError, match="pop from an empty StepStore"):
        StepStore().pop()
    with pytest.raises(DataError, match=r"must have 5 variables \(the segment's\)\. Got 3\."):
        store.append(0.0, 1.0, np.zeros(3), np.eye(3), np.zeros(3), np.eye(3))


def test_the_recorder_keeps_the_prior_the_fused_readings_and_the_state_before_a_reset() -> None:
    ekf = Ekf(process_noise=np.eye(4) * 0.1, initial_covariance=np.eye(4), layout=LINEAR)
    recorder = StepRecorder()
    ekf.observer = recorder
    R = np.eye(2) * 0.1
    readings = [Measurement.create("p", "/p", t, [0, 1], [t, 0.0], R) for t in (1.0, 2.0, 3.0)]
    ekf.process(readings[0])  # initialises: the prior, not a factor
    segment = recorder.segments[0]
    assert segment.start_stamp == 1.0 and segment.start_mean is not None
    np.testing.assert_array_equal(segment.start_mean[:2], [1.0, 0.0])
    ekf.process(readings[1])
    snapshot = ekf.snapshot()
    ekf.process(readings[2])
    assert [(node, m.stamp) for node, m in segment.fused] == [(1, 2.0), (2, 3.0)]
    ekf.restore(snapshot)  # the reading at node 2 is forgotten with its step
    assert [(node, m.stamp) for node, m in segment.fused] == [(1, 2.0)]
    before = ekf.x.copy()
    ekf.reset()  # closes the segment with the filter's last state
    assert segment.final_stamp == 2.0 and segment.final_mean is not None
    np.testing.assert_array_equal(segment.final_mean, before)
    ekf.set_state(np.zeros(4), np.eye(4), 5.0)
    assert len(recorder.segments) == 2 and recorder.segments[1].start_stamp == 5.0
    quiet = StepRecorder(measurements=False)
    ekf.observer = quiet
    ekf.process(Measurement.create("p", "/p", 6.0, [0, 1], [6.0, 0.0], R))
    assert quiet.steps == 1 and quiet.segments[0].fused == []


class _Delegating(ProcessModel):
    """The omnidirectional model behind the generic interface: rts_smooth's per-step path."""

    def __init__(self, inner: Omnidirectional) -> None:
        super().__init__(inner.layout)
        self.inner = inner

    def transition(self, x: np.ndarray, dt: float) -> np.ndarray:
        return self.inner.transition(x, dt)

    def jacobian(self, x: np.ndarray, dt: float) -> np.ndarray:
        return self.inner.jacobian(x, dt)

    def predict(
        self, x: np.ndarray, P: np.ndarray, dt: float, Q: np.ndarray, *, dynamic: bool
    ) -> int:
        return self.inner.predict(x, P, dt, Q, dynamic=dynamic)


def test_the_compiled_pass_over_packed_steps_equals_the_per_step_pass() -> None:
    rng = np.random.default_rng(12)
    n = PLANAR.size
    model = Omnidirectional(PLANAR)
    steps = []
    x = np.array([0.0, 0.0, 3.0, 1.0, 0.1, 0.4])
    P = np.eye(n) * 0.1
    for k in range(StepStore.CHUNK + 30):  # two chunks
        dt = float(rng.uniform(0.01, 0.1))
        F = model.jacobian(x, dt)
        x1 = model.transition(x, dt)
        P1 = F @ P @ F.T + dt * np.diag([0.0, 0.0, 0.0, 0.1, 0.1, 0.2])
        if k == 100:  # a step whose predicted covariance cannot be factored
            P1 = np.zeros((n, n))
        steps.append(Step(0.1 * k, dt, x, P, x1, P1))
        A = rng.normal(size=(n, n)) * 0.01
        x, P = x1 + rng.normal(size=n) * 0.01, 0.9 * P1 + A @ A.T + 1e-3 * np.eye(n)
    segment = Segment(
        steps=StepStore(steps), final_stamp=0.1 * len(steps), final_mean=x, final_covariance=P
    )
    compiled = rts_smooth(segment, model)
    reference = rts_smooth(segment, _Delegating(model))
    assert len(compiled) == len(reference) == len(steps) + 1
    for a, b in zip(compiled, reference, strict=True):
        assert a.stamp == b.stamp
        np.testing.assert_allclose(a.x, b.x, rtol=0, atol=1e-9)
        np.testing.assert_allclose(a.P, b.P, rtol=0, atol=1e-9)
    kept = rts_smooth(segment, model, keep=lambda t: t < 1.0)
    assert [s.stamp for s in kept] == [s.stamp for s in compiled if s.stamp < 1.0]
    assert all(s.x.base is None for s in kept)  # copies: the blocks are not held
