"""The shapes of a record's arrays, checked before the compiled kernels see them.

The log readers and the live node always build records with arrays of the documented shapes
(:mod:`roboloc.sensing.messages`), but a record made in code may carry a covariance of the wrong
size, a flat one or an array of strings.  The kernels are compiled for float arrays of fixed
rank: such a record would raise a compiler error deep inside the pipeline (found by the pipeline
fuzz tests), so :func:`record_problem` names it first and the Localizer drops it as "malformed
message".
"""

from __future__ import annotations

import operator
from collections.abc import Mapping
from types import MappingProxyType

import numpy as np

from roboloc.sensing.messages import (
    ImuMsg,
    OdometryMsg,
    PoseMsg,
    TransformMsg,
    TwistMsg,
    VelocityCommandMsg,
)

__all__ = ["MALFORMED", "record_problem"]

#: The reason a record with an array of the wrong shape or kind is counted under.
MALFORMED = "malformed message"

_POSE = {"pose.position": (3,), "pose.q_xyzw": (4,), "pose.covariance": (6, 6)}
_TWIST = {"twist.linear": (3,), "twist.angular": (3,), "twist.covariance": (6, 6)}
_ARRAYS: Mapping[type, Mapping[str, tuple[int, ...]]] = MappingProxyType(
    {
        OdometryMsg: {**_POSE, **_TWIST},
        PoseMsg: _POSE,
        TwistMsg: _TWIST,
        ImuMsg: {
            "q_xyzw": (4,),
            "orientation_covariance": (3, 3),
            "angular_velocity": (3,),
            "angular_velocity_covariance": (3, 3),
            "linear_acceleration": (3,),
            "linear_acceleration_covariance": (3, 3),
        },
        VelocityCommandMsg: {"linear": (3,), "angular": (3,)},
        TransformMsg: {"translation": (3,), "q_xyzw": (4,)},
    }
)
"""The arrays of each record with arrays, by dotted field path, and their shapes."""


#: per record type, (dotted path, a getter of it, shape) for each array: built once
_GETTERS: Mapping[type, tuple[tuple[str, operator.attrgetter[object], tuple[int, ...]], ...]] = (
    MappingProxyType(
        {
            kind: tuple((path, operator.attrgetter(path), shape) for path, shape in arrays.items())
            for kind, arrays in _ARRAYS.items()
        }
    )
)


def record_problem(record: object) -> str | None:
    """What makes ``record``'s arrays unusable (None: nothing, or a record without arrays).

    Each array must have its documented shape and hold real numbers (any float or integer
    type; their values are checked later, by the pipeline).
    """
    for path, get, shape in _GETTERS.get(type(record), ()):
        value = get(record)
        if type(value) is np.ndarray and value.shape == shape and value.dtype.kind in "fiu":
            continue  # what the readers build: nothing to convert
        try:
            array = value if isinstance(value, np.ndarray) else np.asarray(value)
        except (TypeError, ValueError):  # ragged nested sequences
            array = np.empty(0, dtype=object)
        if array.dtype.kind not in "fiu":
            return f"the field '{path}' must be an array of numbers. Got {type(value).__name__}."
        if array.shape != shape:
            return f"the field '{path}' must have the shape {shape}. Got {array.shape}."
    return None
