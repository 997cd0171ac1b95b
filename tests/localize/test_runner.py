"""Localizer's composition points: a tree passed in, the estimate and outcome hooks, restart."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from roboloc.config import FilterConfig
from roboloc.core.fusion import AnyMeasurement
from roboloc.core.measurement import Outcome
from roboloc.core.state import STATE_SIZE, Gaussian
from roboloc.errors import FrameError
from roboloc.frames import Transform, TransformTree
from roboloc.io import write_estimates, write_records
from roboloc.localize.runner import Localizer, LogPass, RunResult, run_log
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


UPDATE = update_vector("x", "y", "yaw")


def _log(tmp_path: Path, n: int = 30) -> Path:
    path = tmp_path / "odom.mcap"
    write_records(
        path, [(ODOM, T0_NS + k * (NS_PER_S // 10), msg) for k, (_, msg) in enumerate(_odometry(n))]
    )
    return path


def test_run_log_streams_every_estimate_to_a_sink_and_keeps_none(tmp_path: Path) -> None:
    log = _log(tmp_path)
    kept = run_log(_config(), log)
    streamed: list[Gaussian] = []
    result = run_log(_config(), log, sink=streamed.append)
    assert result.estimates == [] and result.estimate_count == len(streamed) > 20
    assert kept.estimate_count == len(kept.estimates) == len(streamed)
    for a, b in zip(kept.estimates, streamed, strict=True):
        assert a.stamp == b.stamp
        np.testing.assert_array_equal(a.x, b.x)
    assert result.final is not None and kept.final is not None
    np.testing.assert_array_equal(result.final.x, kept.final.x)


def test_roboloc_run_streams_its_output_and_keeps_no_estimate(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    import roboloc.localize.runner as runner
    from roboloc.cli import main

    log = _log(tmp_path)
    cfg = tmp_path / "ekf.yaml"
    cfg.write_text(yaml.safe_dump({"frequency": 20, "odom0": ODOM, "odom0_config": UPDATE}))
    results: list[RunResult] = []

    def recording_run_log(*args: Any, **kwargs: Any) -> RunResult:
        results.append(run_log(*args, **kwargs))
        return results[-1]

    monkeypatch.setattr(runner, "run_log", recording_run_log)
    for suffix in (".tum", ".csv"):
        out = tmp_path / f"out{suffix}"
        assert main(["run", str(cfg), "--bag", str(log), "--output", str(out)]) == 0
        written = results[-1]
        assert written.estimates == [] and written.estimate_count > 20
        assert f"wrote {written.estimate_count} estimates to {out}" in capsys.readouterr().out
        # the file is the one the kept estimates give
        kept = run_log(_config(), log).estimates
        write_estimates(
            tmp_path / f"kept{suffix}", kept, world_frame="odom", base_link_frame="base_link"
        )
        assert out.read_bytes() == (tmp_path / f"kept{suffix}").read_bytes()


def test_roboloc_run_that_fuses_nothing_writes_no_output(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from roboloc.cli import main

    path = tmp_path / "zero.mcap"
    write_records(path, [(ODOM, 5, odom_msg(0))])  # a zero stamp: dropped
    cfg = tmp_path / "ekf.yaml"
    cfg.write_text(yaml.safe_dump({"frequency": 20, "odom0": ODOM, "odom0_config": UPDATE}))
    out = tmp_path / "out.tum"
    assert main(["run", str(cfg), "--bag", str(path), "--output", str(out)]) != 0
    assert "No measurement" in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ekf.yaml", "zero.mcap"]
