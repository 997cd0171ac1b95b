"""The ``ros2`` fixture: the interpreter with rclpy, or a skip naming what is missing."""

from __future__ import annotations

import pytest

from ._ros2 import missing_ros2, ros2_python


@pytest.fixture
def ros2() -> str:
    reason = missing_ros2()
    if reason is not None:
        pytest.skip(reason)
    return ros2_python()
