"""The control-input term of robot_localization: commanded velocities become accelerations.

With ``use_control`` the peer turns the latest commanded body velocity (``cmd_vel``) into an
acceleration for each controlled variable before every prediction, and the prediction then
carries it (``FilterBase::prepareControl`` / ``computeControlAcceleration`` and the first step of
``Ekf::predict``):

* :func:`control_acceleration` -- one axis: the gain times the velocity error, clamped to the
  limit; the deceleration gain and limit apply when the velocity moves towards zero (including a
  command of the other sign, whose set point is then 0).
* :class:`ControlInput` -- the latest command and its time; for a prediction to a reference time
  the command counts as zero when it is older than ``timeout`` (or when none came yet), and
  :meth:`ControlInput.apply` writes the accelerations into the state: an angular velocity
  (vroll, vpitch, vyaw) gains ``acceleration * dt``, the linear acceleration (ax, ay, az) of a
  controlled linear velocity is set to it, and the motion model integrates that.

The state layout is looked up by variable name ("vx", "vyaw", "ax", ...), never by a fixed
index: a variable the state lacks leaves its axis uncontrolled (a linear axis needs both its
velocity and its acceleration).  Pure numpy, no I/O.  Units: m/s, rad/s, m/s^2, rad/s^2, s.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from roboloc.errors import ConfigError, DataError

__all__ = [
    "CONTROL_NAMES",
    "CONTROL_SIZE",
    "ControlCommand",
    "ControlInput",
    "ControlSettings",
    "IndexLookup",
    "control_acceleration",
]

FloatArray = npt.NDArray[np.float64]

CONTROL_NAMES: tuple[str, ...] = ("vx", "vy", "vz", "vroll", "vpitch", "vyaw")
"""The commanded variables, in the order of ``control_config`` and of a command."""
CONTROL_SIZE = len(CONTROL_NAMES)
#: the acceleration state a linear velocity's control is written into
_ACCELERATION_OF = {"vx": "ax", "vy": "ay", "vz": "az"}
#: ``|error| <= |command| + _SAME_SIGN_MARGIN`` counts as a command of the velocity's sign
_SAME_SIGN_MARGIN = 0.01

IndexLookup = Mapping[str, int] | Callable[[str], int | None]
"""A state variable's index by name: a mapping (a missing key: not in the state) or a callable
returning ``None`` for a variable the state does not have."""


def control_acceleration(
    velocity: float,
    command: float,
    *,
    acceleration_limit: float,
    acceleration_gain: float,
    deceleration_limit: float,
    deceleration_gain: float,
) -> float:
    """The acceleration that brings ``velocity`` towards ``command`` (one axis).

    The error ``command - velocity`` times the gain, clamped to ``[-limit, limit]``.  The set
    point is the command, or 0 when the command has the other sign (its error exceeds ``|command|
    + 0.01``); when the set point is smaller in magnitude than the velocity the robot slows down
    and the deceleration gain and limit apply, else the acceleration ones.  This is the peer's
    ``computeControlAcceleration``.
    """
    error = command - velocity
    same_sign = abs(error) <= abs(command) + _SAME_SIGN_MARGIN
    set_point = command if same_sign else 0.0
    if abs(set_point) < abs(velocity):
        limit, gain = deceleration_limit, deceleration_gain
    else:
        limit, gain = acceleration_limit, acceleration_gain
    return min(max(gain * error, -limit), limit)


def _six(name: str, values: Sequence[float]) -> tuple[float, ...]:
    if len(values) != CONTROL_SIZE:
        raise ConfigError(
            f"The '{name}' setting must have {CONTROL_SIZE} entries (vx, vy, vz, vroll, vpitch, "
            f"vyaw). Got {len(values)}."
        )
    result = tuple(float(v) for v in values)
    for index, value in enumerate(result):
        if not (math.isfinite(value) and value >= 0.0):
            raise ConfigError(
                f"The '{name}' setting must hold finite numbers >= 0. Got {value!r} for "
                f"{CONTROL_NAMES[index]}."
            )
    return result


@dataclass(frozen=True, kw_only=True)
class ControlSettings:
    """The control term's settings (the peer's ``control_config``, limits, gains, timeout).

    Attributes:
        axes: which of vx, vy, vz, vroll, vpitch, vyaw are controlled (``control_config``).
        timeout: seconds after which a command counts as zero (``control_timeout``).
        acceleration_limits, deceleration_limits: the largest magnitude of the acceleration
            when speeding up and when slowing down, per axis (m/s^2, rad/s^2).
        acceleration_gains, deceleration_gains: the factor on the velocity error (1/s).
        stamped: commands are geometry_msgs/TwistStamped, timed by their header
            (``stamped_control``); else geometry_msgs/Twist, timed on receipt.
    """

    axes: tuple[bool, ...]
    timeout: float
    acceleration_limits: tuple[float, ...] = (1.0,) * CONTROL_SIZE
    acceleration_gains: tuple[float, ...] = (1.0,) * CONTROL_SIZE
    deceleration_limits: tuple[float, ...] = (1.0,) * CONTROL_SIZE
    deceleration_gains: tuple[float, ...] = (1.0,) * CONTROL_SIZE
    stamped: bool = False

    def __post_init__(self) -> None:
        if len(self.axes) != CONTROL_SIZE or not all(isinstance(a, bool) for a in self.axes):
            raise ConfigError(
                f"The 'axes' setting must be {CONTROL_SIZE} booleans (vx, vy, vz, vroll, "
                f"vpitch, vyaw). Got {self.axes!r}."
            )
        if not (math.isfinite(self.timeout) and self.timeout >= 0.0):
            raise ConfigError(
                f"The 'timeout' setting must be a finite number >= 0 s. Got {self.timeout!r}."
            )
        for name in (
            "acceleration_limits",
            "acceleration_gains",
            "deceleration_limits",
            "deceleration_gains",
        ):
            object.__setattr__(self, name, _six(name, getattr(self, name)))


@dataclass(frozen=True)
class ControlCommand:
    """A commanded body velocity ``velocities`` (6,) -- vx, vy, vz, vroll, vpitch, vyaw -- and
    its time ``stamp`` in seconds."""

    velocities: FloatArray
    stamp: float

    def __post_init__(self) -> None:
        self.velocities.setflags(write=False)


def _resolve(index: IndexLookup, name: str) -> int | None:
    value = index.get(name) if isinstance(index, Mapping) else index(name)
    return None if value is None else int(value)


class ControlInput:
    """The latest command of a filter and the accelerations it asks for.

    Args:
        settings: the control settings.
        index: state index by variable name ("vx", "vroll", "ax", ...); see
            :data:`IndexLookup`.  An axis whose variables the state lacks is not controlled.

    Attributes:
        command: the latest :class:`ControlCommand` (``None`` before the first).
    """

    def __init__(self, settings: ControlSettings, index: IndexLookup) -> None:
        self.settings = settings
        self.command: ControlCommand | None = None
        axes: list[int] = []
        velocity_index: list[int] = []
        acceleration_index: list[int] = []  # -1 for an angular axis
        for axis, name in enumerate(CONTROL_NAMES):
            if not settings.axes[axis]:
                continue
            v = _resolve(index, name)
            if v is None:
                continue
            a = -1
            if name in _ACCELERATION_OF:
                found = _resolve(index, _ACCELERATION_OF[name])
                if found is None:
                    continue
                a = found
            axes.append(axis)
            velocity_index.append(v)
            acceleration_index.append(a)
        self._axes = tuple(axes)
        self._velocity_index = tuple(velocity_index)
        self._acceleration_index = tuple(acceleration_index)

    @property
    def controlled(self) -> tuple[str, ...]:
        """The names of the axes this input controls (configured and present in the state)."""
        return tuple(CONTROL_NAMES[axis] for axis in self._axes)

    def set_command(self, velocities: npt.ArrayLike, stamp: float) -> None:
        """Make ``velocities`` (6,) at ``stamp`` seconds the latest command (the peer's
        ``setControl``).

        Raises:
            DataError: for a command that is not 6 finite numbers or a non-finite stamp.
        """
        values = np.array(velocities, dtype=np.float64)
        if values.shape != (CONTROL_SIZE,) or not np.all(np.isfinite(values)):
            raise DataError(
                f"A control command must be {CONTROL_SIZE} finite velocities (vx, vy, vz, vroll, "
                f"vpitch, vyaw). Got {values!r}."
            )
        if not math.isfinite(stamp):
            raise DataError(f"A control command's time must be finite. Got {stamp!r}.")
        self.command = ControlCommand(values, float(stamp))

    def timed_out(self, reference_time: float) -> bool:
        """Whether the latest command is stale at ``reference_time`` (or there is none)."""
        command = self.command
        return command is None or reference_time - command.stamp >= self.settings.timeout

    def accelerations(self, x: FloatArray, reference_time: float) -> FloatArray:
        """The control accelerations (6,) for a prediction to ``reference_time`` from state ``x``.

        Zero for an axis that is not controlled; a stale command counts as zero velocity.
        """
        out = np.zeros(CONTROL_SIZE)
        command = self.command
        stale = self.timed_out(reference_time)
        s = self.settings
        for axis, v in zip(self._axes, self._velocity_index, strict=True):
            wanted = 0.0 if stale or command is None else float(command.velocities[axis])
            out[axis] = control_acceleration(
                float(x[v]),
                wanted,
                acceleration_limit=s.acceleration_limits[axis],
                acceleration_gain=s.acceleration_gains[axis],
                deceleration_limit=s.deceleration_limits[axis],
                deceleration_gain=s.deceleration_gains[axis],
            )
        return out

    def apply(self, x: FloatArray, reference_time: float, dt: float) -> FloatArray:
        """Write the control into ``x`` (in place) before a prediction of ``dt`` seconds.

        An angular velocity gains ``acceleration * dt``; a linear axis's acceleration state is
        set to its control acceleration.  Returns the accelerations (6,).
        """
        accelerations = self.accelerations(x, reference_time)
        for axis, v, a in zip(
            self._axes, self._velocity_index, self._acceleration_index, strict=True
        ):
            if a < 0:
                x[v] += accelerations[axis] * dt
            else:
                x[a] = accelerations[axis]
        return accelerations
