"""What the checks of the sensor pipeline share: the drop signal and the timestamp check.

Both the pipeline (:mod:`roboloc.sensing.sensors`) and the model sensors
(:mod:`roboloc.sensing._model_sensors`) drop a message, or a part of one, by raising
:class:`DropError` and counting it where they catch it; it never leaves the pipeline.
"""

from __future__ import annotations

from collections.abc import Hashable, MutableMapping
from typing import TypeVar

from roboloc.errors import DataError
from roboloc.sensing.messages import NANOSEC_OUT_OF_RANGE

__all__ = ["NANOSEC_REASON", "NANOSEC_TEXT", "DropError", "check_stamp"]

#: The drop reason (and its text) of a header whose nanosec field was 1e9 or more.
NANOSEC_REASON = "nanosec out of range"
NANOSEC_TEXT = "the header's nanosec field is not below 1e9 (an uninitialised stamp?)"

K = TypeVar("K", bound=Hashable)


class DropError(DataError):
    """A message part cannot be used: ``reason`` is the key it is counted under."""

    def __init__(self, reason: str, message: str) -> None:
        super().__init__(message)
        self.reason = reason
        self.message = message


def check_stamp(
    last_stamps: MutableMapping[K, int], key: K, stamp_ns: int, *, what: str = ""
) -> None:
    """Record ``stamp_ns`` as the latest of ``key``, or drop it: a header whose nanosec was out
    of range, zero or negative, repeated, or older than the latest (``what`` names the stream in
    the message, e.g. ``" for id 'a'"``).

    Raises:
        DropError: with the reason "nanosec out of range", "zero timestamp", "repeated
            timestamp" or "timestamp went back".
    """
    if stamp_ns == NANOSEC_OUT_OF_RANGE:
        raise DropError(NANOSEC_REASON, NANOSEC_TEXT)
    if stamp_ns <= 0:
        raise DropError("zero timestamp", "the message has a zero or negative timestamp")
    last = last_stamps.get(key)
    if last is not None and stamp_ns <= last:
        kind = "repeated timestamp" if stamp_ns == last else "timestamp went back"
        raise DropError(
            kind,
            f"stamp {stamp_ns * 1e-9:.9f} s{what} is not after the previous {last * 1e-9:.9f} s",
        )
    last_stamps[key] = stamp_ns
