"""robot_localization's 15 quantities: the one place their names, order and blocks are spelled.

The peer's vectors and matrices of 15 entries (``<sensor>_config``, ``initial_state``,
``process_noise_covariance``, ...) and the 15 quantities the sensor pipeline prepares from a
message before it compacts them onto a filter's state layout are, in this order::

    x y z roll pitch yaw vx vy vz vroll vpitch vyaw ax ay az

``x y z roll pitch yaw`` are the pose in the world frame; ``vx vy vz vroll vpitch vyaw`` the
twist and ``ax ay az`` the linear acceleration, both in the body (base_link) frame.  Units:
metres, radians, seconds.

A filter's state is any :class:`~roboloc.core.layout.StateLayout`; these names and slices are
of the peer's 15-entry vectors only, never of a state.  This module imports nothing.
"""

from __future__ import annotations

from collections.abc import Mapping
from types import MappingProxyType

__all__ = [
    "PEER_ACCELERATION",
    "PEER_ANGULAR_VELOCITY",
    "PEER_INDEX",
    "PEER_LINEAR_VELOCITY",
    "PEER_ORIENTATION",
    "PEER_POSE",
    "PEER_POSITION",
    "PEER_SIZE",
    "PEER_TWIST",
    "PEER_VARIABLES",
]

#: The peer's 15 quantities, in the order of its vectors.
PEER_VARIABLES: tuple[str, ...] = (
    "x", "y", "z", "roll", "pitch", "yaw",  # pose (world frame)
    "vx", "vy", "vz", "vroll", "vpitch", "vyaw",  # twist (body frame)
    "ax", "ay", "az",  # linear acceleration (body frame)
)  # fmt: skip
#: How many there are (the length of every peer vector, the side of every peer matrix).
PEER_SIZE = len(PEER_VARIABLES)
#: The position of each quantity in a peer vector, by name (``PEER_INDEX["vyaw"] == 11``).
PEER_INDEX: Mapping[str, int] = MappingProxyType({n: i for i, n in enumerate(PEER_VARIABLES)})


def _block(first: str, last: str) -> slice:
    """The quantities ``first`` to ``last`` (both included) of a peer vector."""
    return slice(PEER_INDEX[first], PEER_INDEX[last] + 1)


#: x, y, z (world frame).
PEER_POSITION = _block("x", "z")
#: roll, pitch, yaw (world frame).
PEER_ORIENTATION = _block("roll", "yaw")
#: position and orientation together.
PEER_POSE = _block("x", "yaw")
#: vx, vy, vz (body frame).
PEER_LINEAR_VELOCITY = _block("vx", "vz")
#: vroll, vpitch, vyaw (body frame).
PEER_ANGULAR_VELOCITY = _block("vroll", "vyaw")
#: linear and angular velocity together.
PEER_TWIST = _block("vx", "vyaw")
#: ax, ay, az (body frame).
PEER_ACCELERATION = _block("ax", "az")
