"""The strapdown mechanisation: SO(3) helpers, the error Jacobian against finite differences on
the manifold, the compiled kernels against the numpy reference, and the IMU sample record."""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt
import pytest

from roboloc.core import _strapdown_kernels as _sk
from roboloc.core.layout import OMNI_3D, OMNI_3D_ANGULAR_ACCELERATION, BiasState, StateLayout
from roboloc.core.strapdown import (
    ImuSample,
    StrapdownIndex,
    error_jacobian,
    exp_so3,
    input_rows,
    log_so3,
    matrix_from_rpy,
    right_jacobian,
    rpy_from_error,
    rpy_from_matrix,
    transition,
)
from roboloc.errors import ConfigError, DataError

BIASES = [BiasState(f"imu0_{kind}_bias_{a}") for kind in ("gyro", "accel") for a in "xyz"]
LAYOUTS = {
    "omni_3d": OMNI_3D,
    "omni_3d_biases": OMNI_3D.with_biases(BIASES),
    "angular_acceleration_biases": OMNI_3D_ANGULAR_ACCELERATION.with_biases(BIASES),
}
#: a first-order hold: 4 ms since the sample, a rate slope (rad/s^2), a specific-force slope
HOLD = np.array([0.004, 0.3, -0.5, 0.2, 2.0, -1.0, 3.0])


def _random_rotation(rng: np.random.Generator) -> np.ndarray:
    return exp_so3(rng.normal(size=3) * 1.5)


