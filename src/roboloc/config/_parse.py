"""Validation of one node's flat parameters into a :class:`FilterConfig`."""

from __future__ import annotations

import difflib
import math
import re
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import cast

import numpy as np
import numpy.typing as npt

from roboloc.core.control import CONTROL_NAMES, CONTROL_SIZE, ControlSettings
from roboloc.core.layout import MOTION_VARIABLES, BiasState, StateLayout
from roboloc.errors import ConfigError
from roboloc.frames import normalize_frame_id
from roboloc.peer import PEER_INDEX, PEER_SIZE

from . import _values as v
from ._adaptive import adaptive_noise_of_sensor, adaptive_process_noise, divergence_settings
from ._imu import gravity_settings, imu_bias_states, zero_velocity_settings
from ._limits import (
    MAX_COVARIANCE_MAGNITUDE,
    MAX_DURATION,
    MAX_FREQUENCY,
    MAX_GATE_PROBABILITY,
    MAX_GRAVITY,
    MAX_STATE_MAGNITUDE,
    MAX_UKF_ALPHA,
    MAX_UKF_KAPPA_BETA,
    MIN_FREQUENCY,
)
from ._magnetometer import parse_magnetometer
from ._nonholonomic import nonholonomic_settings
from ._values import Where
from .maps import LandmarkMap, load_landmark_map
from .schema import (
    CONTROL_KEYS,
    DEFAULT_ANGULAR_ACCELERATION_NOISE,
    DEFAULT_ANGULAR_ACCELERATION_VARIANCE,
    DEFAULT_GATE_PARTS,
    DEFAULT_GATE_RECOVERY_COUNT,
    DEFAULT_INITIAL_ESTIMATE_COVARIANCE,
    DEFAULT_MAX_STAMP_AHEAD,
    DEFAULT_MAX_STAMP_BEHIND,
    DEFAULT_PROCESS_MODEL_IMU_TIMEOUT,
    DEFAULT_PROCESS_NOISE_COVARIANCE,
    DEFAULT_STAMP_REANCHOR_MESSAGES,
    FILTER_KEYS,
    LIVE_ONLY_KEYS,
    PEER_VARIABLES,
    PLAUSIBILITY_LIMITS,
    TWO_D_PINNED_VARIABLES,
    FilterConfig,
    FilterType,
    ImuSampleTiming,
    ProcessModelName,
    SensorConfig,
    SensorKind,
    StaticTransformSpec,
)
from .sensor_kinds import SENSOR_KINDS, SENSOR_TABLE, SensorKindSpec

__all__ = ["parse_filter_params"]

#: Defaults of the bias states (docs/config.md): initial variance, random-walk density per second
RANGE_BIAS_VARIANCE = 1.0  # m^2
RANGE_BIAS_NOISE = 1e-6  # m^2/s
RANGE_SCALE_VARIANCE = 0.01  # (a std of 10 %)
RANGE_SCALE_NOISE = 1e-8  # 1/s
YAW_RATE_BIAS_VARIANCE = 1e-4  # (rad/s)^2
YAW_RATE_BIAS_NOISE = 1e-8  # (rad/s)^2/s
SPEED_SCALE_VARIANCE = 0.01  # (a std of 10 %)
SPEED_SCALE_NOISE = 1e-8  # 1/s
#: ``<kind><N>`` and ``<kind><N>_<suffix>`` for every kind of the table (longest name first)
_SENSOR_KEY = re.compile(
    "^(" + "|".join(re.escape(k) for k in sorted(SENSOR_KINDS, key=len, reverse=True)) + ")"
    r"(\d+)(?:_(.+))?$"
)
#: What a required suffix of a sensor gives, for the message when it is missing.
_REQUIRED_WHAT = {
    "map": "the file of the landmark or beacon positions",
    "track": "the distance between the wheels in metres",
}
_LIVE_PREFIXES = ("qos_overrides.",)
_CONTROL_SIZE = CONTROL_SIZE  # vx, vy, vz, vroll, vpitch, vyaw
# Names seen in the wild (the first even in the peer's documentation) that the peer never reads.
_SUFFIX_ALIASES = {
    "angular_velocity_rejection_threshold": "twist_rejection_threshold",
    "orientation_rejection_threshold": "pose_rejection_threshold",
}


