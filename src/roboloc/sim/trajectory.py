"""Ground truth of a planar robot: scripted motion segments or a random-acceleration walk.

The robot moves on the plane z = 0 of the world (``map``) frame.  Its body velocity is
``(vx, vy, wz)`` in base_link (``vy`` is always 0 for a differential drive); the pose is
``(x, y, yaw)`` in the world.  The truth is sampled every ``dt`` seconds from ``t = 0``:

* :func:`scripted_truth` follows :class:`Motion` segments (straight, stop, turn in place, arc,
  strafe) whose target velocities are tracked with limited linear and angular acceleration, so
  every velocity is continuous and every acceleration finite; a :class:`Kidnap` teleports the
  robot to another pose and heading while its velocities carry on;
* :func:`random_walk_truth` is the motion model the EKF assumes: the body velocities are driven
  by white acceleration noise of known spectral density, for the consistency check.

Units: metres, radians, seconds.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np
import numpy.typing as npt

from roboloc.errors import ConfigError

__all__ = [
    "Base",
    "Kidnap",
    "KidnapEvent",
    "Motion",
    "Segment",
    "Truth",
    "arc",
    "random_walk_truth",
    "scripted_truth",
    "stop",
    "strafe",
    "straight",
    "turn_in_place",
]

FloatArray = npt.NDArray[np.float64]
Base = Literal["diff_drive", "omni"]


@dataclass(frozen=True, kw_only=True)
class Motion:
    """Drive at the target body velocity ``(vx, vy, wz)`` for ``duration_s`` seconds."""

    duration_s: float
    vx_mps: float = 0.0
    vy_mps: float = 0.0
    wz_radps: float = 0.0


@dataclass(frozen=True, kw_only=True)
class Kidnap:
    """Teleport: add ``(dx, dy)`` metres (world frame) and ``dyaw`` radians to the pose."""

    dx_m: float
    dy_m: float
    dyaw_rad: float


Segment = Motion | Kidnap


def straight(duration_s: float, speed_mps: float) -> Motion:
    return Motion(duration_s=duration_s, vx_mps=speed_mps)


def stop(duration_s: float) -> Motion:
    return Motion(duration_s=duration_s)


def turn_in_place(angle_rad: float, rate_radps: float) -> Motion:
    """Turn by ``angle_rad`` at ``|rate_radps|`` (the rate limiter keeps the total angle)."""
    rate = abs(rate_radps)
    if rate <= 0.0 or not math.isfinite(angle_rad):
        raise ConfigError(f"A turn needs a finite angle and a rate > 0. Got {angle_rad}, {rate}.")
    return Motion(duration_s=abs(angle_rad) / rate, wz_radps=math.copysign(rate, angle_rad))


def arc(duration_s: float, speed_mps: float, yaw_rate_radps: float) -> Motion:
    return Motion(duration_s=duration_s, vx_mps=speed_mps, wz_radps=yaw_rate_radps)


def strafe(duration_s: float, vx_mps: float, vy_mps: float, wz_radps: float = 0.0) -> Motion:
    """Omnidirectional motion with a lateral velocity (only for an ``omni`` base)."""
    return Motion(duration_s=duration_s, vx_mps=vx_mps, vy_mps=vy_mps, wz_radps=wz_radps)


@dataclass(frozen=True)
class KidnapEvent:
    """A teleport at ``t_s`` (seconds from the start) by ``(dx, dy, dyaw)``."""

    t_s: float
    dx_m: float
    dy_m: float
    dyaw_rad: float


@dataclass(frozen=True, eq=False)
class Truth:
    """The true motion, sampled every ``dt_s``: arrays of shape (N,).

    ``yaw`` is continuous (not wrapped); ``ax``/``ay`` are the body-frame inertial acceleration
    (``dv/dt + w x v``), ``dwz`` the angular acceleration.  ``kidnaps`` lists the teleports.
    ``commands`` (N, 3), for a scripted truth, is the commanded body velocity ``(vx, vy, wz)``
    in force from each sample on (the segment's target, which the velocity approaches at the
    acceleration limits); ``None`` for a random walk.
    """

    dt_s: float
    t: FloatArray
    x: FloatArray
    y: FloatArray
    yaw: FloatArray
    vx: FloatArray
    vy: FloatArray
    wz: FloatArray
    ax: FloatArray
    ay: FloatArray
    dwz: FloatArray
    kidnaps: tuple[KidnapEvent, ...] = ()
    commands: FloatArray | None = None

    def __len__(self) -> int:
        return int(self.t.shape[0])

    @property
    def duration_s(self) -> float:
        return float(self.t[-1])


def _check_positive(name: str, value: float) -> None:
    if not (math.isfinite(value) and value > 0.0):
        raise ConfigError(f"The {name!r} must be a finite number > 0. Got {value!r}.")


def _integrate(
    dt: float,
    vx: FloatArray,
    vy: FloatArray,
    wz: FloatArray,
    jumps: dict[int, Kidnap],
    *,
    yaw0: float = 0.0,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Pose from body velocities (midpoint heading); ``jumps[k]`` applies before sample k."""
    n = vx.shape[0]
    x = np.zeros(n)
    y = np.zeros(n)
    yaw = np.zeros(n)
    yaw[0] = yaw0
    for k in range(1, n):
        mid = yaw[k - 1] + 0.5 * wz[k - 1] * dt
        c, s = math.cos(mid), math.sin(mid)
        x[k] = x[k - 1] + (c * vx[k - 1] - s * vy[k - 1]) * dt
        y[k] = y[k - 1] + (s * vx[k - 1] + c * vy[k - 1]) * dt
        yaw[k] = yaw[k - 1] + wz[k - 1] * dt
        jump = jumps.get(k)
        if jump is not None:
            x[k] += jump.dx_m
            y[k] += jump.dy_m
            yaw[k] += jump.dyaw_rad
    return x, y, yaw


