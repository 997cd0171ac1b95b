"""The IMU-driven error-state EKF: a still IMU stays still, a constant rotation integrates
exactly, orientation measurements at pitch +-90 degrees, coasting and the fallback to the
motion model, the angular acceleration from the gyro, snapshots and the published estimate."""

from __future__ import annotations

import math

import numpy as np
import pytest

from roboloc.core.ekf import Ekf
from roboloc.core.imu_ekf import GIMBAL_COS, ImuEkf
from roboloc.core.layout import OMNI_3D, OMNI_3D_ANGULAR_ACCELERATION, BiasState
from roboloc.core.measurement import Measurement
from roboloc.core.models import Heading, ModelMeasurement, VerticalHeading
from roboloc.core.strapdown import (
    ImuSample,
    exp_so3,
    log_so3,
    matrix_from_rpy,
    rpy_from_error,
    rpy_from_matrix,
)
from roboloc.errors import ConfigError, DataError

G = 9.80665
BIASES = [
    BiasState(f"imu0_{kind}_bias_{a}", variance=v, noise=1e-12)
    for kind, v in (("gyro", 1e-4), ("accel", 1e-2))
    for a in "xyz"
]


def _filter(**kwargs: object) -> ImuEkf:
    defaults: dict[str, object] = {
        "process_noise": np.eye(15) * 1e-3,
        "initial_covariance": np.eye(15) * 1e-2,
    }
    defaults.update(kwargs)
    return ImuEkf(**defaults)  # type: ignore[arg-type]


def _sample(
    stamp: float,
    gyro: object = (0.0, 0.0, 0.0),
    accel: object = (0.0, 0.0, G),
    mount: np.ndarray | None = None,
) -> ImuSample:
    return ImuSample(
        source="imu0_input",
        topic="/imu",
        stamp=stamp,
        gyro=np.array(gyro, dtype=np.float64),
        accel=np.array(accel, dtype=np.float64),
        gyro_variance=np.full(3, 1e-6),
        accel_variance=np.full(3, 1e-4),
        base_from_imu=np.eye(3) if mount is None else mount,
    )


def _pose(stamp: float, position: object, R: np.ndarray, sigma: float = 0.01) -> Measurement:
    z = np.concatenate((np.asarray(position, dtype=np.float64), rpy_from_matrix(R)))
    return Measurement.create("pose0", "/pose", stamp, np.arange(6), z, np.eye(6) * sigma**2)


def test_a_still_tilted_imu_keeps_the_state_still() -> None:
    """Gravity cancels: a body resting tilted, an IMU mounted rotated, 5 s of samples."""
    mount = matrix_from_rpy(0.2, -0.1, math.pi / 2)
    body = matrix_from_rpy(0.3, -0.4, 1.0)
    f_imu = mount.T @ body.T @ np.array([0.0, 0.0, G])
    filt = _filter(biases=BIASES)
    assert filt.process(_sample(1.0, accel=f_imu, mount=mount)).status == "initialized"
    o = filt.layout.index("roll")
    np.testing.assert_allclose(filt.x[o : o + 2], [0.3, -0.4], atol=1e-12)  # levelled
    filt.x[o + 2] = 1.0
    filt.rotation = matrix_from_rpy(*filt.x[o : o + 3])
    for k in range(1, 501):
        assert filt.process(_sample(1.0 + 0.01 * k, accel=f_imu, mount=mount)).status == "fused"
    np.testing.assert_allclose(filt.x[:3], 0.0, atol=1e-9)
    np.testing.assert_allclose(filt.x[6:15], 0.0, atol=1e-9)
    np.testing.assert_allclose(filt.rotation, body, atol=1e-12)
    assert filt.stats.samples == 501 and filt.stats.fallbacks == 0


def test_a_robot_held_level_is_not_levelled_by_the_first_sample() -> None:
    """A robot held level (two_d_mode: ``level=False``) keeps its roll and pitch against an
    accelerometer that reads the robot's acceleration and its bias (0.1 rad of apparent
    pitch)."""
    filt = _filter(level=False)
    f = np.array([-0.1 * G, 0.0, G])  # accelerating forward at 0.1 g
    assert filt.process(_sample(1.0, accel=f)).status == "initialized"
    np.testing.assert_array_equal(filt.x[3:5], [0.0, 0.0])
    levelled = _filter()
    levelled.process(_sample(1.0, accel=f))
    assert levelled.x[4] == pytest.approx(math.atan2(0.1 * G, G))