def parse_filter_params(
    params: Mapping[str, object],
    *,
    source: str = "<params>",
    node_name: str = "",
    filter_type: FilterType | None = None,
    static_transforms: tuple[StaticTransformSpec, ...] = (),
) -> FilterConfig:
    """Validate the parameters of one ekf/ukf node and return its :class:`FilterConfig`.

    Args:
        params: flat parameter names (without ``~`` or namespace) and their values, as YAML
            gives them (bools, ints, floats, strings, lists).
        source: where the parameters came from, for messages (a file path).
        node_name: the node they belong to, for messages and :attr:`FilterConfig.node_name`.
        filter_type: the filter the node runs when known from elsewhere (a launch file's node
            type); a ``filter_type`` parameter that disagrees with it is an error.
        static_transforms: transforms found next to the node (launch files).

    Raises:
        ConfigError: naming the parameter, where it came from and what is wrong with it.
    """
    where = Where(source, node_name)
    if not isinstance(params, Mapping):
        raise where.error(
            f"The parameters must be a mapping of names to values. Got {v.describe(params)}."
        )
    for key in params:
        if not isinstance(key, str):
            raise where.error(f"Parameter names must be strings. Got {v.describe(key)}.")
    sensor_keys = _check_keys(where, params)
    p = params

    def get(key: str, default: object) -> object:
        return p.get(key, default)

    chosen_type = _filter_type(where, p, filter_type)
    use_control = v.flag(where, "use_control", get("use_control", False))
    live_only = _live_only(where, p)

    frequency = v.number(
        where,
        "frequency",
        get("frequency", 30.0),
        positive=True,
        minimum=MIN_FREQUENCY,
        maximum=MAX_FREQUENCY,
    )
    sensor_timeout = v.number(
        where,
        "sensor_timeout",
        get("sensor_timeout", 1.0 / frequency),
        minimum=0.0,
        maximum=MAX_DURATION,
    )
    control = _control(where, p, sensor_timeout) if use_control else None
    inactive = {} if use_control else _control_settings(where, p)
    frames = _frames(where, p, live_only.get("tf_prefix", ""))
    process_noise = (
        v.covariance(
            where,
            "process_noise_covariance",
            p["process_noise_covariance"],
            magnitude=MAX_COVARIANCE_MAGNITUDE,
        )
        if "process_noise_covariance" in p
        else DEFAULT_PROCESS_NOISE_COVARIANCE
    )
    initial_covariance = (
        v.covariance(
            where,
            "initial_estimate_covariance",
            p["initial_estimate_covariance"],
            magnitude=MAX_COVARIANCE_MAGNITUDE,
        )
        if "initial_estimate_covariance" in p
        else DEFAULT_INITIAL_ESTIMATE_COVARIANCE
    )
    initial_state = v.number_vector(
        where,
        "initial_state",
        get("initial_state", [0.0] * PEER_SIZE),
        (PEER_SIZE,),
        f"a list of {PEER_SIZE} numbers",
        magnitude=MAX_STATE_MAGNITUDE,
    )

    def flag(key: str, default: bool = False) -> bool:
        return v.flag(where, key, get(key, default))

    def real(
        key: str, default: float, *, minimum: float | None = None, maximum: float | None = None
    ) -> float:
        return v.number(where, key, get(key, default), minimum=minimum, maximum=maximum)

    def tolerance(key: str, default: float) -> float:
        """Seconds > 0; infinity turns the check off."""
        return v.number(where, key, get(key, default), positive=True, allow_inf=True)

    two_d_mode = flag("two_d_mode")
    sensors = _sensors(where, p, sensor_keys)
    state_variables = _state_variables(where, p, sensors, two_d_mode=two_d_mode)
    process_model, process_imu, imu_timeout = _process_model(
        where, p, sensors, chosen_type, state_variables
    )
    return FilterConfig(
        node_name=node_name,
        source=source,
        filter_type=chosen_type,
        frequency=frequency,
        sensor_timeout=sensor_timeout,
        two_d_mode=two_d_mode,
        map_frame=frames["map_frame"],
        odom_frame=frames["odom_frame"],
        base_link_frame=frames["base_link_frame"],
        world_frame=frames["world_frame"],
        base_link_frame_output=frames["base_link_frame_output"],
        transform_time_offset=real(
            "transform_time_offset", 0.0, minimum=-MAX_DURATION, maximum=MAX_DURATION
        ),
        transform_timeout=real("transform_timeout", 0.0, minimum=0.0, maximum=MAX_DURATION),
        publish_tf=flag("publish_tf", True),
        publish_acceleration=flag("publish_acceleration"),
        permit_corrected_publication=flag("permit_corrected_publication"),
        smooth_lagged_data=flag("smooth_lagged_data"),
        history_length=real("history_length", 0.0, minimum=0.0, maximum=MAX_DURATION),
        predict_to_current_time=flag("predict_to_current_time"),
        dynamic_process_noise_covariance=flag("dynamic_process_noise_covariance"),
        process_noise_covariance=process_noise,
        initial_estimate_covariance=initial_covariance,
        initial_state=initial_state,
        gravitational_acceleration=real(
            "gravitational_acceleration", 9.80665, minimum=0.0, maximum=MAX_GRAVITY
        ),
        reset_on_time_jump=flag("reset_on_time_jump"),
        disabled_at_startup=flag("disabled_at_startup"),
        alpha=v.number(where, "alpha", get("alpha", 0.001), positive=True, maximum=MAX_UKF_ALPHA),
        kappa=real("kappa", 0.0, minimum=-MAX_UKF_KAPPA_BETA, maximum=MAX_UKF_KAPPA_BETA),
        beta=real("beta", 2.0, minimum=-MAX_UKF_KAPPA_BETA, maximum=MAX_UKF_KAPPA_BETA),
        state_variables=state_variables,
        angular_acceleration_process_noise=_three_variances(
            where, p, "angular_acceleration_process_noise", DEFAULT_ANGULAR_ACCELERATION_NOISE
        ),
        angular_acceleration_initial_covariance=_three_variances(
            where,
            p,
            "angular_acceleration_initial_covariance",
            DEFAULT_ANGULAR_ACCELERATION_VARIANCE,
        ),
        max_stamp_ahead=tolerance("max_stamp_ahead", DEFAULT_MAX_STAMP_AHEAD),
        max_stamp_behind=tolerance("max_stamp_behind", DEFAULT_MAX_STAMP_BEHIND),
        stamp_reanchor_messages=v.integer(
            where,
            "stamp_reanchor_messages",
            get("stamp_reanchor_messages", DEFAULT_STAMP_REANCHOR_MESSAGES),
            minimum=1,
        ),
        drop_late_measurements=flag("drop_late_measurements"),
        plausibility_limits={
            name: v.number(
                where,
                f"max_plausible_{name}",
                get(f"max_plausible_{name}", default),
                positive=True,
                allow_inf=True,
            )
            for name, default in PLAUSIBILITY_LIMITS.items()
        },
        default_gate={
            part: v.number(
                where,
                f"default_{part}_rejection_probability",
                get(f"default_{part}_rejection_probability", default),
                minimum=0.0,
                maximum=MAX_GATE_PROBABILITY,
            )
            for part, default in DEFAULT_GATE_PARTS.items()
        },
        gate_recovery_count=v.integer(
            where, "gate_recovery_count", get("gate_recovery_count", DEFAULT_GATE_RECOVERY_COUNT)
        ),
        process_model=process_model,
        process_model_imu=process_imu,
        process_model_imu_timeout=imu_timeout,
        process_model_imu_sample=_imu_sample_timing(where, p),
        adaptive_process_noise=adaptive_process_noise(where, p),
        divergence=divergence_settings(where, p),
        sensors=sensors,
        control=control,
        zero_velocity=zero_velocity_settings(where, p, sensors),
        nonholonomic=nonholonomic_settings(where, p, sensors),
        static_transforms=static_transforms,
        live_only=live_only,
        inactive=inactive,
    )


