"""Runs over damaged logs: cut short, flipped bits, bad /tf -- counted, never aborted."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from rosbags.highlevel import AnyReader

from roboloc.cli import EXIT_DATA, main
from roboloc.config import load_filter_config
from roboloc.io import write_records
from roboloc.localize.runner import Localizer, run_log
from roboloc.sensing.messages import TransformMsg
from roboloc.sim import get_scenario, simulate

CONFIG = "ros2_test_ekf_localization_node_bag2.yaml"
ODOM = "/jackal_velocity_controller/odom"
SIM_CONFIGS = Path(__file__).resolve().parents[2] / "examples" / "sim"
Q = np.array([0.0, 0.0, 0.0, 1.0])


def _cut_copy(source: Path, tmp_path: Path, fraction: float) -> Path:
    data = source.read_bytes()
    cut = tmp_path / f"cut{source.suffix}"
    cut.write_bytes(data[: int(len(data) * fraction)])
    return cut


@pytest.mark.integration
def test_run_on_a_truncated_real_bag_exits_0_with_the_counts(
    peer_data: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    cut = _cut_copy(peer_data / "test2.bag", tmp_path, 0.61)
    config = str(peer_data / "config" / CONFIG)
    assert main(["run", config, "--bag", str(cut)]) == 0
    out = capsys.readouterr().out
    assert "damaged log: cut.bag is damaged (it ends inside a record (cut short))" in out
    assert "salvaged" in out and "final t=" in out


@pytest.mark.integration
def test_run_on_a_log_with_nothing_usable_is_a_data_error(
    peer_data: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    cut = _cut_copy(peer_data / "test2.bag", tmp_path, 0.05)  # inside the first bz2 chunk
    config = str(peer_data / "config" / CONFIG)
    assert main(["run", config, "--bag", str(cut)]) == EXIT_DATA
    assert "is not in" in capsys.readouterr().err  # no topic of the config survived


def _simulated(tmp_path: Path, extra: tuple[tuple[str, int, object], ...] = ()) -> Path:
    """The first 3000 messages of a simulated run (and ``extra``) as a ROS 1 bag."""
    run = simulate(get_scenario("gradual_turns"), np.random.default_rng(3))
    items = sorted([*run.items[:3000], *extra], key=lambda item: item[1])
    path = tmp_path / "sim.bag"
    write_records(path, items)
    return path


def test_flipped_bits_cost_only_the_message(tmp_path: Path) -> None:
    log = _simulated(tmp_path)
    config = load_filter_config(SIM_CONFIGS / "gradual_turns.yaml")
    clean = run_log(config, log)
    with AnyReader([log]) as reader:
        raws = [bytes(raw) for c, _, raw in reader.messages() if c.topic == "/wheel/odom"]
    data = bytearray(log.read_bytes())
    for k in (10, 200):
        at = data.find(raws[k])
        data[at + 14] ^= 0x01  # the frame_id length: "expected 680 bytes of float64 ..."
    log.write_bytes(bytes(data))
    damaged = run_log(config, log)
    stats = damaged.topics["/wheel/odom"]
    assert stats.dropped["undecodable"] == 2
    assert stats.read == clean.topics["/wheel/odom"].read
    assert clean.final is not None and damaged.final is not None
    assert np.linalg.norm(damaged.final.x[:3] - clean.final.x[:3]) < 0.05


def test_bad_transforms_on_tf_are_dropped_and_counted(tmp_path: Path) -> None:
    start = 1_000_000_000_000
    stamp = start + 2_000_000_000
    bad = [
        TransformMsg(stamp, "odom", "x1", np.zeros(3), np.array([np.nan, 0.0, 0.0, 1.0]), False),
        TransformMsg(stamp, "loop", "loop", np.zeros(3), Q, False),
        TransformMsg(stamp, "", "x2", np.zeros(3), Q, False),
        TransformMsg(stamp, "odom", "x3", np.array([np.nan, 0.0, 0.0]), Q, False),
        TransformMsg(stamp, "odom", "x4", np.zeros(3), np.zeros(4), False),
    ]
    good = TransformMsg(stamp, "odom", "wheel_mount", np.array([0.1, 0.0, 0.0]), Q, False)
    log = _simulated(tmp_path, (("/tf", stamp, [*bad, good]),))
    config = load_filter_config(SIM_CONFIGS / "gradual_turns.yaml")
    result = run_log(config, log)
    assert result.topics["/tf"].dropped["bad transform"] == 5
    assert result.final is not None and np.all(np.isfinite(result.final.x))


def test_add_transforms_keeps_the_good_ones() -> None:
    config = load_filter_config(SIM_CONFIGS / "gradual_turns.yaml")
    localizer = Localizer(config)
    localizer.add_transforms(
        [
            TransformMsg(5, "a", "a", np.zeros(3), Q, False),
            TransformMsg(5, "a", "b", np.array([1.0, 2.0, 3.0]), Q, True),
        ]
    )
    assert localizer.topic_stats["/tf"].dropped["bad transform"] == 1
    np.testing.assert_array_equal(localizer.tree.lookup("a", "b").translation, [1.0, 2.0, 3.0])
