"""The filter's recent estimates, read at any stamp: the navsat transform's pose at a fix.

A live navsat node gets the filter's ``odometry/filtered`` a network hop and a timer tick after
the state it carries, while the offline chain interleaves it with the fixes by stamp.  Pairing
a fix with *the latest* estimate (robot_localization's way) therefore pairs it with a different
state live and offline.  :class:`OdometryHistory` keeps a few seconds of estimates and gives the
pose at the fix's own stamp, interpolated between the two estimates around it, so both pair the
same way; :class:`FixHold` bounds how long a fix newer than every estimate waits for one.
"""

from __future__ import annotations

import bisect
import dataclasses
from dataclasses import dataclass

from roboloc.core.state import Gaussian, wrap_angle
from roboloc.errors import ConfigError
from roboloc.frames import EstimatedPose, estimate_pose

__all__ = ["FixHold", "OdometryHistory", "interpolate_pose"]


@dataclass(frozen=True)
class FixHold:
    """How long a fix newer than the filter's latest estimate waits for one at or after it.

    A fix is held (while the navsat transform is not known yet, the only time its pose is
    used for more than the lever arm) until an estimate stamped at or after it arrives, for at
    most ``max_s`` seconds of data time (the newest fix or estimate stamp minus the fix's) and
    while at most ``max_fixes`` fixes wait; past that the oldest is converted with the latest
    estimate, and counted.  The defaults allow a filter that lags by a few ticks on a loaded
    machine, or starts publishing late, and stop waiting for one that is not running.

    Raises:
        ConfigError: ``max_s`` is not positive or ``max_fixes`` is less than 1.
    """

    max_s: float = 5.0
    max_fixes: int = 64

    def __post_init__(self) -> None:
        if not self.max_s > 0.0:
            raise ConfigError(f"The 'max_s' parameter must be greater than 0. Got {self.max_s}.")
        if self.max_fixes < 1:
            raise ConfigError(
                f"The 'max_fixes' parameter must be at least 1. Got {self.max_fixes}."
            )


def interpolate_pose(before: EstimatedPose, after: EstimatedPose, stamp: float) -> EstimatedPose:
    """The pose at ``stamp`` between two estimates: the position and the roll, pitch and yaw
    (each the short way round) linear in time; velocities and covariances of the nearer one."""
    span = after.stamp - before.stamp
    if span <= 0.0:
        return after
    f = min(max((stamp - before.stamp) / span, 0.0), 1.0)
    nearer = before if f < 0.5 else after
    rpy = tuple(
        wrap_angle(a + f * wrap_angle(b - a)) for a, b in zip(before.rpy, after.rpy, strict=True)
    )
    return dataclasses.replace(
        nearer,
        stamp=stamp,
        position=before.position + f * (after.position - before.position),
        rpy=(rpy[0], rpy[1], rpy[2]),
    )


class OdometryHistory:
    """The estimates of the last ``span_s`` seconds (by their stamps), as poses.

    An estimate stamped before the latest one (the filter was reset or its pose set) starts a
    new history; one with the latest's stamp replaces it.
    """

    def __init__(self, span_s: float = 10.0) -> None:
        self.span_s = span_s
        self._stamps: list[float] = []
        self._poses: list[EstimatedPose] = []
        self.latest: Gaussian | None = None

    def __len__(self) -> int:
        return len(self._poses)

    @property
    def latest_stamp(self) -> float | None:
        return self._stamps[-1] if self._stamps else None

    def add(self, estimate: Gaussian) -> None:
        stamp = estimate.stamp
        last = self.latest_stamp
        if last is not None and stamp < last:
            self._stamps.clear()
            self._poses.clear()
        elif last is not None and stamp == last:
            self._stamps.pop()
            self._poses.pop()
        self._stamps.append(stamp)
        self._poses.append(estimate_pose(estimate))
        self.latest = estimate
        old = bisect.bisect_left(self._stamps, stamp - self.span_s)
        if old > 0:
            del self._stamps[:old], self._poses[:old]

    def covers(self, stamp: float) -> bool:
        """Whether an estimate at or after ``stamp`` is known."""
        return bool(self._stamps) and self._stamps[-1] >= stamp

    def before_first(self, stamp: float) -> bool:
        """Whether ``stamp`` is earlier than every estimate kept."""
        return bool(self._stamps) and stamp < self._stamps[0]

    def pose_at(self, stamp: float) -> EstimatedPose | None:
        """The pose at ``stamp``: interpolated between the estimates around it; the latest one
        for a later stamp, the first one for an earlier stamp; None without estimates."""
        if not self._poses:
            return None
        k = bisect.bisect_left(self._stamps, stamp)
        if k >= len(self._stamps):
            return self._poses[-1]
        if self._stamps[k] == stamp or k == 0:
            return self._poses[k]
        return interpolate_pose(self._poses[k - 1], self._poses[k], stamp)
