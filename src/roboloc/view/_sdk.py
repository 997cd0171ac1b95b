"""The one place that imports foxglove-sdk (the optional ``view`` extra), lazily."""

from __future__ import annotations

import importlib
from types import ModuleType

from roboloc.errors import ConfigError

__all__ = ["INSTALL_HINT", "foxglove_started", "mark_foxglove_started", "require_foxglove"]

INSTALL_HINT = "pip install 'roboloc[view]'"
_started: list[bool] = []


def mark_foxglove_started() -> None:
    """Note that this process started a foxglove server or MCAP writer (its runtime threads)."""
    _started.append(True)


def foxglove_started() -> bool:
    """Whether :func:`mark_foxglove_started` was called in this process."""
    return bool(_started)


def require_foxglove() -> ModuleType:
    """The ``foxglove`` package, imported on first use.

    Raises:
        ConfigError: foxglove-sdk is not installed (naming the extra that installs it).
    """
    try:
        return importlib.import_module("foxglove")
    except ImportError as err:
        raise ConfigError(
            "The Foxglove view (--foxglove, --foxglove-schemas, --view-mcap, roboloc view) needs "
            f"the foxglove-sdk package. Got: {err}. Install it with {INSTALL_HINT}."
        ) from err
