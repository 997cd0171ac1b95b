"""Orientation errors: the total angle and BROAD's heading / inclination split."""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt
import pytest
from scipy.spatial.transform import Rotation

from roboloc.errors import DataError
from roboloc.eval import Trajectory, evaluate
from roboloc.eval.orientation import (
    error_quaternions,
    orientation_errors,
    quaternion_errors,
    quaternion_product_xyzw,
)

FloatArray = npt.NDArray[np.float64]


def _random_orientations(n: int, seed: int) -> FloatArray:
    rng = np.random.default_rng(seed)
    q = rng.normal(size=(n, 4))
    return np.asarray(q / np.linalg.norm(q, axis=1)[:, None])


def _about(axis: str, angle_rad: float, n: int) -> FloatArray:
    q = Rotation.from_euler(axis, angle_rad).as_quat()  # scipy: x, y, z, w
    return np.tile(q, (n, 1))


def test_product_matches_scipy() -> None:
    a, b = _random_orientations(50, 1), _random_orientations(50, 2)
    ours = quaternion_product_xyzw(a, b)
    theirs = (Rotation.from_quat(a) * Rotation.from_quat(b)).as_quat()
    # q and -q are one rotation
    sign = np.sign(np.sum(ours * theirs, axis=1))[:, None]
    np.testing.assert_allclose(ours, sign * theirs, atol=1e-12)


@pytest.mark.parametrize(
    ("heading_deg", "tilt_deg", "tilt_axis"),
    [(10.0, 0.0, "x"), (0.0, 5.0, "x"), (0.0, 7.0, "y"), (30.0, 4.0, "x"), (-120.0, 20.0, "y")],
)
def test_known_heading_and_inclination(heading_deg: float, tilt_deg: float, tilt_axis: str) -> None:
    n = 40
    ref = _random_orientations(n, 3)
    # an error applied in the global frame: first a tilt, then a turn about the vertical
    err = quaternion_product_xyzw(
        _about("z", math.radians(heading_deg), n), _about(tilt_axis, math.radians(tilt_deg), n)
    )
    est = quaternion_product_xyzw(err, ref)
    e = quaternion_errors(est, ref)
    np.testing.assert_allclose(np.degrees(e.heading_rad), abs(heading_deg), atol=1e-9)
    np.testing.assert_allclose(np.degrees(e.inclination_rad), tilt_deg, atol=1e-9)
    # the total is the angle of the whole error rotation
    total = np.degrees(Rotation.from_quat(err).magnitude())
    np.testing.assert_allclose(np.degrees(e.total_rad), total, atol=1e-9)
    assert e.rotation_rmse_deg == pytest.approx(float(total[0]), abs=1e-9)
    assert e.heading_rmse_deg == pytest.approx(abs(heading_deg), abs=1e-9)
    assert e.inclination_rmse_deg == pytest.approx(tilt_deg, abs=1e-9)


def test_total_is_the_angle_between_random_orientations() -> None:
    est, ref = _random_orientations(200, 4), _random_orientations(200, 5)
    e = quaternion_errors(est, ref)
    angle = (Rotation.from_quat(est) * Rotation.from_quat(ref).inv()).magnitude()
    np.testing.assert_allclose(e.total_rad, angle, atol=1e-9)
    # every part lies in [0, pi], and neither part exceeds the whole
    assert np.all(e.heading_rad <= math.pi + 1e-12) and np.all(e.inclination_rad >= 0.0)
    assert np.all(e.inclination_rad <= e.total_rad + 1e-9)
    assert np.all(e.heading_rad <= e.total_rad + 1e-9)


def test_body_frame_error_is_not_a_global_heading_error() -> None:
    """A turn about the *sensor's* z axis is a heading error only while the sensor is level."""
    n = 10
    tilted = _about("x", math.radians(90.0), n)  # the sensor's z axis lies horizontal
    est = quaternion_product_xyzw(tilted, _about("z", math.radians(10.0), n))
    e = quaternion_errors(est, tilted)
    np.testing.assert_allclose(np.degrees(e.heading_rad), 0.0, atol=1e-9)
    np.testing.assert_allclose(np.degrees(e.inclination_rad), 10.0, atol=1e-9)