#: The variables two_d_mode pins to zero: a layout without them needs no pinning, and a sensor
#: that fuses them in two_d_mode loses nothing.
_TWO_D_PINNED = frozenset(TWO_D_PINNED_VARIABLES)


def _state_variables(
    where: Where,
    params: Mapping[str, object],
    sensors: tuple[SensorConfig, ...],
    *,
    two_d_mode: bool,
) -> tuple[str, ...]:
    """roboloc's ``state_variables``: the motion variables to estimate (default: the peer's 15).

    Every variable a sensor's ``_config`` fuses must be among them, except, in ``two_d_mode``,
    the ones that mode pins to zero anyway.
    """
    key = "state_variables"
    if key not in params:
        return PEER_VARIABLES
    value = params[key]
    expected = "a list of state variable names (" + " ".join(MOTION_VARIABLES) + ")"
    if not isinstance(value, (list, tuple)) or not all(isinstance(n, str) for n in value):
        raise where.error(f"The '{key}' parameter must be {expected}. Got {v.describe(value)}.")
    try:
        layout = StateLayout.create(value)
    except ConfigError as err:
        raise where.error(f"The '{key}' parameter is not a valid state: {err}") from err
    for sensor in sensors:
        for name, used in zip(PEER_VARIABLES, sensor.update_vector, strict=True):
            if used and not layout.has(name) and not (two_d_mode and name in _TWO_D_PINNED):
                raise where.error(
                    f"The sensor '{sensor.name}' fuses {name!r} ('{sensor.name}_config') but "
                    f"'{key}' has no {name!r} (it holds {layout.describe()}). Add it to "
                    f"'{key}' or set its entry in '{sensor.name}_config' to false."
                )
    return layout.motion


def _three_variances(
    where: Where, params: Mapping[str, object], key: str, default: float
) -> tuple[float, float, float]:
    """Three non-negative variances (roll, pitch, yaw axes), or one for all three."""
    if key not in params:
        return (default, default, default)
    values = v.number_vector(
        where,
        key,
        params[key],
        (1, 3),
        "a list of 1 or 3 non-negative numbers",
        magnitude=MAX_COVARIANCE_MAGNITUDE,
    )
    if np.any(values < 0.0):
        raise where.error(
            f"The '{key}' parameter must be non-negative variances. Got {values.tolist()}."
        )
    if values.shape[0] == 1:
        return (float(values[0]),) * 3
    return (float(values[0]), float(values[1]), float(values[2]))


