"""LiveLocalizer: late messages, enable/toggle/reset/set_pose, the REP-105 transforms."""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np
import pytest

from roboloc.config import FilterConfig
from roboloc.core.state import Gaussian
from roboloc.errors import ConfigError, DataError, FrameError
from roboloc.frames import Transform, map_from_odom, quaternion_from_rpy, world_from_base
from roboloc.localize.live import SET_POSE_VARIANCE, LiveLocalizer, warm_up
from roboloc.localize.runner import Localizer
from roboloc.sensing.messages import PoseMsg, PoseWithCovariance

from .._records import (
    NS_PER_S,
    T0_NS,
    Item,
    config,
    drive,
    imu_msg,
    odom_msg,
    pose_msg,
    update_vector,
)

ODOM, IMU = "/odom", "/imu"


def _config(**extra: object) -> FilterConfig:
    params: dict[str, object] = {
        "frequency": 50,
        "sensor_timeout": 0.1,
        "odom0": ODOM,
        "odom0_config": update_vector("vx", "vy", "vyaw"),
        "imu0": IMU,
        "imu0_config": update_vector("yaw", "vyaw", "ax"),
    }
    params.update(extra)
    return config(params)


def _stream(n: int = 150) -> list[tuple[int, Item]]:
    """(log time ns, (topic, record)): odometry and IMU at 50 Hz, turning and speeding up."""
    out: list[tuple[int, Item]] = []
    step = NS_PER_S // 50
    for k in range(n):
        t = T0_NS + k * step
        v, w = 0.5 + 0.01 * k, 0.2 * math.sin(0.05 * k)
        yaw = 0.2 * k / 50
        out.append((t, (IMU, imu_msg(t, q_xyzw=quaternion_from_rpy(0.0, 0.0, yaw),
                                     angular_velocity=(0.0, 0.0, w),
                                     linear_acceleration=(0.5, 0.0, 0.0)))))  # fmt: skip
        out.append((t + 4_000_000, (ODOM, odom_msg(t + 4_000_000, linear=(v, 0.0, 0.0),
                                                   angular=(0.0, 0.0, w)))))  # fmt: skip
    return out


def _play(localizer: Localizer, stream: list[tuple[int, Item]], delay: Mapping[str, int]) -> None:
    """Deliver each message ``delay[topic]`` ns after its log time, ticking at 50 Hz between.

    A tick due at a message's arrival comes after it (the clock and the message arrive together).
    """
    arrivals = sorted(
        ((t + delay.get(item[0], 0), i, item) for i, (t, item) in enumerate(stream)),
        key=lambda a: (a[0], a[1]),
    )
    tick = arrivals[0][0]
    for arrival, _, (topic, record) in arrivals:
        while tick < arrival:
            localizer.tick(tick * 1e-9)
            tick += NS_PER_S // 50
        localizer.handle(topic, record)
    for _ in range(3):
        localizer.tick(tick * 1e-9)
        tick += NS_PER_S // 50


def _in_order(cfg: FilterConfig, stream: list[tuple[int, Item]]) -> Gaussian:
    final = drive(Localizer(cfg), [item for _, item in stream])
    assert final is not None
    return final


def test_late_messages_within_the_window_give_the_in_order_result() -> None:
    cfg, stream = _config(), _stream()
    live = LiveLocalizer(cfg, reorder_window=0.25)
    _play(live, stream, {ODOM: 30_000_000})  # odometry arrives 30 ms late
    assert live.loop.stats.replays > 50
    assert live.late_corrected == 0
    assert live.latest is not None
    expected = _in_order(cfg, stream)
    np.testing.assert_allclose(live.latest.x, expected.x, atol=1e-9)
    np.testing.assert_allclose(live.latest.P, expected.P, atol=1e-12)
    # every measurement is reported once, replays or not
    for topic in (ODOM, IMU):
        stats = live.diagnostics.stats(topic)
        assert stats.fused == stats.measurements > 0


def test_without_a_window_late_messages_are_fused_without_prediction() -> None:
    cfg, stream = _config(), _stream()
    live = LiveLocalizer(cfg, reorder_window=0.0)
    _play(live, stream, {ODOM: 30_000_000})
    assert live.loop.stats.replays == 0
    assert live.late_corrected > 100  # nearly every odometry message is late
    assert live.loop.stats.lagged_dropped == 0
    assert live.latest is not None and np.all(np.isfinite(live.latest.x))
    assert live.diagnostics.stats(ODOM).fused == live.diagnostics.stats(ODOM).measurements
    # close to, but not the same as, in-order fusion
    expected = _in_order(cfg, stream)
    gap = float(np.linalg.norm(live.latest.x[:2] - expected.x[:2]))
    assert 0.0 < gap < 0.05


