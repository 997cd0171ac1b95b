"""Evaluation math: association, alignment, ATE, RPE, NEES, chi-square bounds, recovery."""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt
import pytest
from scipy.signal import lfilter
from scipy.stats import chi2

from roboloc.errors import DataError
from roboloc.eval import (
    Trajectory,
    associate,
    ate,
    chi_square_mean_bounds,
    consistency_test,
    effective_sample_size,
    evaluate,
    final_error,
    integrated_autocorrelation_time,
    nees,
    recovery_time,
    rpe,
    umeyama,
)
from roboloc.frames import (
    matrix_from_quaternion,
    matrix_from_rpy,
    quaternion_from_matrix,
    quaternion_from_rpy,
)

FloatArray = npt.NDArray[np.float64]


def _circle(n: int = 200, *, z: float = 0.0) -> Trajectory:
    t = np.linspace(0.0, 20.0, n)
    angle = 0.3 * t
    positions = np.stack([5 * np.cos(angle), 5 * np.sin(angle), np.full(n, z)], axis=1)
    q = np.array([quaternion_from_rpy(0.0, 0.0, a + math.pi / 2) for a in angle])
    return Trajectory.create(t, positions, q, name="circle")


def _moved(traj: Trajectory, R: FloatArray, t: FloatArray) -> Trajectory:
    positions = traj.positions @ R.T + t
    q = np.array([quaternion_from_matrix(R @ _rot(q)) for q in traj.q_xyzw])
    return Trajectory.create(traj.stamps, positions, q, name="moved")


def _rot(q: FloatArray) -> FloatArray:
    return matrix_from_quaternion(q)


def test_ate_of_a_constant_offset() -> None:
    ref = _circle()
    est = Trajectory.create(ref.stamps, ref.positions + np.array([0.3, -0.4, 0.0]), ref.q_xyzw)
    result = ate(est, ref)
    assert result.rmse == pytest.approx(0.5) and result.max == pytest.approx(0.5)
    assert final_error(est, ref) == pytest.approx(0.5)
    assert ate(est, ref, align="se2").rmse == pytest.approx(0.0, abs=1e-9)


def test_se3_alignment_recovers_a_rigid_motion() -> None:
    ref = _circle(z=0.0)
    # a non-planar path so that the 3D rotation is determined
    ref = Trajectory.create(
        ref.stamps, ref.positions + np.stack([0 * ref.stamps, 0 * ref.stamps,
                                              np.sin(ref.stamps)], axis=1), ref.q_xyzw
    )  # fmt: skip
    R = matrix_from_rpy(0.1, -0.2, 0.7)
    t = np.array([1.0, -2.0, 0.5])
    est = _moved(ref, R, t)
    alignment = umeyama(est.positions, ref.positions, "se3")
    np.testing.assert_allclose(alignment.rotation, R.T, atol=1e-9)
    assert ate(est, ref, align="se3").rmse == pytest.approx(0.0, abs=1e-9)
    assert ate(est, ref, align="none").rmse > 1.0
    # a planar alignment cannot undo roll and pitch
    assert ate(est, ref, align="se2").rmse > 0.05


def test_se2_alignment_is_a_yaw_and_xy_shift_only() -> None:
    ref = _circle()
    R = matrix_from_rpy(0.0, 0.0, -1.1)
    est = _moved(ref, R, np.array([3.0, 4.0, 2.0]))
    alignment = umeyama(est.positions, ref.positions, "se2")
    assert alignment.yaw_rad == pytest.approx(1.1)
    assert alignment.translation[2] == 0.0
    # the z offset stays: the error is 2 m everywhere
    assert ate(est, ref, align="se2").rmse == pytest.approx(2.0)


def test_association_nearest_within_max_dt() -> None:
    ref = Trajectory.create([0.0, 1.0, 2.0, 3.0], np.zeros((4, 3)))
    est = Trajectory.create([0.004, 0.995, 1.5, 2.995, 9.0], np.zeros((5, 3)))
    a, b = associate(est, ref, max_dt=0.01)
    np.testing.assert_array_equal(a.stamps, [0.004, 0.995, 2.995])
    np.testing.assert_array_equal(b.stamps, [0.0, 1.0, 3.0])
    a, b = associate(est, ref, max_dt=0.01, offset_s=0.5)
    np.testing.assert_array_equal(b.stamps, [2.0])
    with pytest.raises(DataError, match=r"No pose of .* within 0.001 s"):
        associate(Trajectory.create([5.5], np.zeros((1, 3))), ref, max_dt=0.001)
    with pytest.raises(DataError, match=r"maximum time difference"):
        associate(est, ref, max_dt=-1.0)