def _closest(word: str, choices: Iterable[str], cutoff: float) -> str | None:
    matches = difflib.get_close_matches(word, sorted(choices), n=1, cutoff=cutoff)
    return matches[0] if matches else None


def _check_keys(where: Where, params: Mapping[str, object]) -> dict[tuple[str, int], set[str]]:
    """Reject unknown keys; return the suffixes given for each sensor (``""`` = its topic)."""
    known = FILTER_KEYS | CONTROL_KEYS | LIVE_ONLY_KEYS
    sensors: dict[tuple[str, int], set[str]] = {}
    for key in params:
        if key in known or key.startswith(_LIVE_PREFIXES):
            continue
        match = _SENSOR_KEY.match(key)
        if match is None or match.group(2) != str(int(match.group(2))):
            suggestion = _closest(key, known, 0.6)
            hint = f" Did you mean '{suggestion}'?" if suggestion else ""
            raise ConfigError(
                f"Unknown parameter '{key}' in {where}.{hint} "
                "See docs/config.md for the parameters roboloc accepts."
            )
        kind = match.group(1)
        index, suffix = int(match.group(2)), match.group(3) or ""
        valid = SENSOR_TABLE[kind].suffixes
        if suffix and suffix not in valid:
            alias = _SUFFIX_ALIASES.get(suffix)
            best = alias if alias in valid else _closest(suffix, valid, 0.4)
            hint = f" Did you mean '{kind}{index}_{best}'?" if best else ""
            raise ConfigError(
                f"Unknown parameter '{key}' in {where}.{hint} "
                f"{kind} sensors take: {', '.join(sorted(valid))}."
            )
        sensors.setdefault((kind, index), set()).add(suffix)
    for (sensor_kind, index), suffixes in sorted(sensors.items()):
        name = f"{sensor_kind}{index}"
        if "" not in suffixes:
            given = ", ".join(sorted(f"{name}_{s}" for s in suffixes))
            raise where.error(
                f"The sensor '{name}' has settings ({given}) but no '{name}' parameter "
                "giving its topic."
            )
        if index > 0 and (sensor_kind, index - 1) not in sensors:
            raise where.error(
                f"The sensor '{name}' is given but '{sensor_kind}{index - 1}' is not; sensors of "
                f"a kind must be numbered from 0 without gaps (the peer stops reading at "
                "the first missing number)."
            )
    return sensors


#: The motion variables the IMU-driven process model needs (the peer's 15, in 3D).
_IMU_MODEL_VARIABLES = MOTION_VARIABLES[:15]


def _imu_sample_timing(where: Where, params: Mapping[str, object]) -> ImuSampleTiming:
    """``process_model_imu_sample``: ``point`` (default) or ``interval`` (docs/imu.md)."""
    if "process_model_imu_sample" not in params:
        return "point"
    key = "process_model_imu_sample"
    value = v.text(where, key, params[key], what="'point' or 'interval'").lower()
    if value not in ("point", "interval"):
        raise where.error(f"The '{key}' parameter must be 'point' or 'interval'. Got {value!r}.")
    return cast(ImuSampleTiming, value)


def _process_model(
    where: Where,
    params: Mapping[str, object],
    sensors: tuple[SensorConfig, ...],
    filter_type: FilterType,
    state_variables: tuple[str, ...],
) -> tuple[ProcessModelName, str, float]:
    """``process_model`` (``omni`` or ``imu``), the driving IMU and its coasting time.

    ``process_model_imu`` defaults to the first IMU sensor; it and the timeout are checked
    whatever the model (and used only by ``imu``).
    """
    value = "omni"
    if "process_model" in params:
        value = v.text(where, "process_model", params["process_model"], what="'omni' or 'imu'")
        value = value.lower()
        if value not in ("omni", "imu"):
            raise where.error(
                f"The 'process_model' parameter must be 'omni' or 'imu'. Got {value!r}."
            )
    imus = [s.name for s in sensors if s.kind == "imu"]
    imu = imus[0] if imus else ""
    if "process_model_imu" in params:
        imu = v.text(where, "process_model_imu", params["process_model_imu"], what="a sensor name")
        if imu not in imus:
            have = ", ".join(imus) or "none"
            raise where.error(
                "The 'process_model_imu' parameter must name a configured IMU sensor (imu0, "
                f"imu1, ...). Got {imu!r}; the IMU sensors are: {have}."
            )
    timeout = v.number(
        where,
        "process_model_imu_timeout",
        params.get("process_model_imu_timeout", DEFAULT_PROCESS_MODEL_IMU_TIMEOUT),
        positive=True,
        maximum=MAX_DURATION,
    )
    if value == "imu":
        if filter_type != "ekf":
            raise where.error(
                "The 'process_model' parameter 'imu' is available for the EKF only. Got "
                f"filter_type {filter_type!r}."
            )
        if not imu:
            raise where.error(
                "The 'process_model' parameter 'imu' needs an IMU sensor (imu0) to drive the "
                "prediction. Got no IMU sensor."
            )
        missing = [name for name in _IMU_MODEL_VARIABLES if name not in state_variables]
        if missing:
            raise where.error(
                "The 'process_model' parameter 'imu' needs the state variables "
                f"{' '.join(_IMU_MODEL_VARIABLES)}. Got a state without {' '.join(missing)}."
            )
    return cast(ProcessModelName, value), imu, timeout