def test_a_message_later_than_the_window_does_not_move_the_filter_time() -> None:
    cfg = _config()
    live = LiveLocalizer(cfg, reorder_window=0.05)
    odometry = [(t, item) for t, item in _stream(40) if item[0] == ODOM]
    _play(live, odometry, {})
    before = live.filter.last_measurement_time
    x_before = live.filter.x.copy()
    late_imu = imu_msg(T0_NS, q_xyzw=quaternion_from_rpy(0.0, 0.0, 0.1))  # 0.8 s late
    assert live.handle(IMU, late_imu) > 0
    live.tick(before)  # fused at the next tick, like every measurement
    assert live.late_corrected == 3  # its orientation, angular velocity, acceleration parts
    assert live.filter.last_measurement_time == before
    assert not np.array_equal(live.filter.x, x_before)  # it was fused


def test_in_order_live_equals_the_offline_localizer() -> None:
    cfg, stream = _config(), _stream()
    live = LiveLocalizer(cfg)
    final = drive(live, [item for _, item in stream])
    assert final is not None
    np.testing.assert_allclose(final.x, _in_order(cfg, stream).x, atol=1e-12)


@pytest.mark.parametrize("window", [-0.1, math.inf, math.nan])
def test_bad_reorder_window(window: float) -> None:
    with pytest.raises(ConfigError, match="reorder window must be a finite number"):
        LiveLocalizer(_config(), reorder_window=window)


def test_disabled_at_startup_until_enabled() -> None:
    live = LiveLocalizer(_config(disabled_at_startup=True))
    assert not live.enabled
    t = T0_NS
    assert live.handle(ODOM, odom_msg(t, linear=(1.0, 0.0, 0.0))) == 0
    assert live.diagnostics.stats(ODOM).dropped["filter disabled"] == 1
    assert live.tick(t * 1e-9) is None
    assert live.enable() is True
    assert live.enable() is False
    assert live.handle(ODOM, odom_msg(t + 10**7, linear=(1.0, 0.0, 0.0))) > 0
    estimate = live.tick((t + 10**7) * 1e-9)
    assert estimate is not None and estimate.x[6] == pytest.approx(1.0)


def test_toggle_holds_the_state_and_moves_its_time() -> None:
    live = LiveLocalizer(_config())
    stream = _stream(20)
    _play(live, stream, {})
    held = live.latest
    assert held is not None
    assert live.toggle(False) is True
    assert live.toggle(False) is False
    later = stream[-1][0] + NS_PER_S
    assert live.handle(ODOM, odom_msg(later, linear=(5.0, 0.0, 0.0))) == 0
    assert live.diagnostics.stats(ODOM).dropped["processing toggled off"] == 1
    estimate = live.tick(later * 1e-9)
    assert estimate is not None
    np.testing.assert_array_equal(estimate.x, held.x)
    assert estimate.stamp == pytest.approx(later * 1e-9)
    assert live.toggle(True) is True
    live.handle(ODOM, odom_msg(later + 10**7, linear=(5.0, 0.0, 0.0)))
    estimate = live.tick((later + 10**7) * 1e-9)
    assert estimate is not None
    # no prediction across the pause: only 10 ms of motion since the held state
    assert np.linalg.norm(estimate.x[:2] - held.x[:2]) < 0.2


def test_reset_forgets_everything() -> None:
    live = LiveLocalizer(_config())
    stream = _stream(20)
    _play(live, stream, {})
    assert live.filter.initialized
    live.reset()
    assert not live.filter.initialized
    assert live.latest is None
    assert len(live.loop) == 0
    assert live.tick(stream[-1][0] * 1e-9 + 1.0) is None
    # and starts again from the next message, even an older one
    first = stream[1][1][1]
    assert live.handle(ODOM, first) > 0


def _pose(stamp_ns: int, frame: str = "odom", **kwargs: object) -> PoseMsg:
    return pose_msg(stamp_ns, (2.0, -1.0, 0.5), rpy=(0.0, 0.0, 0.3), frame_id=frame, **kwargs)  # type: ignore[arg-type]


def test_set_pose_sets_the_state_and_ignores_older_messages() -> None:
    live = LiveLocalizer(_config())
    stream = _stream(30)
    _play(live, stream[:30], {})
    t = stream[29][0] + 10**6
    covariance = np.diag([0.1, 0.2, 0.3, 0.01, 0.02, 0.03])
    estimate = live.set_pose(_pose(t, covariance=covariance))
    np.testing.assert_allclose(estimate.x[:6], [2.0, -1.0, 0.5, 0.0, 0.0, 0.3], atol=1e-12)
    np.testing.assert_array_equal(estimate.x[6:], 0.0)
    np.testing.assert_allclose(estimate.P[:6, :6], covariance, atol=1e-15)
    np.testing.assert_allclose(np.diag(estimate.P)[6:], SET_POSE_VARIANCE)
    assert estimate.stamp == pytest.approx(t * 1e-9)
    assert live.handle(ODOM, odom_msg(t - 10**6, linear=(1.0, 0.0, 0.0))) == 0
    assert live.diagnostics.stats(ODOM).dropped["before set_pose"] == 1
    assert live.handle(ODOM, odom_msg(t + 10**7, linear=(1.0, 0.0, 0.0))) > 0
    after = live.tick((t + 10**7) * 1e-9)
    assert after is not None
    assert after.x[0] == pytest.approx(2.0, abs=0.05)  # moved on from the set pose


