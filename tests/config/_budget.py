"""Running a loader within a time and memory budget: it must return or raise ConfigError."""

from __future__ import annotations

import resource
import time
import tracemalloc
from collections.abc import Callable
from pathlib import Path
from typing import TypeVar

from roboloc.errors import ConfigError

__all__ = ["MEMORY_BUDGET", "TIME_BUDGET", "within_budget"]

TIME_BUDGET = 5.0
"""Seconds any config input may take to be read or refused (issue 13's acceptance)."""

MEMORY_BUDGET = 500 * 2**20
"""Bytes any config input may take at its peak (issue 13's acceptance: 500 MB)."""

T = TypeVar("T")


def _resident_bytes() -> int | None:
    """The process's resident memory now (Linux), or None where it cannot be read."""
    try:
        pages = int(Path("/proc/self/statm").read_text().split()[1])
    except (OSError, IndexError, ValueError):
        return None
    return pages * resource.getpagesize()


def within_budget(load: Callable[[], T], *, traced: bool = True) -> T | ConfigError:
    """``load()``'s result or its ConfigError; any other exception propagates (a failure).

    Fails when the call took longer than :data:`TIME_BUDGET` or took more than
    :data:`MEMORY_BUDGET`: with ``traced``, the peak of the allocations tracemalloc sees (exact,
    but it slows PyYAML about 3.5 times); without, how far the process's peak resident memory
    rose above its resident memory before the call (free, and enough to see a runaway read).
    """
    before = None if traced else _resident_bytes()
    if traced:
        tracemalloc.start()
    start = time.perf_counter()
    try:
        result: T | ConfigError = load()
    except ConfigError as err:
        result = err
    finally:
        elapsed = time.perf_counter() - start
        if traced:
            peak = tracemalloc.get_traced_memory()[1]
            tracemalloc.stop()
        else:
            peak_resident = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024  # KiB
            peak = 0 if before is None else peak_resident - before
    assert elapsed < TIME_BUDGET, f"took {elapsed:.1f} s"
    assert peak < MEMORY_BUDGET, f"took {peak / 2**20:.0f} MiB at its peak"
    return result
