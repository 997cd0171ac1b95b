"""UKF: the motion model it propagates, a textbook reference, EKF agreement, failure paths, SPD."""

from __future__ import annotations

import math

import numpy as np
import pytest

from roboloc.config import parse_filter_params
from roboloc.config.schema import (
    DEFAULT_INITIAL_ESTIMATE_COVARIANCE,
    DEFAULT_PROCESS_NOISE_COVARIANCE,
)
from roboloc.core import _kernels, _ukf_kernels
from roboloc.core.ekf import Ekf, ekf_correct, ekf_predict
from roboloc.core.fusion import FusionLoop, FusionSettings
from roboloc.core.measurement import Measurement, pack_measurement
from roboloc.core.models import Heading, ModelMeasurement, RangeToBeacon
from roboloc.core.motion import transition
from roboloc.core.state import ANGLES, STATE_SIZE, StateIndex, wrap_angle
from roboloc.core.ukf import (
    SigmaWeights,
    Ukf,
    nearest_positive_definite,
    ukf_correct,
    ukf_predict,
)
from roboloc.errors import ConfigError, NumericalError
from roboloc.localize.runner import build_filter


def _meas(idx: list[int], z: list[float], var: float, *, stamp: float = 1.0,
          threshold: float = math.inf) -> Measurement:  # fmt: skip
    n = len(idx)
    return Measurement.create("test", "/test", stamp, np.array(idx, dtype=np.int64),
                              np.array(z, float), np.eye(n) * var, threshold)  # fmt: skip


def _random_state(rng: np.random.Generator) -> np.ndarray:
    x = rng.normal(size=STATE_SIZE)
    x[3:6] = rng.uniform([-np.pi, -1.2, -np.pi], [np.pi, 1.2, np.pi])
    return x


def _spd(rng: np.random.Generator, scale: float = 1.0) -> np.ndarray:
    A = rng.normal(size=(STATE_SIZE, STATE_SIZE))
    return (A @ A.T / STATE_SIZE + 0.1 * np.eye(STATE_SIZE)) * scale


def _is_spd(P: np.ndarray) -> bool:
    return bool(
        np.all(np.isfinite(P)) and np.array_equal(P, P.T) and np.linalg.eigvalsh(P).min() > 0.0
    )


def _textbook_predict(
    x: np.ndarray, P: np.ndarray, dt: float, Q: np.ndarray, alpha: float, kappa: float,
    beta: float,
) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """Scaled unscented transform with absolute sigma points and circular angle means.

    ``x`` may hold bias states after the 15 (unmoved by the motion model); ``Q`` is then the
    (n, n) noise density.
    """
    n = x.shape[0]
    lam = alpha**2 * (n + kappa) - n
    L = np.linalg.cholesky((n + lam) * P)
    points = [x] + [x + L[:, j] for j in range(n)] + [x - L[:, j] for j in range(n)]
    Y = np.array([np.concatenate((transition(p[:STATE_SIZE], dt), p[STATE_SIZE:])) for p in points])
    wm = np.full(2 * n + 1, 1.0 / (2 * (n + lam)))
    wc = wm.copy()
    wm[0] = lam / (n + lam)
    wc[0] = wm[0] + 1 - alpha**2 + beta
    mean = wm @ Y
    for i in ANGLES:
        mean[i] = math.atan2(wm @ np.sin(Y[:, i]), wm @ np.cos(Y[:, i]))
    dev = Y - mean
    for i in ANGLES:
        dev[:, i] = (dev[:, i] + np.pi) % (2 * np.pi) - np.pi
    return mean, (wc[:, None] * dev).T @ dev + dt * Q


# -- the model and the transform ---------------------------------------------------------------
@pytest.mark.parametrize("seed", range(6))
def test_increment_kernel_is_the_motion_model(seed: int) -> None:
    rng = np.random.default_rng(seed)
    x = _random_state(rng)
    dt = float(rng.uniform(0.001, 0.2))
    g = np.zeros(STATE_SIZE)
    _ukf_kernels.increment(x, dt, g)
    moved = x + g
    for i in ANGLES:
        moved[i] = wrap_angle(float(moved[i]))
    np.testing.assert_allclose(moved, transition(x, dt), rtol=0, atol=1e-12)
    # and the same as the state part of the EKF's compiled prediction
    xe = x.copy()
    _kernels.predict_inplace(
        xe, np.eye(15), dt, np.zeros((15, 15)), False, np.zeros((15, 15)), np.zeros((15, 15))
    )
    np.testing.assert_allclose(moved, xe, rtol=0, atol=1e-12)