def test_set_pose_on_a_planar_state_takes_the_planar_part() -> None:
    live = LiveLocalizer(
        _config(state_variables=["x", "y", "yaw", "vx", "vy", "vyaw", "ax", "ay"], two_d_mode=True)
    )
    covariance = np.diag([0.1, 0.2, 0.3, 0.01, 0.02, 0.03])
    estimate = live.set_pose(_pose(T0_NS, covariance=covariance))
    assert estimate.layout.motion == ("x", "y", "yaw", "vx", "vy", "vyaw", "ax", "ay")
    np.testing.assert_allclose(estimate.x, [2.0, -1.0, 0.3] + [0.0] * 5, atol=1e-12)
    np.testing.assert_allclose(np.diag(estimate.P), [0.1, 0.2, 0.03] + [SET_POSE_VARIANCE] * 5)


def test_set_pose_in_another_frame_is_transformed() -> None:
    live = LiveLocalizer(_config())
    live.tree.add_static(
        "odom", "site", Transform.from_xyz_rpy(1.0, 0.0, 0.0, 0.0, 0.0, math.pi / 2)
    )
    covariance = np.diag([0.1, 0.4, 0.0, 0.0, 0.0, 0.0]) + 1e-6 * np.eye(6)
    estimate = live.set_pose(_pose(T0_NS, frame="site", covariance=covariance))
    # site (2, -1) -> odom: rotate by 90 degrees, shift by (1, 0)
    np.testing.assert_allclose(estimate.x[:2], [2.0, 2.0], atol=1e-12)
    assert estimate.x[5] == pytest.approx(0.3 + math.pi / 2)
    assert estimate.P[0, 0] == pytest.approx(0.4 + 1e-6)  # the variances swap axes
    assert estimate.P[1, 1] == pytest.approx(0.1 + 1e-6)


def test_set_pose_without_a_stamp_uses_now() -> None:
    live = LiveLocalizer(_config())
    estimate = live.set_pose(_pose(0), now=12.5)
    assert estimate.stamp == 12.5
    with pytest.raises(DataError, match="needs a stamp"):
        live.set_pose(_pose(0))


def test_set_pose_rejects_bad_input() -> None:
    live = LiveLocalizer(_config())
    with pytest.raises(DataError, match="NaN or infinite position"):
        live.set_pose(pose_msg(T0_NS, (math.nan, 0.0, 0.0)))
    with pytest.raises(DataError, match="negative variance"):
        live.set_pose(pose_msg(T0_NS, covariance=-1.0))
    asymmetric = np.eye(6)
    asymmetric[0, 1] = 0.5
    with pytest.raises(DataError, match="not symmetric"):
        live.set_pose(pose_msg(T0_NS, covariance=asymmetric))
    zero_q = PoseMsg(T0_NS, "odom", PoseWithCovariance(np.zeros(3), np.zeros(4), np.eye(6)))
    with pytest.raises(DataError, match="invalid orientation"):
        live.set_pose(zero_q)
    with pytest.raises(FrameError, match="'nowhere'"):
        live.set_pose(_pose(T0_NS, frame="nowhere"))
    assert not live.filter.initialized  # nothing was changed


def test_rep105_transforms() -> None:
    x = np.zeros(15)
    x[:6] = [3.0, 1.0, 0.2, 0.01, -0.02, 0.7]
    estimate = Gaussian(1.0, x, np.eye(15))
    map_from_base = world_from_base(estimate)
    np.testing.assert_allclose(map_from_base.translation, x[:3])
    np.testing.assert_allclose(map_from_base.rpy, x[3:6], atol=1e-12)
    odom_from_base = Transform.from_xyz_rpy(1.0, -2.0, 0.0, 0.0, 0.0, 0.4)
    map_to_odom = map_from_odom(estimate, odom_from_base)
    composed = map_to_odom @ odom_from_base
    np.testing.assert_allclose(composed.rotation, map_from_base.rotation, atol=1e-12)
    np.testing.assert_allclose(composed.translation, map_from_base.translation, atol=1e-12)


def test_warm_up_leaves_no_trace() -> None:
    cfg = _config(pose0="/pose", pose0_config=update_vector("x", "y"), twist0="/twist",
                  twist0_config=update_vector("vx"))  # fmt: skip
    warm_up(cfg)
    live = LiveLocalizer(cfg)
    assert not live.filter.initialized
    assert live.diagnostics.topics == {}
