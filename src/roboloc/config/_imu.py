"""An IMU's bias blocks (``imuN_gyro_bias``, ``imuN_accel_bias``): three bias states each;
the zero-velocity updates' settings (``zero_velocity_*``), which make them observable parked.

With ``imu0_gyro_bias: true`` the filter estimates the gyro biases ``imu0_gyro_bias_x``,
``_y``, ``_z`` (rad/s, along the IMU's own axes); with ``imu0_accel_bias: true`` the
accelerometer biases ``imu0_accel_bias_x``, ``_y``, ``_z`` (m/s^2).  Each block takes
``_initial`` (its value before any measurement), ``_initial_variance`` and ``_noise`` (the
random walk's variance per second), each one number for the three axes or a list of three.
The defaults are those of a typical consumer MEMS IMU (docs/config.md, "IMU bias blocks").
"""

from __future__ import annotations

from collections.abc import Mapping

from roboloc.core.layout import BiasState

from . import _values as v
from ._limits import MAX_COVARIANCE_MAGNITUDE, MAX_DURATION, MAX_STATE_MAGNITUDE
from ._values import Where
from .schema import GRAVITY_TIME_CONSTANT_S, GravitySettings, SensorConfig, ZeroVelocitySettings

__all__ = [
    "ACCEL_BIAS_NOISE",
    "ACCEL_BIAS_VARIANCE",
    "GYRO_BIAS_NOISE",
    "GYRO_BIAS_VARIANCE",
    "IMU_BIAS_AXES",
    "gravity_settings",
    "imu_bias_states",
    "zero_velocity_settings",
]

#: The axes of a bias block, in state order (the IMU's own x, y, z).
IMU_BIAS_AXES = ("x", "y", "z")
#: Gyro bias: an initial standard deviation of 1 deg/s (0.01745 rad/s), the turn-on offset a
#: consumer MEMS gyro's data sheet allows after mounting, squared.
GYRO_BIAS_VARIANCE = 3.0e-4  # (rad/s)^2
#: Gyro bias random walk: 1e-4 rad/s per sqrt(s) (0.34 deg/s per sqrt(hour)), the upper end of
#: the in-run drift of consumer MEMS gyros (bias instability of a few deg/h plus temperature).
GYRO_BIAS_NOISE = 1.0e-8  # (rad/s)^2/s
#: Accelerometer bias: an initial standard deviation of 0.2 m/s^2 (about 20 mg, the zero-g
#: offset a consumer MEMS accelerometer's data sheet allows), squared.
ACCEL_BIAS_VARIANCE = 0.04  # (m/s^2)^2
#: Accelerometer bias random walk: 1e-3 m/s^2 per sqrt(s).
ACCEL_BIAS_NOISE = 1.0e-6  # (m/s^2)^2/s

_BLOCKS = {
    "gyro_bias": ("rad/s", GYRO_BIAS_VARIANCE, GYRO_BIAS_NOISE),
    "accel_bias": ("m/s^2", ACCEL_BIAS_VARIANCE, ACCEL_BIAS_NOISE),
}


def imu_bias_states(
    where: Where, params: Mapping[str, object], name: str, block: str
) -> tuple[BiasState, ...]:
    """The three bias states of ``<name>_<block>`` (``block``: ``gyro_bias`` or
    ``accel_bias``), or none when it is not estimated.

    Raises:
        ConfigError: for a value of the wrong type or range, or a ``_initial``,
            ``_initial_variance`` or ``_noise`` key given without the block turned on.
    """
    flag_key = f"{name}_{block}"
    unit, default_variance, default_noise = _BLOCKS[block]
    if not v.flag(where, flag_key, params.get(flag_key, False)):
        for suffix in ("_initial", "_initial_variance", "_noise"):
            if f"{flag_key}{suffix}" in params:
                raise where.error(
                    f"The '{flag_key}{suffix}' parameter only applies to an estimated bias: "
                    f"set '{flag_key}' to true, or remove it."
                )
        return ()
    initial = _three(where, params, f"{flag_key}_initial", 0.0, f"numbers ({unit})", lowest=None)
    variance = _three(
        where, params, f"{flag_key}_initial_variance", default_variance,
        f"positive variances (({unit})^2)", lowest=0.0, strictly=True,
    )  # fmt: skip
    noise = _three(
        where, params, f"{flag_key}_noise", default_noise,
        f"non-negative variances per second (({unit})^2/s)", lowest=0.0,
    )  # fmt: skip
    return tuple(
        BiasState(f"{flag_key}_{axis}", initial=initial[k], variance=variance[k], noise=noise[k])
        for k, axis in enumerate(IMU_BIAS_AXES)
    )


