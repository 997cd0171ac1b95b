"""The adaptive-noise and divergence-recovery keys through a Localizer: parsed, validated,
reported in the run summary and the live diagnostics (issue 18; docs/adaptive.md)."""

from __future__ import annotations

import numpy as np
import pytest

from roboloc.commands.run import format_summary
from roboloc.config._adaptive import (
    DEFAULT_ADAPTIVE_NOISE,
    DEFAULT_ADAPTIVE_PROCESS_NOISE,
    DEFAULT_DIVERGENCE,
)
from roboloc.core.adaptive import AdaptiveNoise
from roboloc.errors import ConfigError
from roboloc.localize.runner import Localizer, LogPass
from tests._records import config, drive, odom_msg, pose_msg, stamps, update_vector

ODOM = {"odom0": "/odom", "odom0_config": update_vector("vx", "vy", "vyaw")}
FIXES = {"pose0": "/fix", "pose0_config": update_vector("x", "y")}


def test_the_defaults_are_the_documented_values_and_off() -> None:
    assert AdaptiveNoise(window=50, lower=0.1, upper=100.0) == DEFAULT_ADAPTIVE_NOISE
    assert AdaptiveNoise(window=200, lower=0.1, upper=10.0) == DEFAULT_ADAPTIVE_PROCESS_NOISE
    assert (DEFAULT_DIVERGENCE.window, DEFAULT_DIVERGENCE.probability) == (10, 1e-4)
    c = config(ODOM)
    assert c.sensors[0].adaptive_noise is None
    assert c.adaptive_process_noise is None and c.divergence is None
    assert Localizer(c).loop.adaptation is None


def test_the_keys_are_parsed() -> None:
    c = config(
        {
            **ODOM,
            "odom0_adaptive_noise": True,
            "odom0_adaptive_noise_window": 20,
            "odom0_adaptive_noise_bounds": [0.5, 30],
            "adaptive_process_noise": True,
            "adaptive_process_noise_bounds": [0.2, 5.0],
            "divergence_recovery": True,
            "divergence_window": 4,
            "divergence_probability": 1e-3,
        }
    )
    assert c.sensors[0].adaptive_noise == AdaptiveNoise(window=20, lower=0.5, upper=30.0)
    assert c.adaptive_process_noise == AdaptiveNoise(window=200, lower=0.2, upper=5.0)
    white = config({**ODOM, "adaptive_process_noise": True,
                    "adaptive_process_noise_estimator": "whiteness"})  # fmt: skip
    assert white.adaptive_process_noise is not None
    assert white.adaptive_process_noise.estimator == "whiteness"
    position = config({**ODOM, "adaptive_process_noise": True,
                       "adaptive_process_noise_estimator": "position"})  # fmt: skip
    assert position.adaptive_process_noise is not None
    assert position.adaptive_process_noise.estimator == "position"
    assert c.divergence is not None
    assert (c.divergence.window, c.divergence.probability) == (4, 1e-3)
    rows = config({**ODOM, "odom0_adaptive_noise": True,
                   "odom0_adaptive_noise_estimator": "rows"})  # fmt: skip
    assert rows.sensors[0].adaptive_noise == AdaptiveNoise(estimator="rows")


