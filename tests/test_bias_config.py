"""Bias states from the configuration: keys, checks, pipeline models, runner, summary."""

from __future__ import annotations

import dataclasses
import math
import re
from pathlib import Path

import numpy as np
import pytest

from roboloc.commands.run import format_summary
from roboloc.config import parse_filter_params
from roboloc.core.ekf import Ekf
from roboloc.core.layout import BiasState
from roboloc.core.models import RangeToBeacon
from roboloc.core.state import STATE_SIZE, StateIndex
from roboloc.core.ukf import Ukf
from roboloc.errors import ConfigError
from roboloc.io import write_records
from roboloc.localize.runner import Localizer, build_filter, run_log
from roboloc.sensing.messages import RangeObservationMsg
from tests._records import NS_PER_S, T0_NS, odom_msg

BEACONS = {"a": (0.0, 0.0), "b": (6.0, 0.0), "c": (6.0, 5.0), "d": (0.0, 5.0)}
N = STATE_SIZE


@pytest.fixture
def beacon_map(tmp_path: Path) -> Path:
    path = tmp_path / "beacons.yaml"
    path.write_text("".join(f"{k}: [{x}, {y}]\n" for k, (x, y) in BEACONS.items()), "utf-8")
    return path


def _params(map_path: Path, **extra: object) -> dict[str, object]:
    params: dict[str, object] = {
        "frequency": 20,
        "two_d_mode": True,
        "world_frame": "map",
        "odom0": "/odom",
        "odom0_config": [False] * 6 + [True, True, False, False, False, True] + [False] * 3,
        "range0": "/uwb",
        "range0_map": str(map_path),
        "range0_planar": True,
        "initial_state": [3.0, 1.0] + [0.0] * 13,
        "initial_estimate_covariance": [0.25, 0.25, 1e-9, 1e-9, 1e-9, 0.01] + [0.1] * 9,
    }
    params.update(extra)
    return params


def test_bias_keys_become_bias_states(beacon_map: Path) -> None:
    config = parse_filter_params(
        _params(
            beacon_map,
            range0_estimate_bias=True,
            range0_bias=0.2,
            range0_bias_variance=4.0,
            range0_estimate_scale=True,
            odom0_estimate_yaw_rate_bias=True,
            odom0_yaw_rate_bias_noise=1e-6,
        )
    )
    # sensors in kind order (odom before range); per range sensor: offset, then scale
    assert config.bias_states == (
        BiasState("odom0_yaw_rate_bias", initial=0.0, variance=1e-4, noise=1e-6),
        BiasState("range0_bias", initial=0.2, variance=4.0, noise=1e-6),
        BiasState("range0_scale", initial=0.0, variance=0.01, noise=1e-8),
    )
    assert [config.bias_index(n) for n in ("odom0_yaw_rate_bias", "range0_scale")] == [15, 17]
    with pytest.raises(
        ConfigError, match=r"No bias state 'range1_bias' is estimated \(bias states: odom0"
    ):
        config.bias_index("range1_bias")
    per_beacon = parse_filter_params(
        _params(beacon_map, range0_estimate_bias=True, range0_bias_per_beacon=True)
    )
    assert [b.name for b in per_beacon.bias_states] == [f"range0_bias_{k}" for k in BEACONS]
    plain = parse_filter_params(_params(beacon_map, range0_bias=0.3))
    assert plain.bias_states == () and plain.sensor("range0").bias == 0.3


@pytest.mark.parametrize(
    ("extra", "match"),
    [
        (
            {"range0_estimate_bias": True, "range0_bias_variance": -1.0},
            r"The 'range0_bias_variance' parameter must be greater than 0. Got -1",
        ),
        (
            {"range0_estimate_bias": True, "range0_bias_variance": 0},
            r"'range0_bias_variance' parameter must be greater than 0",
        ),
        (
            {"range0_estimate_bias": True, "range0_bias_noise": -1e-3},
            r"'range0_bias_noise' parameter must be at least 0",
        ),
        ({"range0_estimate_bias": 1}, r"'range0_estimate_bias' parameter must be"),
        (
            {"range0_bias_variance": 1.0},
            r"'range0_bias_variance' parameter only applies to an estimated bias: "
            r"set 'range0_estimate_bias' to true",
        ),
        ({"range0_scale": 0.05}, r"'range0_scale' parameter only applies to an estimated bias"),
        (
            {"odom0_yaw_rate_bias": 0.01},
            r"'odom0_yaw_rate_bias' parameter only applies to an estimated bias",
        ),
        (
            {"range0_bias_per_beacon": True},
            r"'range0_bias_per_beacon' parameter needs 'range0_estimate_bias: true'",
        ),
        (
            {"range0_estimate_yaw_rate_bias": True},
            r"Unknown parameter 'range0_estimate_yaw_rate_bias'.* range sensors take:",
        ),
        (
            {"imu0": "/imu", "imu0_estimate_bias": True},
            r"Unknown parameter 'imu0_estimate_bias'.* imu sensors take:",
        ),
        (
            {"odom0_estimate_bias": True},
            r"Unknown parameter 'odom0_estimate_bias'.* "
            r"Did you mean 'odom0_estimate_yaw_rate_bias'",
        ),
        (
            {"odom0_estimate_yaw_rate_bias": True, "odom0_config": [True] * 6 + [False] * 9},
            r"'odom0' estimates a yaw-rate bias .* set entry 12 \(vyaw\) of 'odom0_config' to true",
        ),
    ],
)
def test_bad_bias_settings_are_config_errors(
    beacon_map: Path, extra: dict[str, object], match: str
) -> None:
    with pytest.raises(ConfigError, match=match):
        parse_filter_params(_params(beacon_map, **extra))