def test_a_constant_rotation_integrates_exactly() -> None:
    w = np.array([0.3, -0.2, 0.5])
    filt = _filter(gravity=0.0)
    filt.process(_sample(1.0, gyro=w, accel=(0.0, 0.0, 0.0)))
    R0 = filt.rotation.copy()
    for k in range(1, 201):
        filt.process(_sample(1.0 + 0.01 * k, gyro=w, accel=(0.0, 0.0, 0.0)))
    np.testing.assert_allclose(filt.rotation, R0 @ exp_so3(w * 2.0), atol=1e-12)
    o = filt.layout.index("roll")
    np.testing.assert_allclose(matrix_from_rpy(*filt.x[o : o + 3]), filt.rotation, atol=1e-12)
    np.testing.assert_allclose(filt.x[filt.layout.block("angular_velocity")], w, atol=1e-15)


def test_interval_samples_drive_the_step_to_their_own_stamp() -> None:
    """process_model_imu_sample: interval: each sample's rate turns the body over the interval
    that ends at its stamp (BROAD's and VQF's convention), so a rate that steps at one sample
    is integrated from the step before it; the point reading holds the earlier sample there."""
    w1, w2 = np.array([0.0, 0.0, 0.4]), np.array([0.2, 0.0, -0.6])
    gyros = [w1] * 11 + [w2] * 10  # samples 0..20, 0.01 s apart, the rate steps at sample 11
    results = {}
    for interval in (True, False):
        filt = _filter(gravity=0.0, interval_samples=interval)
        for k, w in enumerate(gyros):
            filt.process(_sample(1.0 + 0.01 * k, gyro=w, accel=(0.0, 0.0, 0.0)))
        results[interval] = filt.rotation.copy()
        assert filt.stats.samples == len(gyros)  # each sample counted once
    # interval: samples 1..10 over their intervals, then 11..20
    np.testing.assert_allclose(results[True], exp_so3(w1 * 0.1) @ exp_so3(w2 * 0.1), atol=1e-12)
    assert np.linalg.norm(log_so3(results[True].T @ results[False])) > 1e-3


def test_orientation_at_pitch_90_is_fused_as_a_rotation_error() -> None:
    filt = _filter()
    up = matrix_from_rpy(0.0, math.pi / 2, 0.3)
    filt.process(_pose(1.0, (0.0, 0.0, 0.0), up))
    np.testing.assert_allclose(filt.rotation, up, atol=1e-9)
    truth = up @ exp_so3(np.array([0.02, -0.01, 0.03]))
    before = np.linalg.norm(log_so3(filt.rotation.T @ truth))
    outcome = filt.process(_pose(1.01, (0.0, 0.0, 0.0), truth, sigma=0.001))
    assert outcome.status == "fused"
    after = np.linalg.norm(log_so3(filt.rotation.T @ truth))
    assert filt.is_finite() and after < 0.1 * before
    # yaw alone is not defined there: left out and counted, pitch alone is fused
    o = filt.layout.index("roll")
    yaw = Measurement.create("h", "/h", 1.02, [o + 2], [0.0], [[1e-4]])
    assert filt.process(yaw).status == "rejected"
    assert filt.stats.gimbal_skipped == 1
    pitch = Measurement.create("p", "/p", 1.03, [o + 1], [math.pi / 2 - 0.001], [[1e-4]])
    assert filt.process(pitch).status == "fused"
    assert filt.is_finite()


def test_a_partial_orientation_away_from_the_singularity_uses_the_euler_jacobian() -> None:
    filt = _filter()
    R = matrix_from_rpy(0.1, 0.4, -0.5)
    filt.process(_pose(1.0, (0.0, 0.0, 0.0), R))
    o = filt.layout.index("roll")
    P = filt.P[o : o + 3, o : o + 3].copy()
    yaw = Measurement.create("h", "/h", 1.0, [o + 2], [-0.45], [[1e-4]])
    filt.process(yaw)
    # the Euler-to-error row at the nominal, as the filter must have used it
    h = rpy_from_error(0.1, 0.4)[2]
    gain = P @ h / (h @ P @ h + 1e-4)
    expected = R @ exp_so3(gain * 0.05)
    np.testing.assert_allclose(filt.rotation, expected, atol=1e-8)
    assert abs(math.cos(0.4)) > GIMBAL_COS


def test_a_model_reading_takes_its_jacobian_on_the_rotation_error() -> None:
    for pitch in (0.3, math.pi / 2 - 1e-4):
        filt = _filter()
        filt.process(_pose(1.0, (0.0, 0.0, 0.0), matrix_from_rpy(0.0, pitch, 0.2)))
        reading = ModelMeasurement("h", "/h", 1.0, Heading(), np.array([0.25]), np.eye(1) * 1e-4)
        assert filt.process(reading).status == "fused"
        assert filt.is_finite()
        o = filt.layout.index("roll")
        assert abs(filt.x[o + 1] - pitch) < 1e-3


