"""The nose_up run: pitched through +-90 degrees and back, the IMU-driven model keeps a finite,
bounded and (nearly) consistent estimate; and the same log through the configuration."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from roboloc.config import load_filter_config
from roboloc.core.imu_ekf import ImuEkf
from roboloc.core.layout import BiasState
from roboloc.core.measurement import Measurement
from roboloc.core.strapdown import ImuSample, log_so3, matrix_from_rpy, rpy_from_matrix
from roboloc.errors import ConfigError
from roboloc.eval.stats import consistency_test
from roboloc.frames import matrix_from_quaternion
from roboloc.localize.runner import run_log
from roboloc.sensing.messages import ImuMsg, PoseMsg
from roboloc.sim.nose_up import NoseUp, NoseUpRun, write_nose_up_log

ROOT = Path(__file__).resolve().parents[2]
BIASES = [
    BiasState(f"imu0_{kind}_bias_{a}", variance=v, noise=1e-12)
    for kind, v in (("gyro", 1e-4), ("accel", 1e-2))
    for a in "xyz"
]


@pytest.fixture(scope="module")
def run() -> NoseUpRun:
    return NoseUp().simulate(np.random.default_rng(1))


def test_the_nose_goes_over_the_top_both_ways(run: NoseUpRun) -> None:
    nose = run.truth.rotation[:, :, 0]  # the body x axis in the world
    elevation = np.degrees(np.arcsin(np.clip(nose[:, 2], -1.0, 1.0)))
    assert elevation.max() > 89.0 and elevation.min() < -89.0
    # past the vertical, the nose points backwards (up, then down)
    back = nose[:, 0] * nose[0, 0] + nose[:, 1] * nose[0, 1] < -0.3
    assert np.any(back & (nose[:, 2] > 0.5)) and np.any(back & (nose[:, 2] < -0.5))


def _errors(run: NoseUpRun) -> tuple[np.ndarray, ImuEkf]:
    """Run the IMU-driven EKF (with the IMU's bias states) over the run: per step the time,
    the position error (m), the rotation error (deg) and the 6-dof NEES of both."""
    Q = np.diag([1e-4] * 3 + [0.03] * 3 + [1e-4] * 3 + [0.01] * 6)
    filt = ImuEkf(process_noise=Q, initial_covariance=np.eye(15) * 0.01, biases=BIASES)
    truth = run.truth
    rows = []
    for topic, _, record in run.items:
        if isinstance(record, ImuMsg):
            cov_w = record.angular_velocity_covariance.reshape(3, 3)
            cov_a = record.linear_acceleration_covariance.reshape(3, 3)
            m: Measurement | ImuSample = ImuSample(
                source="imu0_input", topic=topic, stamp=record.stamp_ns * 1e-9,
                gyro=record.angular_velocity, accel=record.linear_acceleration,
                gyro_variance=np.diag(cov_w).copy(), accel_variance=np.diag(cov_a).copy(),
            )  # fmt: skip
        elif isinstance(record, PoseMsg):
            R = matrix_from_quaternion(record.pose.q_xyzw)
            z = np.concatenate((record.pose.position, rpy_from_matrix(R)))
            m = Measurement.create(
                "pose0", topic, record.stamp_ns * 1e-9, np.arange(6), z, record.pose.covariance
            )
        else:
            continue
        filt.process(m)
        t = filt.last_measurement_time - run.start_ns * 1e-9
        k = round(t / truth.dt_s)
        d = np.concatenate(
            (truth.position[k] - filt.x[:3], log_so3(filt.rotation.T @ truth.rotation[k]))
        )
        nees = float(d @ np.linalg.solve(filt.P[:6, :6], d))
        rows.append((t, np.linalg.norm(d[:3]), np.degrees(np.linalg.norm(d[3:])), nees))
    return np.array(rows), filt


def test_the_imu_driven_model_stays_finite_bounded_and_nearly_consistent(
    run: NoseUpRun,
) -> None:
    """Measured (seed 1, 100 Hz IMU, the input's first-order hold): position RMSE 0.034 m,
    rotation RMSE 0.17 deg, mean 6-dof NEES 4.56 against its 95 % bounds [4.90, 7.21] (seeds 2
    and 3: 6.34 [4.43, 7.80] and 6.00 [4.89, 7.22]); 0.2 % of the steps above the 95 % bound
    of one step (12.6).  Held flat (a zero-order hold) the samples lagged half a sample: mean
    NEES 11.5, 33 % of the steps above 12.6."""
    errors, filt = _errors(run)
    assert filt.is_finite() and np.all(np.isfinite(errors))
    settled = errors[:, 0] > 2.0
    assert float(np.sqrt(np.mean(errors[:, 1] ** 2))) < 0.05
    assert float(np.sqrt(np.mean(errors[:, 2] ** 2))) < 0.25
    assert float(errors[settled, 2].max()) < 1.0
    nees = consistency_test(errors[:, 3], 6)
    assert 0.75 * 6.0 < nees.mean < nees.upper  # not overconfident, not far underconfident
    assert float(np.mean(errors[:, 3] > 12.59)) < 0.01
    # the biases are learnt: within 3 sigma of the simulator's
    truth = np.concatenate((NoseUp().gyro_bias_radps, NoseUp().accel_bias_mps2))
    sigma = np.sqrt(np.diag(filt.P)[15:])
    assert np.all(np.abs(filt.x[15:] - truth) < 3.0 * sigma + 1e-3)
    assert filt.stats.gimbal_skipped == 0 and filt.stats.fallbacks == 0


def test_the_log_through_the_shipped_configuration(run: NoseUpRun, tmp_path: Path) -> None:
    """Without bias states (a configuration cannot ask for them yet): bounded, not consistent."""
    log = tmp_path / "nose_up.bag"
    write_nose_up_log(log, run)
    config = load_filter_config(ROOT / "examples" / "imu" / "nose_up.yaml")
    result = run_log(config, log)
    truth = run.truth
    worst = 0.0
    for estimate in result.estimates:
        k = round((estimate.stamp - run.start_ns * 1e-9) / truth.dt_s)
        o = estimate.layout.index("roll")
        R = matrix_from_rpy(*estimate.x[o : o + 3])
        worst = max(worst, float(np.degrees(np.linalg.norm(log_so3(R.T @ truth.rotation[k])))))
        assert np.all(np.isfinite(estimate.x))
    assert worst < 3.0
    assert result.topics["/imu/data"].fused == result.topics["/imu/data"].read


def test_bad_scenario_settings_are_refused() -> None:
    with pytest.raises(ConfigError, match="'imu_rate_hz' of nose_up must be positive"):
        NoseUp(imu_rate_hz=0.0)
    with pytest.raises(ConfigError, match="'pose_rate_hz' of nose_up must be positive"):
        NoseUp(pose_rate_hz=-1.0)