@pytest.mark.parametrize("k", [0, 3])
@pytest.mark.parametrize(("alpha", "kappa", "beta"), [(1.0, 0.0, 2.0), (0.5, 3.0, 2.0),
                                                      (0.3, 0.0, 0.5)])  # fmt: skip
def test_predict_matches_textbook_unscented_transform(
    alpha: float, kappa: float, beta: float, k: int
) -> None:
    """Also with k bias states correlated with the motion states (n = 15 + k sigma weights)."""
    rng = np.random.default_rng(5)
    n = STATE_SIZE + k
    x = np.concatenate((_random_state(rng), rng.normal(size=k)))
    x[StateIndex.YAW] = 3.1  # sigma points straddle the +-pi seam
    A = rng.normal(size=(n, n))
    P = (A @ A.T / n + 0.1 * np.eye(n)) * 1e-3
    Q = np.diag(rng.uniform(0.001, 0.1, STATE_SIZE))
    bias_noise = rng.uniform(0.001, 0.01, k)
    x2, P2 = ukf_predict(
        x, P, 0.05, Q, alpha=alpha, kappa=kappa, beta=beta, bias_noise=bias_noise if k else None
    )
    Qn = np.zeros((n, n))
    Qn[:STATE_SIZE, :STATE_SIZE] = Q
    Qn[STATE_SIZE:, STATE_SIZE:] = np.diag(bias_noise)
    xr, Pr = _textbook_predict(x, P, 0.05, Qn, alpha, kappa, beta)
    diff = x2 - xr
    for i in ANGLES:
        diff[i] = wrap_angle(float(diff[i]))
    np.testing.assert_allclose(diff, 0.0, atol=1e-9)
    np.testing.assert_allclose(P2, Pr, rtol=0, atol=1e-8)
    assert _is_spd(P2)


def test_small_alpha_predict_is_close_to_the_ekf_for_small_uncertainty() -> None:
    """With tiny sigma spread the unscented and linearised predictions agree to second order."""
    rng = np.random.default_rng(8)
    x = _random_state(rng)
    P = _spd(rng, 1e-6)
    Q = np.eye(STATE_SIZE) * 0.01
    xu, Pu = ukf_predict(x, P, 0.02, Q)
    xe, Pe = ekf_predict(x, P, 0.02, Q)
    # the means differ by the second-order term the EKF drops: about dt * |P| * |v| ~ 2e-8
    np.testing.assert_allclose(xu, xe, rtol=0, atol=1e-7)
    assert np.abs(xu - xe).max() > 0.0
    np.testing.assert_allclose(Pu, Pe, rtol=1e-5, atol=1e-12)


def test_weights_are_the_scaled_unscented_weights() -> None:
    for n in (STATE_SIZE, STATE_SIZE + 3):
        sw = SigmaWeights.create(0.001, 0.0, 2.0, n=n)
        assert sw.n == n
        assert sw.wm0 + 2 * n * sw.w == pytest.approx(1.0)
        assert sw.gamma**2 == pytest.approx(0.001**2 * n)
        assert sw.wc0 == pytest.approx(sw.wm0 + 1 - 1e-6 + 2.0)


@pytest.mark.parametrize(
    ("alpha", "kappa", "beta", "match"),
    [(0.0, 0.0, 2.0, "'alpha' must be positive"),
     (-1.0, 0.0, 2.0, "'alpha' must be positive"),
     (1.0, -15.0, 2.0, "positive sigma-point spread"),
     (1.0, 0.0, math.nan, "'beta' must be finite"),
     (math.inf, 0.0, 2.0, "'alpha' must be finite")],
)  # fmt: skip
def test_bad_sigma_parameters_are_config_errors(
    alpha: float, kappa: float, beta: float, match: str
) -> None:
    with pytest.raises(ConfigError, match=match):
        Ukf(process_noise=np.eye(15), initial_covariance=np.eye(15), alpha=alpha, kappa=kappa,
            beta=beta)  # fmt: skip


