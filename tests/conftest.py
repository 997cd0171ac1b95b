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


# The live ROS tests share one pytest-xdist worker (make test's ``--dist loadgroup``): each starts
# its own master or nodes, and two of them at once on a two-core machine only make both slow.
LIVE_TEST_DIRS = tuple(str(Path(__file__).resolve().parent / name) for name in ("ros1", "ros2"))


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    for item in items:
        if str(item.path).startswith(LIVE_TEST_DIRS):
            item.add_marker(pytest.mark.xdist_group("live"))