def test_a_vertical_heading_turns_about_the_vertical_and_leaves_the_tilt() -> None:
    """A magnetometer's heading (VerticalHeading) corrects the attitude by a turn about the
    world's vertical: at a tilted attitude, and at pitch 90 degrees, the direction of gravity
    in the body stays; the Euler yaw's chain-rule row (Heading) tilts the body instead."""
    for roll, pitch in ((0.5, 0.8), (0.3, math.pi / 2 - 1e-4)):
        R0 = matrix_from_rpy(roll, pitch, 0.2)
        row = VerticalHeading().rotation_jacobian(R0)
        assert row is not None
        np.testing.assert_allclose(row, R0[2:3, :])
        assert Heading().rotation_jacobian(R0) is None
        tilts = []
        for model in (VerticalHeading(), Heading()):
            filt = _filter()
            filt.process(_pose(1.0, (0.0, 0.0, 0.0), R0, sigma=0.1))
            reading = ModelMeasurement("h", "/h", 1.0, model, np.array([0.45]), np.eye(1) * 1e-4)
            assert filt.process(reading).status == "fused"
            assert filt.is_finite()
            turn = filt.rotation @ R0.T  # the correction, in the world frame
            up = np.array([0.0, 0.0, 1.0])
            tilts.append(float(np.linalg.norm(turn @ up - up)))  # ~ the tilt angle
            if isinstance(model, VerticalHeading):
                # a turn about the vertical by most of the 0.25 rad innovation
                assert 0.2 < float(log_so3(turn)[2]) < 0.26
        assert tilts[0] < 1e-9
        if pitch < 1.0:
            assert tilts[1] > 0.02


def test_the_prediction_coasts_then_falls_back_to_the_motion_model() -> None:
    filt = _filter(imu_timeout=0.25)
    filt.process(_pose(1.0, (0.0, 0.0, 0.0), np.eye(3)))  # level: the 0.5 m/s^2 is motion
    for k in range(101):
        filt.process(_sample(1.0 + 0.01 * k, accel=(0.5, 0.0, G)))
    v = filt.layout.index("vx")
    assert filt.x[v] == pytest.approx(0.5, rel=1e-9)
    twist = filt.layout.index("vy")
    # 0.2 s without a sample: still driven by the last one (the velocity keeps growing)
    filt.process(Measurement.create("odom", "/odom", 2.2, [twist], [0.0], [[1e-4]]))
    assert filt.x[v] == pytest.approx(0.6, rel=1e-6)
    assert filt.stats.fallbacks == 0 and not filt.stats.in_fallback
    # past the timeout: the motion model, counted once
    filt.process(Measurement.create("odom", "/odom", 2.4, [twist], [0.0], [[1e-4]]))
    filt.process(Measurement.create("odom", "/odom", 2.6, [twist], [0.0], [[1e-4]]))
    assert filt.stats.fallbacks == 1 and filt.stats.in_fallback
    # the motion model's noise: far more than the IMU's on the rates
    w = filt.layout.index("vyaw")
    assert filt.P[w, w] > 1e-4
    filt.process(_sample(2.7))
    assert not filt.stats.in_fallback and filt.stats.fallbacks == 1
    assert filt.P[w, w] < 1e-5


def test_snapshot_and_restore_keep_the_rotation_and_the_input_time() -> None:
    filt = _filter()
    filt.process(_sample(1.0, gyro=(0.0, 0.5, 0.0)))
    for k in range(1, 400):  # through pitch 90 degrees
        filt.process(_sample(1.0 + 0.01 * k, gyro=(0.0, 0.5, 0.0)))
    snap = filt.snapshot()
    R = filt.rotation.copy()
    filt.process(_sample(5.0, gyro=(0.3, 0.0, 0.0)))
    filt.process(_sample(5.5))
    filt.restore(snap)
    np.testing.assert_array_equal(filt.rotation, R)
    assert filt.last_sample == snap.last_sample
    filt.reset()
    np.testing.assert_array_equal(filt.rotation, np.eye(3))
    assert filt.last_sample is None


def test_the_published_estimate_has_euler_angle_covariances() -> None:
    filt = _filter()
    filt.process(_pose(1.0, (0.0, 0.0, 0.0), matrix_from_rpy(0.2, 0.5, 1.0)))
    est = filt.estimate()
    o = filt.layout.index("roll")
    G_ = rpy_from_error(0.2, 0.5)
    T = slice(o, o + 3)
    np.testing.assert_allclose(est.P[T, T], G_ @ filt.P[T, T] @ G_.T, atol=1e-15)
    np.testing.assert_array_equal(filt.error_estimate().P, filt.P)
    np.testing.assert_array_equal(est.x, filt.x)


