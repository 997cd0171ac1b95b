"""The view in a process of its own (what ``roboloc run`` uses) writes what the view in the
run's process writes, reports a port in use as the same error, and leaves no file behind
when the run does not finish."""

from __future__ import annotations

import pstats
import socket
from pathlib import Path

import pytest
from mcap.reader import make_reader

from roboloc.config import FilterConfig, load_filter_config
from roboloc.errors import ConfigError
from roboloc.localize.runner import run_log
from roboloc.view import ServerAddress, ViewFrames, ViewOptions, ViewSession
from roboloc.view.worker import PROFILE_ENV, ViewProcess

from .conftest import NODE


def _messages(path: Path) -> list[tuple[str, int, bytes]]:
    with path.open("rb") as stream:
        return [
            (channel.topic, message.log_time, message.data)
            for _, channel, message in make_reader(stream).iter_messages(log_time_order=False)
        ]


def _frames(config_path: Path) -> tuple[FilterConfig, ViewFrames, list[str]]:
    config = load_filter_config(config_path, node=NODE)
    frames = ViewFrames(
        world_frame=config.world_frame,
        base_link_frame=config.base_link_frame_output,
        state_names=tuple(config.layout.names),
    )
    return config, frames, [s.topic for s in config.sensors]


def test_the_view_process_writes_the_same_messages(
    tmp_path: Path, gps_log: Path, gated_config: Path
) -> None:
    config, frames, topics = _frames(gated_config)
    written = {}
    kinds: tuple[tuple[str, type[ViewSession] | type[ViewProcess]], ...] = (
        ("here", ViewSession),
        ("there", ViewProcess),
    )
    for name, kind in kinds:
        path = tmp_path / f"{name}.mcap"
        with kind(frames, ViewOptions(mcap_path=path), topics=topics, fixes=gps_log) as view:
            run_log(config, gps_log, sink=view.estimate, on_outcome=view.outcome)
            view.finish()
        written[name] = _messages(path)
    assert len(written["there"]) > 100
    assert sorted(written["there"]) == sorted(written["here"])


def test_the_view_process_reports_a_port_in_use(gated_config: Path) -> None:
    _, frames, _ = _frames(gated_config)
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        options = ViewOptions(address=ServerAddress("127.0.0.1", port), linger_s=0)
        with pytest.raises(ConfigError, match=r"'--foxglove' parameter must name a free port"):
            ViewProcess(frames, options)


def test_an_unfinished_view_process_leaves_no_file(
    tmp_path: Path, gps_log: Path, gated_config: Path
) -> None:
    config, frames, topics = _frames(gated_config)
    path = tmp_path / "view.mcap"
    with ViewProcess(frames, ViewOptions(mcap_path=path), topics=topics) as view:
        run_log(config, gps_log, sink=view.estimate, on_outcome=view.outcome)
    assert not path.exists()
    assert list(tmp_path.iterdir()) == []


def test_the_view_process_profiles_itself_when_asked(
    tmp_path: Path, gps_log: Path, gated_config: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    config, frames, topics = _frames(gated_config)
    profile = tmp_path / "view.prof"
    monkeypatch.setenv(PROFILE_ENV, str(profile))
    with ViewProcess(frames, ViewOptions(mcap_path=tmp_path / "v.mcap"), topics=topics) as view:
        run_log(config, gps_log, sink=view.estimate, on_outcome=view.outcome)
        view.finish()
    stats = pstats.Stats(str(profile))
    assert any(name == "_play_items" for _, _, name in stats.stats)  # type: ignore[attr-defined]