# -- the update: same as the EKF for measurements of state variables ---------------------------
@pytest.mark.parametrize(
    ("idx", "pairs"),
    [([0, 1, 5], ()), ([6, 7, 8, 9, 10, 11], ()), (list(range(15)), ()), ([3, 4, 5], ()),
     # with bias states 15 and 16 (n = 17): row 0 (yaw, across the seam) and row 2 read a bias
     ([5, 6, 11], ((0, 16, 1.0), (2, 15, 1.0))), (list(range(15)), ((11, 15, 1.0),))],
)  # fmt: skip
def test_correct_matches_the_ekf(idx: list[int], pairs: tuple[tuple[int, int, float], ...]) -> None:
    """Measurements of state variables (plus bias states) are linear: the Kalman update."""
    rng = np.random.default_rng(len(idx))
    n = STATE_SIZE + (2 if pairs else 0)
    x = rng.normal(size=n)
    x[5] = 3.0
    A = rng.normal(size=(n, n))
    P = A @ A.T / n + 0.1 * np.eye(n)
    A = rng.normal(size=(len(idx), len(idx)))
    z = rng.normal(size=len(idx))
    if 5 in idx:
        z[idx.index(5)] = -3.0  # innovation across the seam
    R = A @ A.T + 0.05 * np.eye(len(idx))
    m = Measurement("t", "/t", 1.0, pack_measurement(idx, z, R), biases=pairs)
    xu, Pu, ou = ukf_correct(x, P, m)
    xe, Pe, oe = ekf_correct(x, P, m)
    assert ou.status == oe.status == "fused"
    assert ou.nis == pytest.approx(oe.nis, rel=1e-12)
    np.testing.assert_allclose(xu, xe, rtol=0, atol=1e-10)
    np.testing.assert_allclose(Pu, Pe, rtol=0, atol=1e-10)
    assert _is_spd(Pu)


def test_gate_has_the_ekf_semantics_and_leaves_state() -> None:
    x, P = np.zeros(STATE_SIZE), np.eye(STATE_SIZE)
    for threshold, status in ((1.5, "rejected"), (2.0, "rejected"), (2.5, "fused")):
        m = _meas([0], [4.0], 3.0, threshold=threshold)  # NIS = 16 / 4 = 4: rejected at >= 2^2
        xu, Pu, ou = ukf_correct(x, P, m)
        assert ou.status == ekf_correct(x, P, m)[2].status == status
        assert ou.nis == 4.0
        if status == "rejected":
            np.testing.assert_array_equal(xu, x)
            np.testing.assert_array_equal(Pu, P)


def test_indefinite_innovation_fails_and_leaves_state() -> None:
    x, P = np.ones(STATE_SIZE), np.eye(STATE_SIZE) * 1e-12
    m = Measurement.create("t", "/t", 1.0, [0, 1], np.zeros(2), [[1.0, 2.0], [2.0, 1.0]])
    x2, P2, outcome = ukf_correct(x, P, m)
    assert outcome.status == "failed"
    np.testing.assert_array_equal(x2, x)
    np.testing.assert_array_equal(P2, P)


@pytest.mark.parametrize(("z", "R"), [([math.nan], [[1.0]]), ([1.0], [[math.nan]]),
                                      ([math.inf], [[1.0]]), ([1e308], [[1e-300]])])  # fmt: skip
def test_non_finite_measurement_fails_and_leaves_state(
    z: list[float], R: list[list[float]]
) -> None:
    ukf = Ukf(process_noise=np.eye(15) * 0.01, initial_covariance=np.eye(15))
    ukf.process(_meas([6], [0.0], 1.0, stamp=0.0))
    before = ukf.snapshot()
    outcome = ukf.process(Measurement("t", "/t", 0.0, pack_measurement([0], z, R)))
    assert outcome.status in ("failed", "rejected")
    np.testing.assert_array_equal(ukf.x, before.x)
    np.testing.assert_array_equal(ukf.P, before.P)
    assert ukf.is_finite()


