"""The peer's 15 quantities (roboloc.peer) agree with the core's layout of the same name."""

from __future__ import annotations

import pytest

from roboloc.core import state
from roboloc.core.layout import MOTION_VARIABLES, OMNI_3D
from roboloc.peer import (
    PEER_ACCELERATION,
    PEER_ANGULAR_VELOCITY,
    PEER_INDEX,
    PEER_LINEAR_VELOCITY,
    PEER_ORIENTATION,
    PEER_POSE,
    PEER_POSITION,
    PEER_SIZE,
    PEER_TWIST,
    PEER_VARIABLES,
)


def test_the_peer_variables_are_the_first_fifteen_motion_variables() -> None:
    assert PEER_SIZE == 15
    assert PEER_VARIABLES == MOTION_VARIABLES[:15] == OMNI_3D.motion
    assert [PEER_INDEX[n] for n in ("x", "yaw", "vx", "vyaw", "az")] == [0, 5, 6, 11, 14]


@pytest.mark.parametrize(
    ("block", "names"),
    [
        (PEER_POSITION, ("x", "y", "z")),
        (PEER_ORIENTATION, ("roll", "pitch", "yaw")),
        (PEER_POSE, ("x", "y", "z", "roll", "pitch", "yaw")),
        (PEER_LINEAR_VELOCITY, ("vx", "vy", "vz")),
        (PEER_ANGULAR_VELOCITY, ("vroll", "vpitch", "vyaw")),
        (PEER_TWIST, ("vx", "vy", "vz", "vroll", "vpitch", "vyaw")),
        (PEER_ACCELERATION, ("ax", "ay", "az")),
    ],
)
def test_each_block_holds_its_quantities(block: slice, names: tuple[str, ...]) -> None:
    assert PEER_VARIABLES[block] == names


def test_the_blocks_are_those_of_the_core_15_vector() -> None:
    pairs = [
        (PEER_POSITION, state.POSITION),
        (PEER_ORIENTATION, state.ORIENTATION),
        (PEER_POSE, state.POSE),
        (PEER_LINEAR_VELOCITY, state.LINEAR_VELOCITY),
        (PEER_ANGULAR_VELOCITY, state.ANGULAR_VELOCITY),
        (PEER_TWIST, state.TWIST),
        (PEER_ACCELERATION, state.ACCELERATION),
    ]
    assert all(ours == theirs for ours, theirs in pairs)
