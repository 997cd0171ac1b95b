"""Parameters from the parameter server: flattened, then checked as strictly as a file's."""

from __future__ import annotations

import pytest

from roboloc.errors import ConfigError
from roboloc.ros1._params import config_from_params, flatten_params

BASE: dict[str, object] = {
    "frequency": 50,
    "odom0": "/odom",
    "odom0_config": [False] * 6 + [True] * 3 + [False] * 6,
}


def test_flatten_joins_nested_names_with_dots() -> None:
    nested = {"a": 1, "diagnostic_updater": {"period": 2.0, "deep": {"x": True}}}
    assert flatten_params(nested) == {
        "a": 1,
        "diagnostic_updater.period": 2.0,
        "diagnostic_updater.deep.x": True,
    }


def test_flatten_keeps_an_empty_namespace_visible() -> None:
    assert flatten_params({"odom0_cfg": {}}) == {"odom0_cfg": {}}


def test_flatten_rejects_non_string_names() -> None:
    with pytest.raises(ConfigError, match="must be strings"):
        flatten_params({1: 2})  # type: ignore[dict-item]


def test_the_peer_parameters_give_a_config() -> None:
    params = {**BASE, "diagnostic_updater": {"period": 2.0}}
    config = config_from_params(params, node_name="/ekf")
    assert config.node_name == "/ekf"
    assert config.frequency == 50.0
    assert config.sensors[0].topic == "/odom"
    assert config.live_only["diagnostic_updater.period"] == 2.0


@pytest.mark.parametrize(
    ("params", "message"),
    [
        ({**BASE, "odom0_confg": [True] * 15}, r"Unknown parameter 'odom0_confg'.*odom0_config"),
        ({**BASE, "frequncy": 30}, r"Unknown parameter 'frequncy'.*Did you mean 'frequency'"),
        ({**BASE, "odom0": {"config": [True] * 15}}, r"Unknown parameter 'odom0.config'"),
        ({**BASE, "frequency": "fast"}, r"'frequency'"),
        ({**BASE, "odom0_config": [True] * 14}, r"odom0_config.*15"),
    ],
)
def test_bad_parameters_name_the_parameter_and_the_node(
    params: dict[str, object], message: str
) -> None:
    with pytest.raises(ConfigError, match=message) as info:
        config_from_params(params, node_name="/robot/ekf")
    assert "/robot/ekf" in str(info.value)
    assert "parameter server" in str(info.value)


def test_no_parameters_at_all() -> None:
    with pytest.raises(ConfigError, match=r"no private parameters.*CONFIG"):
        config_from_params({}, node_name="/ekf")
    with pytest.raises(ConfigError, match="must hold parameters"):
        config_from_params(3, node_name="/ekf")


def test_exponent_strings_from_roslaunch_are_numbers() -> None:
    # roslaunch's <rosparam> (PyYAML, YAML 1.1) leaves 1e-9 a string, as in the peer's bag2 file
    diagonal = ["1e-9", "1E-3", "+2e5", ".5e1", 0.1, 1, "1e-9", 0, 0, 0, 0, 0, 0, 0, 0]
    config = config_from_params({**BASE, "initial_estimate_covariance": diagonal}, node_name="/e")
    assert config.initial_estimate_covariance[0, 0] == 1e-9
    assert config.initial_estimate_covariance[1, 1] == 1e-3
    assert config.initial_estimate_covariance[2, 2] == 2e5
    assert config.initial_estimate_covariance[3, 3] == 5.0
    assert flatten_params({"a": "1e-9", "b": "e5", "c": "1e", "d": "odom"}) == {
        "a": 1e-9,
        "b": "e5",
        "c": "1e",
        "d": "odom",
    }
    with pytest.raises(ConfigError, match="initial_estimate_covariance"):
        config_from_params({**BASE, "initial_estimate_covariance": ["1x-9"] * 15}, node_name="/e")