def gravity_settings(
    where: Where, params: Mapping[str, object], name: str
) -> GravitySettings | None:
    """The settings of ``<name>_gravity: true`` (the accelerometer fused as the direction of
    gravity, docs/imu.md), else None.

    Raises:
        ConfigError: for a value that is not a number in its range, or a ``_gravity_variance``,
            ``_gravity_norm_tolerance`` or ``_gravity_time_constant`` key given without
            ``<name>_gravity: true``.
    """
    flag_key = f"{name}_gravity"
    if not v.flag(where, flag_key, params.get(flag_key, False)):
        for suffix in ("_variance", "_norm_tolerance", "_time_constant"):
            if f"{flag_key}{suffix}" in params:
                raise where.error(
                    f"The '{flag_key}{suffix}' parameter only applies to an accelerometer fused "
                    f"as gravity: set '{flag_key}' to true, or remove it."
                )
        return None
    d = GravitySettings()
    # the low-pass turns with the bias-corrected gyro: without the bias states, or when the
    # filter's rates are states of their own (the peer's model splits a gyro reading between
    # its rate and the bias), it would carry the bias into the tilt (bias x time constant), so
    # it is on by default only for an IMU with gyro-bias states under the IMU-driven model
    driven = params.get("process_model") == "imu"
    with_bias = driven and params.get(f"{name}_gyro_bias", False) is True
    time_constant = GRAVITY_TIME_CONSTANT_S if with_bias else d.time_constant
    return GravitySettings(
        variance=v.number(
            where, f"{flag_key}_variance", params.get(f"{flag_key}_variance", d.variance),
            minimum=0.0, maximum=MAX_COVARIANCE_MAGNITUDE,
        ),
        norm_tolerance=v.number(
            where, f"{flag_key}_norm_tolerance",
            params.get(f"{flag_key}_norm_tolerance", d.norm_tolerance),
            positive=True, allow_inf=True,
        ),
        time_constant=v.number(
            where, f"{flag_key}_time_constant",
            params.get(f"{flag_key}_time_constant", time_constant),
            minimum=0.0, maximum=MAX_COVARIANCE_MAGNITUDE,
        ),
    )  # fmt: skip


def _three(
    where: Where,
    params: Mapping[str, object],
    key: str,
    default: float,
    what: str,
    *,
    lowest: float | None,
    strictly: bool = False,
) -> tuple[float, float, float]:
    """One number for the three axes, or a list of one or three; each above ``lowest``
    (inclusive unless ``strictly``)."""
    if key not in params:
        return (default, default, default)
    value = params[key]
    limit = MAX_STATE_MAGNITUDE if lowest is None else MAX_COVARIANCE_MAGNITUDE
    expected = f"a number or a list of 3 {what}"
    if isinstance(value, list | tuple):
        values = [float(x) for x in v.number_vector(where, key, value, (1, 3), expected)]
    else:
        values = [v.number(where, key, value)]
    for x in values:
        low = lowest is not None and (x <= lowest if strictly else x < lowest)
        if low or abs(x) > limit:
            shown = values[0] if len(values) == 1 else values
            raise where.error(f"The '{key}' parameter must be {expected}. Got {shown}.")
    if len(values) == 1:
        return (values[0], values[0], values[0])
    return (values[0], values[1], values[2])


#: The zero-velocity keys after ``zero_velocity_``, their field and upper bound (each > 0).
_ZERO_VELOCITY_KEYS = {
    "speed_threshold": MAX_STATE_MAGNITUDE,
    "rate_threshold": MAX_STATE_MAGNITUDE,
    "gyro_threshold": MAX_STATE_MAGNITUDE,
    "acceleration_threshold": MAX_STATE_MAGNITUDE,
    "hold_time": MAX_DURATION,
    "linear_variance": MAX_COVARIANCE_MAGNITUDE,
    "angular_variance": MAX_COVARIANCE_MAGNITUDE,
}


def zero_velocity_settings(
    where: Where, params: Mapping[str, object], sensors: tuple[SensorConfig, ...]
) -> ZeroVelocitySettings | None:
    """The zero-velocity settings with ``zero_velocity_update: true``, else None (the other
    ``zero_velocity_*`` keys are checked either way, and kept without effect while it is off).

    Raises:
        ConfigError: for a value that is not a positive number, or zero-velocity updates
            without a sensor of wheel speeds (an odom or twist sensor fusing a velocity): an
            IMU alone cannot tell standing still from driving steadily.
    """
    values = v.positive_numbers(where, params, "zero_velocity", _ZERO_VELOCITY_KEYS)
    if not v.flag(where, "zero_velocity_update", params.get("zero_velocity_update", False)):
        return None
    if not any(s.measures_speed for s in sensors):
        raise where.error(
            "The 'zero_velocity_update' parameter needs a sensor of wheel speeds (an odom or "
            "twist sensor fusing vx, vy, vz or vyaw): an IMU alone cannot tell standing still "
            "from driving at a steady speed."
        )
    return ZeroVelocitySettings(**values)
