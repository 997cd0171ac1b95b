"""roboloc's ``state_variables`` and the angular-acceleration keys: parsing, strict checks, and
the peer's 15-entry vectors mapped onto the layout."""

from __future__ import annotations

import numpy as np
import pytest

from roboloc.config import parse_filter_params
from roboloc.core.layout import OMNI_3D, OMNI_3D_ANGULAR_ACCELERATION, PLANAR_ACCELERATION
from roboloc.errors import ConfigError

PLANAR8 = ["x", "y", "yaw", "vx", "vy", "vyaw", "ax", "ay"]
ODOM_VX_VYAW = [False] * 6 + [True, False, False] + [False, False, True] + [False] * 3
IMU_RPY = [False] * 3 + [True] * 3 + [False] * 9


def test_absent_means_the_peers_15() -> None:
    config = parse_filter_params({"odom0": "/odom", "odom0_config": ODOM_VX_VYAW})
    assert config.layout == OMNI_3D
    np.testing.assert_array_equal(config.state_index_of_peer_variable, np.arange(15))
    np.testing.assert_array_equal(config.motion_process_noise, config.process_noise_covariance)
    assert config.pinned_state_indices == ()


def test_a_planar_layout_maps_the_peer_vectors_onto_its_variables() -> None:
    Q = list(np.arange(1.0, 16.0))
    x0 = list(np.arange(0.5, 15.5))
    config = parse_filter_params(
        {
            "state_variables": list(reversed(PLANAR8)),  # any order: kept canonical
            "process_noise_covariance": Q,
            "initial_state": x0,
            "odom0": "/odom",
            "odom0_config": ODOM_VX_VYAW,
        }
    )
    assert config.layout == PLANAR_ACCELERATION
    peer = [OMNI_3D.index(n) for n in PLANAR8]
    np.testing.assert_array_equal(np.diag(config.motion_process_noise), np.array(Q)[peer])
    np.testing.assert_array_equal(config.motion_initial_state, np.array(x0)[peer])
    at = config.state_index_of_peer_variable
    assert at[OMNI_3D.index("yaw")] == 2 and at[OMNI_3D.index("z")] == -1


def test_angular_acceleration_gets_its_own_noise_and_initial_variance() -> None:
    config = parse_filter_params(
        {
            "state_variables": list(OMNI_3D_ANGULAR_ACCELERATION.motion),
            "angular_acceleration_process_noise": [0.2, 0.3, 0.4],
            "angular_acceleration_initial_covariance": [2.0],
        }
    )
    assert config.layout == OMNI_3D_ANGULAR_ACCELERATION
    Q = config.motion_process_noise
    np.testing.assert_array_equal(np.diag(Q)[15:], [0.2, 0.3, 0.4])
    np.testing.assert_array_equal(np.diag(Q)[:15], np.diag(config.process_noise_covariance))
    np.testing.assert_array_equal(np.diag(config.motion_initial_covariance)[15:], [2.0] * 3)
    assert config.motion_initial_state.shape == (18,)


def test_a_fused_variable_the_layout_lacks_names_both() -> None:
    params = {"state_variables": PLANAR8, "imu0": "/imu", "imu0_config": IMU_RPY}
    with pytest.raises(ConfigError, match=r"'imu0' fuses 'roll' \('imu0_config'\) but "):
        parse_filter_params(params)


def test_two_d_mode_lets_a_planar_layout_skip_what_it_pins() -> None:
    params = {
        "state_variables": PLANAR8,
        "two_d_mode": True,
        "imu0": "/imu",
        "imu0_config": IMU_RPY,
    }
    config = parse_filter_params(params)
    assert config.layout == PLANAR_ACCELERATION
    assert config.pinned_state_indices == ()  # the planar layout holds none of them
    pinned15 = parse_filter_params({"two_d_mode": True}).pinned_state_indices
    assert pinned15 == tuple(
        OMNI_3D.index(n) for n in ("z", "roll", "pitch", "vz", "vroll", "vpitch", "az")
    )


@pytest.mark.parametrize(
    ("value", "message"),
    [
        ("x y yaw", r"'state_variables' parameter must be a list of state variable names"),
        (["x", "y", 3], r"must be a list of state variable names"),
        (["x", "y", "yaww"], r"not a valid state: Unknown state variable 'yaww'"),
        (["x", "yaw"], r"not a valid state: A state layout must hold 'y'"),
    ],
)
def test_bad_state_variables(value: object, message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        parse_filter_params({"state_variables": value}, source="robot.yaml")


@pytest.mark.parametrize(
    ("value", "message"),
    [
        ([0.1, 0.2], r"list of 1 or 3 non-negative numbers. Got 2 values"),
        ([0.1, -0.2, 0.1], r"must be non-negative variances. Got \[0.1, -0.2, 0.1\]"),
        ([float("nan")], r"not finite"),
    ],
)
def test_bad_angular_acceleration_noise(value: object, message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        parse_filter_params({"angular_acceleration_process_noise": value})


def test_a_misspelled_key_suggests_the_right_one() -> None:
    with pytest.raises(ConfigError, match="Did you mean 'state_variables'"):
        parse_filter_params({"state_variable": ["x", "y"]})
