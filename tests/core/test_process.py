"""Process models over layouts: Jacobians, compiled kernels against the numpy reference, the
angular-acceleration kinematics, and the peer's kernel against the layout kernel."""

from __future__ import annotations

import math

import numpy as np
import pytest

from roboloc.core import _kernels, _motion_kernels
from roboloc.core import _ukf_kernels as _uk
from roboloc.core.ekf import Ekf, ekf_predict
from roboloc.core.layout import (
    OMNI_3D,
    OMNI_3D_ANGULAR_ACCELERATION,
    PLANAR,
    PLANAR_ACCELERATION,
    BiasState,
    StateLayout,
)
from roboloc.core.measurement import Measurement
from roboloc.core.motion import dynamic_process_noise
from roboloc.core.process import Omnidirectional
from roboloc.core.ukf import Ukf, ukf_predict

LAYOUTS = {
    "omni_3d": OMNI_3D,
    "angular_acceleration": OMNI_3D_ANGULAR_ACCELERATION,
    "planar": PLANAR,
    "planar_acceleration": PLANAR_ACCELERATION,
    "constant_velocity_3d": StateLayout.create(OMNI_3D.motion[:12]),
    "planar_with_biases": PLANAR.with_biases([BiasState("b0"), BiasState("b1")]),
}


def _state(layout: StateLayout, rng: np.random.Generator) -> np.ndarray:
    x = rng.normal(size=layout.size)
    for i in layout.angles:
        x[i] = rng.uniform(-1.2, 1.2)  # pitch stays away from +-pi/2
    return x


@pytest.mark.parametrize("name", sorted(LAYOUTS))
@pytest.mark.parametrize("seed", range(4))
def test_jacobian_matches_finite_differences(name: str, seed: int) -> None:
    layout = LAYOUTS[name]
    model = Omnidirectional(layout)
    rng = np.random.default_rng(seed)
    x = _state(layout, rng)
    dt = float(rng.uniform(0.005, 0.3))
    J = model.jacobian(x, dt)
    eps = 1e-6
    numeric = np.zeros_like(J)
    for i in range(layout.size):
        e = np.zeros(layout.size)
        e[i] = eps
        numeric[:, i] = (model.transition(x + e, dt) - model.transition(x - e, dt)) / (2 * eps)
    np.testing.assert_allclose(J, numeric, atol=2e-7)


@pytest.mark.parametrize("name", sorted(LAYOUTS))
@pytest.mark.parametrize("dynamic", [False, True])
def test_compiled_prediction_matches_the_reference(name: str, dynamic: bool) -> None:
    layout = LAYOUTS[name]
    model = Omnidirectional(layout)
    rng = np.random.default_rng(7)
    x = _state(layout, rng)
    A = rng.normal(size=(layout.size, layout.size)) * 0.2
    P = A @ A.T + 0.1 * np.eye(layout.size)
    Q = np.diag(rng.uniform(0.001, 0.1, layout.motion_size))
    bias_noise = rng.uniform(0.0, 0.01, len(layout.biases))
    density = model.noise_density(Q, bias_noise)
    dt = 0.05
    expected_P = model.jacobian(x, dt) @ P @ model.jacobian(x, dt).T
    expected_P += model.discrete_noise(density, x, dt, dynamic=dynamic)
    for kernel in (
        _motion_kernels.predict_layout_inplace,
        _motion_kernels.predict_layout_inplace.py_func,
    ):
        x2, P2 = x.copy(), P.copy()
        ws = np.zeros((5, max(layout.size, 18), max(layout.size, 18)))
        kernel(x2, P2, dt, density, dynamic, model.at, model.pattern, model.angles, model.spans, ws)
        np.testing.assert_allclose(x2, model.transition(x, dt), rtol=0, atol=1e-12)
        np.testing.assert_allclose(P2, expected_P, rtol=1e-11, atol=1e-12)


def test_the_layout_kernel_gives_the_peer_kernel_numbers_on_the_peer_layout() -> None:
    rng = np.random.default_rng(3)
    x = _state(OMNI_3D, rng)
    A = rng.normal(size=(15, 15)) * 0.2
    P = A @ A.T + 0.1 * np.eye(15)
    Q = np.diag(rng.uniform(0.001, 0.1, 15))
    model = Omnidirectional(OMNI_3D)
    x_peer, P_peer = x.copy(), P.copy()
    _kernels.predict_inplace(x_peer, P_peer, 0.04, Q, True, np.zeros((15, 15)), np.zeros((15, 15)))
    x_lay, P_lay = x.copy(), P.copy()
    ws = np.zeros((5, 18, 18))
    _motion_kernels.predict_layout_inplace(
        x_lay, P_lay, 0.04, Q, True, model.at, model.pattern, model.angles, model.spans, ws
    )
    np.testing.assert_allclose(x_lay, x_peer, rtol=0, atol=1e-14)
    np.testing.assert_allclose(P_lay, P_peer, rtol=1e-13, atol=1e-15)


def test_angular_acceleration_moves_the_rate_and_the_angle() -> None:
    """Body frame, level robot: vyaw grows by ayaw dt, yaw by vyaw dt + ayaw dt^2 / 2."""
    layout = OMNI_3D_ANGULAR_ACCELERATION
    x = np.zeros(layout.size)
    x[layout.index("vyaw")] = 0.4
    x[layout.index("ayaw")] = 2.0
    x[layout.index("vx")] = 1.0
    out = Omnidirectional(layout).transition(x, 0.5)
    assert out[layout.index("vyaw")] == pytest.approx(0.4 + 2.0 * 0.5)
    assert out[layout.index("yaw")] == pytest.approx(0.4 * 0.5 + 0.5 * 2.0 * 0.25)
    assert out[layout.index("ayaw")] == 2.0
    assert out[layout.index("x")] == pytest.approx(0.5)


