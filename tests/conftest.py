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
