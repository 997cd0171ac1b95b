"""Running a loader within a time and memory budget: it must return or raise ConfigError."""

from __future__ import annotations

import time
import tracemalloc
from collections.abc import Callable
from typing import TypeVar

from roboloc.errors import ConfigError

__all__ = ["MEMORY_BUDGET", "TIME_BUDGET", "within_budget"]

TIME_BUDGET = 5.0
"""Seconds any config input may take to be read or refused (issue 13's acceptance)."""

MEMORY_BUDGET = 500 * 2**20
"""Bytes any config input may allocate at its peak (issue 13's acceptance: 500 MB)."""

T = TypeVar("T")


def within_budget(load: Callable[[], T]) -> T | ConfigError:
    """``load()``'s result or its ConfigError; any other exception propagates (a failure).

    Fails when the call took longer than :data:`TIME_BUDGET` or its traced allocations peaked
    above :data:`MEMORY_BUDGET`.
    """
    tracemalloc.start()
    start = time.perf_counter()
    try:
        result: T | ConfigError = load()
    except ConfigError as err:
        result = err
    finally:
        elapsed = time.perf_counter() - start
        _, peak = tracemalloc.get_traced_memory()
        tracemalloc.stop()
    assert elapsed < TIME_BUDGET, f"took {elapsed:.1f} s"
    assert peak < MEMORY_BUDGET, f"allocated {peak / 2**20:.0f} MiB at its peak"
    return result
