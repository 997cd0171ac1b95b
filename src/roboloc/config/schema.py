"""The validated configuration of one state-estimation node, and the names it accepts.

:func:`roboloc.config.parse_filter_params` fills these records from the flat parameters of
one ekf/ukf node; the key tables here are the names it accepts.  docs/config.md lists every
parameter with its type, default and meaning.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Literal

import numpy as np
import numpy.typing as npt

from roboloc.core.adaptive import AdaptiveNoise, DivergenceSettings
from roboloc.core.constraints import DEFAULT_NONHOLONOMIC_VARIANCE, DEFAULT_REVERSAL_THRESHOLD
from roboloc.core.control import ControlSettings
from roboloc.core.layout import OMNI_3D, BiasState, StateLayout
from roboloc.errors import ConfigError
from roboloc.frames import Transform
from roboloc.peer import PEER_INDEX, PEER_SIZE, PEER_VARIABLES

from ._adaptive import ADAPTIVE_FILTER_KEYS
from .maps import LandmarkMap
from .sensor_kinds import (
    MODEL_SENSOR_KINDS,
    SENSOR_KINDS,
    SENSOR_SUFFIXES,
    SENSOR_TABLE,
    YAW_RATE_BIAS_SUFFIXES,
)

__all__ = [
    "CONTROL_KEYS",
    "DEFAULT_ANGULAR_ACCELERATION_NOISE",
    "DEFAULT_ANGULAR_ACCELERATION_VARIANCE",
    "DEFAULT_GATE_PARTS",
    "DEFAULT_GATE_RECOVERY_COUNT",
    "DEFAULT_INITIAL_ESTIMATE_COVARIANCE",
    "DEFAULT_MAX_STAMP_AHEAD",
    "DEFAULT_MAX_STAMP_BEHIND",
    "DEFAULT_PROCESS_MODEL_IMU_TIMEOUT",
    "DEFAULT_PROCESS_NOISE_COVARIANCE",
    "DEFAULT_STAMP_REANCHOR_MESSAGES",
    "FILTER_KEYS",
    "GRAVITY_TIME_CONSTANT_S",
    "LIVE_ONLY_KEYS",
    "MODEL_SENSOR_KINDS",
    "PEER_VARIABLES",
    "PLAUSIBILITY_LIMITS",
    "SENSOR_KINDS",
    "SENSOR_SUFFIXES",
    "TWO_D_PINNED_VARIABLES",
    "YAW_RATE_BIAS_SUFFIXES",
    "FilterConfig",
    "FilterType",
    "GravitySettings",
    "ImuSampleTiming",
    "MagnetometerSettings",
    "NonholonomicSettings",
    "ProcessModelName",
    "SensorConfig",
    "SensorKind",
    "StaticTransformSpec",
    "ZeroVelocitySettings",
]

FloatArray = npt.NDArray[np.float64]
#: The name of a sensor kind: a key of :data:`~roboloc.config.sensor_kinds.SENSOR_TABLE`.
SensorKind = str
FilterType = Literal["ekf", "ukf"]
ProcessModelName = Literal["omni", "imu"]
#: What a sample of the driving IMU stands for (``process_model_imu_sample``): the rate and
#: specific force at its stamp (``point``) or their means over the interval ending there.
ImuSampleTiming = Literal["point", "interval"]
#: How long (s) an IMU-driven prediction coasts on the last good sample
#: (``process_model_imu_timeout``).
DEFAULT_PROCESS_MODEL_IMU_TIMEOUT = 0.25

#: roboloc's plausibility limits and their defaults: a measured linear velocity (m/s), angular
#: velocity (rad/s) or linear acceleration (m/s^2) of larger magnitude is dropped as
#: "implausible value" (``max_plausible_<name>``; ``.inf`` turns a limit off).  Each is beyond
#: what the sensors robot_localization serves can report: 1,000 m/s is about Mach 3; 35 rad/s
#: is just above the +-2,000 deg/s full scale of common MEMS gyros; 2,000 m/s^2 is about the
#: +-200 g full scale of the widest-range MEMS accelerometers.
PLAUSIBILITY_LIMITS: Mapping[str, float] = MappingProxyType(
    {"linear_speed": 1000.0, "angular_rate": 35.0, "linear_acceleration": 2000.0}
)
#: The parts a default innovation gate can cover, with the probability (of a consistent
#: measurement being rejected) it is set at unless configured: ``pose`` (positions and
#: orientations), ``twist`` (velocities) and ``linear_acceleration``.  0 turns it off; the
#: rates are off by default, since real logs report their noise too small for a statistical
#: gate (docs/reliability.md).
DEFAULT_GATE_PARTS: Mapping[str, float] = MappingProxyType(
    {"pose": 1e-9, "twist": 0.0, "linear_acceleration": 0.0}
)
#: Consecutive rejections by a default gate after which a source is re-admitted.
DEFAULT_GATE_RECOVERY_COUNT = 5

FILTER_KEYS: frozenset[str] = frozenset(
    {
        "filter_type",
        "frequency",
        "sensor_timeout",
        "two_d_mode",
        "map_frame",
        "odom_frame",
        "base_link_frame",
        "base_link_frame_output",
        "world_frame",
        "transform_time_offset",
        "transform_timeout",
        "publish_tf",
        "publish_acceleration",
        "permit_corrected_publication",
        "smooth_lagged_data",
        "history_length",
        "predict_to_current_time",
        "dynamic_process_noise_covariance",
        "process_noise_covariance",
        "initial_estimate_covariance",
        "initial_state",
        "gravitational_acceleration",
        "reset_on_time_jump",
        "disabled_at_startup",
        "use_control",
        "alpha",
        "kappa",
        "beta",
        # roboloc's extensions: the state layout and the angular acceleration's noise
        "state_variables",
        "angular_acceleration_process_noise",
        "angular_acceleration_initial_covariance",
        # roboloc's extensions: time sanity and late measurements (docs/reliability.md)
        "max_stamp_ahead",
        "max_stamp_behind",
        "stamp_reanchor_messages",
        "drop_late_measurements",
        # roboloc's protections (docs/reliability.md): plausibility limits, the default gate
        *(f"max_plausible_{what}" for what in PLAUSIBILITY_LIMITS),
        *(f"default_{part}_rejection_probability" for part in DEFAULT_GATE_PARTS),
        "gate_recovery_count",
        # zero-velocity updates (ZeroVelocitySettings)
        "zero_velocity_update",
        "zero_velocity_speed_threshold",
        "zero_velocity_rate_threshold",
        "zero_velocity_gyro_threshold",
        "zero_velocity_acceleration_threshold",
        "zero_velocity_hold_time",
        "zero_velocity_linear_variance",
        "zero_velocity_angular_variance",
        # the motion constraints of a non-holonomic robot (NonholonomicSettings)
        "nonholonomic",
        "nonholonomic_variance",
        "nonholonomic_reversal_threshold",
        # the IMU-driven process model (docs/imu.md)
        "process_model",
        "process_model_imu",
        "process_model_imu_timeout",
        "process_model_imu_sample",
        # adaptive process noise and divergence recovery (docs/adaptive.md)
        *ADAPTIVE_FILTER_KEYS,
    }
)
"""Node-wide keys that become fields of :class:`FilterConfig`."""

#: The variables two_d_mode pins to zero (measured as 0 alongside every measurement).
TWO_D_PINNED_VARIABLES: tuple[str, ...] = ("z", "roll", "pitch", "vz", "vroll", "vpitch", "az")
#: Default per-second variance of each angular acceleration (rad^2 s^-4 per s).
DEFAULT_ANGULAR_ACCELERATION_NOISE = 0.1
#: Default initial variance of each angular acceleration (rad^2 s^-4).
DEFAULT_ANGULAR_ACCELERATION_VARIANCE = 1.0
#: Default seconds a header stamp may be after the time its message was logged (received):
#: stamps trail their arrival by the sensor's latency, so only clocks out of step lead it.
DEFAULT_MAX_STAMP_AHEAD = 1.0
#: Default seconds a header stamp may be before the time its message was logged (received):
#: far beyond any sensor latency (the peer's bags: 36 ms; the simulated GPS: 0.1 s).
DEFAULT_MAX_STAMP_BEHIND = 60.0
#: Default number of consecutive messages that agree on a new offset of a topic's stamps to
#: its log time before the topic is re-anchored to it (its clock jumped).
DEFAULT_STAMP_REANCHOR_MESSAGES = 5

CONTROL_KEYS: frozenset[str] = frozenset(
    {
        "stamped_control",
        "control_timeout",
        "control_config",
        "acceleration_limits",
        "deceleration_limits",
        "acceleration_gains",
        "deceleration_gains",
    }
)
"""Settings of the peer's control-input term: they become :attr:`FilterConfig.control` with
``use_control: true``, and are checked and kept in :attr:`FilterConfig.inactive` without it."""

LIVE_ONLY_KEYS: frozenset[str] = frozenset(
    {
        "print_diagnostics",
        "debug",
        "debug_out_file",
        "use_sim_time",
        "clear_params",
        "silent_tf_failure",
        "tf_prefix",
        "diagnostic_period",
        "diagnostic_updater.period",
        "diagnostic_updater.use_fqn",
        "start_type_description_service",
    }
)
"""Node-wide keys only a live ROS node uses; they go to :attr:`FilterConfig.live_only`.

