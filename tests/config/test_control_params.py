"""The control-term parameters: strict with ``use_control: true``, the peer's defaults."""

from __future__ import annotations

import math

import pytest

from roboloc.config import parse_filter_params
from roboloc.errors import ConfigError

AXES = [True, False, False, False, False, True]


def test_defaults_are_the_peers() -> None:
    config = parse_filter_params({"use_control": True, "control_config": AXES, "frequency": 20})
    control = config.control
    assert control is not None
    assert control.axes == tuple(AXES)
    assert control.timeout == pytest.approx(0.05)  # sensor_timeout = 1 / frequency
    assert control.acceleration_limits == (1.0,) * 6
    assert control.acceleration_gains == (1.0,) * 6
    assert control.deceleration_limits == (1.0,) * 6
    assert control.deceleration_gains == (1.0,) * 6
    assert control.stamped is False
    assert not config.inactive


def test_deceleration_defaults_follow_the_acceleration_settings() -> None:
    config = parse_filter_params(
        {
            "use_control": True,
            "control_config": AXES,
            "sensor_timeout": 0.3,
            "acceleration_limits": [1.3, 0, 0, 0, 0, 3.4],
            "acceleration_gains": [0.8, 0, 0, 0, 0, 0.9],
            "stamped_control": True,
        }
    )
    control = config.control
    assert control is not None
    assert control.timeout == 0.3
    assert control.deceleration_limits == (1.3, 0.0, 0.0, 0.0, 0.0, 3.4)
    assert control.deceleration_gains == (0.8, 0.0, 0.0, 0.0, 0.0, 0.9)
    assert control.stamped is True


def test_without_use_control_there_is_no_control_term() -> None:
    config = parse_filter_params({"control_config": AXES, "control_timeout": 0.2})
    assert config.control is None
    assert config.inactive["control_timeout"] == 0.2


@pytest.mark.parametrize(
    ("params", "message"),
    [
        ({}, r"'control_config' parameter must be a list of 6 booleans .*Got none"),
        ({"control_config": AXES[:5]}, r"'control_config' parameter must be a list of 6 "
         r"booleans\. Got 5 values\."),
        ({"control_config": [1, 0, 0, 0, 0, 1]}, r"'control_config' parameter must be a list of "
         r"6 booleans; entry 0 is the int 1"),
        ({"control_timeout": -0.1}, r"'control_timeout' parameter must be at least 0\. Got -0\.1"),
        ({"control_timeout": math.nan}, r"'control_timeout' parameter must be a finite number"),
        ({"stamped_control": "yes"}, r"'stamped_control' parameter must be a boolean"),
        ({"acceleration_limits": [1.3, 0, 0, 0, 3.4]}, r"'acceleration_limits' parameter must "
         r"be a list of 6 numbers\. Got 5 values\."),
        ({"acceleration_limits": [1.3, 0, 0, 0, 0, -3.4]}, r"'acceleration_limits' parameter "
         r"must be a list of 6 numbers >= 0; entry 5 \(vyaw\) is -3\.4\."),
        ({"deceleration_limits": [1.3, 0, 0, 0, 0, math.inf]}, r"'deceleration_limits' "
         r"parameter must be a list of 6 numbers; entry 5 is inf, which is not finite"),
        ({"acceleration_gains": [0.8, 0, 0, 0, 0, "0.9"]}, r"'acceleration_gains' parameter "
         r"must be a list of 6 numbers; entry 5 is the str '0\.9'"),
        ({"deceleration_gains": [-1.0, 0, 0, 0, 0, 1.0]}, r"'deceleration_gains' parameter "
         r"must be a list of 6 numbers >= 0; entry 0 \(vx\) is -1\."),
    ],
)  # fmt: skip
def test_control_parameters_are_checked_strictly(params: dict[str, object], message: str) -> None:
    full: dict[str, object] = {"use_control": True, "control_config": AXES, **params}
    if not params:
        del full["control_config"]
    with pytest.raises(ConfigError, match=message):
        parse_filter_params(full, source="ekf.yaml")
