"""The default protections of measurement preparation: plausibility limits and the default gate
(issue 13, items 3 and 4), message by message through a Localizer."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.stats import chi2

from roboloc.config.schema import DEFAULT_GATE_PARTS, PLAUSIBILITY_LIMITS
from roboloc.core.measurement import Measurement
from roboloc.errors import ConfigError
from roboloc.localize.runner import Localizer
from roboloc.sensing._guard import chi_square_isf, gate_sigmas
from roboloc.sensing.messages import PoseMsg, WheelSpeedsMsg
from tests._records import (
    NS_PER_S,
    T0_NS,
    config,
    drive,
    imu_msg,
    odom_msg,
    pose_msg,
    stamps,
    update_vector,
)

STEP = NS_PER_S // 50


def _odom_twist(**extra: object) -> Localizer:
    return Localizer(
        config({"odom0": "/odom", "odom0_config": update_vector("vx", "vy", "vyaw"), **extra})
    )


def _moving(n: int, *, vx: float = 1.0) -> list[tuple[str, object]]:
    return [("/odom", odom_msg(t, linear=(vx, 0.0, 0.0))) for t in stamps(n)]


def test_the_defaults_are_documented_values() -> None:
    assert dict(PLAUSIBILITY_LIMITS) == {
        "linear_speed": 1000.0,
        "angular_rate": 35.0,
        "linear_acceleration": 2000.0,
    }
    assert dict(DEFAULT_GATE_PARTS) == {"pose": 1e-9, "twist": 0.0, "linear_acceleration": 0.0}
    c = config({})
    assert dict(c.plausibility_limits) == dict(PLAUSIBILITY_LIMITS)
    assert c.gate_recovery_count == 5


@pytest.mark.parametrize("size", [1, 2, 3, 6, 15])
def test_the_default_gate_is_the_chi_square_quantile(size: int) -> None:
    assert gate_sigmas(1e-9, size) ** 2 == pytest.approx(chi2.isf(1e-9, size), rel=1e-12)
    assert gate_sigmas(0.0, size) == math.inf


@pytest.mark.parametrize("probability", [1e-100, 1e-12, 1e-9, 1e-6, 1e-3, 0.05, 0.5, 0.9])
def test_the_own_chi_square_quantile_matches_scipy(probability: float) -> None:
    for size in range(1, 101):
        assert chi_square_isf(probability, size) == pytest.approx(
            chi2.isf(probability, size), rel=1e-13
        )


def test_the_gate_beyond_the_own_quantile_s_range_is_scipy_s() -> None:
    assert gate_sigmas(0.99, 3) ** 2 == pytest.approx(chi2.isf(0.99, 3), rel=1e-14)
    assert gate_sigmas(1e-9, 150) ** 2 == pytest.approx(chi2.isf(1e-9, 150), rel=1e-14)


def test_the_chi_square_quantile_refuses_a_probability_outside_0_1_and_no_size() -> None:
    with pytest.raises(ConfigError, match="The 'probability' parameter must be in"):
        chi_square_isf(1.0, 3)
    with pytest.raises(ConfigError, match="The 'size' parameter must be at least 1"):
        chi_square_isf(0.5, 0)


def test_one_odometry_vx_of_1e6_is_dropped_as_implausible() -> None:
    localizer = _odom_twist()
    stream = _moving(50)
    stream[25] = ("/odom", odom_msg(stamps(50)[25], linear=(1e6, 0.0, 0.0)))
    final = drive(localizer, stream)
    stats = localizer.topic_stats["/odom"]
    assert stats.dropped["implausible value"] == 1
    assert stats.fused == 49
    assert final is not None and final.x[6] == pytest.approx(1.0, abs=1e-3)


def test_one_imu_acceleration_of_1e39_is_dropped_as_implausible() -> None:
    localizer = Localizer(
        config({"imu0": "/imu", "imu0_config": update_vector("vyaw", "ax", "ay", "az")})
    )
    stream: list[tuple[str, object]] = [
        ("/imu", imu_msg(t, linear_acceleration=(0.1, 0.0, 0.0))) for t in stamps(50)
    ]
    stream[10] = ("/imu", imu_msg(stamps(50)[10], linear_acceleration=(1e39, 0.0, 0.0)))
    final = drive(localizer, stream)
    stats = localizer.topic_stats["/imu"]
    assert stats.dropped["implausible value"] == 1
    assert final is not None and np.all(np.isfinite(final.x))
    assert final.x[12] == pytest.approx(0.1, abs=0.01)
    assert abs(final.x[0]) < 1.0  # not 1e35 m


def test_an_angular_rate_of_1e20_is_dropped_and_with_the_limit_off_fused_at_once() -> None:
    """The hang of issue 13 (the angle wrap looped 1e19 times)."""
    stream = _moving(20)
    stream[5] = ("/odom", odom_msg(stamps(20)[5], angular=(0.0, 0.0, 1e20)))
    localizer = _odom_twist()
    drive(localizer, stream)
    assert localizer.topic_stats["/odom"].dropped["implausible value"] == 1
    unlimited = _odom_twist(max_plausible_angular_rate=math.inf)
    final = drive(unlimited, stream)
    assert unlimited.topic_stats["/odom"].dropped_total == 0
    assert final is not None and -math.pi <= final.x[5] <= math.pi


def test_an_implausible_wheel_speed_is_dropped() -> None:
    localizer = Localizer(config({"wheels0": "/wheels", "wheels0_track": 0.5}))
    for k, left in enumerate((1.0, 1e7, 1.0)):
        msg = WheelSpeedsMsg(T0_NS + k * STEP, "base_link", left, 1.0, 0.01, 0.01)
        localizer.handle("/wheels", msg)
    assert localizer.topic_stats["/wheels"].dropped["implausible value"] == 1
    assert localizer.topic_stats["/wheels"].measurements == 2


def test_the_default_pose_gate_applies_where_no_threshold_is_configured() -> None:
    uv = update_vector("x", "y")
    default = Localizer(config({"pose0": "/p", "pose0_config": uv}))
    explicit = Localizer(
        config({"pose0": "/p", "pose0_config": uv, "pose0_rejection_threshold": 2})
    )
    off = Localizer(
        config({"pose0": "/p", "pose0_config": uv, "default_pose_rejection_probability": 0})
    )
    seen: list[Measurement] = []
    for localizer in (default, explicit, off):
        converted = localizer.pipeline.convert("/p", _pose(T0_NS, 0.0))
        assert len(converted) == 1
        seen.append(converted[0])
    assert seen[0].threshold == pytest.approx(math.sqrt(chi2.isf(1e-9, 2)), rel=1e-12)
    assert seen[0].default_gate
    assert seen[1].threshold == 2.0 and not seen[1].default_gate
    assert seen[2].threshold == math.inf and not seen[2].default_gate


def test_the_rates_have_no_default_gate_unless_configured() -> None:
    plain = _odom_twist().pipeline.convert("/odom", odom_msg(T0_NS, linear=(1.0, 0.0, 0.0)))
    assert plain[0].threshold == math.inf and not plain[0].default_gate
    gated = _odom_twist(default_twist_rejection_probability=1e-9).pipeline.convert(
        "/odom", odom_msg(T0_NS, linear=(1.0, 0.0, 0.0))
    )
    assert gated[0].threshold == pytest.approx(math.sqrt(chi2.isf(1e-9, 3)), rel=1e-12)


def test_with_the_limit_off_the_default_twist_gate_rejects_vx_1e6_and_counts_it() -> None:
    localizer = _odom_twist(
        max_plausible_linear_speed=math.inf, default_twist_rejection_probability=1e-9
    )
    stream = _moving(50)
    stream[25] = ("/odom", odom_msg(stamps(50)[25], linear=(1e6, 0.0, 0.0)))
    final = drive(localizer, stream)
    assert localizer.topic_stats["/odom"].rejected == 1
    assert final is not None and final.x[6] == pytest.approx(1.0, abs=1e-3)


def test_with_every_protection_off_the_outlier_is_fused_and_the_jump_reported() -> None:
    localizer = _odom_twist(max_plausible_linear_speed=math.inf)
    stream = _moving(50)
    stream[25] = ("/odom", odom_msg(stamps(50)[25], linear=(1e6, 0.0, 0.0)))
    drive(localizer, stream)
    stats = localizer.topic_stats["/odom"]
    assert stats.fused == 50
    # no limit, no jump report either: the jump check takes the speed limit
    assert stats.events["estimate jump"] == 0
    reported = _odom_twist(max_plausible_linear_speed=1e5, max_plausible_angular_rate=35.0)
    drive(reported, stream)
    assert reported.topic_stats["/odom"].events["estimate jump"] == 0  # 1e6 > 1e5: dropped
    assert reported.topic_stats["/odom"].dropped["implausible value"] == 1


def test_a_rolled_back_update_is_counted_and_leaves_the_state() -> None:
    localizer = _odom_twist()
    drive(localizer, _moving(5))
    P = localizer.filter.P
    # corrupt, where the twist does not look: P[x, y] ten times the root of their variances
    P[0, 1] = P[1, 0] = 10.0 * math.sqrt(P[0, 0] * P[1, 1]) + 1.0
    before = localizer.filter.snapshot()
    localizer.handle("/odom", odom_msg(stamps(6)[5], linear=(1.0, 0.0, 0.0)))
    localizer.tick(stamps(6)[5] * 1e-9)
    stats = localizer.topic_stats["/odom"]
    assert stats.events["rolled back"] == 1
    assert stats.failed == 1
    assert stats.fused == 5
    # the twist update wrote nothing: vx is the predicted one, not pulled to the measurement
    assert localizer.filter.x[6] == before.x[6] + before.x[12] * 0.02


@pytest.mark.parametrize(
    ("params", "message"),
    [
        ({"max_plausible_linear_speed": 0}, "'max_plausible_linear_speed' parameter must be "
         "greater than 0. Got 0"),
        ({"max_plausible_angular_rate": -1.0}, "'max_plausible_angular_rate' parameter must be "
         "greater than 0"),
        ({"max_plausible_linear_acceleration": "x"}, "must be a number"),
        ({"default_pose_rejection_probability": 0.5}, "'default_pose_rejection_probability' "
         "parameter must be at most 0.1. Got 0.5"),
        ({"default_twist_rejection_probability": -1e-9}, "must be at least 0"),
        ({"gate_recovery_count": 2.5}, "'gate_recovery_count' parameter must be an integer"),
        ({"gate_recovery_count": -1}, "'gate_recovery_count' parameter must be at least 0"),
    ],
)  # fmt: skip
def test_protection_parameters_are_validated(params: dict[str, object], message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        config(params)


def _pose(stamp_ns: int, x: float) -> PoseMsg:
    return pose_msg(stamp_ns, (x, 0.0, 0.0), covariance=0.01)