def test_rpe_ignores_a_global_offset_and_sees_a_scale_error() -> None:
    ref = _circle(400)
    est = _moved(ref, matrix_from_rpy(0, 0, 0.5), np.array([2.0, 1.0, 0.0]))
    result = rpe(est, ref, delta=2.0, unit="m")
    assert result.translation_rmse == pytest.approx(0.0, abs=1e-9)
    assert result.rotation_rmse_deg == pytest.approx(0.0, abs=1e-6)
    scaled = Trajectory.create(ref.stamps, ref.positions * 1.1, ref.q_xyzw)
    by_time = rpe(scaled, ref, delta=1.0, unit="s")
    # 1 s at 1.5 m/s along a gentle arc: about 0.15 m of scale error per second
    assert by_time.translation_mean == pytest.approx(0.15, rel=0.02)
    with pytest.raises(DataError, match=r"are 100.0 m apart"):
        rpe(est, ref, delta=100.0)
    with pytest.raises(DataError, match=r"delta must be a number > 0"):
        rpe(est, ref, delta=0.0)


def test_nees_position_and_pose() -> None:
    ref = _circle(5)
    est_positions = ref.positions + np.array([0.2, 0.0, 0.0])
    yaw_error = 0.1
    q = np.array([quaternion_from_matrix(matrix_from_rpy(0, 0, yaw_error) @ _rot(v))
                  for v in ref.q_xyzw])  # fmt: skip
    cov = np.tile(np.diag([0.04, 0.01, 1.0, 1.0, 1.0, 0.01]), (5, 1, 1))
    est = Trajectory.create(ref.stamps, est_positions, q, covariance=cov)
    np.testing.assert_allclose(nees(est, ref, ("x", "y")), 1.0)
    np.testing.assert_allclose(nees(est, ref, ("x", "y", "yaw")), 2.0)
    bad = cov.copy()
    bad[3, 0, 0] = -1.0
    broken = Trajectory.create(ref.stamps, est_positions, q, covariance=bad)
    with pytest.raises(DataError, match=r"at pose 3 .* not positive definite"):
        nees(broken, ref)
    with pytest.raises(DataError, match=r"has no covariance"):
        nees(ref, ref)
    with pytest.raises(DataError, match=r"NEES variables"):
        nees(est, ref, ("x", "w"))


def test_nees_of_a_wrapped_heading() -> None:
    ref = Trajectory.create([0.0], [[0.0, 0.0, 0.0]], [quaternion_from_rpy(0, 0, math.pi - 0.05)])
    est = Trajectory.create(
        [0.0], [[0.0, 0.0, 0.0]], [quaternion_from_rpy(0, 0, -math.pi + 0.05)],
        covariance=[np.eye(6) * 0.01],
    )  # fmt: skip
    assert nees(est, ref, ("yaw",))[0] == pytest.approx(1.0)


def test_chi_square_bounds_of_the_mean() -> None:
    lo, hi = chi_square_mean_bounds(1, 2)
    assert (lo, hi) == pytest.approx((chi2.ppf(0.025, 2), chi2.ppf(0.975, 2)))
    lo, hi = chi_square_mean_bounds(100, 3)
    assert (lo, hi) == pytest.approx((chi2.ppf(0.025, 300) / 100, chi2.ppf(0.975, 300) / 100))
    assert lo < 3.0 < hi
    for n, dof, conf in ((0, 2, 0.95), (10, 0, 0.95), (10, 2, 1.0)):
        with pytest.raises(DataError):
            chi_square_mean_bounds(n, dof, conf)


def test_effective_sample_size_of_white_and_correlated_series() -> None:
    rng = np.random.default_rng(11)
    white = rng.standard_normal(20_000)
    assert integrated_autocorrelation_time(white) == pytest.approx(1.0, abs=0.15)
    rho = 0.9
    ar = lfilter([1.0], [1.0, -rho], rng.standard_normal(100_000))
    # an AR(1) series has tau = (1 + rho) / (1 - rho) = 19; the estimate scatters by ~10 %
    assert integrated_autocorrelation_time(ar) == pytest.approx(19.0, rel=0.2)
    assert effective_sample_size(ar) == pytest.approx(100_000 / 19.0, rel=0.2)
    assert integrated_autocorrelation_time(np.ones(10)) == 1.0
    with pytest.raises(DataError, match=r"at least 2"):
        integrated_autocorrelation_time([1.0])


def test_consistency_test_on_simulated_samples() -> None:
    rng = np.random.default_rng(5)
    consistent = rng.chisquare(2, 500)
    test = consistency_test(consistent, 2, correlated=False)
    assert test.within and test.verdict == "consistent" and test.samples == 500
    assert consistency_test(consistent * 2.0, 2, correlated=False).verdict == "overconfident"
    assert consistency_test(consistent * 0.5, 2, correlated=False).verdict == "underconfident"
    with pytest.raises(DataError, match=r"finite"):
        consistency_test([1.0, math.nan], 2)