def test_angular_acceleration_about_a_pitched_body_axis_goes_through_the_euler_rates() -> None:
    layout = OMNI_3D_ANGULAR_ACCELERATION
    x = np.zeros(layout.size)
    pitch = 0.3
    x[layout.index("pitch")] = pitch
    x[layout.index("ayaw")] = 1.0  # about the body z axis
    out = Omnidirectional(layout).transition(x, 0.2)
    # E(roll=0, pitch) maps a body z rate to a yaw rate of 1 / cos(pitch), a roll rate of
    # tan(pitch) and no pitch rate; the angle change is E (w dt + alpha dt^2 / 2), w = 0
    turned = 0.5 * 1.0 * 0.2**2
    assert out[layout.index("yaw")] == pytest.approx(turned / math.cos(pitch))
    assert out[layout.index("roll")] == pytest.approx(turned * math.tan(pitch))
    assert out[layout.index("pitch")] == pytest.approx(pitch)
    assert out[layout.index("vyaw")] == pytest.approx(0.2)


def test_a_planar_layout_moves_as_the_3d_model_with_the_rest_at_zero() -> None:
    rng = np.random.default_rng(5)
    x8 = _state(PLANAR_ACCELERATION, rng)
    x15 = np.zeros(15)
    for i, name in enumerate(PLANAR_ACCELERATION.motion):
        x15[OMNI_3D.index(name)] = x8[i]
    out8 = Omnidirectional(PLANAR_ACCELERATION).transition(x8, 0.1)
    out15 = Omnidirectional(OMNI_3D).transition(x15, 0.1)
    for i, name in enumerate(PLANAR_ACCELERATION.motion):
        assert out8[i] == pytest.approx(out15[OMNI_3D.index(name)], abs=1e-15)


def test_dynamic_noise_scales_the_pose_block_of_a_layout() -> None:
    x = np.zeros(PLANAR.size)
    x[PLANAR.index("vx")] = 2.0
    x[PLANAR.index("vyaw")] = 1.0
    Q = np.eye(PLANAR.size)
    scaled = dynamic_process_noise(Q, x, PLANAR)
    np.testing.assert_allclose(np.diag(scaled), [5.0, 5.0, 5.0, 1.0, 1.0, 1.0])


@pytest.mark.parametrize("name", ["angular_acceleration", "planar", "planar_with_biases"])
def test_ukf_layout_prediction_agrees_with_the_ekf_for_a_short_step(name: str) -> None:
    """Over a short step the motion is nearly linear: the UKF's mean and covariance approach
    the EKF's (to the second-order terms the EKF drops)."""
    layout = LAYOUTS[name]
    rng = np.random.default_rng(11)
    x = _state(layout, rng) * 0.3
    P = np.eye(layout.size) * 1e-4
    Q = np.eye(layout.motion_size) * 0.01
    noise = np.full(len(layout.biases), 1e-3)
    xe, Pe = ekf_predict(x, P, 0.01, Q, layout=layout, bias_noise=noise)
    xu, Pu = ukf_predict(x, P, 0.01, Q, layout=layout, bias_noise=noise, alpha=0.3)
    # the second-order terms: the curvature of the motion times the spread, 1e-4 * 1e-2
    np.testing.assert_allclose(xu, xe, atol=1e-6)
    np.testing.assert_allclose(Pu, Pe, atol=1e-8)


def test_ukf_layout_kernel_gives_the_peer_kernel_numbers_on_the_peer_layout() -> None:
    rng = np.random.default_rng(2)
    n = 15
    x = _state(OMNI_3D, rng)
    A = rng.normal(size=(n, n)) * 0.1
    P = A @ A.T + 0.01 * np.eye(n)
    Q = np.eye(n) * 0.01
    model = Omnidirectional(OMNI_3D)
    outs = []
    for peer in (True, False):
        xi, Pi = x.copy(), P.copy()
        mats = np.zeros((_uk.MATS, n, n))
        mats[1] = math.nan
        Dt, vecs = np.zeros((1, n, 2 * n)), np.zeros((_uk.VECS, n))
        args = (xi, Pi, 0.05, Q, False, 1.5, 1 / (2 * 2.25), 2.0 - 0.09, mats, Dt, vecs)
        if peer:
            status = _uk.predict_inplace(*args)
        else:
            status = _uk.predict_layout_inplace(
                *args, model.at, model.angles, model.spans, np.zeros((2, 18))
            )
        assert status == _uk.ACCEPTED
        outs.append((xi, Pi))
    np.testing.assert_allclose(outs[1][0], outs[0][0], rtol=0, atol=1e-13)
    np.testing.assert_allclose(outs[1][1], outs[0][1], rtol=1e-11, atol=1e-14)


@pytest.mark.parametrize("cls", [Ekf, Ukf])
def test_a_filter_on_a_planar_layout_fuses_by_layout_index(cls: type[Ekf] | type[Ukf]) -> None:
    f = cls(process_noise=np.eye(6) * 0.01, initial_covariance=np.eye(6), layout=PLANAR)
    assert f.layout == PLANAR
    yaw = PLANAR.index("yaw")
    f.process(Measurement.create("odom", "/o", 1.0, [0, 1, yaw], [1.0, 2.0, 3.0], np.eye(3) * 0.01))
    f.process(Measurement.create("odom", "/o", 1.1, [yaw], [-3.0], np.eye(1) * 0.01))
    # yaw 3.0 and -3.0 are 0.28 rad apart across +-pi: the update wraps
    assert abs(f.x[yaw]) > 3.0
    estimate = f.estimate()
    assert estimate.layout == PLANAR