Keys starting with ``qos_overrides.`` (ROS 2) are live-only too, and so are the per-sensor
``<sensor>_queue_size`` and ``<sensor>_nodelay`` (kept on :class:`SensorConfig`).
"""

DEFAULT_PROCESS_NOISE_COVARIANCE: FloatArray = np.diag(
    [0.05, 0.05, 0.06, 0.03, 0.03, 0.06, 0.025, 0.025, 0.04, 0.01, 0.01, 0.02, 0.01, 0.01, 0.015]
)
DEFAULT_PROCESS_NOISE_COVARIANCE.setflags(write=False)
DEFAULT_INITIAL_ESTIMATE_COVARIANCE: FloatArray = 1e-9 * np.eye(PEER_SIZE)
DEFAULT_INITIAL_ESTIMATE_COVARIANCE.setflags(write=False)


def _read_only(values: npt.ArrayLike, shape: tuple[int, ...], name: str) -> FloatArray:
    array = np.array(values, dtype=np.float64)
    if array.shape != shape:
        raise ConfigError(f"The '{name}' field must have shape {shape}. Got {array.shape}.")
    array.setflags(write=False)
    return array


def _empty_mapping() -> Mapping[str, object]:
    return MappingProxyType({})


@dataclass(frozen=True)
class StaticTransformSpec:
    """A fixed transform ``parent_from_child``, e.g. from a static_transform_publisher node."""

    parent: str
    child: str
    transform: Transform


@dataclass(frozen=True, kw_only=True)
class ZeroVelocitySettings:
    """Zero-velocity updates (``zero_velocity_update: true``; docs/config.md).

    The robot stands still when, over the last ``hold_time`` seconds, every wheel-speed sensor
    read a speed below ``speed_threshold`` (m/s) and a rate below ``rate_threshold`` (rad/s),
    and every IMU a gyro rate (norm) below ``gyro_threshold`` (rad/s) and an accelerometer norm
    within ``acceleration_threshold`` (m/s^2) of gravity.  Then each wheel-speed message also
    gives a measurement of zero linear velocity (variance ``linear_variance``) and zero angular
    rate (``angular_variance``), on the pseudo-topic ``zupt``.
    """

    speed_threshold: float = 0.01
    rate_threshold: float = 0.01
    gyro_threshold: float = 0.1
    acceleration_threshold: float = 0.5
    hold_time: float = 1.0
    linear_variance: float = 1e-4
    angular_variance: float = 1e-6


@dataclass(frozen=True, kw_only=True)
class NonholonomicSettings:
    """The motion constraints of a non-holonomic robot (``nonholonomic: true``; docs/config.md).

    With every message of a wheel-odometry sensor (an odom or twist sensor fusing ``vx``, or a
    wheels sensor) the filter also fuses a zero lateral and vertical body velocity (variance
    ``variance``, on the pseudo-topic ``nonholonomic``), and tests the sign of the odometry's
    forward speed against the filter's: past ``reversal_threshold`` (a log-likelihood ratio)
    the state is turned by 180 degrees (:mod:`roboloc.core.constraints`).
    """

    variance: float = DEFAULT_NONHOLONOMIC_VARIANCE
    reversal_threshold: float = DEFAULT_REVERSAL_THRESHOLD


@dataclass(frozen=True, kw_only=True)
class MagnetometerSettings:
    """How a ``magN`` sensor turns a field into a heading and when it calls a field disturbed.

    The defaults are docs/config.md's ("Magnetometers"): a heading noise of 2 degrees on top
    of the field's own, a field whose norm is off its running reference by more than 10 % or
    whose dip is off by more than 5 degrees is disturbed, the reference follows accepted fields
    with a time constant of 10 s, and after 60 s of nothing but disturbed fields the current
    field becomes the reference.
    """

    #: declination of magnetic north, radians, east of true north positive
    declination_rad: float = 0.0
    #: rad^2 added to the heading variance derived from the field's covariance
    heading_variance: float = math.radians(2.0) ** 2
    #: largest relative deviation of the field norm from its reference
    norm_tolerance: float = 0.1
    #: largest deviation of the dip angle from its reference, radians
    dip_tolerance_rad: float = math.radians(5.0)
    #: seconds over which the reference follows accepted fields
    reference_time_constant_s: float = 10.0
    #: seconds of disturbed fields after which the current one becomes the reference
    disturbance_timeout_s: float = 60.0


#: seconds: ``imuN_gravity_time_constant``'s default for an IMU with gyro-bias states
GRAVITY_TIME_CONSTANT_S = 3.0


@dataclass(frozen=True, kw_only=True)
class GravitySettings:
    """How an IMU's accelerometer is fused as the direction of gravity (``imuN_gravity``).

    The defaults are docs/imu.md's ("The accelerometer as gravity"): with gyro-bias states
    under the IMU-driven model the accelerometer is low-passed over 3 s in a frame the
    bias-corrected gyro keeps inertial (the motion's acceleration averages out there: it
    integrates to a bounded velocity); the motion's
    acceleration is noise of 1 m/s^2 (std) on top of the accelerometer's own, plus the
    reading's distance of its norm from gravity, squared; a reading whose norm is more than
    1 m/s^2 off gravity is not fused (the body accelerates: it holds no tilt worth having).
    """

    #: (m/s^2)^2 added to the accelerometer's own variance: the motion's acceleration as noise
    variance: float = 1.0
    #: largest | |f| - g | (m/s^2) of a fused sample (of the low-passed vector when
    #: ``time_constant`` > 0)
    norm_tolerance: float = 1.0
    #: seconds: the accelerometer is low-passed with this time constant in a frame that the
    #: gyro keeps inertial (VQF's tauAcc) before its direction is fused; 0 fuses each sample.
    #: The key's default is :data:`GRAVITY_TIME_CONSTANT_S` for an IMU with gyro-bias states
    #: under ``process_model: imu`` (the low-pass turns with the bias-corrected gyro), else 0
    time_constant: float = 0.0


@dataclass(frozen=True, kw_only=True)
class SensorConfig:
    """One input of the filter: ``odom0``, ``imu2``, ``pose1``, ``twist0``, ..."""

    name: str
    kind: SensorKind
    topic: str
    update_vector: tuple[bool, ...] = (False,) * PEER_SIZE
    differential: bool = False
    relative: bool = False
    pose_rejection_threshold: float = math.inf
    twist_rejection_threshold: float = math.inf
    linear_acceleration_rejection_threshold: float = math.inf
    remove_gravitational_acceleration: bool = False
    pose_use_child_frame: bool = False
    queue_size: int = 1
    nodelay: bool = False
    # roboloc's model sensors (range, landmark, wheels); the gate of range and landmark sensors
    # is pose_rejection_threshold, that of wheels twist_rejection_threshold
    landmark_map: LandmarkMap | None = None
    robust_threshold: float = math.inf
    lever_arm: tuple[float, float, float] = (0.0, 0.0, 0.0)
    bias: float = 0.0
    planar: bool = False
    track: float = 0.0
    # bias states the filter estimates for this sensor (roboloc's extension): a range or
    # landmark sensor's range offset (its initial value is ``bias``), a range sensor's scale
    # error, an odom or twist sensor's yaw-rate bias and speed scale error
    bias_state: BiasState | None = None
    beacon_bias_states: tuple[BiasState, ...] = ()  # one offset per beacon (bias_per_beacon)
    scale_state: BiasState | None = None
    yaw_rate_bias_state: BiasState | None = None
    #: the ``*_rejection_threshold`` fields the configuration set; a part whose threshold was
    #: not set is gated by the filter's default gate (:attr:`FilterConfig.default_gate`)
    explicit_thresholds: frozenset[str] = frozenset()
    # an IMU's gyro and accelerometer bias blocks (imuN_gyro_bias, imuN_accel_bias): three states
    # each, along the IMU's x, y, z axes, or none
    gyro_bias_states: tuple[BiasState, ...] = ()
    accel_bias_states: tuple[BiasState, ...] = ()
    # a magnetometer's heading and disturbance settings (magN sensors only)
    magnetometer: MagnetometerSettings | None = None
    #: the estimator of a scale on this sensor's reported noise (``<name>_adaptive_noise``;
    #: None: the noise as reported; docs/adaptive.md)
    adaptive_noise: AdaptiveNoise | None = None
    #: a constant factor on the covariance this sensor's messages report
    #: (``<name>_covariance_scale``, roboloc's key; 1: the covariance as reported)
    covariance_scale: float = 1.0
    # an IMU's accelerometer fused as the direction of gravity (imuN_gravity), or None
    gravity: GravitySettings | None = None

    def __post_init__(self) -> None:
        if self.kind not in SENSOR_TABLE:
            raise ConfigError(
                f"The 'kind' field of sensor '{self.name}' must be one of "
                f"{', '.join(SENSOR_TABLE)}. Got {self.kind!r}."
            )
        if len(self.update_vector) != PEER_SIZE:
            raise ConfigError(
                f"The update vector of sensor '{self.name}' must have {PEER_SIZE} entries. "
                f"Got {len(self.update_vector)}."
            )

    @property
    def measures_speed(self) -> bool:
        """Whether the sensor tells the robot's wheel speeds (what zero-velocity updates read):
        an odom or twist sensor fusing a linear velocity or the yaw rate."""
        fused = self.update_vector
        return self.kind in ("odom", "twist") and (any(fused[6:9]) or fused[11])

    @property
    def index(self) -> int:
        """The number in the sensor's name (``imu2`` -> 2)."""
        return int(self.name[len(self.kind) :])


