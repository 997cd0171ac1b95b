"""The 15-variable state of robot_localization, as named indices and slices.

``x y z roll pitch yaw`` are the pose in the world frame; ``vx vy vz vroll vpitch vyaw`` the twist
and ``ax ay az`` the linear acceleration, both in the body (base_link) frame.  Units: metres,
radians, seconds.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from roboloc.errors import ConfigError

__all__ = [
    "ACCELERATION",
    "ANGLES",
    "ANGULAR_VELOCITY",
    "LINEAR_VELOCITY",
    "ORIENTATION",
    "POSE",
    "POSITION",
    "STATE_NAMES",
    "STATE_SIZE",
    "TWIST",
    "BiasState",
    "Gaussian",
    "StateIndex",
    "wrap_angle",
]

FloatArray = npt.NDArray[np.float64]

STATE_SIZE = 15
STATE_NAMES: tuple[str, ...] = (
    "x",
    "y",
    "z",
    "roll",
    "pitch",
    "yaw",
    "vx",
    "vy",
    "vz",
    "vroll",
    "vpitch",
    "vyaw",
    "ax",
    "ay",
    "az",
)


class StateIndex:
    """Index of each state variable (no magic numbers elsewhere)."""

    X = 0
    Y = 1
    Z = 2
    ROLL = 3
    PITCH = 4
    YAW = 5
    VX = 6
    VY = 7
    VZ = 8
    VROLL = 9
    VPITCH = 10
    VYAW = 11
    AX = 12
    AY = 13
    AZ = 14


POSITION = slice(0, 3)
ORIENTATION = slice(3, 6)
POSE = slice(0, 6)
LINEAR_VELOCITY = slice(6, 9)
ANGULAR_VELOCITY = slice(9, 12)
TWIST = slice(6, 12)
ACCELERATION = slice(12, 15)
ANGLES = (StateIndex.ROLL, StateIndex.PITCH, StateIndex.YAW)


def wrap_angle(angle: float) -> float:
    """Wrap an angle into [-pi, pi)."""
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


@dataclass(frozen=True)
class BiasState:
    """An extra state variable after the 15: a bias that drifts as a random walk.

    ``name`` labels it in summaries (``"range0_bias"``); ``initial`` is its value before any
    measurement, ``variance`` its initial variance and ``noise`` the variance it gains per second
    (the random walk's density; 0 for a constant).  Units are those of the reading it offsets
    (metres for a range, rad/s for a yaw rate).
    """

    name: str
    initial: float = 0.0
    variance: float = 1.0
    noise: float = 0.0

    def __post_init__(self) -> None:
        if not math.isfinite(self.initial):
            raise ConfigError(f"The initial value of the bias {self.name!r} must be finite.")
        if not (math.isfinite(self.variance) and self.variance > 0.0):
            raise ConfigError(
                f"The initial variance of the bias {self.name!r} must be a positive number. "
                f"Got {self.variance}."
            )
        if not (math.isfinite(self.noise) and self.noise >= 0.0):
            raise ConfigError(
                f"The random-walk noise of the bias {self.name!r} must be a non-negative "
                f"number. Got {self.noise}."
            )


@dataclass(frozen=True)
class Gaussian:
    """A state estimate: mean ``x`` (n,), covariance ``P`` (n, n), at ``stamp`` seconds.

    ``n`` is 15, plus one per :class:`BiasState` of the filter (after the 15).
    """

    stamp: float
    x: FloatArray
    P: FloatArray

    def __post_init__(self) -> None:
        self.x.setflags(write=False)
        self.P.setflags(write=False)