def _state(layout: StateLayout, R: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    x = rng.normal(size=layout.size)
    o = layout.index("roll")
    x[o : o + 3] = rpy_from_matrix(R)
    return x


def _random_case(
    layout: StateLayout, seed: int
) -> tuple[StrapdownIndex, int, np.random.Generator, np.ndarray, np.ndarray, np.ndarray]:
    """The blocks, size, a generator, a rotation, a state and a covariance of ``layout``."""
    rng = np.random.default_rng(seed)
    R = _random_rotation(rng)
    x = _state(layout, R, rng)
    A = rng.normal(size=(layout.size, layout.size))
    return StrapdownIndex.of(layout, "imu0"), layout.size, rng, R, x, A @ A.T + np.eye(layout.size)


def _boxplus(x: np.ndarray, R: np.ndarray, d: np.ndarray, o: int) -> tuple[np.ndarray, np.ndarray]:
    x2 = x + d
    R2 = R @ exp_so3(d[o : o + 3])
    x2[o : o + 3] = rpy_from_matrix(R2)
    return x2, R2


def _boxminus(
    x: np.ndarray, R: np.ndarray, y: np.ndarray, S: np.ndarray, o: int
) -> npt.NDArray[np.float64]:
    d: npt.NDArray[np.float64] = np.array(x - y, dtype=np.float64)
    d[o : o + 3] = log_so3(S.T @ R)
    return d


def test_so3_helpers_round_trip() -> None:
    rng = np.random.default_rng(1)
    for _ in range(20):
        phi = rng.normal(size=3)
        phi *= min(1.0, 3.0 / float(np.linalg.norm(phi)))  # an angle below pi
        np.testing.assert_allclose(log_so3(exp_so3(phi)), phi, atol=1e-10)
        R = exp_so3(phi)
        np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
        np.testing.assert_allclose(exp_so3(log_so3(R)), R, atol=1e-12)
        np.testing.assert_allclose(matrix_from_rpy(*rpy_from_matrix(R)), R, atol=1e-12)
        # the right Jacobian: Exp(phi + d) = Exp(phi) Exp(Jr d) to second order
        d = rng.normal(size=3) * 1e-6
        np.testing.assert_allclose(
            exp_so3(phi + d), exp_so3(phi) @ exp_so3(right_jacobian(phi) @ d), atol=1e-11
        )
    # pitch +-90 degrees: the angles still give the same rotation
    for pitch in (math.pi / 2, -math.pi / 2):
        R = matrix_from_rpy(0.3, pitch, -1.1)
        np.testing.assert_allclose(matrix_from_rpy(*rpy_from_matrix(R)), R, atol=1e-12)


def test_rpy_from_error_is_the_euler_derivative() -> None:
    R = matrix_from_rpy(0.4, -0.7, 2.0)
    G = rpy_from_error(0.4, -0.7)
    for k in range(3):
        d = np.zeros(3)
        d[k] = 1e-7
        plus = rpy_from_matrix(R @ exp_so3(d))
        minus = rpy_from_matrix(R @ exp_so3(-d))
        np.testing.assert_allclose((plus - minus) / 2e-7, G[:, k], atol=1e-6)


@pytest.mark.parametrize("name", sorted(LAYOUTS))
def test_error_jacobian_matches_finite_differences(name: str) -> None:
    layout = LAYOUTS[name]
    at = StrapdownIndex.of(layout, "imu0")
    o = at.orientation
    rng = np.random.default_rng(7)
    for dt, hold in ((0.01, None), (0.3, None), (0.05, HOLD)):
        R = _random_rotation(rng)
        x = _state(layout, R, rng)
        F = error_jacobian(x, R, dt, at, 9.81, hold=hold)
        x1, R1 = transition(x, R, dt, at, 9.81, hold=hold)
        eps = 1e-6
        numeric = np.zeros_like(F)
        for k in range(layout.size):
            d = np.zeros(layout.size)
            d[k] = eps
            xp, Rp = _boxplus(x, R, d, o)
            xm, Rm = _boxplus(x, R, -d, o)
            yp, Sp = transition(xp, Rp, dt, at, 9.81, hold=hold)
            ym, Sm = transition(xm, Rm, dt, at, 9.81, hold=hold)
            numeric[:, k] = (_boxminus(yp, Sp, x1, R1, o) - _boxminus(ym, Sm, x1, R1, o)) / (
                2 * eps
            )
        np.testing.assert_allclose(F, numeric, atol=2e-6)


@pytest.mark.parametrize("held", [False, True])
@pytest.mark.parametrize("name", sorted(LAYOUTS))
def test_predict_kernel_matches_reference(name: str, held: bool) -> None:
    layout = LAYOUTS[name]
    at, n, rng, R, x, P = _random_case(layout, 3)
    q = rng.uniform(0.0, 0.1, size=n)
    dt = 0.05
    hold = HOLD if held else np.zeros(7)
    F = error_jacobian(x, R, dt, at, 9.81, hold=hold)
    x_ref, R_ref = transition(x, R, dt, at, 9.81, hold=hold)
    P_ref = F @ P @ F.T + dt * np.diag(q)
    rows = np.concatenate([at.block(s) for s in (at.position, at.orientation, at.velocity,
                                                 at.rate)])  # fmt: skip
    blocks = [at.position, at.orientation, at.velocity, at.rate, at.acceleration]
    if at.angular_acceleration >= 0:
        blocks.append(at.angular_acceleration)
    cols = np.concatenate([at.block(s) for s in blocks])
    ws = np.zeros((3, max(n, 24), max(n, 24)))
    plan = _sk.predict_plan(at.packed, rows, cols)
    for kernel in (_sk.predict, _sk.predict.py_func):
        x2, P2, R2 = x.copy(), P.copy(), R.copy()
        kernel(x2, P2, R2, dt, 9.81, plan, q, hold, ws)
        np.testing.assert_allclose(x2, x_ref, atol=1e-12)
        np.testing.assert_allclose(R2, R_ref, atol=1e-12)
        np.testing.assert_allclose(P2, P_ref, rtol=1e-10, atol=1e-10)


@pytest.mark.parametrize("rate", [True, False])
def test_take_input_kernel_matches_reference(rate: bool) -> None:
    layout = LAYOUTS["omni_3d_biases"]
    at, n, rng, R, x, P = _random_case(layout, 5)
    Rbi = matrix_from_rpy(0.1, -0.2, math.pi / 2)
    sample = ImuSample(
        source="imu0_input", topic="/imu", stamp=1.0, gyro=rng.normal(size=3),
        accel=rng.normal(size=3) + np.array([0.0, 0.0, 9.8]),
        gyro_variance=np.array([1e-4, 2e-4, 3e-4]),
        accel_variance=np.array([1e-2, 2e-2, 3e-2]), base_from_imu=Rbi,
    )  # fmt: skip
    w, a, H_w, H_a = input_rows(x, R, sample, at, 9.81)
    T = np.eye(n)
    W = at.block(at.rate)
    Acc = at.block(at.acceleration)
    replaced = np.concatenate((W, Acc)) if rate else Acc
    T[Acc] = H_a
    if rate:
        T[W] = H_w
    P_ref = T @ P @ T.T
    P_ref[np.ix_(Acc, Acc)] += Rbi @ np.diag(sample.accel_variance) @ Rbi.T
    if rate:
        P_ref[np.ix_(W, W)] += Rbi @ np.diag(sample.gyro_variance) @ Rbi.T
    x_ref = x.copy()
    x_ref[Acc] = a
    if rate:
        x_ref[W] = w
    for kernel in (_sk.take_input, _sk.take_input.py_func):
        x2, P2 = x.copy(), P.copy()
        hold = np.zeros(13)
        hold[7:13] = np.concatenate((sample.gyro - 0.02, sample.accel + 0.5))  # 10 ms ago
        kernel(x2, P2, R, sample.packed, at.packed, 9.81, rate, np.zeros((12, n)), hold, 0.01)
        np.testing.assert_allclose(x2, x_ref, atol=1e-12)
        np.testing.assert_allclose(P2, P_ref, rtol=1e-10, atol=1e-10)
        # the slopes since the last sample, in the base axes; the sample is the last now
        rate_slope = Rbi @ np.full(3, 2.0) if rate else np.zeros(3)
        np.testing.assert_allclose(hold[1:4], rate_slope, atol=1e-12)
        np.testing.assert_allclose(hold[4:7], Rbi @ np.full(3, -50.0), atol=1e-12)
        np.testing.assert_array_equal(hold[7:13], np.concatenate((sample.gyro, sample.accel)))
        untouched = np.setdiff1d(np.arange(n), replaced)
        np.testing.assert_array_equal(P2[np.ix_(untouched, untouched)],
                                      P[np.ix_(untouched, untouched)])  # fmt: skip


def test_inject_moves_the_error_into_the_rotation() -> None:
    layout = LAYOUTS["omni_3d"]
    o = layout.index("roll")
    rng = np.random.default_rng(9)
    R = _random_rotation(rng)
    x = _state(layout, R, rng)
    before = x[o : o + 3].copy()
    d = np.array([0.01, -0.02, 0.005])
    x[o : o + 3] += d
    P = np.eye(layout.size)
    R2 = R.copy()
    _sk.inject(x, P, R2, o, before, np.zeros((3, layout.size)))
    np.testing.assert_allclose(R2, R @ exp_so3(d), atol=1e-12)
    np.testing.assert_allclose(x[o : o + 3], rpy_from_matrix(R2), atol=1e-12)
    G = np.eye(3) - 0.5 * np.array([[0, -d[2], d[1]], [d[2], 0, -d[0]], [-d[1], d[0], 0]])
    np.testing.assert_allclose(P[o : o + 3, o : o + 3], G @ G.T, atol=1e-12)


def test_strapdown_index_needs_the_3d_motion_and_whole_bias_blocks() -> None:
    with pytest.raises(ConfigError, match="needs the 3D pose"):
        StrapdownIndex.of(StateLayout.create(("x", "y", "yaw", "vx", "vy", "vyaw")), "imu0")
    partial = OMNI_3D.with_biases([BiasState("imu0_gyro_bias_x"), BiasState("imu0_gyro_bias_y")])
    with pytest.raises(ConfigError, match="must all be in the state"):
        StrapdownIndex.of(partial, "imu0")
    alpha = StateLayout.create((*OMNI_3D.motion, "ayaw"))
    with pytest.raises(ConfigError, match="aroll apitch ayaw or none"):
        StrapdownIndex.of(alpha, "imu0")
    at = StrapdownIndex.of(LAYOUTS["omni_3d_biases"], "imu0")
    assert (at.gyro_bias, at.accel_bias) == (15, 18)
    assert StrapdownIndex.of(LAYOUTS["omni_3d_biases"], "imu1").gyro_bias == -1


def test_imu_sample_checks_its_values() -> None:
    good = {
        "source": "imu0_input", "topic": "/imu", "stamp": 1.0, "gyro": np.zeros(3),
        "accel": np.zeros(3), "gyro_variance": np.ones(3), "accel_variance": np.ones(3),
    }  # fmt: skip
    with pytest.raises(DataError, match="the gyro must be 3 finite numbers"):
        ImuSample(**{**good, "gyro": np.array([0.0, math.nan, 0.0])})  # type: ignore[arg-type]
    with pytest.raises(DataError, match="variances must be positive"):
        ImuSample(**{**good, "accel_variance": np.zeros(3)})  # type: ignore[arg-type]
    with pytest.raises(DataError, match="must be a rotation matrix"):
        ImuSample(**good, base_from_imu=np.ones((3, 3)))  # type: ignore[arg-type]
