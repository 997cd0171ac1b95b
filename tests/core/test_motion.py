"""The motion model: analytic Jacobian, compiled kernel against the numpy reference."""

from __future__ import annotations

import numpy as np
import pytest

from roboloc.core import _kernels
from roboloc.core.ekf import ekf_predict
from roboloc.core.motion import dynamic_process_noise, transition, transition_jacobian
from roboloc.core.state import STATE_SIZE, StateIndex


def _random_state(rng: np.random.Generator) -> np.ndarray:
    x = rng.normal(size=STATE_SIZE)
    x[3:6] = rng.uniform([-np.pi, -1.2, -np.pi], [np.pi, 1.2, np.pi])
    return x


@pytest.mark.parametrize("seed", range(10))
def test_jacobian_matches_finite_differences(seed: int) -> None:
    rng = np.random.default_rng(seed)
    x = _random_state(rng)
    dt = float(rng.uniform(0.001, 0.2))
    J = transition_jacobian(x, dt)
    eps = 1e-6
    numeric = np.zeros((STATE_SIZE, STATE_SIZE))
    for i in range(STATE_SIZE):
        e = np.zeros(STATE_SIZE)
        e[i] = eps
        numeric[:, i] = (transition(x + e, dt) - transition(x - e, dt)) / (2 * eps)
    np.testing.assert_allclose(J, numeric, atol=1e-7)


@pytest.mark.parametrize("seed", range(5))
def test_kernel_matches_reference(seed: int) -> None:
    rng = np.random.default_rng(100 + seed)
    x = _random_state(rng)
    A = rng.normal(size=(STATE_SIZE, STATE_SIZE)) * 0.25  # angle variances below the cap
    P = A @ A.T + np.eye(STATE_SIZE)
    Q = np.diag(rng.uniform(0.001, 0.1, STATE_SIZE))
    dt = 0.04
    x2, P2 = ekf_predict(x, P, dt, Q)
    J = transition_jacobian(x, dt)
    np.testing.assert_allclose(x2, transition(x, dt), rtol=0, atol=1e-12)
    np.testing.assert_allclose(P2, J @ P @ J.T + dt * Q, rtol=1e-12, atol=1e-12)


def test_prediction_caps_angle_variances_by_a_congruence() -> None:
    rng = np.random.default_rng(9)
    x = _random_state(rng)
    A = rng.normal(size=(STATE_SIZE, STATE_SIZE))
    P = A @ A.T + np.eye(STATE_SIZE) * 20.0  # roll, pitch, yaw variances far above pi^2
    Q = np.eye(STATE_SIZE) * 0.01
    x2, P2 = ekf_predict(x, P, 0.04, Q)
    J = transition_jacobian(x, 0.04)
    uncapped = J @ P @ J.T + 0.04 * Q
    np.testing.assert_allclose(x2, transition(x, 0.04), rtol=0, atol=1e-12)
    d = np.ones(STATE_SIZE)
    for a in (3, 4, 5):
        assert uncapped[a, a] > _kernels.ANGLE_VARIANCE_CAP
        d[a] = np.sqrt(_kernels.ANGLE_VARIANCE_CAP / uncapped[a, a])
    # P' = D P D: the angles' variances at the cap, correlations kept, still positive definite
    np.testing.assert_allclose(P2, d[:, None] * uncapped * d[None, :], rtol=1e-12, atol=1e-12)
    assert np.linalg.eigvalsh(P2).min() > 0.0


def test_compiled_and_python_kernels_agree() -> None:
    rng = np.random.default_rng(7)
    x = _random_state(rng)
    P = np.eye(STATE_SIZE) * 0.3
    Q = np.eye(STATE_SIZE) * 0.01
    outs = []
    for kernel in (_kernels.predict_inplace, _kernels.predict_inplace.py_func):
        xi, Pi = x.copy(), P.copy()
        kernel(xi, Pi, 0.1, Q, True, np.zeros((15, 15)), np.zeros((15, 15)))
        outs.append((xi, Pi))
    np.testing.assert_allclose(outs[0][0], outs[1][0], rtol=0, atol=1e-12)
    np.testing.assert_allclose(outs[0][1], outs[1][1], rtol=0, atol=1e-12)


def test_dynamic_process_noise_scales_pose_block_by_twist_norm() -> None:
    x = np.zeros(STATE_SIZE)
    x[StateIndex.VX] = 3.0
    x[StateIndex.VYAW] = 4.0
    Q = np.eye(STATE_SIZE)
    scaled = dynamic_process_noise(Q, x)
    np.testing.assert_allclose(np.diag(scaled)[:6], 25.0)
    np.testing.assert_allclose(np.diag(scaled)[6:], 1.0)
    _x2, P2 = ekf_predict(x, np.zeros((15, 15)), 0.1, Q, dynamic_process_noise=True)
    J = transition_jacobian(x, 0.1)
    np.testing.assert_allclose(P2, 0.1 * scaled + J @ np.zeros((15, 15)) @ J.T, atol=1e-12)


def test_constant_velocity_straight_line() -> None:
    x = np.zeros(STATE_SIZE)
    x[StateIndex.YAW] = np.pi / 2
    x[StateIndex.VX] = 2.0
    for _ in range(10):
        x = transition(x, 0.1)
    np.testing.assert_allclose(x[:3], [0.0, 2.0, 0.0], atol=1e-12)


def test_angles_wrap() -> None:
    x = np.zeros(STATE_SIZE)
    x[StateIndex.YAW] = np.pi - 0.01
    x[StateIndex.VYAW] = 1.0
    x2, _ = ekf_predict(x, np.eye(15), 0.1, np.eye(15))
    assert -np.pi <= x2[StateIndex.YAW] < -np.pi + 0.1