def test_both_filters_carry_the_bias_states(beacon_map: Path) -> None:
    config = parse_filter_params(
        _params(beacon_map, filter_type="ukf", range0_estimate_bias=True, range0_bias=0.2)
    )
    ukf = build_filter(config)
    assert isinstance(ukf, Ukf) and ukf.weights.n == N + 1
    ekf = build_filter(dataclasses.replace(config, filter_type="ekf"))
    assert isinstance(ekf, Ekf)
    for filt in (ukf, ekf):
        assert filt.size == N + 1 and filt.x[N] == 0.2 and filt.P[N, N] == 1.0
        assert filt.biases == config.bias_states


def test_the_pipeline_wires_models_and_measurements_to_the_bias_states(beacon_map: Path) -> None:
    config = parse_filter_params(
        _params(
            beacon_map,
            range0_estimate_bias=True,
            range0_estimate_scale=True,
            odom0_estimate_yaw_rate_bias=True,
        )
    )
    loc = Localizer(config)
    [reading] = loc.pipeline.convert_model("/uwb", RangeObservationMsg(T0_NS, "", "b", 3.0, 0.04))
    assert isinstance(reading.model, RangeToBeacon)
    assert (reading.model.bias_index, reading.model.scale_index, reading.model.bias) == (
        16,
        17,
        0.0,
    )
    [twist] = loc.pipeline.convert(
        "/odom", odom_msg(T0_NS, linear=(0.5, 0, 0), angular=(0, 0, 0.2))
    )
    vyaw_row = twist.indices.tolist().index(StateIndex.VYAW)
    assert twist.biases == ((vyaw_row, 15, 1.0),)
    plain = Localizer(parse_filter_params(_params(beacon_map)))
    [twist] = plain.pipeline.convert("/odom", odom_msg(T0_NS, angular=(0, 0, 0.2)))
    assert twist.biases == ()


def _circle_log(path: Path, *, yaw_rate_bias: float, range_bias: float, steps: int = 600) -> None:
    rng = np.random.default_rng(3)
    v, w, dt = 0.5, 0.25, 0.1
    x, y, yaw = 3.0, 1.0, 0.0
    items: list[tuple[str, int, object]] = []
    for k in range(steps):
        stamp = T0_NS + k * int(dt * NS_PER_S)
        measured_w = w + yaw_rate_bias + rng.normal(0.0, 0.01)
        odom = odom_msg(stamp, linear=(v + rng.normal(0.0, 0.01), 0, 0), angular=(0, 0, measured_w),
                        twist_covariance=1e-4)  # fmt: skip
        items.append(("/odom", stamp, odom))
        bid = "abcd"[k % 4]
        bx, by = BEACONS[bid]
        r = math.hypot(x - bx, y - by) + range_bias + rng.normal(0.0, 0.05)
        items.append(("/uwb", stamp + 1, RangeObservationMsg(stamp + 1, "tag", bid, r, 0.0025)))
        x += v * math.cos(yaw) * dt
        y += v * math.sin(yaw) * dt
        yaw += w * dt
    write_records(path, items)


@pytest.mark.parametrize("filter_type", ["ekf", "ukf"])
def test_a_run_estimates_a_yaw_rate_bias_and_a_range_bias(
    tmp_path: Path, beacon_map: Path, filter_type: str
) -> None:
    log = tmp_path / "log.mcap"
    _circle_log(log, yaw_rate_bias=0.05, range_bias=0.3)
    config = parse_filter_params(
        _params(
            beacon_map,
            filter_type=filter_type,
            range0_estimate_bias=True,
            odom0_estimate_yaw_rate_bias=True,
            odom0_yaw_rate_bias_variance=0.01,  # a prior std of 0.1 rad/s: 0.05 is within it
            # a pose noise that lets the ranges show the heading drift (the default 0.05 m^2/s
            # lets the position absorb it)
            process_noise_covariance=[1e-3] * 6 + [0.05] * 6 + [1e-3] * 3,
        )
    )
    result = run_log(config, log)
    assert result.final is not None
    x = result.final.x
    assert x[config.bias_index("odom0_yaw_rate_bias")] == pytest.approx(0.05, abs=0.01)
    assert x[config.bias_index("range0_bias")] == pytest.approx(0.3, abs=0.05)
    assert x[StateIndex.VYAW] == pytest.approx(0.25, abs=0.02)
    sd = np.sqrt(np.diag(result.final.P))
    assert sd[config.bias_index("odom0_yaw_rate_bias")] < 0.1 / 5  # the prior's std was 0.1
    assert sd[config.bias_index("range0_bias")] < 1.0 / 10  # and 1
    summary = format_summary(result)
    pattern = r"estimated biases: odom0_yaw_rate_bias=0\.0\d+ \(std 0\.0\d+\), range0_bias=0\.3"
    assert re.search(pattern, summary)
    # without bias states: 15 variables and no bias line
    plain = run_log(parse_filter_params(_params(beacon_map, filter_type=filter_type)), log)
    assert plain.final is not None and plain.final.x.shape == (N,)
    assert "estimated biases" not in format_summary(plain)