# -- measurement models: sigma points through h ------------------------------------------------
@pytest.mark.parametrize("model", [RangeToBeacon(beacon=np.array([40.0, -30.0, 2.0])), Heading()])
def test_model_update_is_close_to_the_ekf_when_nearly_linear(
    model: RangeToBeacon | Heading,
) -> None:
    rng = np.random.default_rng(6)
    x = rng.normal(size=STATE_SIZE) * 0.5
    x[5] = 3.1  # heading near the seam
    P = _spd(rng, 1e-4)
    z = model.h(x) + 0.01
    if model.angular[0]:
        z = np.array([wrap_angle(float(z[0]) + 0.1)])  # crosses +-pi
    m = ModelMeasurement("t", "/t", 1.0, model, z, np.eye(1) * 1e-4)
    ukf = Ukf(process_noise=np.eye(15), initial_covariance=P, initial_state=x)
    ekf = Ekf(process_noise=np.eye(15), initial_covariance=P, initial_state=x)
    for f in (ukf, ekf):
        f.initialized = True
    ou, oe = ukf.correct(m), ekf.correct(m)
    assert ou.status == oe.status == "fused"
    assert ou.nis == pytest.approx(oe.nis, rel=1e-3)
    np.testing.assert_allclose(ukf.x, ekf.x, rtol=0, atol=1e-5)
    np.testing.assert_allclose(ukf.P, ekf.P, rtol=0, atol=1e-6)
    assert _is_spd(ukf.P)


def test_model_update_gate_and_robust_scaling() -> None:
    model = RangeToBeacon(beacon=np.array([10.0, 0.0, 0.0]))
    ukf = Ukf(process_noise=np.eye(15), initial_covariance=np.eye(15) * 0.01)
    ukf.initialized = True
    before = ukf.snapshot()
    far = ModelMeasurement("t", "/t", 0.0, model, np.array([15.0]), np.eye(1) * 0.01, 3.0)
    assert ukf.correct(far).status == "rejected"
    np.testing.assert_array_equal(ukf.x, before.x)
    robust = ModelMeasurement("t", "/t", 0.0, model, np.array([12.0]), np.eye(1) * 0.01,
                              robust_threshold=1.0)  # fmt: skip
    plain = ModelMeasurement("t", "/t", 0.0, model, np.array([12.0]), np.eye(1) * 0.01)
    moved = []
    for m in (robust, plain):
        ukf.restore(before)
        outcome = ukf.correct(m)
        assert outcome.status == "fused"
        moved.append(abs(ukf.x[0]))
    assert moved[0] < 0.5 * moved[1]  # the outlier moves the state less when robust


# -- failure paths of the prediction and the covariance repair ---------------------------------
def test_overflowing_prediction_restores_state_and_time_and_reports_failed() -> None:
    ukf = Ukf(process_noise=np.eye(15), initial_covariance=np.eye(15) * 1e300)
    ukf.process(_meas([6], [1e300], 1e300, stamp=0.0))
    before = ukf.snapshot()
    outcome = ukf.process(_meas([0], [0.0], 1.0, stamp=1.0))
    assert outcome.status == "failed"
    assert ukf.stats.failed_predictions == 1 and ukf.stats.non_finite == 1
    np.testing.assert_array_equal(ukf.x, before.x)
    np.testing.assert_array_equal(ukf.P, before.P)
    assert ukf.last_measurement_time == 0.0
    ukf.predict_to(2.0)  # the timer's prediction fails the same way
    assert ukf.last_measurement_time == 0.0 and ukf.stats.failed_predictions == 2
    assert ukf.is_finite()
    with pytest.raises(NumericalError, match="not give a finite state"):
        ukf_predict(before.x, before.P, 1.0, np.eye(15))


def test_indefinite_covariance_is_repaired_and_counted() -> None:
    ukf = Ukf(process_noise=np.eye(15) * 0.01, initial_covariance=np.eye(15))
    ukf.process(_meas([0], [0.0], 1.0, stamp=0.0))
    P = np.eye(STATE_SIZE)
    P[0, 1] = P[1, 0] = 1.5  # symmetric, eigenvalue -0.5
    ukf.P[:] = P
    assert ukf.process(_meas([6], [1.0], 0.1, stamp=0.1)).status == "fused"
    assert ukf.stats.repairs == 1
    assert _is_spd(ukf.P)


def test_nearest_positive_definite() -> None:
    rng = np.random.default_rng(2)
    P = _spd(rng)
    same = nearest_positive_definite(P)
    assert same is not None
    np.testing.assert_allclose(same, P, rtol=1e-8, atol=1e-12)
    # badly scaled: the repair works per variable scale, small variances survive
    bad = np.diag([1e-9, 1e7, 1.0] + [1.0] * 12)
    bad[1, 2] = bad[2, 1] = 1e4  # makes it indefinite
    fixed = nearest_positive_definite(bad)
    assert fixed is not None and _is_spd(fixed)
    assert fixed[0, 0] == pytest.approx(1e-9, rel=1e-6)
    zero = np.zeros((STATE_SIZE, STATE_SIZE))
    fixed_zero = nearest_positive_definite(zero)
    assert fixed_zero is not None and _is_spd(fixed_zero)
    nan = np.eye(STATE_SIZE)
    nan[3, 3] = math.nan
    assert nearest_positive_definite(nan) is None


