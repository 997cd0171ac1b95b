"""Localizer's composition points: a tree passed in, the estimate and outcome hooks, restart."""

from __future__ import annotations

import numpy as np
import pytest

from roboloc.config import FilterConfig
from roboloc.core.fusion import AnyMeasurement
from roboloc.core.measurement import Outcome
from roboloc.core.state import STATE_SIZE, Gaussian
from roboloc.errors import FrameError
from roboloc.frames import Transform, TransformTree
from roboloc.localize.runner import Localizer, LogPass
from roboloc.sensing.messages import TransformMsg

from .._records import NS_PER_S, T0_NS, config, drive, odom_msg, update_vector

ODOM = "/odom"


def _config(**extra: object) -> FilterConfig:
    params: dict[str, object] = {
        "frequency": 20,
        "odom0": ODOM,
        "odom0_config": update_vector("x", "y", "yaw"),  # one measurement a message
    }
    params.update(extra)
    return config(params)


def _odometry(n: int) -> list[tuple[str, object]]:
    step = NS_PER_S // 10
    return [
        (ODOM, odom_msg(T0_NS + k * step, (0.1 * k, 0.0, 0.0), linear=(1.0, 0.0, 0.0)))
        for k in range(n)
    ]


def test_a_tree_passed_in_is_the_one_used_and_gets_the_static_transforms() -> None:
    tree = TransformTree()
    arm = Transform.from_xyz_rpy(0.2, 0.0, 0.5, 0.0, 0.0, 0.0)
    localizer = Localizer(_config(), tree=tree, static_transforms=[("base_link", "gps", arm)])
    assert localizer.tree is tree
    np.testing.assert_allclose(tree.lookup("base_link", "gps").translation, [0.2, 0.0, 0.5])
    localizer.add_transforms(
        [
            TransformMsg(
                T0_NS,
                "odom",
                "dock",
                np.array([1.0, 2.0, 0.0]),
                np.array([0.0, 0.0, 0.0, 1.0]),
                static=True,
            )
        ]
    )
    np.testing.assert_allclose(tree.lookup("odom", "dock").translation, [1.0, 2.0, 0.0])


def test_dynamic_transforms_are_looked_up_at_their_stamp() -> None:
    localizer = Localizer(_config())
    q = np.array([0.0, 0.0, 0.0, 1.0])
    t0 = T0_NS * 1e-9
    localizer.add_transforms(
        [
            TransformMsg(T0_NS, "map", "odom", np.array([0.0, 0.0, 0.0]), q, static=False),
            TransformMsg(T0_NS + NS_PER_S, "map", "odom", np.array([2.0, 0.0, 0.0]), q, False),
        ]
    )
    np.testing.assert_allclose(localizer.tree.lookup("map", "odom", t0 + 0.5).translation[0], 1.0)
    with pytest.raises(FrameError, match="map"):
        localizer.tree.lookup("map", "odom", t0 + 5.0)


def test_on_estimate_gets_every_newer_estimate_once() -> None:
    seen: list[Gaussian] = []
    localizer = Localizer(_config(), on_estimate=seen.append)
    final = drive(localizer, _odometry(20))
    assert final is not None and len(seen) > 10
    stamps = [e.stamp for e in seen]
    assert np.all(np.diff(stamps) > 0)
    assert seen[-1] is final or seen[-1].stamp >= final.stamp
    again = localizer.tick(stamps[-1])  # the same time: no newer estimate, nothing passed on
    assert again is not None and len(seen) == len(stamps)


def test_on_outcome_runs_after_the_counts() -> None:
    counted: list[int] = []
    localizer: Localizer

    def outcome(measurement: AnyMeasurement, result: Outcome) -> None:
        counted.append(localizer.topic_stats[measurement.topic].fused)

    localizer = Localizer(_config(), on_outcome=outcome)
    drive(localizer, _odometry(5))
    assert counted == [1, 2, 3, 4, 5]


def test_restart_keeps_the_counts_and_forgets_the_queue() -> None:
    localizer = Localizer(_config())
    drive(localizer, _odometry(6))
    processed = localizer.fusion_stats.processed
    assert processed == 6
    localizer.handle(*_odometry(7)[-1])
    assert len(localizer.loop) == 1
    localizer.restart()
    assert len(localizer.loop) == 0
    assert localizer.fusion_stats.processed == processed
    drive(localizer, [(ODOM, odom_msg(T0_NS + 2 * NS_PER_S, (0.7, 0.0, 0.0)))])
    assert localizer.fusion_stats.processed == processed + 1


def test_set_state_and_reset() -> None:
    localizer = Localizer(_config())
    x = np.zeros(STATE_SIZE)
    x[0] = 3.0
    estimate = localizer.set_state(x, np.eye(STATE_SIZE), 10.0)
    assert localizer.initialized and localizer.last_measurement_time == 10.0
    assert estimate.stamp == 10.0 and estimate.x[0] == 3.0
    localizer.reset()
    assert not localizer.initialized
    assert localizer.hold(20.0) is None


def test_hold_moves_the_state_time_but_not_the_state() -> None:
    localizer = Localizer(_config())
    x = np.zeros(STATE_SIZE)
    x[6] = 1.0  # moving: a prediction would change x
    localizer.set_state(x, np.eye(STATE_SIZE), 10.0)
    held = localizer.hold(12.0)
    assert held is not None and held.stamp == 12.0
    np.testing.assert_array_equal(held.x, x)
    assert localizer.hold(11.0) is not None and localizer.last_measurement_time == 12.0


def test_count_dropped_counts_a_read_and_a_reason() -> None:
    localizer = Localizer(_config())
    localizer.count_dropped(ODOM, "unreadable message", "a test")
    stats = localizer.topic_stats[ODOM]
    assert (stats.read, stats.dropped["unreadable message"]) == (1, 1)
    assert ODOM in localizer.sensors_by_topic
    assert localizer.sensors_by_topic[ODOM][0].name == "odom0"


def test_run_result_takes_the_counts_of_the_localizer() -> None:
    estimates: list[Gaussian] = []
    localizer = Localizer(_config(), on_estimate=estimates.append)
    final = drive(localizer, _odometry(8))
    result = localizer.run_result(estimates, final, log_pass=LogPass(8, 0.7, 0.9), wall_s=0.5)
    assert result.estimates is estimates and result.final is final
    assert result.fusion.processed == 8 and result.topics[ODOM].fused == 8
    assert (result.messages, result.data_duration_s, result.log_duration_s) == (8, 0.7, 0.9)
    assert result.realtime_factor == pytest.approx(1.4)
