"""A short simulated GPS log and a single-filter configuration with a tight gate, for the view's
tests (the odom-frame filter of examples/sim/gps_navsat.yaml: wheel odometry and IMU, the log
with NavSatFix fixes and /tf_static)."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
import yaml

from roboloc.sim import get_scenario, simulate, write_log
from roboloc.sim.trajectory import arc, straight

EXAMPLES = Path(__file__).resolve().parents[2] / "examples" / "sim"
NODE = "ekf_filter_node_odom"

pytest.importorskip("foxglove")


@pytest.fixture(scope="session")
def gps_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    scenario = dataclasses.replace(
        get_scenario("gps_navsat"), motion=(straight(4.0, 1.0), arc(4.0, 1.0, 0.3))
    )
    path = tmp_path_factory.mktemp("view") / "gps.bag"
    write_log(path, simulate(scenario, np.random.default_rng(3)))
    return path


@pytest.fixture(scope="session")
def gated_config(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The odom filter with a one-sigma gate on the IMU's angular velocity: some of its
    measurements are rejected, so both statuses appear."""
    document = yaml.safe_load((EXAMPLES / "gps_navsat.yaml").read_text())
    params = document[NODE]["ros__parameters"]
    params["imu0_twist_rejection_threshold"] = 1.0
    path = tmp_path_factory.mktemp("view_config") / "odom.yaml"
    path.write_text(yaml.safe_dump({NODE: {"ros__parameters": params}}))
    return path