def test_unrepairable_covariance_fails_the_step() -> None:
    ukf = Ukf(process_noise=np.eye(15) * 0.01, initial_covariance=np.eye(15))
    ukf.process(_meas([0], [0.0], 1.0, stamp=0.0))
    ukf.P[2, 2] = math.nan  # corrupted from outside
    assert ukf.process(_meas([6], [1.0], 0.1, stamp=0.1)).status == "failed"
    assert ukf.process(_meas([6], [1.0], 0.1, stamp=0.1)).status == "failed"  # no predict
    assert ukf.last_measurement_time == 0.0


# -- the stateful filter -------------------------------------------------------------------------
def test_pure_and_stateful_filters_agree() -> None:
    Q = np.eye(STATE_SIZE) * 0.02
    ukf = Ukf(process_noise=Q, initial_covariance=np.eye(STATE_SIZE), alpha=0.3)
    ukf.initialized = True
    x, P = ukf.x.copy(), ukf.P.copy()
    m = _meas([0, 6], [1.0, 0.5], 0.1)
    ukf.predict(0.1)
    ukf.correct(m)
    x, P = ukf_predict(x, P, 0.1, Q, alpha=0.3)
    x, P, _ = ukf_correct(x, P, m)
    np.testing.assert_allclose(ukf.x, x, rtol=0, atol=1e-12)
    np.testing.assert_allclose(ukf.P, P, rtol=0, atol=1e-12)


def test_ukf_and_ekf_agree_on_a_velocity_stream() -> None:
    """Velocities and orientation at 50 Hz: the orientation stays certain, so the motion model is
    nearly linear over the sigma points and both filters must give nearly the same estimate."""
    rng = np.random.default_rng(4)
    Q, P0 = DEFAULT_PROCESS_NOISE_COVARIANCE, DEFAULT_INITIAL_ESTIMATE_COVARIANCE
    filters = [cls(process_noise=Q, initial_covariance=P0) for cls in (Ukf, Ekf)]
    for k in range(1500):
        t = 0.02 * k
        if k % 2:
            m = _meas([6, 7, 11], list(rng.normal([1.0, 0.0, 0.3], 0.02)), 0.0004, stamp=t)
        else:
            z = rng.normal([0.0, 0.0, wrap_angle(0.3 * t)], 0.01)
            m = _meas([3, 4, 5], list(z), 0.0001, stamp=t)
        outcomes = [f.process(m).status for f in filters]
        assert outcomes[0] == outcomes[1]
    ukf, ekf = filters
    assert np.linalg.norm(ekf.x[:2]) > 3.0  # it went somewhere
    # position within 0.1% of the distance travelled (the UKF keeps the second-order shrinkage
    # of E[R(yaw)] v that the EKF drops); everything else within 1e-4
    assert np.linalg.norm(ukf.x[:3] - ekf.x[:3]) < 1e-3 * np.linalg.norm(ekf.x[:3])
    np.testing.assert_allclose(ukf.x[3:], ekf.x[3:], rtol=0, atol=1e-4)
    np.testing.assert_allclose(np.diag(ukf.P), np.diag(ekf.P), rtol=2e-2)


def test_lagged_replay_equals_in_order_fusion() -> None:
    """Snapshots and restores write P from outside the kernels (the cached factor must follow)."""
    rng = np.random.default_rng(0)
    stream = []
    for k in range(200):
        if k % 2:
            idx, z, var = [6, 7, 11], rng.normal([1.0, 0.0, 0.2], 0.05), 0.0025
        else:
            idx, z, var = [0, 1, 5], rng.normal([0.02 * k, 0.0, 0.004 * k], 0.1), 0.01
        stream.append(_meas(idx, list(z), var, stamp=1.0 + 0.02 * k))

    def run(order: list[Measurement]) -> FusionLoop:
        ukf = Ukf(process_noise=np.eye(15) * 0.02, initial_covariance=np.eye(15), alpha=0.5)
        loop = FusionLoop(ukf, FusionSettings(smooth_lagged_data=True, history_length=1.0))
        for m in order:
            loop.add(m)
            loop.update(max(mm.stamp for mm in order[: order.index(m) + 1]))
        loop.drain()
        return loop

    reference = run(stream)
    shuffled = list(stream)
    for k in range(10, 190, 10):
        shuffled.insert(k + 5, shuffled.pop(k))
    lagged = run(shuffled)
    assert lagged.stats.lagged_replayed > 0
    np.testing.assert_allclose(lagged.filter.x, reference.filter.x, rtol=0, atol=1e-9)
    np.testing.assert_allclose(lagged.filter.P, reference.filter.P, rtol=0, atol=1e-9)


