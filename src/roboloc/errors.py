"""The one exception hierarchy of roboloc.

Every error roboloc raises on purpose derives from :class:`RobolocError`; the command-line tool
maps these to one clear line and a non-zero exit code.  Third-party errors are translated at the
boundary with ``raise ... from err``.
"""

from __future__ import annotations

__all__ = [
    "ConfigError",
    "DataError",
    "FrameError",
    "NumericalError",
    "RobolocError",
]


class RobolocError(Exception):
    """Root of every error roboloc raises on purpose."""


class ConfigError(RobolocError, ValueError):
    """A parameter file or a command-line option is invalid."""


class DataError(RobolocError):
    """A log file or a message in it cannot be read or used."""


class FrameError(RobolocError):
    """A transform between two frames is unknown or invalid."""


class NumericalError(RobolocError):
    """A filter computation failed numerically (e.g. a singular innovation covariance)."""