@dataclass(frozen=True, kw_only=True, eq=False)
class FilterConfig:
    """Everything a state-estimation node is configured with, validated.

    Arrays are read-only; equality is identity (arrays have no single truth value).  The
    derived fields ``sensor_timeout``, ``world_frame`` and ``base_link_frame_output`` have no
    default here; :func:`parse_filter_params` fills them as the peer does.
    """

    node_name: str = ""
    source: str = "<params>"
    filter_type: FilterType = "ekf"
    frequency: float = 30.0
    sensor_timeout: float
    two_d_mode: bool = False
    map_frame: str = "map"
    odom_frame: str = "odom"
    base_link_frame: str = "base_link"
    world_frame: str
    base_link_frame_output: str
    transform_time_offset: float = 0.0
    transform_timeout: float = 0.0
    publish_tf: bool = True
    publish_acceleration: bool = False
    permit_corrected_publication: bool = False
    smooth_lagged_data: bool = False
    history_length: float = 0.0
    predict_to_current_time: bool = False
    dynamic_process_noise_covariance: bool = False
    process_noise_covariance: FloatArray = field(
        default_factory=lambda: DEFAULT_PROCESS_NOISE_COVARIANCE
    )
    initial_estimate_covariance: FloatArray = field(
        default_factory=lambda: DEFAULT_INITIAL_ESTIMATE_COVARIANCE
    )
    initial_state: FloatArray = field(default_factory=lambda: np.zeros(PEER_SIZE))
    gravitational_acceleration: float = 9.80665
    reset_on_time_jump: bool = False
    disabled_at_startup: bool = False
    alpha: float = 0.001
    kappa: float = 0.0
    beta: float = 2.0
    #: the motion variables the filter estimates (roboloc's ``state_variables``; canonical order)
    state_variables: tuple[str, ...] = OMNI_3D.motion
    angular_acceleration_process_noise: tuple[float, float, float] = (
        DEFAULT_ANGULAR_ACCELERATION_NOISE,
    ) * 3
    angular_acceleration_initial_covariance: tuple[float, float, float] = (
        DEFAULT_ANGULAR_ACCELERATION_VARIANCE,
    ) * 3
    #: time sanity (roboloc's extension): seconds a stamp may lead / trail its log (receive)
    #: time, and the messages that re-anchor a topic whose clock jumped
    max_stamp_ahead: float = DEFAULT_MAX_STAMP_AHEAD
    max_stamp_behind: float = DEFAULT_MAX_STAMP_BEHIND
    stamp_reanchor_messages: int = DEFAULT_STAMP_REANCHOR_MESSAGES
    #: a measurement older than the last fused one (without smooth_lagged_data) is dropped
    #: (True) or, as the peer does, corrected into the state without prediction (False)
    drop_late_measurements: bool = False
    #: the plausibility limits by name (see :data:`PLAUSIBILITY_LIMITS`; inf: off)
    plausibility_limits: Mapping[str, float] = field(default_factory=lambda: PLAUSIBILITY_LIMITS)
    #: the default gate's probability by part (see :data:`DEFAULT_GATE_PARTS`; 0: off)
    default_gate: Mapping[str, float] = field(default_factory=lambda: DEFAULT_GATE_PARTS)
    #: consecutive default-gate rejections after which a source is re-admitted (0: never)
    gate_recovery_count: int = DEFAULT_GATE_RECOVERY_COUNT
    #: the process model: ``omni`` (the peer's kinematics) or ``imu`` (strapdown, docs/imu.md)
    process_model: ProcessModelName = "omni"
    #: the IMU sensor whose samples drive the ``imu`` process model (``imu0``, ...)
    process_model_imu: str = ""
    #: seconds without a good sample after which the ``imu`` model falls back to ``omni``
    process_model_imu_timeout: float = DEFAULT_PROCESS_MODEL_IMU_TIMEOUT
    #: ``point`` (a sample is the value at its stamp: first-order hold) or ``interval`` (the
    #: mean over the interval ending at its stamp: it drives the step to its stamp)
    process_model_imu_sample: ImuSampleTiming = "point"
    #: the process-noise scale's estimator (``adaptive_process_noise``; None: Q as configured)
    adaptive_process_noise: AdaptiveNoise | None = None
    #: the divergence monitor and recovery (``divergence_recovery``; None: off)
    divergence: DivergenceSettings | None = None
    sensors: tuple[SensorConfig, ...] = ()
    #: the control term (``use_control: true``): commanded velocities from ``cmd_vel``
    control: ControlSettings | None = None
    #: zero-velocity updates (``zero_velocity_update: true``), or none
    zero_velocity: ZeroVelocitySettings | None = None
    #: the non-holonomic constraints (``nonholonomic: true``), or none
    nonholonomic: NonholonomicSettings | None = None
    static_transforms: tuple[StaticTransformSpec, ...] = ()
    live_only: Mapping[str, object] = field(default_factory=_empty_mapping)
    inactive: Mapping[str, object] = field(default_factory=_empty_mapping)

    def __post_init__(self) -> None:
        n = PEER_SIZE
        for name, shape in (
            ("process_noise_covariance", (n, n)),
            ("initial_estimate_covariance", (n, n)),
            ("initial_state", (n,)),
        ):
            object.__setattr__(self, name, _read_only(getattr(self, name), shape, name))
        object.__setattr__(self, "live_only", MappingProxyType(dict(self.live_only)))
        object.__setattr__(self, "inactive", MappingProxyType(dict(self.inactive)))
        for name, table in (
            ("plausibility_limits", PLAUSIBILITY_LIMITS),
            ("default_gate", DEFAULT_GATE_PARTS),
        ):
            given = dict(getattr(self, name))
            if set(given) != set(table):
                raise ConfigError(
                    f"The '{name}' field must name {', '.join(table)}. Got {', '.join(given)}."
                )
            object.__setattr__(self, name, MappingProxyType(given))
        motion = StateLayout.create(self.state_variables)
        object.__setattr__(self, "state_variables", motion.motion)
        object.__setattr__(self, "_layout", motion.with_biases(self.bias_states))

    # -- the state layout and the peer's 15-entry vectors on it --------------------------------
    @property
    def layout(self) -> StateLayout:
        """The filter's state: the motion variables, then the bias states."""
        layout: StateLayout = self.__dict__["_layout"]
        return layout

    @property
    def state_index_of_peer_variable(self) -> npt.NDArray[np.int64]:
        """For each of the peer's 15 variables, its index in :attr:`layout` (-1: not held)."""
        return self.layout.embedding(PEER_VARIABLES)

    def _on_layout(self, M: FloatArray, angular: tuple[float, float, float]) -> FloatArray:
        """A 15x15 matrix of the peer's variables over the layout's motion variables, the
        angular accelerations (which the peer lacks) on the diagonal from ``angular``."""
        names = self.layout.motion
        out = np.zeros((len(names), len(names)))
        peer = PEER_INDEX
        for a, na in enumerate(names):
            for b, nb in enumerate(names):
                if na in peer and nb in peer:
                    out[a, b] = M[peer[na], peer[nb]]
        for k, name in enumerate(("aroll", "apitch", "ayaw")):
            if name in names:
                i = names.index(name)
                out[i, i] = angular[k]
        return out

    @property
    def pinned_state_indices(self) -> tuple[int, ...]:
        """The state indices two_d_mode pins to zero alongside every measurement (those of z,
        roll, pitch, vz, vroll, vpitch, az the layout holds; none without two_d_mode)."""
        if not self.two_d_mode:
            return ()
        found = (self.layout.find(n) for n in TWO_D_PINNED_VARIABLES)
        return tuple(i for i in found if i >= 0)

    @property
    def motion_process_noise(self) -> FloatArray:
        """``process_noise_covariance`` on the layout's motion variables."""
        return self._on_layout(
            self.process_noise_covariance, self.angular_acceleration_process_noise
        )

    @property
    def motion_initial_covariance(self) -> FloatArray:
        """``initial_estimate_covariance`` on the layout's motion variables."""
        return self._on_layout(
            self.initial_estimate_covariance, self.angular_acceleration_initial_covariance
        )

    @property
    def motion_initial_state(self) -> FloatArray:
        """``initial_state`` on the layout's motion variables (angular accelerations 0)."""
        return self.vector_on_layout(self.initial_state)

    def vector_on_layout(self, values: npt.ArrayLike) -> FloatArray:
        """A vector of the peer's 15 variables on the layout's motion variables (the angular
        accelerations, which the peer lacks, 0)."""
        v = np.asarray(values, dtype=np.float64)
        peer = PEER_INDEX
        return np.array([v[peer[n]] if n in peer else 0.0 for n in self.layout.motion])

    def matrix_on_layout(self, M: npt.ArrayLike, angular_variance: float) -> FloatArray:
        """A 15x15 matrix of the peer's variables on the layout's motion variables, each
        angular acceleration with ``angular_variance`` on the diagonal."""
        return self._on_layout(np.asarray(M, dtype=np.float64), (angular_variance,) * 3)

    @property
    def bias_states(self) -> tuple[BiasState, ...]:
        """The bias states the filter estimates, in sensor order, after the motion variables."""
        states: list[BiasState] = []
        for sensor in self.sensors:
            states.extend(sensor.beacon_bias_states)
            for state in (sensor.bias_state, sensor.scale_state, sensor.yaw_rate_bias_state):
                if state is not None:
                    states.append(state)
            states.extend(sensor.gyro_bias_states)
            states.extend(sensor.accel_bias_states)
        return tuple(states)

    def bias_index(self, name: str) -> int:
        """The state index of the bias state called ``name`` (``"range0_bias"``).

        Raises:
            ConfigError: when there is no bias state of that name.
        """
        for position, state in enumerate(self.bias_states):
            if state.name == name:
                return len(self.state_variables) + position
        known = ", ".join(s.name for s in self.bias_states) or "none"
        raise ConfigError(f"No bias state '{name}' is estimated (bias states: {known}).")

    def sensor(self, name: str) -> SensorConfig:
        """The sensor called ``name`` (``"imu0"``).

        Raises:
            ConfigError: listing the configured sensors when there is none of that name.
        """
        for sensor in self.sensors:
            if sensor.name == name:
                return sensor
        known = ", ".join(s.name for s in self.sensors) or "none"
        raise ConfigError(f"No sensor '{name}' is configured (sensors: {known}).")