def _filter_type(where: Where, params: Mapping[str, object], hint: FilterType | None) -> FilterType:
    if "filter_type" not in params:
        return hint or "ekf"
    value = v.text(where, "filter_type", params["filter_type"], what="'ekf' or 'ukf'").lower()
    if value not in ("ekf", "ukf"):
        raise where.error(f"The 'filter_type' parameter must be 'ekf' or 'ukf'. Got {value!r}.")
    if hint is not None and value != hint:
        raise where.error(
            f"The 'filter_type' parameter is {value!r} but the node runs the {hint} filter."
        )
    return cast(FilterType, value)


def _control_settings(where: Where, params: Mapping[str, object]) -> dict[str, object]:
    """Check the control-term settings (kept without effect while use_control is off)."""
    result: dict[str, object] = {}
    for key in sorted(CONTROL_KEYS & params.keys()):
        value = params[key]
        if key == "stamped_control":
            result[key] = v.flag(where, key, value)
        elif key == "control_timeout":
            result[key] = v.number(where, key, value, minimum=0.0, maximum=MAX_DURATION)
        elif key == "control_config":
            result[key] = v.bool_vector(where, key, value, _CONTROL_SIZE)
        else:
            result[key] = tuple(float(x) for x in _six_vector(where, key, value))
    return result


def _six_vector(where: Where, key: str, value: object) -> npt.NDArray[np.float64]:
    """Six finite numbers, one per commanded variable, each within the state's bound."""
    expected = f"a list of {_CONTROL_SIZE} numbers"
    return v.number_vector(
        where, key, value, (_CONTROL_SIZE,), expected, magnitude=MAX_STATE_MAGNITUDE
    )


def _six_numbers(
    where: Where, params: Mapping[str, object], key: str, default: tuple[float, ...]
) -> tuple[float, ...]:
    """Six finite numbers >= 0 (one per commanded variable), or ``default`` when absent."""
    if key not in params:
        return default
    value = params[key]
    numbers = _six_vector(where, key, value)
    for index, number in enumerate(numbers):
        if number < 0.0:
            raise where.error(
                f"The '{key}' parameter must be a list of {_CONTROL_SIZE} numbers >= 0; entry "
                f"{index} ({CONTROL_NAMES[index]}) is {number:g}."
            )
    return tuple(float(x) for x in numbers)


def _control(where: Where, params: Mapping[str, object], sensor_timeout: float) -> ControlSettings:
    """The control term's settings with ``use_control: true``, defaults as the peer's."""
    if "control_config" not in params:
        raise where.error(
            f"The 'control_config' parameter must be a list of {_CONTROL_SIZE} booleans (vx, vy, "
            "vz, vroll, vpitch, vyaw) when use_control is true. Got none (the peer would run "
            "without the control term)."
        )
    axes = v.bool_vector(where, "control_config", params["control_config"], _CONTROL_SIZE)
    timeout = v.number(
        where,
        "control_timeout",
        params.get("control_timeout", sensor_timeout),
        minimum=0.0,
        maximum=MAX_DURATION,
    )
    ones = (1.0,) * _CONTROL_SIZE
    acceleration_limits = _six_numbers(where, params, "acceleration_limits", ones)
    acceleration_gains = _six_numbers(where, params, "acceleration_gains", ones)
    return ControlSettings(
        axes=axes,
        timeout=timeout,
        acceleration_limits=acceleration_limits,
        acceleration_gains=acceleration_gains,
        deceleration_limits=_six_numbers(where, params, "deceleration_limits", acceleration_limits),
        deceleration_gains=_six_numbers(where, params, "deceleration_gains", acceleration_gains),
        stamped=v.flag(where, "stamped_control", params.get("stamped_control", False)),
    )


_LIVE_BOOLS = frozenset(
    {
        "print_diagnostics",
        "debug",
        "use_sim_time",
        "clear_params",
        "silent_tf_failure",
        "diagnostic_updater.use_fqn",
        "start_type_description_service",
    }
)
_LIVE_STRINGS = frozenset({"debug_out_file", "tf_prefix"})


