"""The peer's own regression tests, run offline: final position within the peer's tolerance."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from roboloc.cli import main
from roboloc.io import read_tum

BAG1_STATIC_TF = "0 -0.3 0.52 -1.570796327 0 1.570796327 base_link imu_link"

CASES = [
    ("noetic_test_ekf_localization_node_bag1.test", "test1.bag", [],
     (-40.0454, -76.9988, -2.6974), 1.0452),
    ("ros2_test_ekf_localization_node_bag1.yaml", "test1.bag", ["--static-tf", BAG1_STATIC_TF],
     (-40.0454, -76.9988, -2.6974), 1.0452),
    ("noetic_test_ekf_localization_node_bag2.test", "test2.bag", [],
     (1.0206, 3.4292, 0.7419), 0.1383),
    ("ros2_test_ekf_localization_node_bag2.yaml", "test2.bag", [],
     (1.0206, 3.4292, 0.7419), 0.1383),
    ("noetic_test_ukf_localization_node_bag1.test", "test1.bag", [],
     (-39.7333, -76.9820, -2.4427), 1.2910),
    ("ros2_test_ukf_localization_node_bag1.yaml", "test1.bag", ["--static-tf", BAG1_STATIC_TF],
     (-39.7333, -76.9820, -2.4427), 1.2910),
    ("noetic_test_ukf_localization_node_bag2.test", "test2.bag", [],
     (1.0438, 3.4940, 0.7260), 0.2351),
    ("ros2_test_ukf_localization_node_bag2.yaml", "test2.bag", [],
     (1.0438, 3.4940, 0.7260), 0.2351),
]  # fmt: skip


@pytest.mark.integration
@pytest.mark.parametrize(("config", "bag", "extra", "expected", "tolerance"), CASES)
def test_peer_bag_final_position(
    peer_data: Path,
    tmp_path: Path,
    config: str,
    bag: str,
    extra: list[str],
    expected: tuple[float, float, float],
    tolerance: float,
) -> None:
    out = tmp_path / "out.tum"
    argv = ["run", str(peer_data / "config" / config), "--bag", str(peer_data / bag)]
    code = main([*argv, "--output", str(out), "--quiet", *extra])
    assert code == 0
    times, poses = read_tum(out)
    assert np.all(np.diff(times) > 0)
    assert np.all(np.isfinite(poses))
    distance = float(np.linalg.norm(poses[-1, :3] - np.array(expected)))
    assert distance < tolerance, f"final position {poses[-1, :3]} is {distance:.4f} m away"


@pytest.mark.integration
@pytest.mark.parametrize(("config", "bag"), [
    ("noetic_test_ukf_localization_node_bag1.test", "test1.bag"),
    ("noetic_test_ukf_localization_node_bag2.test", "test2.bag"),
])  # fmt: skip
def test_ukf_bag_run_has_no_nan_in_any_estimate(peer_data: Path, config: str, bag: str) -> None:
    from roboloc.config import load_filter_config
    from roboloc.localize.runner import run_log

    result = run_log(load_filter_config(peer_data / "config" / config), peer_data / bag)
    assert len(result.estimates) > 1000
    for estimate in result.estimates:
        assert np.all(np.isfinite(estimate.x)), f"non-finite state at {estimate.stamp}"
        assert np.all(np.isfinite(estimate.P)), f"non-finite covariance at {estimate.stamp}"
        assert np.array_equal(estimate.P, estimate.P.T)
    assert np.linalg.eigvalsh(result.estimates[-1].P).min() > 0.0
    assert sum(s.failed for s in result.topics.values()) == 0