def test_with_angular_acceleration_the_gyro_is_differentiated() -> None:
    """A spin-up at 0.5 rad/s^2: the gyro is a measurement of the rates, ayaw follows."""
    rng = np.random.default_rng(4)
    Q = np.eye(18) * 1e-3
    Q[15:, 15:] = np.eye(3) * 0.05
    filt = ImuEkf(
        process_noise=Q, initial_covariance=np.eye(18) * 1e-2,
        layout=OMNI_3D_ANGULAR_ACCELERATION,
    )  # fmt: skip
    assert filt.rate_observed
    a = filt.layout.index("ayaw")
    w = filt.layout.index("vyaw")
    errors = []
    for k in range(600):
        t = 0.01 * k
        rate = 0.5 * t if t < 3.0 else 1.5 - 0.5 * (t - 3.0)
        truth_alpha = 0.5 if t < 3.0 else -0.5
        gyro = (0.0, 0.0, rate + 0.002 * rng.standard_normal())
        filt.process(_sample(1.0 + t, gyro=gyro))
        if 1.0 < t < 2.9 or t > 4.0:
            errors.append(filt.x[a] - truth_alpha)
        assert abs(filt.x[w] - rate) < 0.02
    assert float(np.sqrt(np.mean(np.square(errors)))) < 0.1


def test_an_imu_sample_needs_an_imu_driven_filter() -> None:
    ekf = Ekf(process_noise=np.eye(15), initial_covariance=np.eye(15))
    ekf.process(Measurement.create("o", "/o", 1.0, [6], [0.0], [[1.0]]))
    with pytest.raises(DataError, match="drives the prediction of an IMU-driven filter"):
        ekf.process(_sample(1.1))


def test_bad_filter_settings_are_refused() -> None:
    with pytest.raises(ConfigError, match="'gravity' must be a finite number"):
        _filter(gravity=math.nan)
    with pytest.raises(ConfigError, match="'imu_timeout' must be a positive number"):
        _filter(imu_timeout=0.0)
    with pytest.raises(ConfigError, match="needs the 3D pose"):
        ImuEkf(
            process_noise=np.eye(12), initial_covariance=np.eye(12),
            layout=OMNI_3D.__class__.create(OMNI_3D.motion[:12]),
        )  # fmt: skip


def test_a_replay_through_a_fallback_does_not_count_it_again() -> None:
    from roboloc.core.fusion import FusionLoop, FusionSettings

    filt = _filter(imu_timeout=0.25)
    loop = FusionLoop(filt, FusionSettings(smooth_lagged_data=True, history_length=5.0))
    loop.add(_pose(1.0, (0.0, 0.0, 0.0), np.eye(3)))
    for k in range(11):
        loop.add(_sample(1.0 + 0.01 * k))
    twist = filt.layout.index("vy")
    for t in (1.5, 1.8):  # after the IMU fell silent
        loop.add(Measurement.create("odom", "/odom", t, [twist], [0.0], [[1e-4]]))
    loop.update(2.0)
    assert filt.stats.fallbacks == 1
    loop.add(Measurement.create("odom", "/odom", 1.2, [twist], [0.0], [[1e-4]]))  # lagged
    loop.update(2.1)
    assert loop.stats.lagged_replayed == 1
    assert filt.stats.fallbacks == 1 and filt.stats.in_fallback


def test_a_replaced_rotation_takes_the_dispatcher_and_agrees_to_the_bit() -> None:
    """The compiled steps bound to the filter's own arrays (called past numba's dispatcher)
    and the dispatcher, which a filter whose rotation was replaced falls back to, give the
    same state, covariance and rotation."""
    bound, replaced = _filter(biases=BIASES), _filter(biases=BIASES)
    replaced.rotation = replaced.rotation.copy()  # no longer the array the steps were bound to
    assert bound._holds_bound() and not replaced._holds_bound()
    rng = np.random.default_rng(3)
    twist = Measurement.create("odom0", "/odom", 0.0, [6, 7, 11], np.zeros(3), np.eye(3) * 0.01)
    for filt in (bound, replaced):
        filt.process(_sample(1.0))
    for k in range(1, 50):
        sample = _sample(1.0 + 0.01 * k, gyro=rng.normal(0.0, 0.2, 3), accel=(0.1, -0.2, G))
        z = rng.normal(0.0, 0.1, 3)
        for filt in (bound, replaced):
            assert filt.process(sample).status == "fused"
            reading = Measurement.create(
                "odom0", "/odom", sample.stamp + 0.005, twist.indices, z, twist.R
            )
            assert filt.process(reading).status == "fused"
    np.testing.assert_array_equal(bound.x, replaced.x)
    np.testing.assert_array_equal(bound.P, replaced.P)
    np.testing.assert_array_equal(bound.rotation, replaced.rotation)
    assert np.abs(bound.x[6:9]).max() > 0.0  # the corrections moved the state
