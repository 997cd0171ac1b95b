"""The ROS 1 tests share one pytest-xdist worker (``--dist loadgroup``): each starts its own
master and nodes, and two such tests at once on a two-core machine only make both slow."""

from __future__ import annotations

import pytest


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    here = __file__.rsplit("/", 1)[0]
    for item in items:
        if str(item.path).startswith(here):
            item.add_marker(pytest.mark.xdist_group("ros1"))