def test_recovery_time() -> None:
    t = np.arange(0.0, 30.0, 0.1)
    err = np.where(t < 12.0, 5.0, 0.2)
    err[(t > 14.0) & (t < 14.5)] = 1.5  # a relapse shorter than the hold time
    assert recovery_time(t, err, start_s=10.0, threshold=1.0, hold_s=5.0) == pytest.approx(4.5)
    assert recovery_time(t, err, start_s=20.0) == 0.0
    assert recovery_time(t, np.full(t.shape, 3.0), start_s=10.0) is None
    # recovered at the very end counts (it stays below until the end)
    late = np.where(t < 29.0, 3.0, 0.1)
    assert recovery_time(t, late, start_s=10.0) == pytest.approx(19.0)


def test_trajectory_rejects_bad_input() -> None:
    with pytest.raises(DataError, match=r"pose 2 .* goes back"):
        Trajectory.create([0.0, 1.0, 0.5], np.zeros((3, 3)))
    with pytest.raises(DataError, match=r"pose 1 .* repeats"):
        Trajectory.create([0.0, 0.0], np.zeros((2, 3)))
    with pytest.raises(DataError, match=r"pose 1 has a NaN"):
        Trajectory.create([0.0, 1.0], np.array([[0.0, 0, 0], [math.nan, 0, 0]]))
    with pytest.raises(DataError, match=r"zero quaternion"):
        Trajectory.create([0.0], [[0, 0, 0]], [[0, 0, 0, 0]])
    with pytest.raises(DataError, match=r"shape \(2, 3\)"):
        Trajectory.create([0.0, 1.0], np.zeros((3, 3)))


def test_evaluate_reports_everything() -> None:
    ref = _circle(300)
    rng = np.random.default_rng(0)
    noise = rng.standard_normal((300, 3)) * [0.1, 0.1, 0.0]
    cov = np.tile(np.diag([0.01, 0.01, 1e-6, 1e-6, 1e-6, 0.01]), (300, 1, 1))
    est = Trajectory.create(ref.stamps, ref.positions + noise, ref.q_xyzw, covariance=cov)
    result = evaluate(est, ref, rpe_deltas=((2.0, "m"), (1000.0, "s")))
    assert result.planar
    assert result.ate.pairs == 300
    assert result.ate.rmse == pytest.approx(0.1 * math.sqrt(2), rel=0.1)
    assert len(result.rpe) == 1  # the 1000 s delta is longer than the trajectory
    assert result.nees_position_test is not None and result.nees_position_test.within
    d = result.to_dict()
    assert d["nees_position"]["dof"] == 2 and d["nees_pose"]["dof"] == 3


def _positions_only(traj: Trajectory) -> Trajectory:
    return Trajectory.create(traj.stamps, traj.positions, name="truth", orientation=False)


def test_rpe_against_positions_only_uses_world_displacements() -> None:
    ref = _circle(400)
    truth = _positions_only(ref)
    # the right positions with a heading the truth knows nothing about: no error
    assert rpe(ref, truth, delta=1.0, unit="s").translation_rmse == pytest.approx(0.0, abs=1e-12)
    # with orientation, the identity placeholders would make the same estimate look wrong
    placeholder = Trajectory.create(ref.stamps, ref.positions, name="truth")
    assert rpe(ref, placeholder, delta=1.0, unit="s").translation_rmse > 0.1
    scaled = Trajectory.create(ref.stamps, ref.positions * 1.1, ref.q_xyzw)
    result = rpe(scaled, truth, delta=1.0, unit="s")
    assert result.translation_mean == pytest.approx(0.15, rel=0.02)
    assert math.isnan(result.rotation_rmse_deg)
    assert np.all(np.isnan(result.rotation_errors_rad))


def test_evaluate_against_positions_only_skips_orientation() -> None:
    ref = _circle(300)
    cov = np.tile(np.diag([0.01, 0.01, 1e-6, 1e-6, 1e-6, 0.01]), (300, 1, 1))
    est = Trajectory.create(ref.stamps, ref.positions, ref.q_xyzw, covariance=cov)
    result = evaluate(est, _positions_only(ref))
    assert result.heading_errors_rad.size == 0 and math.isnan(result.heading_rmse_deg)
    assert result.nees_position is not None and result.nees_pose is None
    d = result.to_dict()
    assert d["heading_rmse_deg"] is None and d["nees_pose"] is None
    assert all(r["rotation_rmse_deg"] is None for r in d["rpe"])
    with pytest.raises(DataError, match="truth has positions only"):
        nees(est, _positions_only(ref), ("x", "y", "yaw"))