def _live_only(where: Where, params: Mapping[str, object]) -> dict[str, object]:
    result: dict[str, object] = {}
    for key, value in params.items():
        if key in _LIVE_BOOLS:
            result[key] = v.flag(where, key, value)
        elif key in _LIVE_STRINGS:
            if not isinstance(value, str):
                raise where.error(
                    f"The '{key}' parameter must be a string. Got {v.describe(value)}."
                )
            result[key] = value.strip()
        elif key in LIVE_ONLY_KEYS:  # the diagnostic periods
            result[key] = v.number(where, key, value, minimum=0.0, maximum=MAX_DURATION)
        elif key.startswith(_LIVE_PREFIXES):
            result[key] = value
    return result


def _frames(where: Where, params: Mapping[str, object], tf_prefix: object) -> dict[str, str]:
    """The frame ids, normalised, with a ROS 1 ``tf_prefix`` prepended as the peer does."""
    frames: dict[str, str] = {}
    for key, default in (
        ("map_frame", "map"),
        ("odom_frame", "odom"),
        ("base_link_frame", "base_link"),
    ):
        frames[key] = v.text(where, key, params.get(key, default), what="a frame id")
    frames["base_link_frame_output"] = v.text(
        where,
        "base_link_frame_output",
        params.get("base_link_frame_output", frames["base_link_frame"]),
        what="a frame id",
    )
    frames["world_frame"] = v.text(
        where, "world_frame", params.get("world_frame", frames["odom_frame"]), what="a frame id"
    )
    prefix = normalize_frame_id(str(tf_prefix)).rstrip("/")
    for key, value in frames.items():
        value = normalize_frame_id(value)
        if not value:
            raise where.error(f"The '{key}' parameter must be a frame id. Got {value!r}.")
        frames[key] = f"{prefix}/{value}" if prefix else value
    if frames["world_frame"] not in (frames["map_frame"], frames["odom_frame"]):
        raise where.error(
            f"The 'world_frame' parameter must be the map_frame ({frames['map_frame']!r}) or "
            f"the odom_frame ({frames['odom_frame']!r}). Got {frames['world_frame']!r}."
        )
    pairs = (
        ("map_frame", "odom_frame"),
        ("map_frame", "base_link_frame"),
        ("odom_frame", "base_link_frame"),
        ("map_frame", "base_link_frame_output"),
        ("odom_frame", "base_link_frame_output"),
    )
    for first, second in pairs:
        if frames[first] == frames[second]:
            raise where.error(
                f"The '{first}' and '{second}' parameters must name different frames. "
                f"Both are {frames[first]!r}."
            )
    return frames


def _sensors(
    where: Where, params: Mapping[str, object], sensor_keys: Mapping[tuple[str, int], set[str]]
) -> tuple[SensorConfig, ...]:
    order: dict[str, int] = {kind: position for position, kind in enumerate(SENSOR_KINDS)}
    result = []
    for kind, index in sorted(sensor_keys, key=lambda item: (order[item[0]], item[1])):
        result.append(_sensor(where, params, kind, f"{kind}{index}"))
    return tuple(result)