def test_build_filter_makes_the_ukf_with_its_parameters() -> None:
    config = parse_filter_params(
        {"filter_type": "ukf", "alpha": 0.25, "kappa": 1.0, "beta": 1.5, "odom0": "/odom"},
        source="test",
    )
    filt = build_filter(config)
    assert isinstance(filt, Ukf)
    assert (filt.weights.alpha, filt.weights.kappa, filt.weights.beta) == (0.25, 1.0, 1.5)
    with pytest.raises(ConfigError, match="positive sigma-point spread"):
        build_filter(parse_filter_params({"filter_type": "ukf", "kappa": -20.0}, source="t"))


# -- robustness: the case where the peer's UKF turns NaN after 431 steps -----------------------
def circle_run(ukf: Ukf, steps: int, rng: np.random.Generator, check_every: int) -> float:
    """3D mode, a circle at 1 m/s, x y yaw vx vy vyaw measured at 50 Hz; roll and pitch not.

    Returns the smallest eigenvalue of P seen at the checks; raises AssertionError as soon as P
    is not symmetric positive definite or the state is not finite.
    """
    dt, v, yaw_rate = 0.02, 1.0, 0.2
    radius = v / yaw_rate
    idx = np.array([0, 1, 5, 6, 7, 11])
    sd = np.array([0.05, 0.05, 0.01, 0.02, 0.02, 0.01])
    R = np.diag(sd**2)
    noise = rng.normal(size=(steps, 6)) * sd
    smallest = math.inf
    for k in range(steps):
        yaw = yaw_rate * k * dt
        truth = np.array([radius * math.sin(yaw), radius * (1 - math.cos(yaw)), yaw, v, 0.0,
                          yaw_rate])  # fmt: skip
        z = truth + noise[k]
        z[2] = wrap_angle(float(z[2]))
        outcome = ukf.process(Measurement("circle", "/circle", k * dt, pack_measurement(idx, z, R)))
        assert outcome.status in ("fused", "initialized"), f"step {k}: {outcome}"
        if k % check_every == 0 or k == steps - 1:
            assert ukf.is_finite(), f"step {k}: not finite"
            assert np.array_equal(ukf.P, ukf.P.T), f"step {k}: P not symmetric"
            smallest = min(smallest, float(np.linalg.eigvalsh(ukf.P).min()))
            assert smallest > 0.0, f"step {k}: P not positive definite ({smallest})"
            assert abs(ukf.x[0] - truth[0]) < 0.5 and abs(ukf.x[1] - truth[1]) < 0.5
            assert abs(wrap_angle(float(ukf.x[5] - truth[2]))) < 0.1
    return smallest


@pytest.mark.parametrize(("alpha", "steps"), [(0.001, 100_000), (1.0, 20_000)])
def test_circle_with_unobserved_roll_and_pitch_stays_spd(alpha: float, steps: int) -> None:
    """The peer's defaults (template Q and initial P, alpha 0.001); about 3 s for 100,000 steps."""
    ukf = Ukf(process_noise=DEFAULT_PROCESS_NOISE_COVARIANCE,
              initial_covariance=DEFAULT_INITIAL_ESTIMATE_COVARIANCE, alpha=alpha)  # fmt: skip
    smallest = circle_run(ukf, steps, np.random.default_rng(1), check_every=500)
    assert smallest > 0.0
    assert ukf.stats.non_finite == 0 and ukf.stats.failed_predictions == 0
    if alpha == 1.0:  # wide sigma points: roll and pitch uncertainty reaches the cap
        assert ukf.stats.angle_caps > 0
        assert ukf.P[StateIndex.ROLL, StateIndex.ROLL] <= _ukf_kernels.ANGLE_VARIANCE_CAP
