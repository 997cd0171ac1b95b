"""The perturbations of a recording that benchmarks/bench_datasets.py --variants runs."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from roboloc.datasets._common import Conversion
from roboloc.datasets.perturb import (
    STANDARD_VARIANTS,
    Perturbation,
    every_other,
    offset_start_heading,
    perturb_conversion,
    perturb_record,
)
from roboloc.errors import DataError
from roboloc.io import open_log, write_records
from roboloc.sensing.messages import (
    LandmarkObservationMsg,
    RangeObservationMsg,
    TwistMsg,
    TwistWithCovariance,
    WheelSpeedsMsg,
)


def _twist(stamp_ns: int = 5) -> TwistMsg:
    twist = TwistWithCovariance(np.array([1.0, 0.0, 0.0]), np.array([0.0, 0.0, 0.2]), np.eye(6))
    return TwistMsg(stamp_ns, "base_link", twist)


def test_the_standard_variants_are_the_issues() -> None:
    names = [p.name for p in STANDARD_VARIANTS]
    assert names == [
        "start heading +30 deg",
        "start heading -30 deg",
        "start heading +90 deg",
        "start heading -90 deg",
        "range bias +0.5 m",
        "odometry scale +5 %",
        "odometry scale -5 %",
    ]


def test_a_range_bias_moves_every_range_and_removed_landmarks_are_left_out() -> None:
    p = Perturbation(name="p", range_bias_m=0.5, removed_landmarks=frozenset({"7"}))
    rng = perturb_record(RangeObservationMsg(1, "uwb", "3", 10.0, 1.0), p)
    assert isinstance(rng, RangeObservationMsg) and rng.range == 10.5
    seen = perturb_record(LandmarkObservationMsg(1, "camera", "3", 2.0, 0.1, 0.01, 0.01), p)
    assert isinstance(seen, LandmarkObservationMsg) and (seen.range, seen.bearing) == (2.5, 0.1)
    assert perturb_record(RangeObservationMsg(1, "uwb", "7", 10.0, 1.0), p) is None
    # the odometry is not touched by it
    twist = _twist()
    assert perturb_record(twist, p) is twist


def test_an_odometry_scale_multiplies_twists_and_wheel_speeds() -> None:
    p = Perturbation(name="p", odometry_scale=1.05)
    out = perturb_record(_twist(), p)
    assert isinstance(out, TwistMsg)
    np.testing.assert_allclose(out.twist.linear, [1.05, 0.0, 0.0])
    np.testing.assert_allclose(out.twist.angular, [0.0, 0.0, 0.21])
    np.testing.assert_array_equal(out.twist.covariance, np.eye(6))
    wheels = perturb_record(WheelSpeedsMsg(1, "base_link", 1.0, 2.0, 0.1, 0.1), p)
    assert isinstance(wheels, WheelSpeedsMsg)
    assert (wheels.left, wheels.right) == pytest.approx((1.05, 2.1))
    rng = RangeObservationMsg(1, "uwb", "3", 10.0, 1.0)
    assert perturb_record(rng, p) is rng


def test_a_heading_offset_moves_the_start_and_widens_its_variance() -> None:
    params = {"initial_state": [0.0] * 5 + [3.0] + [0.0] * 9, "frequency": 10.0}
    params["initial_estimate_covariance"] = [0.01] * 15
    out = offset_start_heading(params, math.radians(90.0))
    state = out["initial_state"]
    assert isinstance(state, list)
    assert state[5] == pytest.approx(math.remainder(3.0 + math.pi / 2, 2 * math.pi))
    cov = out["initial_estimate_covariance"]
    assert isinstance(cov, list) and cov[5] == pytest.approx((math.pi / 2) ** 2)
    assert cov[4] == 0.01 and out["frequency"] == 10.0
    # a variance already wider is kept; a full matrix has its diagonal entry changed
    full = np.diag([4.0] * 15).ravel().tolist()
    kept = offset_start_heading({"initial_estimate_covariance": full}, 0.5)
    assert kept["initial_estimate_covariance"] == full
    assert kept["initial_state"] == [0.0] * 5 + [0.5] + [0.0] * 9


@pytest.mark.parametrize(
    ("params", "match"),
    [
        ({"initial_state": [0.0] * 3}, r"The 'initial_state' must hold 15 numbers. Got 3"),
        ({"initial_state": "zero"}, r"The 'initial_state' must be a list of numbers. Got str"),
        ({"initial_estimate_covariance": [1.0] * 14},
         r"The 'initial_estimate_covariance' must hold 15 or 225 numbers. Got 14"),
        ({"initial_estimate_covariance": [True] * 15},
         r"The 'initial_estimate_covariance' must be a list of numbers. Got True"),
    ],
)  # fmt: skip
def test_bad_start_parameters_are_refused(params: dict[str, object], match: str) -> None:
    with pytest.raises(DataError, match=match):
        offset_start_heading(params, 0.1)


def test_bad_perturbations_are_refused() -> None:
    with pytest.raises(DataError, match=r"The 'odometry_scale' of a perturbation must be greater"):
        Perturbation(name="bad", odometry_scale=0.0)
    with pytest.raises(DataError, match=r"The 'range_bias_m' of a perturbation must be finite"):
        Perturbation(name="bad", range_bias_m=math.nan)


def test_every_other_landmark_is_removed_spread_over_the_map() -> None:
    assert every_other(["10", "2", "1", "3"]) == frozenset({"2", "10"})
    assert every_other(["b", "a", "c"]) == frozenset({"b"})
    assert every_other([]) == frozenset()


def _conversion(folder: Path) -> Conversion:
    log = folder / "log.mcap"
    items = [
        ("/odom", 1_000_000_000, _twist(1_000_000_000)),
        ("/uwb", 1_100_000_000, RangeObservationMsg(1_100_000_000, "uwb", "1", 5.0, 1.0)),
        ("/uwb", 1_200_000_000, RangeObservationMsg(1_200_000_000, "uwb", "2", 6.0, 1.0)),
    ]
    write_records(log, items)
    config = folder / "config.yaml"
    params = {"frequency": 10.0, "initial_state": [0.0] * 15}
    config.write_text(yaml.safe_dump({"roboloc_ekf": {"ros__parameters": params}}), "utf-8")
    truth = folder / "truth.tum"
    return Conversion(folder, log, truth, None, config, messages=len(items))


def test_a_conversion_is_perturbed_next_to_its_files(tmp_path: Path) -> None:
    conv = _conversion(tmp_path)
    p = Perturbation(name="both", range_bias_m=0.5, heading_offset_rad=0.25,
                     removed_landmarks=frozenset({"2"}))  # fmt: skip
    variant = perturb_conversion(conv, p)
    assert (variant.log.name, variant.config.name) == ("log_both.mcap", "config_both.yaml")
    assert (variant.truth, variant.map) == (conv.truth, conv.map)
    with open_log(variant.log) as log:
        records = [r for _, _, r in log.messages(log.topics)]
    ranges = [r for r in records if isinstance(r, RangeObservationMsg)]
    assert [(r.id, r.range) for r in ranges] == [("1", 5.5)]
    assert sum(isinstance(r, TwistMsg) for r in records) == 1
    params = yaml.safe_load(variant.config.read_text("utf-8"))["roboloc_ekf"]["ros__parameters"]
    assert params["initial_state"][5] == pytest.approx(0.25)
    # the originals are untouched, and a variant that changes nothing shares them
    unchanged = perturb_conversion(conv, Perturbation(name="none"))
    assert (unchanged.log, unchanged.config) == (conv.log, conv.config)
    with pytest.raises(DataError, match=r"exists already"):
        perturb_conversion(conv, p)
    # signs are spelled out: the two odometry scales get files of their own
    up = perturb_conversion(conv, Perturbation(name="scale +5 %", odometry_scale=1.05))
    down = perturb_conversion(conv, Perturbation(name="scale -5 %", odometry_scale=0.95))
    assert (up.log.name, down.log.name) == ("log_scale_plus_5.mcap", "log_scale_minus_5.mcap")


def test_a_configuration_that_is_not_one_nodes_is_refused(tmp_path: Path) -> None:
    conv = _conversion(tmp_path)
    conv.config.write_text("a: 1\nb: 2\n", "utf-8")
    with pytest.raises(DataError, match=r"is not a ROS 2 parameter file of one node"):
        perturb_conversion(conv, Perturbation(name="h", heading_offset_rad=0.1))