def _sensor(
    where: Where, params: Mapping[str, object], kind: SensorKind, name: str
) -> SensorConfig:
    def get(suffix: str, default: object) -> object:
        return params.get(f"{name}_{suffix}", default)

    def flag(suffix: str) -> bool:
        return v.flag(where, f"{name}_{suffix}", get(suffix, False))

    def threshold(suffix: str) -> float:
        key = f"{name}_{suffix}"
        return v.number(where, key, params.get(key, float("inf")), minimum=0.0, allow_inf=True)

    spec = SENSOR_TABLE[kind]
    if spec.model:
        return _model_sensor(where, params, spec, name)
    suffixes = spec.suffixes

    def option(suffix: str) -> bool:
        return flag(suffix) if suffix in suffixes else False

    def gate(suffix: str | None) -> float:
        return threshold(suffix) if suffix is not None else float("inf")

    topic = v.text(where, name, params[name], what="a topic name (a string)")
    update_vector = (
        v.bool_vector(where, f"{name}_config", params[f"{name}_config"], PEER_SIZE)
        if f"{name}_config" in params
        else (False,) * PEER_SIZE
    )
    yaw_rate_bias = _bias_state(
        where,
        params,
        name=name,
        what="yaw_rate_bias",
        flag_suffix="estimate_yaw_rate_bias",
        defaults=(YAW_RATE_BIAS_VARIANCE, YAW_RATE_BIAS_NOISE),
        fixed=False,
        suffixes=suffixes,
    )
    if yaw_rate_bias[1] is not None and not update_vector[PEER_INDEX["vyaw"]]:
        raise where.error(
            f"The sensor '{name}' estimates a yaw-rate bias ('{name}_estimate_yaw_rate_bias') "
            f"but does not fuse vyaw: set entry 12 (vyaw) of '{name}_config' to true."
        )
    speed_scale = _scale_state(
        where, params, name, suffixes, (SPEED_SCALE_VARIANCE, SPEED_SCALE_NOISE)
    )
    if speed_scale[1] is not None and not any(
        update_vector[PEER_INDEX[v]] for v in ("vx", "vy", "vz", "vyaw")
    ):
        raise where.error(
            f"The sensor '{name}' estimates a speed scale ('{name}_estimate_scale') but fuses "
            f"no speed: set an entry of vx, vy, vz or vyaw (7, 8, 9, 12) of '{name}_config' "
            "to true."
        )
    differential = option("differential")
    relative = option("relative")
    if differential and relative:
        relative = False  # the peer warns and uses differential mode
    return SensorConfig(
        name=name,
        kind=kind,
        topic=topic,
        update_vector=update_vector,
        differential=differential,
        relative=relative,
        pose_rejection_threshold=gate(spec.pose_threshold),
        twist_rejection_threshold=gate(spec.twist_threshold),
        linear_acceleration_rejection_threshold=gate(spec.acceleration_threshold),
        explicit_thresholds=frozenset(
            field
            for field, suffix in (
                ("pose_rejection_threshold", spec.pose_threshold),
                ("twist_rejection_threshold", spec.twist_threshold),
                ("linear_acceleration_rejection_threshold", spec.acceleration_threshold),
            )
            if suffix is not None and f"{name}_{suffix}" in params
        ),
        remove_gravitational_acceleration=option("remove_gravitational_acceleration"),
        pose_use_child_frame=option("pose_use_child_frame"),
        queue_size=v.integer(where, f"{name}_queue_size", get("queue_size", 1)),
        nodelay=flag("nodelay"),
        yaw_rate_bias_state=yaw_rate_bias[1],
        scale_state=speed_scale[1],
        gyro_bias_states=(
            imu_bias_states(where, params, name, "gyro_bias") if "gyro_bias" in suffixes else ()
        ),
        accel_bias_states=(
            imu_bias_states(where, params, name, "accel_bias") if "accel_bias" in suffixes else ()
        ),
        adaptive_noise=adaptive_noise_of_sensor(where, params, name),
        covariance_scale=v.number(
            where, f"{name}_covariance_scale", get("covariance_scale", 1.0), positive=True
        ),
        gravity=gravity_settings(where, params, name) if "gravity" in suffixes else None,
    )


def _per_beacon(
    where: Where,
    params: Mapping[str, object],
    name: str,
    spec: SensorKindSpec,
    offset: tuple[float, BiasState | None],
    landmark_map: LandmarkMap | None,
) -> tuple[tuple[float, BiasState | None], tuple[BiasState, ...]]:
    """With ``<name>_bias_per_beacon: true`` the range offset becomes one state per beacon."""
    key = f"{name}_bias_per_beacon"
    if "bias_per_beacon" not in spec.suffixes or not v.flag(where, key, params.get(key, False)):
        return offset, ()
    value, state = offset
    if state is None or landmark_map is None:
        raise where.error(
            f"The '{key}' parameter needs '{name}_estimate_bias: true' (it splits the estimated "
            "range offset into one state per beacon)."
        )
    states = tuple(
        BiasState(f"{state.name}_{lid}", initial=value, variance=state.variance, noise=state.noise)
        for lid in landmark_map
    )
    return (value, None), states


def _bias_state(
    where: Where,
    params: Mapping[str, object],
    *,
    name: str,
    what: str,
    flag_suffix: str,
    defaults: tuple[float, float],
    fixed: bool = True,
    suffixes: frozenset[str],
) -> tuple[float, BiasState | None]:
    """``<name>_<what>`` (the value) and, with ``<name>_<flag_suffix>: true``, its bias state;
    ``(0.0, None)`` for a sensor kind whose ``suffixes`` lack the flag.

    ``<name>_<what>_variance`` and ``<name>_<what>_noise`` are only accepted with the flag on,
    and so is ``<name>_<what>`` itself unless the bias can be ``fixed`` (configured).
    """
    if flag_suffix not in suffixes:
        return 0.0, None

    def key(suffix: str) -> str:
        return f"{name}_{suffix}"

    value = v.number(
        where,
        key(what),
        params.get(key(what), 0.0),
        minimum=-MAX_STATE_MAGNITUDE,
        maximum=MAX_STATE_MAGNITUDE,
    )
    estimate = v.flag(where, key(flag_suffix), params.get(key(flag_suffix), False))
    if not estimate:
        for suffix in (*(() if fixed else (what,)), f"{what}_variance", f"{what}_noise"):
            if key(suffix) in params:
                raise where.error(
                    f"The '{key(suffix)}' parameter only applies to an estimated bias: set "
                    f"'{key(flag_suffix)}' to true, or remove it."
                )
        return value, None
    variance = v.number(
        where, key(f"{what}_variance"), params.get(key(f"{what}_variance"), defaults[0]),
        positive=True, maximum=MAX_COVARIANCE_MAGNITUDE,
    )  # fmt: skip
    noise = v.number(
        where,
        key(f"{what}_noise"),
        params.get(key(f"{what}_noise"), defaults[1]),
        minimum=0.0,
        maximum=MAX_COVARIANCE_MAGNITUDE,
    )
    return value, BiasState(key(what), initial=value, variance=variance, noise=noise)