@pytest.mark.parametrize(
    ("params", "message"),
    [
        ({"odom0_adaptive_noise": 1}, "'odom0_adaptive_noise' parameter must be a boolean"),
        ({"odom0_adaptive_noise_window": 1}, "'odom0_adaptive_noise_window' parameter must be "
         "at least 2. Got 1"),
        ({"odom0_adaptive_noise_bounds": [1.0]}, "'odom0_adaptive_noise_bounds' parameter must "
         "be a list of 2 numbers"),
        ({"odom0_adaptive_noise_bounds": [2.0, 1.0]}, "'odom0_adaptive_noise_bounds' parameter "
         "must be two numbers 0 < lower <= upper. Got \\[2, 1\\]"),
        ({"adaptive_process_noise_bounds": [0.0, 1.0]}, "'adaptive_process_noise_bounds' "
         "parameter must be two numbers 0 < lower"),
        ({"adaptive_process_noise_estimator": "mean"}, "'adaptive_process_noise_estimator' "
         "parameter must be one of nis, whiteness, position. Got 'mean'"),
        ({"odom0_adaptive_noise_estimator": "position"}, "'odom0_adaptive_noise_estimator' "
         "parameter must be one of nis, rows. Got 'position'"),
        ({"adaptive_process_noise_estimator": "rows"}, "'adaptive_process_noise_estimator' "
         "parameter must be one of nis, whiteness, position. Got 'rows'"),
        ({"divergence_recovery": "yes"}, "'divergence_recovery' parameter must be a boolean"),
        ({"divergence_window": 0}, "'divergence_window' parameter must be at least 1"),
        ({"divergence_probability": 0.5}, "'divergence_probability' parameter must be at most "
         "0.1"),
        ({"odom0_adaptive_nois": True}, "odom0_adaptive_nois"),
    ],
)  # fmt: skip
def test_bad_values_are_refused(params: dict[str, object], message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        config({**ODOM, **params})


@pytest.mark.parametrize("two_d", [False, True])
def test_a_3x_noisier_odometry_is_scaled_and_reported(two_d: bool) -> None:
    """Odometry at 50 Hz reporting 0.02 m/s where its noise is 0.06 m/s, trusted fixes at
    5 Hz, a constant velocity the process noise allows for: the scale of odom0_twist ends
    near 9, in the summary and the diagnostics.  In two_d_mode the pinned variables measured
    with every message are not degrees of freedom (counted, they would pull the scale to 1/2)."""
    rng = np.random.default_rng(11)
    c = config(
        {
            **ODOM,
            **FIXES,
            "odom0_adaptive_noise": True,
            "adaptive_process_noise": True,
            "divergence_recovery": True,
            "process_noise_covariance": [1e-4] * 15,
            "two_d_mode": two_d,
        }
    )
    localizer = Localizer(c)
    stream: list[tuple[str, object]] = []
    for k, ns in enumerate(stamps(2500)):
        t = k * 0.02
        vx, vy, w = rng.normal(0.0, 0.06, 3)
        stream.append(("/odom", odom_msg(ns, linear=(1.0 + vx, vy, 0.0), angular=(0.0, 0.0, w),
                                         twist_covariance=0.02**2)))  # fmt: skip
        if k % 10 == 0:
            x, y = rng.normal(0.0, 0.3, 2)
            stream.append(("/fix", pose_msg(ns, (t + x, y, 0.0), covariance=0.09)))
    drive(localizer, stream)
    scales = localizer.noise_scales
    assert set(scales) == {"odom0_twist"}
    topic, value = scales["odom0_twist"]
    assert topic == "/odom" and value == pytest.approx(9.0, rel=0.2)
    assert localizer.process_noise_scale is not None
    report = localizer.adaptation_report()
    assert report["noise scale odom0_twist (/odom)"] == f"{value:.4g}"
    assert "process noise scale" in report and report["divergences recovered"] == "0"
    result = localizer.run_result(
        [], None, log_pass=LogPass(messages=len(stream), log_duration_s=50.0, data_duration_s=50.0),
        wall_s=1.0,
    )  # fmt: skip
    assert result.extra["noise_scales"] == {"odom0_twist": ("/odom", value)}
    text = format_summary(result)
    assert f"adaptive noise scales: /odom: odom0_twist x{value:.3g}; process noise x" in text


def test_a_kidnapped_fix_readmitted_by_the_gate_recovery_is_a_divergence() -> None:
    """Fixes under the default gate jump 20 m: rejected five times, re-admitted, and the
    position covariance inflated, so the estimate is back at once."""
    c = config({**FIXES, "divergence_recovery": True})
    localizer = Localizer(c)
    stream: list[tuple[str, object]] = []
    for k, ns in enumerate(stamps(110, rate_hz=5.0)):
        x = 0.0 if k < 100 else 20.0
        stream.append(("/fix", pose_msg(ns, (x, 0.0, 0.0), covariance=0.25)))
    final = drive(localizer, stream)
    assert final is not None and abs(final.x[0] - 20.0) < 0.5
    assert localizer.fusion_stats.readmitted == 1
    assert localizer.fusion_stats.divergences == 1
    assert localizer.topic_stats["/fix"].events["divergence"] == 1


def test_a_configured_gate_keeps_rejecting_a_jump() -> None:
    c = config({**FIXES, "pose0_rejection_threshold": 4.0, "divergence_recovery": True})
    localizer = Localizer(c)
    stream: list[tuple[str, object]] = []
    for k, ns in enumerate(stamps(120, rate_hz=5.0)):
        x = 0.0 if k < 100 else 20.0
        stream.append(("/fix", pose_msg(ns, (x, 0.0, 0.0), covariance=0.25)))
    final = drive(localizer, stream)
    assert final is not None and abs(final.x[0]) < 0.5
    assert localizer.fusion_stats.divergences == 0
    assert localizer.topic_stats["/fix"].rejected == 20