def test_sign_and_scale_of_the_quaternions_do_not_matter() -> None:
    est, ref = _random_orientations(30, 6), _random_orientations(30, 7)
    a = quaternion_errors(est, ref)
    b = quaternion_errors(-3.0 * est, 0.5 * ref)
    np.testing.assert_allclose(a.total_rad, b.total_rad, atol=1e-12)
    np.testing.assert_allclose(a.heading_rad, b.heading_rad, atol=1e-12)
    np.testing.assert_allclose(a.inclination_rad, b.inclination_rad, atol=1e-12)


def test_subset_and_empty() -> None:
    ref = _random_orientations(6, 8)
    est = quaternion_product_xyzw(_about("z", 0.1, 6), ref)
    e = quaternion_errors(est, ref)
    part = e.subset(np.array([True, False, True, False, False, False]))
    assert part.pairs == 2 and part.heading_rmse_deg == pytest.approx(math.degrees(0.1))
    assert math.isnan(e.subset(np.zeros(6, dtype=bool)).rotation_rmse_deg)


def test_bad_quaternions_raise() -> None:
    good = _random_orientations(3, 9)
    with pytest.raises(DataError, match=r"must be an \(N, 4\) array. Got shape \(3, 3\)"):
        error_quaternions(good[:, :3], good)
    zero = good.copy()
    zero[1] = 0.0
    with pytest.raises(DataError, match="reference quaternions must be finite and non-zero"):
        error_quaternions(good, zero)
    nan = good.copy()
    nan[2, 0] = math.nan
    with pytest.raises(DataError, match=r"estimated quaternions must be finite.*row 2"):
        error_quaternions(nan, good)
    with pytest.raises(DataError, match=r"pair up row by row\. Got 3 and 2 rows"):
        error_quaternions(good, good[:2])


def _trajectory(q: FloatArray, *, orientation: bool = True) -> Trajectory:
    n = q.shape[0]
    t = np.arange(n) * 0.1
    return Trajectory.create(t, np.zeros((n, 3)), q, name="t", orientation=orientation)


def test_orientation_errors_of_trajectories() -> None:
    ref = _random_orientations(20, 10)
    est = quaternion_product_xyzw(_about("x", 0.05, 20), ref)
    e = orientation_errors(_trajectory(est), _trajectory(ref))
    assert e is not None and e.inclination_rmse_deg == pytest.approx(math.degrees(0.05))
    assert orientation_errors(_trajectory(est), _trajectory(ref, orientation=False)) is None
    with pytest.raises(DataError, match="must be associated first: 20 and 19 poses"):
        orientation_errors(_trajectory(est), _trajectory(ref[:19]))


def test_evaluate_reports_the_split_in_json() -> None:
    n = 100
    ref = _random_orientations(n, 11)
    err = quaternion_product_xyzw(_about("z", math.radians(3.0), n), _about("y", 0.02, n))
    d = evaluate(_trajectory(quaternion_product_xyzw(err, ref)), _trajectory(ref)).to_dict()
    assert d["heading_rmse_deg"] == pytest.approx(3.0, abs=1e-9)
    assert d["inclination_rmse_deg"] == pytest.approx(math.degrees(0.02), abs=1e-9)
    assert d["rotation_rmse_deg"] > d["heading_rmse_deg"]


def test_planar_heading_equals_the_yaw_difference() -> None:
    """On planar data the split's heading is the wrapped yaw difference, as before."""
    n = 200
    rng = np.random.default_rng(12)
    yaw_ref = rng.uniform(-math.pi, math.pi, n)
    yaw_est = yaw_ref + rng.normal(0.0, 0.2, n)
    ref = _trajectory(Rotation.from_euler("z", yaw_ref[:, None]).as_quat())
    est = _trajectory(Rotation.from_euler("z", yaw_est[:, None]).as_quat())
    result = evaluate(est, ref)
    assert result.orientation is not None
    assert result.orientation.heading_rmse_deg == pytest.approx(result.heading_rmse_deg, rel=1e-9)
    assert result.to_dict()["inclination_rmse_deg"] == pytest.approx(0.0, abs=1e-6)
