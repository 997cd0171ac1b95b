"""Shared test helpers: where the shared real data lives."""

from __future__ import annotations

from pathlib import Path

import pytest

SHARED_DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"
PEER = SHARED_DATA / "robot_localization"


@pytest.fixture
def peer_data() -> Path:
    """The robot_localization bags and configs; skips the test when ../shared/data is absent."""
    if not (PEER / "test1.bag").exists():
        pytest.skip(f"robot_localization regression data not found at {PEER}")
    return PEER


# The live ROS tests are marked ``live``: make test runs them after the others, on their own, as
# each starts a master or several nodes and plays a log in real time (with another test beside
# them on a two-core machine they fall behind the playback).
LIVE_TEST_DIRS = tuple(str(Path(__file__).resolve().parent / name) for name in ("ros1", "ros2"))


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    for item in items:
        if str(item.path).startswith(LIVE_TEST_DIRS):
            item.add_marker(pytest.mark.live)
