"""Estimates (:class:`Gaussian`) and robot_localization's 15-variable layout as named indices.

The indices and slices here are those of the peer's layout
(:data:`~roboloc.core.layout.OMNI_3D`); code that works on any layout reads indices from its
:class:`~roboloc.core.layout.StateLayout` instead.

``x y z roll pitch yaw`` are the pose in the world frame; ``vx vy vz vroll vpitch vyaw`` the twist
and ``ax ay az`` the linear acceleration, both in the body (base_link) frame.  Units: metres,
radians, seconds.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from roboloc.core.layout import OMNI_3D, StateLayout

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
    "Gaussian",
    "StateIndex",
    "wrap_angle",
]

STATE_SIZE = OMNI_3D.size

FloatArray = npt.NDArray[np.float64]

STATE_NAMES: tuple[str, ...] = OMNI_3D.motion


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
class Gaussian:
    """A state estimate: mean ``x`` (n,), covariance ``P`` (n, n), at ``stamp`` seconds.

    ``layout`` names its variables (:class:`~roboloc.core.layout.StateLayout`); when not given
    it is robot_localization's 15 variables.  Read variables by name through :meth:`select`.
    """

    stamp: float
    x: FloatArray
    P: FloatArray
    layout: StateLayout = OMNI_3D

    def __post_init__(self) -> None:
        self.x.setflags(write=False)
        self.P.setflags(write=False)

    def select(self, names: tuple[str, ...] = ()) -> tuple[FloatArray, FloatArray]:
        """The mean and covariance of the variables ``names`` (default: all 18 motion
        variables); a variable the layout lacks reads as 0 with zero variance."""
        return self.layout.select(self.x, self.P, names)
