"""Validation of one node's parameters: defaults, accepted forms and every error branch."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from roboloc.config import (
    LIVE_ONLY_KEYS,
    FilterConfig,
    SensorConfig,
    parse_filter_params,
)
from roboloc.errors import ConfigError

VX_VY_VZ = [False] * 6 + [True] * 3 + [False] * 6


def minimal(**extra: object) -> dict[str, object]:
    params: dict[str, object] = {"odom0": "/wheel/odom", "odom0_config": list(VX_VY_VZ)}
    params.update(extra)
    return params


def test_defaults_are_the_peers() -> None:
    config = parse_filter_params({})
    assert config.filter_type == "ekf"
    assert config.frequency == 30.0
    assert config.sensor_timeout == pytest.approx(1.0 / 30.0)
    assert (config.map_frame, config.odom_frame, config.base_link_frame) == (
        "map",
        "odom",
        "base_link",
    )
    assert config.world_frame == "odom"
    assert config.base_link_frame_output == "base_link"
    assert config.publish_tf is True
    assert config.history_length == 0.0
    assert config.gravitational_acceleration == 9.80665
    assert (config.alpha, config.kappa, config.beta) == (0.001, 0.0, 2.0)
    expected_q = [0.05, 0.05, 0.06, 0.03, 0.03, 0.06, 0.025, 0.025, 0.04]
    expected_q += [0.01, 0.01, 0.02, 0.01, 0.01, 0.015]
    np.testing.assert_array_equal(config.process_noise_covariance, np.diag(expected_q))
    np.testing.assert_array_equal(config.initial_estimate_covariance, 1e-9 * np.eye(15))
    np.testing.assert_array_equal(config.initial_state, np.zeros(15))
    assert config.sensors == ()
    assert config.static_transforms == ()
    assert dict(config.live_only) == {}


def test_sensor_timeout_defaults_to_the_period() -> None:
    assert parse_filter_params({"frequency": 50}).sensor_timeout == pytest.approx(0.02)


def test_arrays_and_mappings_are_read_only() -> None:
    config = parse_filter_params(minimal(print_diagnostics=True))
    with pytest.raises(ValueError, match="read-only"):
        config.process_noise_covariance[0, 0] = 1.0
    with pytest.raises(ValueError, match="read-only"):
        config.initial_state[0] = 1.0
    with pytest.raises(TypeError):
        config.live_only["debug"] = True  # type: ignore[index]
    with pytest.raises(dataclasses.FrozenInstanceError):
        config.frequency = 1.0  # type: ignore[misc]


def test_sensor_fields() -> None:
    config = parse_filter_params(
        {
            "odom1": "b",
            "odom0": "/a",
            "odom0_config": VX_VY_VZ,
            "odom0_pose_rejection_threshold": 5,
            "odom0_twist_rejection_threshold": float("inf"),
            "odom0_queue_size": 10,
            "odom0_pose_use_child_frame": True,
            "imu0": "imu/data",
            "imu0_remove_gravitational_acceleration": True,
            "imu0_linear_acceleration_rejection_threshold": 0.8,
            "pose0": "p",
            "pose0_rejection_threshold": 2,
            "pose0_differential": True,
            "pose0_relative": True,
            "twist0": "t",
            "twist0_rejection_threshold": 3.5,
            "twist0_nodelay": True,
        }
    )
    assert [s.name for s in config.sensors] == ["odom0", "odom1", "imu0", "pose0", "twist0"]
    odom0 = config.sensor("odom0")
    assert odom0 == SensorConfig(
        name="odom0",
        kind="odom",
        topic="/a",
        update_vector=tuple(VX_VY_VZ),
        pose_rejection_threshold=5.0,
        queue_size=10,
        pose_use_child_frame=True,
        explicit_thresholds=frozenset({"pose_rejection_threshold", "twist_rejection_threshold"}),
    )
    assert config.sensor("odom1").update_vector == (False,) * 15  # legal; the peer warns
    assert config.sensor("odom1").explicit_thresholds == frozenset()
    imu0 = config.sensor("imu0")
    assert imu0.kind == "imu" and imu0.index == 0
    assert imu0.remove_gravitational_acceleration
    assert imu0.linear_acceleration_rejection_threshold == 0.8
    pose0 = config.sensor("pose0")
    assert pose0.pose_rejection_threshold == 2.0 and math.isinf(pose0.twist_rejection_threshold)
    assert pose0.differential and not pose0.relative  # differential wins, as in the peer
    twist0 = config.sensor("twist0")
    assert twist0.twist_rejection_threshold == 3.5 and twist0.nodelay
    with pytest.raises(ConfigError, match=r"No sensor 'imu1' is configured \(sensors: odom0"):
        config.sensor("imu1")


def test_covariance_forms() -> None:
    diagonal = [float(i + 1) for i in range(15)]
    config = parse_filter_params({"process_noise_covariance": diagonal})
    np.testing.assert_array_equal(config.process_noise_covariance, np.diag(diagonal))
    full = np.eye(15)
    full[0, 1] = full[1, 0] = 0.5
    config = parse_filter_params({"initial_estimate_covariance": full.ravel().tolist()})
    np.testing.assert_array_equal(config.initial_estimate_covariance, full)
    ints = parse_filter_params({"process_noise_covariance": [1] * 15})
    np.testing.assert_array_equal(ints.process_noise_covariance, np.eye(15))


def test_frames_are_normalised_and_tf_prefix_applied() -> None:
    config = parse_filter_params({"map_frame": "/map", "world_frame": "/map"})
    assert config.map_frame == "map" and config.world_frame == "map"
    prefixed = parse_filter_params({"tf_prefix": "robot1"})
    assert prefixed.base_link_frame == "robot1/base_link"
    assert prefixed.world_frame == "robot1/odom"
    assert prefixed.live_only["tf_prefix"] == "robot1"


def test_live_only_and_inactive_keys() -> None:
    config = parse_filter_params(
        minimal(
            debug=False,
            debug_out_file="x.txt",
            use_sim_time=True,
            silent_tf_failure=False,
            **{"diagnostic_updater.period": 1.0, "qos_overrides./tf.publisher.depth": 10},
            use_control=False,
            control_config=[True, False, False, False, False, True],
            acceleration_limits=[1.3, 0, 0, 0, 0, 3.4],
            control_timeout=0.2,
        )
    )
    assert config.live_only["debug_out_file"] == "x.txt"
    assert config.live_only["qos_overrides./tf.publisher.depth"] == 10
    assert set(config.live_only) - {"qos_overrides./tf.publisher.depth"} <= LIVE_ONLY_KEYS
    assert config.inactive["control_config"] == (True, False, False, False, False, True)
    assert config.inactive["acceleration_limits"] == (1.3, 0.0, 0.0, 0.0, 0.0, 3.4)


def test_filter_type() -> None:
    assert parse_filter_params({"filter_type": "ukf"}).filter_type == "ukf"
    assert parse_filter_params({}, filter_type="ukf").filter_type == "ukf"
    with pytest.raises(ConfigError, match="'filter_type' parameter is 'ekf' but the node runs"):
        parse_filter_params({"filter_type": "ekf"}, filter_type="ukf")
    with pytest.raises(ConfigError, match=r"must be 'ekf' or 'ukf'\. Got 'pf'"):
        parse_filter_params({"filter_type": "pf"})


def test_direct_construction_checks_shapes() -> None:
    with pytest.raises(ConfigError, match=r"'initial_state' field must have shape \(15,\)"):
        FilterConfig(
            sensor_timeout=0.1,
            world_frame="odom",
            base_link_frame_output="base_link",
            initial_state=np.zeros(14),
        )
    with pytest.raises(ConfigError, match=r"must have 15 entries\. Got 3"):
        SensorConfig(name="odom0", kind="odom", topic="o", update_vector=(True,) * 3)


@pytest.mark.parametrize(
    ("params", "message"),
    [
        (
            minimal(odom0_mahal_threshold=3),
            r"Unknown parameter 'odom0_mahal_threshold' in <params>\. "
            r"Did you mean 'odom0_pose_rejection_threshold'\?",
        ),
        (
            {"frequncy": 30},
            r"Unknown parameter 'frequncy' in <params>\. Did you mean 'frequency'\?",
        ),
        ({"final_x": 1.0}, r"Unknown parameter 'final_x' in <params>\. See docs/config.md"),
        ({"odom01": "x"}, r"Unknown parameter 'odom01'"),
        (
            {"pose0": "p", "pose0_twist_rejection_threshold": 1},
            r"'pose0_twist_rejection_threshold'.*Did you mean 'pose0_rejection_threshold'\?",
        ),
        (
            minimal(odom0_remove_gravitational_acceleration=True),
            r"Unknown parameter 'odom0_remove_gravitational_acceleration'.*odom sensors take",
        ),
        ({"twist0": "t", "twist0_differential": True}, r"Unknown parameter 'twist0_differential'"),
        (
            {"imu0": "i", "imu0_angular_velocity_rejection_threshold": 1},
            r"Did you mean 'imu0_twist_rejection_threshold'\?",
        ),
        (
            minimal(odom1_config=VX_VY_VZ),
            r"sensor 'odom1' has settings \(odom1_config\) but no 'odom1' parameter",
        ),
        (minimal(odom2="x"), r"'odom2' is given but 'odom1' is not"),
        (
            minimal(odom0_config=VX_VY_VZ[:14]),
            r"The 'odom0_config' parameter must be a list of 15 booleans\. Got 14 values\.",
        ),
        (
            minimal(odom0_config=[0] * 15),
            r"'odom0_config' parameter must be a list of 15 booleans; entry 0 is the int 0\.",
        ),
        (minimal(odom0_config="all"), r"must be a list of 15 booleans\. Got the str 'all'"),
        (
            {"process_noise_covariance": [0.1] * 14},
            r"'process_noise_covariance' parameter must be a list of 15 \(the diagonal\) or "
            r"225 .* Got 14 values\.",
        ),
        (
            {"process_noise_covariance": [0.1] * 14 + ["x"]},
            r"entry 14 is the str 'x'",
        ),
        (
            {"initial_estimate_covariance": [1.0] * 14 + [float("nan")]},
            r"entry 14 is nan, which is not finite",
        ),
        ({"frequency": -5}, r"The 'frequency' parameter must be greater than 0\. Got -5\."),
        ({"frequency": 0}, r"'frequency' parameter must be greater than 0\. Got 0\."),
        ({"frequency": True}, r"'frequency' parameter must be a number\. Got the bool True\."),
        ({"frequency": "30"}, r"'frequency' parameter must be a number\. Got the str '30'\."),
        ({"frequency": float("inf")}, r"'frequency' parameter must be a finite number"),
        ({"sensor_timeout": -0.1}, r"'sensor_timeout' parameter must be at least 0\."),
        ({"history_length": -1}, r"'history_length' parameter must be at least 0\."),
        ({"transform_timeout": -1}, r"'transform_timeout' parameter must be at least 0\."),
        ({"alpha": 0}, r"'alpha' parameter must be greater than 0"),
        ({"two_d_mode": 1}, r"'two_d_mode' parameter must be a boolean \(true or false\)\. "),
        ({"two_d_mode": "true"}, r"'two_d_mode' parameter must be a boolean"),
        (minimal(odom0_differential=0), r"'odom0_differential' parameter must be a boolean"),
        (
            minimal(odom0_pose_rejection_threshold=-1),
            r"'odom0_pose_rejection_threshold' parameter must be at least 0\. Got -1\.",
        ),
        (minimal(odom0_queue_size=2.5), r"'odom0_queue_size' parameter must be an integer"),
        ({"odom0": 5}, r"The 'odom0' parameter must be a topic name \(a string\)\. Got the int"),
        ({"odom0": " "}, r"'odom0' parameter must be a topic name .* empty string"),
        (
            {"world_frame": "earth"},
            r"'world_frame' parameter must be the map_frame \('map'\) or the odom_frame "
            r"\('odom'\)\. Got 'earth'\.",
        ),
        (
            {"odom_frame": "base_link"},
            r"'odom_frame' and 'base_link_frame' parameters must name different frames",
        ),
        ({"map_frame": ""}, r"'map_frame' parameter must be a frame id"),
        ({"initial_state": [0.0] * 3}, r"'initial_state' parameter must be a list of 15 numbers"),
        ({"debug": "yes"}, r"'debug' parameter must be a boolean"),
        ({"debug_out_file": 3}, r"'debug_out_file' parameter must be a string"),
        ({"diagnostic_period": -1}, r"'diagnostic_period' parameter must be at least 0"),
        ({"control_config": [True] * 5}, r"'control_config' parameter must be a list of 6"),
        (
            {"use_control": True},
            r"The 'control_config' parameter must be a list of 6 booleans .* when use_control "
            r"is true\. Got none",
        ),
        ({"use_control": "false"}, r"'use_control' parameter must be a boolean"),
    ],
)
def test_invalid_parameters(params: dict[str, object], message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        parse_filter_params(params)


def test_messages_name_the_source_and_node() -> None:
    with pytest.raises(ConfigError, match=r"^ekf\.yaml \(node ekf_se\): The 'frequency'"):
        parse_filter_params({"frequency": -1}, source="ekf.yaml", node_name="ekf_se")
    with pytest.raises(ConfigError, match=r"Unknown parameter 'x' in ekf\.yaml \(node ekf_se\)"):
        parse_filter_params({"x": 1}, source="ekf.yaml", node_name="ekf_se")


def test_params_must_be_a_mapping() -> None:
    with pytest.raises(ConfigError, match=r"must be a mapping of names to values\. Got a list"):
        parse_filter_params([1, 2])  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match=r"Parameter names must be strings\. Got the int 3"):
        parse_filter_params({3: 1})  # type: ignore[dict-item]


def test_covariance_must_be_symmetric() -> None:
    matrix = np.eye(15)
    matrix[0, 3] = 0.1
    with pytest.raises(
        ConfigError,
        match=r"'process_noise_covariance' parameter must be symmetric; "
        r"entry \(0, 3\) is 0\.1 but \(3, 0\) is 0\.",
    ):
        parse_filter_params({"process_noise_covariance": matrix.ravel().tolist()})


def test_covariance_tiny_asymmetry_is_accepted_and_removed() -> None:
    matrix = np.eye(15)
    matrix[0, 3], matrix[3, 0] = 0.1, 0.1 + 1e-12
    config = parse_filter_params({"process_noise_covariance": matrix.ravel().tolist()})
    np.testing.assert_array_equal(
        config.process_noise_covariance, config.process_noise_covariance.T
    )


def test_covariance_must_be_positive_semi_definite() -> None:
    with pytest.raises(ConfigError, match=r"must be positive semi-definite; its smallest eig"):
        parse_filter_params({"process_noise_covariance": [1.0] * 14 + [-0.5]})
    matrix = np.eye(15)
    matrix[0, 1] = matrix[1, 0] = 2.0  # symmetric, eigenvalue -1
    with pytest.raises(ConfigError, match=r"initial_estimate_covariance.*smallest eigenvalue"):
        parse_filter_params({"initial_estimate_covariance": matrix.ravel().tolist()})
    zeros = parse_filter_params({"process_noise_covariance": [0.0] * 15})
    assert not zeros.process_noise_covariance.any()  # semi-definite is enough
