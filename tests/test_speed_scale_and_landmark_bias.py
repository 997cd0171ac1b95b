"""An odometry speed scale state and a landmark sensor's range offset state (issue 18, item 5).

Keys and their checks, the terms the pipeline builds, and constructed runs in which each state
converges to the truth within three of its standard deviations, in the EKF and the UKF.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from roboloc.config import parse_filter_params
from roboloc.core.layout import BiasState
from roboloc.core.models import RangeBearingToLandmark
from roboloc.core.state import StateIndex
from roboloc.errors import ConfigError, DataError
from roboloc.io import write_records
from roboloc.localize.runner import Localizer, run_log
from roboloc.localize.smooth import smooth_log
from roboloc.sensing.messages import LandmarkObservationMsg, RangeObservationMsg
from tests._records import NS_PER_S, T0_NS, odom_msg

MARKS = {"a": (0.0, 0.0), "b": (6.0, 0.0), "c": (6.0, 5.0), "d": (0.0, 5.0)}
_TWIST_ONLY = [False] * 6 + [True, True, False, False, False, True] + [False] * 3


@pytest.fixture
def mark_map(tmp_path: Path) -> Path:
    path = tmp_path / "marks.yaml"
    path.write_text("".join(f"{k}: [{x}, {y}]\n" for k, (x, y) in MARKS.items()), "utf-8")
    return path


def _params(map_path: Path, sensor: str, **extra: object) -> dict[str, object]:
    params: dict[str, object] = {
        "frequency": 20,
        "two_d_mode": True,
        "world_frame": "map",
        "odom0": "/odom",
        "odom0_config": _TWIST_ONLY,
        sensor: "/marks",
        f"{sensor}_map": str(map_path),
        "initial_state": [3.0, 1.0] + [0.0] * 13,
        "initial_estimate_covariance": [0.25, 0.25, 1e-9, 1e-9, 1e-9, 0.01] + [0.1] * 9,
        # a pose noise small enough for the ranges to show what the odometry gets wrong
        "process_noise_covariance": [1e-3] * 6 + [0.05] * 6 + [1e-3] * 3,
    }
    if sensor.startswith("range"):
        params[f"{sensor}_planar"] = True
    params.update(extra)
    return params


def test_the_keys_become_bias_states(mark_map: Path) -> None:
    config = parse_filter_params(
        _params(
            mark_map,
            "landmark0",
            odom0_estimate_scale=True,
            odom0_scale_noise=1e-7,
            landmark0_estimate_bias=True,
            landmark0_bias=0.1,
        )
    )
    assert config.bias_states == (
        BiasState("odom0_scale", initial=0.0, variance=0.01, noise=1e-7),
        BiasState("landmark0_bias", initial=0.1, variance=1.0, noise=1e-6),
    )
    fixed = parse_filter_params(_params(mark_map, "landmark0", landmark0_bias=0.2))
    assert fixed.bias_states == () and fixed.sensor("landmark0").bias == 0.2


@pytest.mark.parametrize(
    ("extra", "match"),
    [
        (
            {"odom0_estimate_sacle": True},
            r"Unknown parameter 'odom0_estimate_sacle'.* Did you mean 'odom0_estimate_scale'",
        ),
        (
            {"landmark0_estimate_bais": True},
            r"Unknown parameter 'landmark0_estimate_bais'.* "
            r"Did you mean 'landmark0_estimate_bias'",
        ),
        (
            {"odom0_scale_variance": 0.01},
            r"'odom0_scale_variance' parameter only applies to an estimated bias: "
            r"set 'odom0_estimate_scale' to true",
        ),
        ({"odom0_scale": 0.05}, r"'odom0_scale' parameter only applies to an estimated bias"),
        (
            {"odom0_estimate_scale": True, "odom0_scale_variance": 0.0},
            r"'odom0_scale_variance' parameter must be greater than 0",
        ),
        (
            {"odom0_estimate_scale": True, "odom0_config": [True] * 6 + [False] * 9},
            r"'odom0' estimates a speed scale .* set an entry of vx, vy, vz or vyaw",
        ),
        (
            {"landmark0_bias_noise": 1e-6},
            r"'landmark0_bias_noise' parameter only applies to an estimated bias: "
            r"set 'landmark0_estimate_bias' to true",
        ),
        (
            {"landmark0_estimate_bias": True, "landmark0_bias_per_beacon": True},
            r"Unknown parameter 'landmark0_bias_per_beacon'.* landmark sensors take:",
        ),
    ],
)
def test_bad_settings_are_config_errors(
    mark_map: Path, extra: dict[str, object], match: str
) -> None:
    with pytest.raises(ConfigError, match=match):
        parse_filter_params(_params(mark_map, "landmark0", **extra))


def test_the_pipeline_builds_the_scale_terms_and_the_offset_model(mark_map: Path) -> None:
    config = parse_filter_params(
        _params(
            mark_map,
            "landmark0",
            odom0_estimate_scale=True,
            odom0_estimate_yaw_rate_bias=True,
            landmark0_estimate_bias=True,
        )
    )
    scale, yaw_bias = config.bias_index("odom0_scale"), config.bias_index("odom0_yaw_rate_bias")
    loc = Localizer(config)
    [twist] = loc.pipeline.convert(
        "/odom", odom_msg(T0_NS, linear=(0.5, 0, 0), angular=(0, 0, 0.2))
    )
    rows = twist.indices.tolist()
    vx, vyaw = rows.index(StateIndex.VX), rows.index(StateIndex.VYAW)
    # vy reads 0: no scale term; vyaw carries the yaw-rate bias and the scale
    assert sorted(twist.biases) == sorted(
        ((vyaw, yaw_bias, 1.0), (vx, scale, 0.5), (vyaw, scale, 0.2))
    )
    msg = LandmarkObservationMsg(T0_NS, "cam", "b", 3.0, 0.1, 0.01, 0.001)
    [reading] = loc.pipeline.convert_model("/marks", msg)
    assert isinstance(reading.model, RangeBearingToLandmark)
    assert reading.model.bias_index == config.bias_index("landmark0_bias")
    x = np.zeros(config.layout.size)
    x[reading.model.bias_index] = 0.4
    J = reading.model.jacobian(x)
    assert J[0, reading.model.bias_index] == 1.0 and J[1, reading.model.bias_index] == 0.0
    assert reading.model.h(x)[0] == pytest.approx(6.0 + 0.4)


def test_a_landmark_model_checks_its_offset_state() -> None:
    with pytest.raises(DataError, match=r"bias_index of a RangeBearingToLandmark must be a bias"):
        RangeBearingToLandmark(np.zeros(3), bias_index=3)
    model = RangeBearingToLandmark(np.zeros(3), bias_index=16)
    with pytest.raises(DataError, match=r"using state 16 needs a state of more than 16"):
        model.h(np.zeros(16))


def _circle_log(
    path: Path, *, kind: str, speed_scale: float = 1.0, range_bias: float = 0.0
) -> None:
    """A robot on a circle in the square of four marks: odometry whose speeds read
    ``speed_scale`` times the truth, ranges (or ranges and bearings) ``range_bias`` long."""
    rng = np.random.default_rng(11)
    v, w, dt = 0.5, 0.25, 0.1
    x, y, yaw = 3.0, 1.0, 0.0
    items: list[tuple[str, int, object]] = []
    for k in range(900):
        stamp = T0_NS + k * int(dt * NS_PER_S)
        linear = (speed_scale * v + rng.normal(0.0, 0.01), 0.0, 0.0)
        angular = (0.0, 0.0, speed_scale * w + rng.normal(0.0, 0.01))
        items.append(("/odom", stamp, odom_msg(stamp, linear=linear, angular=angular,
                                               twist_covariance=1e-4)))  # fmt: skip
        mid = "abcd"[k % 4]
        mx, my = MARKS[mid]
        r = math.hypot(x - mx, y - my) + range_bias + rng.normal(0.0, 0.05)
        if kind == "range":
            msg: object = RangeObservationMsg(stamp + 1, "tag", mid, r, 0.0025)
        else:
            bearing = math.atan2(my - y, mx - x) - yaw + rng.normal(0.0, 0.01)
            msg = LandmarkObservationMsg(stamp + 1, "cam", mid, r, bearing, 0.0025, 1e-4)
        items.append(("/marks", stamp + 1, msg))
        x += v * math.cos(yaw) * dt
        y += v * math.sin(yaw) * dt
        yaw += w * dt
    write_records(path, items)


@pytest.mark.parametrize("filter_type", ["ekf", "ukf"])
@pytest.mark.parametrize("speed_scale", [1.05, 0.95])
def test_the_speed_scale_converges(
    tmp_path: Path, mark_map: Path, filter_type: str, speed_scale: float
) -> None:
    log = tmp_path / "log.mcap"
    _circle_log(log, kind="range", speed_scale=speed_scale)
    params = _params(mark_map, "range0", filter_type=filter_type, odom0_estimate_scale=True)
    config = parse_filter_params(params)
    result = run_log(config, log)
    assert result.final is not None
    i = config.bias_index("odom0_scale")
    truth = 1.0 - 1.0 / speed_scale  # the true speed is (1 - s) times the reading
    estimate, sd = result.final.x[i], math.sqrt(result.final.P[i, i])
    assert abs(estimate - truth) < 3.0 * sd
    assert sd < 0.1 / 5  # learnt: the prior's std was 0.1
    assert result.final.x[StateIndex.VX] == pytest.approx(0.5, abs=0.02)
    # without the state the filter keeps the reading's speed
    plain = run_log(parse_filter_params(_params(mark_map, "range0", filter_type=filter_type)), log)
    assert plain.final is not None
    assert abs(plain.final.x[StateIndex.VX] - 0.5) > abs(result.final.x[StateIndex.VX] - 0.5)


@pytest.mark.parametrize("filter_type", ["ekf", "ukf"])
def test_the_landmark_range_offset_converges(
    tmp_path: Path, mark_map: Path, filter_type: str
) -> None:
    log = tmp_path / "log.mcap"
    _circle_log(log, kind="landmark", range_bias=0.5)
    params = _params(mark_map, "landmark0", filter_type=filter_type, landmark0_estimate_bias=True)
    config = parse_filter_params(params)
    result = run_log(config, log)
    assert result.final is not None
    i = config.bias_index("landmark0_bias")
    estimate, sd = result.final.x[i], math.sqrt(result.final.P[i, i])
    assert abs(estimate - 0.5) < 3.0 * sd
    assert sd < 0.1


@pytest.mark.parametrize("method", ["rts", "batch"])
def test_the_smoothers_carry_the_speed_scale(tmp_path: Path, mark_map: Path, method: str) -> None:
    log = tmp_path / "log.mcap"
    _circle_log(log, kind="range", speed_scale=1.05)
    config = parse_filter_params(_params(mark_map, "range0", odom0_estimate_scale=True))
    i = config.bias_index("odom0_scale")
    smoothed = smooth_log(config, log, method=method)
    first = smoothed.estimates[0]
    # smoothed backwards, the first estimate knows the scale the whole log tells
    assert first.x.shape == (config.layout.size,)
    assert abs(first.x[i] - (1.0 - 1.0 / 1.05)) < 3.0 * math.sqrt(first.P[i, i])
    assert math.sqrt(first.P[i, i]) < 0.1 / 5
