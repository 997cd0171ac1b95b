"""The UKF with bias states after the 15: equivalences, learning, EKF agreement, SPD, bad input."""

from __future__ import annotations

import math

import numpy as np
import pytest

from roboloc.core import _ukf_kernels
from roboloc.core.ekf import Ekf, ekf_correct
from roboloc.core.filter_base import KalmanFilter
from roboloc.core.layout import BiasState
from roboloc.core.measurement import Measurement, pack_measurement
from roboloc.core.models import ModelMeasurement, RangeToBeacon
from roboloc.core.state import STATE_SIZE, StateIndex, wrap_angle
from roboloc.core.ukf import Ukf, ukf_correct, ukf_predict
from roboloc.errors import ConfigError, DataError

N = STATE_SIZE
BEACONS = ((0.0, 0.0), (6.0, 0.0), (6.0, 5.0), (0.0, 5.0))


def _spd(rng: np.random.Generator, n: int, scale: float = 1.0) -> np.ndarray:
    A = rng.normal(size=(n, n))
    return (A @ A.T / n + 0.1 * np.eye(n)) * scale


def _is_spd(P: np.ndarray) -> bool:
    return bool(
        np.all(np.isfinite(P)) and np.array_equal(P, P.T) and np.linalg.eigvalsh(P).min() > 0.0
    )


def _biased(idx: list[int], z: np.ndarray, R: np.ndarray, terms: tuple[tuple[int, int, float], ...],
            *, stamp: float = 1.0, source: str = "twist0_twist") -> Measurement:  # fmt: skip
    return Measurement(source, "/odom", stamp, pack_measurement(idx, z, R), biases=terms)