def _scale_state(
    where: Where,
    params: Mapping[str, object],
    name: str,
    suffixes: frozenset[str],
    defaults: tuple[float, float],
) -> tuple[float, BiasState | None]:
    """``<name>_estimate_scale``: a scale error state (a range's or an odometry's speeds)."""
    return _bias_state(
        where,
        params,
        name=name,
        what="scale",
        flag_suffix="estimate_scale",
        defaults=defaults,
        fixed=False,
        suffixes=suffixes,
    )


def _map_path(where: Where, key: str, value: object) -> Path:
    """A map file named relative to the parameter file (or the working folder)."""
    path = Path(v.text(where, key, value, what="the path of a landmark map file"))
    if not path.is_absolute():
        origin = Path(where.source)
        if origin.is_file():
            path = origin.parent / path
    return path


def _model_sensor(
    where: Where, params: Mapping[str, object], spec: SensorKindSpec, name: str
) -> SensorConfig:
    """A range, landmark, wheels or mag sensor (roboloc's extensions; see docs/config.md)."""

    def key(suffix: str) -> str:
        return f"{name}_{suffix}"

    def threshold(suffix: str) -> float:
        value = params.get(key(suffix), math.inf)
        return v.number(where, key(suffix), value, positive=True, allow_inf=True)

    topic = v.text(where, name, params[name], what="a topic name (a string)")
    suffixes = spec.suffixes
    for needed in sorted(spec.required):
        if key(needed) not in params:
            what = _REQUIRED_WHAT.get(needed, "see docs/config.md")
            raise where.error(f"The sensor '{name}' needs a '{key(needed)}' parameter: {what}.")
    landmark_map = None
    lever_arm = (0.0, 0.0, 0.0)
    track = 0.0
    if "map" in suffixes:
        try:
            landmark_map = load_landmark_map(_map_path(where, key("map"), params[key("map")]))
        except ConfigError as err:
            raise where.error(f"The '{key('map')}' parameter: {err}") from err
        if key("lever_arm") in params:
            arm = v.number_vector(
                where,
                key("lever_arm"),
                params[key("lever_arm")],
                (3,),
                "a list of 3 numbers",
                magnitude=MAX_STATE_MAGNITUDE,
            )
            lever_arm = (float(arm[0]), float(arm[1]), float(arm[2]))
    if "track" in suffixes:
        track = v.number(
            where, key("track"), params[key("track")], positive=True, maximum=MAX_STATE_MAGNITUDE
        )
    pose_gate = threshold(spec.pose_threshold) if spec.pose_threshold else math.inf
    twist_gate = threshold(spec.twist_threshold) if spec.twist_threshold else math.inf
    range_bias = _bias_state(
        where,
        params,
        name=name,
        what="bias",
        flag_suffix="estimate_bias",
        defaults=(RANGE_BIAS_VARIANCE, RANGE_BIAS_NOISE),
        suffixes=suffixes,
    )
    range_bias, beacon_biases = _per_beacon(where, params, name, spec, range_bias, landmark_map)
    range_scale = _scale_state(
        where, params, name, suffixes, (RANGE_SCALE_VARIANCE, RANGE_SCALE_NOISE)
    )
    return SensorConfig(
        name=name,
        kind=spec.kind,
        topic=topic,
        pose_rejection_threshold=pose_gate,
        twist_rejection_threshold=twist_gate,
        queue_size=v.integer(where, key("queue_size"), params.get(key("queue_size"), 1)),
        nodelay=v.flag(where, key("nodelay"), params.get(key("nodelay"), False)),
        landmark_map=landmark_map,
        robust_threshold=threshold("robust_threshold"),
        lever_arm=lever_arm,
        bias=range_bias[0],
        bias_state=range_bias[1],
        beacon_bias_states=beacon_biases,
        scale_state=range_scale[1],
        planar=(
            v.flag(where, key("planar"), params.get(key("planar"), False))
            if "planar" in suffixes
            else False
        ),
        track=track,
        magnetometer=parse_magnetometer(where, params, name) if spec.kind == "mag" else None,
        adaptive_noise=adaptive_noise_of_sensor(where, params, name),
    )