def _accelerations(
    dt: float, vx: FloatArray, vy: FloatArray, wz: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Body-frame inertial acceleration and angular acceleration (forward differences)."""
    dvx = np.append(np.diff(vx) / dt, 0.0)
    dvy = np.append(np.diff(vy) / dt, 0.0)
    dwz = np.append(np.diff(wz) / dt, 0.0)
    return dvx - wz * vy, dvy + wz * vx, dwz


def scripted_truth(
    segments: Sequence[Segment],
    *,
    dt_s: float = 0.01,
    base: Base = "diff_drive",
    max_linear_accel_mps2: float = 1.0,
    max_angular_accel_radps2: float = 2.0,
) -> Truth:
    """Follow the segments from the origin, heading along +x, at rest.

    Raises:
        ConfigError: for a non-positive duration or limit, a lateral velocity on a differential
            drive, or a script without any motion.
    """
    _check_positive("dt_s", dt_s)
    _check_positive("max_linear_accel_mps2", max_linear_accel_mps2)
    _check_positive("max_angular_accel_radps2", max_angular_accel_radps2)
    targets: list[tuple[float, float, float]] = []
    jumps: dict[int, Kidnap] = {}
    for index, segment in enumerate(segments):
        if isinstance(segment, Kidnap):
            if not targets:
                raise ConfigError(f"Segment {index}: a kidnap needs motion before it.")
            jumps[len(targets)] = segment
            continue
        _check_positive(f"segments[{index}].duration_s", segment.duration_s)
        if base == "diff_drive" and segment.vy_mps != 0.0:
            raise ConfigError(
                f"Segment {index} asks for a lateral velocity of {segment.vy_mps} m/s, which a "
                "differential drive cannot have; use base='omni'."
            )
        steps = max(1, round(segment.duration_s / dt_s))
        # the duration is rounded to whole steps; the velocities are scaled to keep the
        # distance and the angle of the segment exact
        keep = segment.duration_s / (steps * dt_s)
        wanted = (segment.vx_mps * keep, segment.vy_mps * keep, segment.wz_radps * keep)
        targets.extend([wanted] * steps)
    if not targets:
        raise ConfigError("A scripted trajectory needs at least one motion segment.")
    target = np.array([*targets, (0.0, 0.0, 0.0)])
    n = target.shape[0]
    velocity = np.zeros((n, 3))
    step_limit = np.array([max_linear_accel_mps2, max_linear_accel_mps2, max_angular_accel_radps2])
    step_limit = step_limit * dt_s
    for k in range(1, n):
        change = np.clip(target[k - 1] - velocity[k - 1], -step_limit, step_limit)
        velocity[k] = velocity[k - 1] + change
    vx, vy, wz = (velocity[:, i].copy() for i in range(3))
    x, y, yaw = _integrate(dt_s, vx, vy, wz, jumps)
    ax, ay, dwz = _accelerations(dt_s, vx, vy, wz)
    t = np.arange(n, dtype=np.float64) * dt_s
    events = tuple(
        KidnapEvent(float(t[k]), j.dx_m, j.dy_m, j.dyaw_rad) for k, j in sorted(jumps.items())
    )
    commands = target.copy()
    commands.setflags(write=False)
    return Truth(dt_s, t, x, y, yaw, vx, vy, wz, ax, ay, dwz, events, commands)


def random_walk_truth(
    rng: np.random.Generator,
    *,
    duration_s: float,
    dt_s: float = 0.01,
    vx0_mps: float = 1.0,
    wz0_radps: float = 0.0,
    q_vx: float,
    q_wz: float,
) -> Truth:
    """A differential drive whose ``vx`` and ``wz`` are Wiener processes.

    Over every step ``dt`` the velocities change by zero-mean Gaussian increments of variance
    ``q_vx * dt`` (m^2/s^3) and ``q_wz * dt`` (rad^2/s^3): exactly the process noise an EKF with
    ``process_noise_covariance`` entries ``q_vx`` (vx) and ``q_wz`` (vyaw), and zeros elsewhere,
    assumes, since the EKF adds ``Q * dt`` per prediction of ``dt`` seconds.
    """
    _check_positive("duration_s", duration_s)
    _check_positive("dt_s", dt_s)
    for name, value in (("q_vx", q_vx), ("q_wz", q_wz)):
        if not (math.isfinite(value) and value >= 0.0):
            raise ConfigError(f"The {name!r} must be a finite number >= 0. Got {value!r}.")
    n = round(duration_s / dt_s) + 1
    increments = rng.standard_normal((n - 1, 2)) * np.sqrt(np.array([q_vx, q_wz]) * dt_s)
    vx = np.concatenate(([vx0_mps], vx0_mps + np.cumsum(increments[:, 0])))
    wz = np.concatenate(([wz0_radps], wz0_radps + np.cumsum(increments[:, 1])))
    vy = np.zeros(n)
    x, y, yaw = _integrate(dt_s, vx, vy, wz, {})
    ax, ay, dwz = _accelerations(dt_s, vx, vy, wz)
    t = np.arange(n, dtype=np.float64) * dt_s
    return Truth(dt_s, t, x, y, yaw, vx, vy, wz, ax, ay, dwz)