# -- what is exactly the 15-state filter ---------------------------------------------------------
@pytest.mark.parametrize(("alpha", "dynamic"), [(0.001, False), (0.5, True), (1.0, False)])
def test_untouched_bias_states_leave_the_motion_block_as_the_15_state_ukf(
    alpha: float, dynamic: bool
) -> None:
    """With k bias states no measurement reads, the motion block evolves as in a 15-state UKF.

    The sigma weights depend on n through ``c = alpha^2 (n + kappa)``: a 15-state UKF with
    ``kappa + k`` has the same ``c``, hence the same spread and weights, and then the prediction
    is the same (the bias columns of the sigma points add exact zeros to the motion sums, and the
    motion columns leave uncorrelated biases alone).  The linear correction is the same for any
    weights.  The biases stay uncorrelated, keep their value and gain ``dt * noise`` of variance.
    """
    k, kappa, dt = 3, 0.5, 0.05
    rng = np.random.default_rng(3)
    biases = tuple(BiasState(f"b{i}", initial=0.1 * i, variance=0.5, noise=1e-3 * (i + 1))
                   for i in range(k))  # fmt: skip
    Q = np.diag(rng.uniform(0.001, 0.05, N))
    P0 = _spd(rng, N, 0.1)
    x0 = rng.normal(size=N) * 0.3
    common = {"process_noise": Q, "initial_covariance": P0, "initial_state": x0,
              "dynamic_process_noise": dynamic}  # fmt: skip
    big = Ukf(alpha=alpha, kappa=kappa, biases=biases, **common)  # type: ignore[arg-type]
    small = Ukf(alpha=alpha, kappa=kappa + k, **common)  # type: ignore[arg-type]
    assert big.size == N + k and big.weights.n == N + k and small.weights.n == N
    assert (big.weights.gamma, big.weights.w) == (small.weights.gamma, small.weights.w)
    same_kappa = Ukf(alpha=alpha, kappa=kappa, **common)  # type: ignore[arg-type]
    assert same_kappa.weights.gamma < big.weights.gamma  # the n-state spread is wider
    for f in (big, small):
        f.initialized = True
    steps = 40
    for step in range(steps):
        for f in (big, small):
            f.predict(dt)
        np.testing.assert_allclose(big.x[:N], small.x, rtol=0, atol=1e-12)
        np.testing.assert_allclose(big.P[:N, :N], small.P, rtol=0, atol=1e-12)
        idx = [0, 1, 5, 6, 11] if step % 2 else [3, 4, 7, 8, 9, 10, 12, 13, 14]
        m = Measurement.create("m", "/m", 0.0, idx, rng.normal(size=len(idx)) * 0.1,
                               0.05 * np.eye(len(idx)))  # fmt: skip
        assert big.correct(m).status == small.correct(m).status == "fused"
        np.testing.assert_allclose(big.x[:N], small.x, rtol=0, atol=1e-12)
        np.testing.assert_allclose(big.P[:N, :N], small.P, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(big.P[:N, N:], 0.0)
    np.testing.assert_array_equal(big.x[N:], [b.initial for b in biases])
    grown = [b.variance + steps * dt * b.noise for b in biases]
    np.testing.assert_allclose(np.diag(big.P)[N:], grown, rtol=1e-12)
    assert big.stats == small.stats
    assert np.linalg.norm(big.x[:N] - x0) > 0.1  # the motion states did move


def test_a_reading_the_bias_explains_moves_nothing() -> None:
    """The predicted reading is ``x[i] + x[b]`` (wrapped for an angle): reading exactly that is
    a zero innovation.  (That the update is the EKF's is in test_ukf.py, with the plain ones.)"""
    rng = np.random.default_rng(5)
    n = N + 2
    x = rng.normal(size=n) * 0.5
    x[StateIndex.YAW], x[N], x[N + 1] = 3.1, 0.02, 0.1  # yaw + its bias wraps around
    P = _spd(rng, n)
    idx = [5, 6, 11]
    z = np.array([wrap_angle(x[5] + x[N + 1]), x[6], x[11] + x[N]])
    terms = ((0, N + 1, 1.0), (2, N, 1.0))
    x2, P2, outcome = ukf_correct(x, P, _biased(idx, z, np.eye(3) * 0.01, terms))
    assert outcome.status == "fused"
    assert outcome.nis == pytest.approx(0.0, abs=1e-20)
    np.testing.assert_allclose(x2, x, rtol=0, atol=1e-15)
    assert np.all(np.diag(P2) <= np.diag(P)) and np.diag(P2)[N] < P[N, N]


def test_the_stateful_filter_uses_the_bias_terms_and_then_forgets_them() -> None:
    """The bias rows are set for one measurement only: the next plain one reads no bias."""
    ukf = Ukf(process_noise=np.eye(N) * 0.01, initial_covariance=np.eye(N),
              biases=(BiasState("twist0_yaw_rate_bias", initial=0.3, variance=0.1),))  # fmt: skip
    ukf.initialized = True
    x, P = ukf.x.copy(), ukf.P.copy()
    biased = _biased([11], np.array([0.5]), np.eye(1) * 0.01, ((0, N, 1.0),))
    plain = Measurement.create("p", "/p", 1.0, [11], [0.5], np.eye(1) * 0.01)
    for m in (biased, plain):
        assert ukf.correct(m).status == "fused"
        x, P, _ = ukf_correct(x, P, m)
        np.testing.assert_allclose(ukf.x, x, rtol=0, atol=1e-14)
        np.testing.assert_allclose(ukf.P, P, rtol=0, atol=1e-14)
    assert ukf._ws.bias[0] == 0.0  # no terms left for the next measurement


def test_a_range_with_offset_and_scale_states_is_close_to_the_ekf_when_nearly_linear() -> None:
    """Sigma points over all n: with a small P the update through ``h = (1 + s) d + b`` is the
    EKF's to first order, the offset and scale included (and correlated with the position)."""
    rng = np.random.default_rng(8)
    n = N + 2
    x = rng.normal(size=n) * 0.5
    x[3:5] = 0.0
    x[N], x[N + 1] = 0.3, 0.05
    P = _spd(rng, n, 1e-5)
    model = RangeToBeacon(np.array([12.0, -7.0, 1.0]), lever=np.array([0.2, 0.1, 0.0]),
                          bias_index=N, scale_index=N + 1)  # fmt: skip
    m = ModelMeasurement("range0", "/uwb", 1.0, model, model.h(x) + 0.004, np.eye(1) * 1e-5)
    filters = [cls(process_noise=np.eye(N), initial_covariance=np.eye(N), biases=(
        BiasState("range0_bias"), BiasState("range0_scale"))) for cls in (Ekf, Ukf)]  # fmt: skip
    for f in filters:
        f.x[:], f.P[:] = x, P
        f.initialized = True
        assert f.correct(m).status == "fused"
    ekf, ukf = filters
    moved = ekf.x - x
    assert abs(moved[N]) > 1e-5 and abs(moved[N + 1]) > 1e-6  # the update reached both states
    np.testing.assert_allclose(ukf.x - x, moved, rtol=0, atol=1e-3 * np.abs(moved).max())
    np.testing.assert_allclose(ukf.P, ekf.P, rtol=0, atol=1e-6 * np.abs(P - ekf.P).max())
    assert _is_spd(ukf.P)


# -- learning a constant bias --------------------------------------------------------------------
def _circle(
    filt: KalmanFilter,
    *,
    steps: int,
    yaw_rate_bias: float,
    range_bias: float,
    seed: int,
    check_every: int = 0,
) -> list[tuple[float, float]]:
    """A robot on a circle (0.5 m/s, 0.25 rad/s) inside 4 beacons: odometry twist whose yaw rate
    reads ``+ yaw_rate_bias`` (bias state 15), ranges that read ``+ range_bias`` (bias state 16).

    Returns the true (x, y) after each step; the filter must start at (3, 1), initialised.  With
    ``check_every``, the state and P are checked finite and SPD every that many steps.
    """
    rng = np.random.default_rng(seed)
    v, w, dt = 0.5, 0.25, 0.1
    px, py, yaw = 3.0, 1.0, 0.0
    models = [RangeToBeacon(np.array([bx, by, 0.0]), planar=True, bias_index=N + 1)
              for bx, by in BEACONS]  # fmt: skip
    twist_idx = [2, 3, 4, 6, 7, 8, 9, 10, 11]  # planar: z, roll, pitch and their rates are 0
    R_twist = np.diag([1e-6] * 3 + [1e-4] * 6)
    truth = []
    for step in range(steps):
        t = dt * (step + 1)
        px += v * math.cos(yaw) * dt
        py += v * math.sin(yaw) * dt
        yaw += w * dt
        truth.append((px, py))
        z = np.zeros(9)
        z[3] = v + rng.normal(0.0, 0.01)
        z[8] = w + yaw_rate_bias + rng.normal(0.0, 0.01)
        filt.process(_biased(twist_idx, z, R_twist, ((8, N, 1.0),), stamp=t))
        model = models[step % 4]
        r = math.hypot(px - model.beacon[0], py - model.beacon[1]) + range_bias
        reading = np.array([r + rng.normal(0.0, 0.05)])
        outcome = filt.process(ModelMeasurement("range0", "/uwb", t + 0.01, model, reading,
                                                np.array([[0.0025]])))  # fmt: skip
        assert outcome.status == "fused", step
        if check_every and step % check_every == 0:
            assert filt.is_finite(), step
            assert _is_spd(filt.P), step
            assert max(filt.P[a, a] for a in (3, 4, 5)) <= _ukf_kernels.ANGLE_VARIANCE_CAP
    return truth


def _bias_filter(cls: type[Ekf] | type[Ukf], **kwargs: float) -> Ekf | Ukf:
    x0 = np.zeros(N)
    x0[0:2] = (3.0, 1.0)
    f = cls(
        process_noise=np.diag([1e-3] * 6 + [0.05] * 6 + [1e-3] * 3),
        initial_covariance=np.diag([0.25, 0.25, 1e-9, 1e-9, 1e-9, 0.01] + [0.1] * 9),
        initial_state=x0,
        biases=(
            BiasState("twist0_yaw_rate_bias", initial=0.0, variance=0.01, noise=1e-8),
            BiasState("range0_bias", initial=0.0, variance=1.0, noise=1e-8),
        ),
        **kwargs,  # type: ignore[arg-type]
    )
    f.initialized = True
    return f


@pytest.mark.parametrize("alpha", [0.001, 1.0])
def test_the_ukf_learns_a_yaw_rate_bias_and_a_range_bias(alpha: float) -> None:
    ukf = _bias_filter(Ukf, alpha=alpha)
    assert isinstance(ukf, Ukf)
    truth = _circle(ukf, steps=600, yaw_rate_bias=0.05, range_bias=0.3, seed=3)
    sd_w, sd_r = math.sqrt(ukf.P[N, N]), math.sqrt(ukf.P[N + 1, N + 1])
    # near the truth, and within 3 sigma of the filter's own belief
    assert ukf.x[N] == pytest.approx(0.05, abs=0.01)
    assert ukf.x[N + 1] == pytest.approx(0.3, abs=0.05)
    assert abs(ukf.x[N] - 0.05) < 3.0 * sd_w and abs(ukf.x[N + 1] - 0.3) < 3.0 * sd_r
    # the variances shrank well below the priors (std 0.1 rad/s and 1 m)
    assert sd_w < 0.1 / 5 and sd_r < 1.0 / 10
    assert math.hypot(ukf.x[0] - truth[-1][0], ukf.x[1] - truth[-1][1]) < 0.2
    assert ukf.stats.non_finite == 0 and ukf.stats.failed_predictions == 0


def test_ekf_and_ukf_agree_on_the_same_biased_sequence() -> None:
    """Same readings, same model: the biases, the pose and their uncertainties nearly agree
    (the UKF keeps second-order terms the EKF drops, so not to rounding)."""
    filters = [_bias_filter(cls) for cls in (Ekf, Ukf)]
    for f in filters:
        _circle(f, steps=600, yaw_rate_bias=0.05, range_bias=0.3, seed=4)
    ekf, ukf = filters
    np.testing.assert_allclose(ukf.x[N:], ekf.x[N:], rtol=0, atol=2e-3)
    np.testing.assert_allclose(ukf.x[0:2], ekf.x[0:2], rtol=0, atol=0.02)
    assert abs(wrap_angle(float(ukf.x[5] - ekf.x[5]))) < 0.01
    np.testing.assert_allclose(np.sqrt(np.diag(ukf.P)[N:]), np.sqrt(np.diag(ekf.P)[N:]),
                               rtol=0.05)  # fmt: skip


# -- robustness ----------------------------------------------------------------------------------
@pytest.mark.parametrize(("alpha", "steps"), [(0.001, 40_000), (1.0, 20_000)])
def test_a_long_run_with_bias_states_stays_finite_and_spd(alpha: float, steps: int) -> None:
    """The case where the peer's UKF turns NaN (3D mode, a circle at 1 m/s, x y yaw vx vy vyaw
    at 50 Hz, roll and pitch never measured), with a yaw-rate bias and a speed bias in the
    twist: P symmetric positive definite at every check, angle variances within the cap,
    nothing non-finite.  (The bias values are not asserted: with roll and pitch unmeasured the
    pose sees ``vx cos(pitch)`` and a yaw rate mixed with the pitch rate, so the biases trade off
    against the unobserved angles, along which the UKF's estimate wanders.)"""
    ukf = Ukf(process_noise=np.eye(N) * 0.01, initial_covariance=np.eye(N), alpha=alpha,
              biases=(BiasState("yaw_rate_bias", variance=0.01, noise=1e-8),
                      BiasState("speed_bias", variance=0.01, noise=1e-8)))  # fmt: skip
    rng = np.random.default_rng(2)
    dt, v, w, radius = 0.02, 1.0, 0.2, 5.0
    sd = np.array([0.05, 0.05, 0.01, 0.02, 0.02, 0.01])
    pose_R, twist_R = np.diag(sd[:3] ** 2), np.diag(sd[3:] ** 2)
    for step in range(steps):
        t, yaw = step * dt, w * step * dt
        pose = np.array([radius * math.sin(yaw), radius * (1 - math.cos(yaw)), yaw])
        pose += rng.normal(size=3) * sd[:3]
        pose[2] = wrap_angle(float(pose[2]))
        twist = np.array([v + 0.1, 0.0, w - 0.03]) + rng.normal(size=3) * sd[3:]
        for m in (Measurement("pose", "/p", t, pack_measurement([0, 1, 5], pose, pose_R)),
                  _biased([6, 7, 11], twist, twist_R, ((2, N, 1.0), (0, N + 1, 1.0)),
                          stamp=t)):  # fmt: skip
            assert ukf.process(m).status in ("fused", "initialized"), step
        if step % 500 == 0 or step == steps - 1:
            assert ukf.is_finite(), step
            assert _is_spd(ukf.P), step
            assert max(ukf.P[a, a] for a in (3, 4, 5)) <= _ukf_kernels.ANGLE_VARIANCE_CAP
    assert ukf.stats.non_finite == 0 and ukf.stats.failed_predictions == 0


def test_an_indefinite_covariance_with_bias_states_is_repaired() -> None:
    ukf = _bias_filter(Ukf)
    assert isinstance(ukf, Ukf)
    ukf.P[N, 11] = ukf.P[11, N] = 1.0  # |correlation| > 1: indefinite
    m = _biased([11], np.array([0.3]), np.eye(1) * 0.01, ((0, N, 1.0),), stamp=0.1)
    assert ukf.process(m).status == "fused"
    assert ukf.stats.repairs == 1
    assert _is_spd(ukf.P)


def test_a_non_finite_biased_reading_fails_and_leaves_the_state() -> None:
    ukf = _bias_filter(Ukf)
    assert isinstance(ukf, Ukf)
    ukf.process(_biased([11], np.array([0.3]), np.eye(1) * 0.01, ((0, N, 1.0),), stamp=0.1))
    before = ukf.snapshot()
    for z, R in ((math.nan, 0.01), (0.3, math.inf), (math.inf, 0.01)):
        m = _biased([11], np.array([z]), np.array([[R]]), ((0, N, 1.0),), stamp=0.1)
        assert ukf.process(m).status in ("failed", "rejected")
        np.testing.assert_array_equal(ukf.x, before.x)
        np.testing.assert_array_equal(ukf.P, before.P)
    assert ukf.is_finite()


@pytest.mark.parametrize(
    ("pairs", "match"),
    [
        (((0, N + 2, 1.0),), r"the bias term \(row 0, state 17\) does not fit a measurement of 1 "
                        r"variables and a filter of 17 state variables"),
        (((0, 11, 1.0),), r"the bias term \(row 0, state 11\) does not fit"),
        (((1, N, 1.0),), r"the bias term \(row 1, state 15\) does not fit a measurement of 1"),
    ],
)  # fmt: skip
def test_a_bias_term_out_of_range_is_a_data_error(
    pairs: tuple[tuple[int, int, float], ...], match: str
) -> None:
    ukf = _bias_filter(Ukf)
    before = ukf.snapshot()
    m = _biased([11], np.array([0.3]), np.eye(1) * 0.01, pairs)
    with pytest.raises(DataError, match=r"twist0_twist: " + match):
        ukf.correct(m)
    with pytest.raises(DataError, match=match):
        ukf_correct(before.x, before.P, m)
    np.testing.assert_array_equal(ukf.x, before.x)
    np.testing.assert_array_equal(ukf.P, before.P)
    # the EKF's stateful and pure corrections check the same way
    ekf = _bias_filter(Ekf)
    with pytest.raises(DataError, match=r"twist0_twist: " + match):
        ekf.correct(m)
    with pytest.raises(DataError, match=match):
        ekf_correct(before.x, before.P, m)


def test_pure_functions_check_shapes() -> None:
    x, P = np.zeros(N + 2), np.eye(N + 2)
    with pytest.raises(DataError, match=r"bias_noise of 2 entries .* Got \(15, 15\) and \(1,\)"):
        ukf_predict(x, P, 0.1, np.eye(N), bias_noise=[0.1])
    with pytest.raises(DataError, match=r"needs Q of shape \(15, 15\)"):
        ukf_predict(x, P, 0.1, np.eye(N + 2))
    with pytest.raises(DataError, match=r"P of shape \(n, n\). Got \(17,\) and \(15, 15\)"):
        ukf_predict(x, np.eye(N), 0.1, np.eye(N))
    with pytest.raises(DataError, match=r"at least 15 variables. Got 14; pass its layout"):
        ukf_correct(np.zeros(14), np.eye(14), Measurement.create("m", "/m", 0.0, [0], [0], [[1]]))
    # the pure prediction is the stateful one
    ukf = _bias_filter(Ukf, alpha=0.5)
    ukf.P[N, 0] = ukf.P[0, N] = 0.05  # correlated, so the bias columns matter
    x0, P0 = ukf.x.copy(), ukf.P.copy()
    ukf.predict(0.1)
    x2, P2 = ukf_predict(x0, P0, 0.1, ukf.Q, alpha=0.5, bias_noise=ukf.bias_noise)
    np.testing.assert_array_equal(ukf.x, x2)
    np.testing.assert_array_equal(ukf.P, P2)


def test_sigma_parameters_are_checked_with_the_state_size() -> None:
    """alpha^2 (n + kappa) > 0 with n = 15 + k: kappa = -15.5 works with one bias state only."""
    common = {"process_noise": np.eye(N), "initial_covariance": np.eye(N), "kappa": -15.5}
    with pytest.raises(ConfigError, match=r"for its n = 15 state variables.*kappa=-15.5"):
        Ukf(**common)  # type: ignore[arg-type]
    ukf = Ukf(biases=(BiasState("b"),), **common)  # type: ignore[arg-type]
    assert ukf.weights.n == 16 and ukf.weights.gamma == pytest.approx(math.sqrt(0.5 * 1e-6))
    with pytest.raises(ConfigError, match=r"for its n = 16 state variables"):
        Ukf(process_noise=np.eye(N), initial_covariance=np.eye(N), kappa=-16.0,
            biases=(BiasState("b"),))  # fmt: skip
