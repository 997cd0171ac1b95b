"""Time sanity per topic: a header stamp is checked against the clock it arrived by.

A message's header stamp says when it was measured; the clock it arrived by says when it was
received: offline the log time (a ROS 1 bag's record time, an MCAP or ROS 2 bag's log time),
live the receive time.  The two differ by the sensor's latency (tens of milliseconds in the
peer's bags, 0.1 s for the simulated GPS), not by minutes.  :class:`StampSanity` drops a stamp
that is far from its arrival, so that it cannot move the data clock, the timer or a topic's
"last stamp": one message stamped +1e6 s ahead used to make the offline timer tick (and store
an estimate) for every period up to it, and one message from the future made every later
message of its topic a "timestamp went back" drop until time caught up.

The rule, per topic:

* a stamp more than ``max_ahead`` seconds after its arrival or more than ``max_behind``
  seconds before it is dropped as "stamp far from log time" (live: "... receive time"), and so
  is a header whose nanosec field was 1e9 or more ("nanosec out of range");
* a sensor whose clock really jumps is followed: when ``reanchor_after`` consecutive messages
  of the topic are all far and agree on one offset from their arrival (within the smaller
  tolerance of each other), the topic is *re-anchored*: its clock is taken to have jumped by
  the difference between that offset and the offset of its last accepted message (0 before
  any), and from then on its stamps are moved back by the jump before they are checked and
  used, which puts them on the log clock again, beside the other topics' (a warning names the
  topic and the jump).  The message that completes the run is the first so accepted.  A
  message within the tolerance ends a run of far ones, and one whose stamp as sent is within
  it again ends the topic's shift at once (its clock came back).

Stamps of zero or below are left to the sensor pipeline, which drops them as "zero timestamp".
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, cast

from roboloc.config.schema import (
    DEFAULT_MAX_STAMP_AHEAD,
    DEFAULT_MAX_STAMP_BEHIND,
    DEFAULT_STAMP_REANCHOR_MESSAGES,
    FilterConfig,
)
from roboloc.errors import ConfigError
from roboloc.sensing._checks import NANOSEC_REASON, NANOSEC_TEXT
from roboloc.sensing.messages import NANOSEC_OUT_OF_RANGE

__all__ = ["NANOSEC_REASON", "NANOSEC_TEXT", "Reanchor", "StampSanity", "StampVerdict"]

_NS_PER_S = 1_000_000_000


@dataclass(frozen=True, slots=True)
class Reanchor:
    """A topic re-anchored at its message stamped ``stamp_s`` (as sent): its clock jumped by
    ``jump_s``, and its stamps are moved back by ``shift_s`` from then on (the jumps so far)."""

    topic: str
    stamp_s: float
    jump_s: float
    shift_s: float


@dataclass(frozen=True, slots=True)
class StampVerdict:
    """What :meth:`StampSanity.check` decided: the stamp to use, or why the message is dropped
    (``reason`` empty when it is not)."""

    stamp_ns: int
    reason: str = ""
    message: str = ""


@dataclass(slots=True)
class _Topic:
    shift_ns: int = 0
    last_offset_ns: int = 0
    run_offset_ns: int = 0
    run_length: int = 0


def _tolerance_ns(key: str, seconds: float) -> int | None:
    """A tolerance in seconds as nanoseconds (None: no limit)."""
    if math.isnan(seconds) or seconds <= 0.0:
        raise ConfigError(f"The '{key}' parameter must be a number of seconds > 0. Got {seconds}.")
    return None if math.isinf(seconds) else round(seconds * _NS_PER_S)


class StampSanity:
    """Checks the header stamps of every topic against the clock the messages arrive by.

    Args:
        max_ahead: seconds a stamp may be after its arrival (``math.inf``: no limit).
        max_behind: seconds a stamp may be before its arrival (``math.inf``: no limit).
        reanchor_after: consecutive far messages that agree on an offset before the topic is
            re-anchored to it.
        clock: what the arrival time is, for the drop reason: "log time" or "receive time".
        warn: ``warn(topic, kind, message)`` is told of every re-anchoring.

    Raises:
        ConfigError: a tolerance is not a positive number of seconds, or ``reanchor_after`` is
            below 1.
    """

    def __init__(
        self,
        *,
        max_ahead: float = DEFAULT_MAX_STAMP_AHEAD,
        max_behind: float = DEFAULT_MAX_STAMP_BEHIND,
        reanchor_after: int = DEFAULT_STAMP_REANCHOR_MESSAGES,
        clock: str = "log time",
        warn: Callable[[str, str, str], None] | None = None,
    ) -> None:
        self._ahead = _tolerance_ns("max_stamp_ahead", max_ahead)
        self._behind = _tolerance_ns("max_stamp_behind", max_behind)
        if isinstance(reanchor_after, bool) or reanchor_after < 1:
            raise ConfigError(
                "The 'stamp_reanchor_messages' parameter must be an integer >= 1. "
                f"Got {reanchor_after!r}."
            )
        known = [t for t in (self._ahead, self._behind) if t is not None]
        #: how close the offsets of a run of far messages must be to each other
        self._agree = min(known) if known else None
        self._reanchor_after = reanchor_after
        self.max_ahead = max_ahead
        self.max_behind = max_behind
        self.clock = clock
        self.reason = f"stamp far from {clock}"
        self._warn = warn
        self._topics: dict[str, _Topic] = {}
        #: every re-anchoring, in order
        self.reanchors: list[Reanchor] = []

    @classmethod
    def from_config(
        cls,
        config: FilterConfig,
        *,
        clock: str = "log time",
        warn: Callable[[str, str, str], None] | None = None,
    ) -> StampSanity:
        """The checks a filter configuration asks for (``max_stamp_ahead``, ...)."""
        return cls(
            max_ahead=config.max_stamp_ahead,
            max_behind=config.max_stamp_behind,
            reanchor_after=config.stamp_reanchor_messages,
            clock=clock,
            warn=warn,
        )

    def shift(self, topic: str) -> float:
        """The seconds the stamps of ``topic`` are moved back by (its clock's jumps so far)."""
        state = self._topics.get(topic)
        return 0.0 if state is None else state.shift_ns / _NS_PER_S

    def check(self, topic: str, stamp_ns: int, arrival_ns: int) -> StampVerdict:
        """The stamp to use for a message of ``topic`` stamped ``stamp_ns`` that arrived at
        ``arrival_ns`` (moved back by the topic's jumps), or why it is dropped: "nanosec out of
        range", or "stamp far from log time" (with the clock's name)."""
        if stamp_ns == NANOSEC_OUT_OF_RANGE:
            return StampVerdict(stamp_ns, NANOSEC_REASON, NANOSEC_TEXT)
        if stamp_ns <= 0:
            return StampVerdict(stamp_ns)
        state = self._topics.get(topic)
        if state is None:
            state = self._topics[topic] = _Topic()
        raw = stamp_ns - arrival_ns
        if state.shift_ns and self._near(raw):
            # the clock is back where it was before its jumps: stamps are used as sent again
            self._reanchor(topic, state, raw, stamp_ns, back=True)
        offset = raw - state.shift_ns
        if self._near(offset):
            state.run_length = 0
            state.last_offset_ns = offset
            return StampVerdict(stamp_ns - state.shift_ns)
        if state.run_length and (
            self._agree is None or abs(offset - state.run_offset_ns) <= self._agree
        ):
            state.run_length += 1
        else:
            state.run_offset_ns, state.run_length = offset, 1
        if state.run_length >= self._reanchor_after:
            self._reanchor(topic, state, offset, stamp_ns)
            return StampVerdict(stamp_ns - state.shift_ns)
        shifted = f" (moved back by its clock's jump, {state.shift_ns / _NS_PER_S:+.3f} s)"
        return StampVerdict(
            stamp_ns,
            self.reason,
            f"stamp {stamp_ns / _NS_PER_S:.9f} s{shifted if state.shift_ns else ''} is "
            f"{offset / _NS_PER_S:+.3f} s from its {self.clock} {arrival_ns / _NS_PER_S:.9f} s; "
            f"allowed: {self.max_behind:g} s before to {self.max_ahead:g} s after",
        )

    def admit(
        self,
        topic: str,
        record: object,
        arrival_ns: int,
        dropped: Callable[[str, str, str], None],
    ) -> object | None:
        """``record`` checked by :meth:`check`: itself, a copy with the stamp moved back by its
        topic's clock jumps, or None after ``dropped(topic, reason, message)`` was told why.  A
        record without an integer ``stamp_ns`` (a list of transforms) passes as it is."""
        stamp_ns = getattr(record, "stamp_ns", None)
        if not isinstance(stamp_ns, int):
            return record
        verdict = self.check(topic, stamp_ns, arrival_ns)
        if verdict.reason:
            dropped(topic, verdict.reason, verdict.message)
            return None
        if verdict.stamp_ns != stamp_ns and dataclasses.is_dataclass(record):
            restamped: object = dataclasses.replace(cast(Any, record), stamp_ns=verdict.stamp_ns)
            return restamped
        return record

    def _near(self, offset: int) -> bool:
        """Whether an offset from the arrival is within the tolerances."""
        return (self._ahead is None or offset <= self._ahead) and (
            self._behind is None or offset >= -self._behind
        )

    def _reanchor(
        self, topic: str, state: _Topic, offset: int, stamp_ns: int, *, back: bool = False
    ) -> None:
        jump = -state.shift_ns if back else offset - state.last_offset_ns
        state.shift_ns += jump
        state.run_length = 0
        record = Reanchor(topic, stamp_ns / _NS_PER_S, jump / _NS_PER_S, state.shift_ns / _NS_PER_S)
        self.reanchors.append(record)
        if self._warn is not None and back:
            self._warn(
                topic,
                "re-anchored",
                f"a message is stamped {offset / _NS_PER_S:+.3f} s from its {self.clock} again: "
                f"the sensor's clock jumped back by {record.jump_s:+.3f} s; its stamps are used "
                "as sent from now on",
            )
        elif self._warn is not None:
            self._warn(
                topic,
                "re-anchored",
                f"{self._reanchor_after} consecutive messages are stamped "
                f"{offset / _NS_PER_S:+.3f} s from their {self.clock}: the sensor's clock jumped "
                f"by {record.jump_s:+.3f} s; "
                f"re-anchored: its stamps are moved back by {record.shift_s:+.3f} s from now on",
            )
