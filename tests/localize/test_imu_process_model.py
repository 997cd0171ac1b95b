"""``process_model: imu`` through the configuration and the localizer: the keys and their
errors, the driving IMU's messages as prediction inputs, bad samples dropped and counted, the
fallback to the motion model warned."""

from __future__ import annotations

import logging
import math
from pathlib import Path

import numpy as np
import pytest

from roboloc.config import FilterConfig
from roboloc.core.ekf import Ekf
from roboloc.core.imu_ekf import ImuEkf
from roboloc.errors import ConfigError
from roboloc.localize.runner import Localizer, build_filter
from roboloc.localize.smooth import smooth_log

from .._records import NS_PER_S, T0_NS, config, drive, imu_msg, odom_msg, update_vector

G = 9.80665
IMU = "/imu/data"
ODOM = "/odom"


def _params(**extra: object) -> dict[str, object]:
    params: dict[str, object] = {
        "frequency": 50,
        "process_model": "imu",
        "imu0": IMU,
        "imu0_config": update_vector("vroll", "vpitch", "vyaw", "ax", "ay", "az"),
        "odom0": ODOM,
        "odom0_config": update_vector("vx", "vy", "vz"),
    }
    params.update(extra)
    return params


def _imu(k: int, **kwargs: object) -> tuple[str, object]:
    stamp = T0_NS + k * NS_PER_S // 100
    values: dict[str, object] = {
        "linear_acceleration": (0.0, 0.0, G),
        "orientation_covariance": -1.0,
        "angular_velocity_covariance": 1e-6,
        "linear_acceleration_covariance": 1e-4,
    }
    values.update(kwargs)
    return IMU, imu_msg(stamp, **values)  # type: ignore[arg-type]


def test_the_default_is_the_peers_model() -> None:
    cfg = config({"odom0": ODOM, "odom0_config": update_vector("vx")})
    assert cfg.process_model == "omni"
    assert type(build_filter(cfg)) is Ekf


def test_process_model_imu_builds_the_imu_driven_filter() -> None:
    cfg = config(_params(process_model_imu_timeout=0.5))
    assert (cfg.process_model, cfg.process_model_imu) == ("imu", "imu0")
    filt = build_filter(cfg)
    assert isinstance(filt, ImuEkf)
    assert filt.imu == "imu0" and filt.imu_timeout == 0.5 and filt.gravity == G
    assert cfg.process_model_imu_sample == "point" and not filt.interval_samples
    interval = config(_params(process_model_imu_sample="interval"))
    assert interval.process_model_imu_sample == "interval"
    built = build_filter(interval)
    assert isinstance(built, ImuEkf) and built.interval_samples


@pytest.mark.parametrize(
    ("extra", "match"),
    [
        ({"process_model": "ins"}, r"The 'process_model' parameter must be 'omni' or 'imu'"),
        ({"process_model": 3}, r"The 'process_model' parameter must be 'omni' or 'imu'"),
        ({"process_model_imu": "imu1"}, r"must name a configured IMU sensor .* Got 'imu1'"),
        ({"process_model_imu": "odom0"}, r"must name a configured IMU sensor"),
        ({"process_model_imu_timeout": 0}, r"'process_model_imu_timeout'"),
        (
            {"process_model_imu_sample": "mean"},
            r"The 'process_model_imu_sample' parameter must be 'point' or 'interval'. Got 'mean'",
        ),
        ({"process_model_imu_sample": 1}, r"'process_model_imu_sample'"),
        ({"filter_type": "ukf"}, r"'imu' is available for the EKF only"),
        (
            {
                "two_d_mode": True,
                "state_variables": ["x", "y", "yaw", "vx", "vy", "vyaw"],
                "imu0_config": update_vector("vyaw"),
                "odom0_config": update_vector("vx"),
            },
            r"'imu' needs the state variables .* without z roll pitch",
        ),
    ],
)
def test_bad_process_model_settings_are_refused(extra: dict[str, object], match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        config(_params(**extra))


def test_the_imu_model_needs_an_imu() -> None:
    params = _params()
    del params["imu0"], params["imu0_config"]
    with pytest.raises(ConfigError, match=r"'imu' needs an IMU sensor"):
        config(params)


def _localizer(**extra: object) -> tuple[Localizer, FilterConfig]:
    cfg = config(_params(**extra))
    return Localizer(cfg), cfg


def test_the_driving_imus_samples_drive_the_prediction_not_measure() -> None:
    localizer, _ = _localizer()
    # the odometry starts the filter level (a first IMU sample would level it by its reading)
    stream: list[tuple[str, object]] = [(ODOM, odom_msg(T0_NS, twist_covariance=1.0))]
    stream += [_imu(k, linear_acceleration=(0.2, 0.0, G)) for k in range(101)]
    final = drive(localizer, stream)
    assert final is not None
    stats = localizer.topic_stats[IMU]
    # one input a message, none of its twist or acceleration as measurements
    assert stats.read == 101 and stats.measurements == 101 and stats.fused == 101
    ax = final.layout.index("ax")
    assert final.x[ax] == pytest.approx(0.2, abs=1e-3)
    assert final.x[final.layout.index("vx")] > 0.1  # integrated, not measured


def test_bad_samples_are_dropped_and_counted_then_the_model_falls_back(
    caplog: pytest.LogCaptureFixture,
) -> None:
    localizer, _ = _localizer()
    stream = [_imu(k) for k in range(50)]
    stream.append(_imu(50, angular_velocity=(0.0, math.nan, 0.0)))
    stream.append(_imu(51, angular_velocity=(0.0, 0.0, 40.0)))
    stream += [_imu(k, linear_acceleration=(math.inf, 0.0, G)) for k in range(52, 90)]
    stream += [(ODOM, odom_msg(T0_NS + k * NS_PER_S // 100)) for k in range(90, 120, 5)]
    stream += [_imu(k) for k in range(120, 130)]
    with caplog.at_level(logging.WARNING):
        drive(localizer, stream)
    stats = localizer.topic_stats[IMU]
    assert stats.dropped["non-finite value"] == 39
    assert stats.dropped["absurd rate"] == 1
    assert stats.fused == 60
    filt = localizer.filter
    assert isinstance(filt, ImuEkf)
    assert filt.stats.fallbacks == 1 and not filt.stats.in_fallback
    assert "falls back to the motion model" in caplog.text
    assert filt.is_finite()


def test_a_reset_forgets_the_input() -> None:
    localizer, _ = _localizer()
    drive(localizer, [_imu(k) for k in range(10)])
    localizer.reset()
    assert isinstance(localizer.filter, ImuEkf)
    assert localizer.filter.last_sample is None
    drive(localizer, [_imu(k) for k in range(5)])  # the same stamps again: not "went back"
    assert localizer.topic_stats[IMU].fused == 15
    np.testing.assert_allclose(localizer.filter.x[:3], 0.0, atol=1e-9)


def test_smoothing_refuses_the_imu_driven_model(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="Smoothing needs the omni process model"):
        smooth_log(config(_params()), tmp_path / "none.bag")


def test_a_repeated_stamp_is_counted_once() -> None:
    localizer, _ = _localizer()
    drive(localizer, [_imu(0), _imu(1), _imu(1), _imu(2)])
    stats = localizer.topic_stats[IMU]
    assert stats.dropped["repeated timestamp"] == 1
    assert stats.fused == 3
