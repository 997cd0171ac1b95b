"""From sensor messages to filter measurements: frames, masks, covariances, bad-input checks.

This is robot_localization's measurement preparation (``RosFilter::prepare*``), done once for the
offline runner and the live node alike:

* an Odometry message gives a pose part (world frame) and a twist part (its ``child_frame_id``);
* an Imu message gives an orientation part, an angular-velocity part and a linear-acceleration
  part; a covariance whose first element is -1 means that part is absent;
* every part is checked (finite values and covariance, symmetric, no negative variance, a new
  timestamp), transformed into the filter's frames (world frame for poses, base_link for twists
  and accelerations) with the update mask and covariance rotated along, and compacted into a
  :class:`~roboloc.core.measurement.Measurement` of just the fused variables.

Differences from the peer, on purpose: an IMU's orientation is turned into the body's by proper
rotation composition (``world_from_base = world_from_imu @ imu_from_base``) instead of subtracting
Euler angles; a bad part is dropped and counted instead of silently patched (the peer takes the
absolute value of a negative variance); linear acceleration measured away from the body origin
has its centripetal part removed.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from roboloc.config import FilterConfig, SensorConfig
from roboloc.config.schema import TWO_D_PINNED_VARIABLES, GravitySettings
from roboloc.config.sensor_kinds import MODEL_SENSOR_KINDS
from roboloc.core import _prep_kernels as _prep
from roboloc.core.measurement import BiasTerm, Measurement
from roboloc.core.models import ModelMeasurement
from roboloc.diagnostics import Diagnostics
from roboloc.errors import FrameError
from roboloc.frames import (
    Transform,
    TransformTree,
    matrix_from_quaternion,
    normalize_frame_id,
    rpy_from_matrix,
)
from roboloc.peer import (
    PEER_ACCELERATION,
    PEER_ANGULAR_VELOCITY,
    PEER_INDEX,
    PEER_ORIENTATION,
    PEER_POSE,
    PEER_POSITION,
    PEER_SIZE,
    PEER_TWIST,
)
from roboloc.sensing._checks import DropError, check_stamp
from roboloc.sensing._gravity import GravityDirection, GravityLowPass, gravity_reading
from roboloc.sensing._guard import DefaultGate, Plausibility
from roboloc.sensing._model_sensors import ModelSensors
from roboloc.sensing.kinds import RECORD_OF_KIND
from roboloc.sensing.messages import (
    ImuMsg,
    OdometryMsg,
    PoseMsg,
    PoseWithCovariance,
    SensorMsg,
    TwistMsg,
)
from roboloc.sensing.zupt import StillnessDetector

__all__ = [
    "FAST_PARTS",
    "MIN_VARIANCE",
    "TWO_D_VARIABLES",
    "FastTables",
    "SensorPipeline",
    "imu_bias_terms",
]

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]
IntArray = npt.NDArray[np.int64]

#: Variances below this are raised to it, as the peer does, so the gain cannot blow up.
MIN_VARIANCE = 1e-9
#: In two_d_mode these variables are measured as 0 with variance 1e-6 alongside every part
#: (their indices among a message's 15 quantities).
TWO_D_VARIABLES: tuple[int, ...] = tuple(PEER_INDEX[n] for n in TWO_D_PINNED_VARIABLES)
_TWO_D_VARIANCE = 1e-6


_first_beyond = _prep.first_beyond

_CODES = {
    _prep.BAD_VALUE: ("non-finite value", "has a NaN or infinite value"),
    _prep.BAD_COVARIANCE: ("non-finite covariance", "covariance has a NaN or infinite entry"),
    _prep.BAD_NEGATIVE: ("negative variance", "covariance has a negative variance"),
    _prep.BAD_ASYMMETRIC: ("non-symmetric covariance", "covariance is not symmetric"),
    _prep.BAD_QUATERNION: ("invalid quaternion", "quaternion is zero or not finite"),
}
_IMU_PARTS = ("orientation", "angular_velocity", "acceleration")
#: the gate part of each IMU part (see FilterConfig.default_gate)
_IMU_GATES = ("pose", "twist", "linear_acceleration")
#: the SensorConfig field of each gate part's configured threshold
_THRESHOLD_FIELD = {
    "pose": "pose_rejection_threshold",
    "twist": "twist_rejection_threshold",
    "linear_acceleration": "linear_acceleration_rejection_threshold",
}


#: the parts the compiled fast path prepares, by their index in its source ids (4 per sensor)
FAST_PARTS = (*_IMU_PARTS, "twist")


@dataclass(frozen=True)
class FastTables:
    """What the compiled fast path (:mod:`roboloc.core._fusion_kernels`) reads of a pipeline:
    each sensor's update vector (S, 15), the threshold of each sensor's gate part (pose, twist,
    linear acceleration) by measurement size and whether it is the default gate (S, 3, m + 1),
    the plausibility limit of each state variable, the variables two_d_mode measures (and
    their variance), the smallest variance, and the state index of each of a message's 15
    quantities."""

    update_vectors: BoolArray
    gates: FloatArray
    default_gates: BoolArray
    limits: FloatArray
    limited: bool
    forced: IntArray
    forced_variance: float
    min_variance: float
    state_at: IntArray


def _raise_for(code: int, what: str) -> None:
    if code != _prep.OK:
        reason, text = _CODES[code]
        raise DropError(reason, f"{what} {text}")


class _Buffers:
    """Full-size scratch buffers a part is prepared into before compaction."""

    def __init__(self) -> None:
        self.z = np.zeros(PEER_SIZE)
        self.R = np.zeros((PEER_SIZE, PEER_SIZE))
        self.mask = np.zeros(PEER_SIZE, dtype=np.bool_)
        self.dirty = False

    def clear(self) -> _Buffers:
        """The buffers, zeroed (compaction leaves them zeroed; a dropped part may not)."""
        if self.dirty:
            self.z.fill(0.0)
            self.R.fill(0.0)
            self.mask.fill(False)
        self.dirty = True
        return self


class SensorPipeline:
    """Turns sensor messages into measurements for one filter configuration.

    Args:
        config: the validated filter configuration (its sensors, frames, two_d_mode, gravity).
        tree: transforms between frames (static ones from the log, config or command line).
        diagnostics: where drops are counted and warned about.
        state: returns the filter's current state (needed to remove the lever-arm part of a
            twist or acceleration and to remove gravity when an IMU gives no orientation).
    """

    def __init__(
        self,
        config: FilterConfig,
        tree: TransformTree,
        diagnostics: Diagnostics,
        state: Callable[[], FloatArray],
    ) -> None:
        self.config = config
        self.tree = tree
        self.diagnostics = diagnostics
        self._filter_state = state
        #: the state index of each of the message's 15 quantities in the filter's layout
        self._state_at = config.state_index_of_peer_variable
        self._peer_layout = bool(np.all(self._state_at == np.arange(self._state_at.shape[0])))
        self._peer_view = np.zeros(self._state_at.shape[0])
        self.world_frame = normalize_frame_id(config.world_frame)
        self.base_link_frame = normalize_frame_id(config.base_link_frame)
        self.by_topic: dict[str, list[SensorConfig]] = {}
        for sensor in config.sensors:
            self.by_topic.setdefault(sensor.topic, []).append(sensor)
        self._update_vectors = {
            s.name: np.array(s.update_vector, dtype=np.bool_) for s in config.sensors
        }
        self._sensor_index = {s.name: i for i, s in enumerate(config.sensors)}
        self._forced = np.array(TWO_D_VARIABLES if config.two_d_mode else (), dtype=np.int64)
        self._buf = _Buffers()
        self._codes = np.zeros(3, dtype=np.int64)
        self._wanted = np.zeros(3, dtype=np.bool_)
        self._imu_labels = {
            s.name: tuple(f"{s.name}_{part}" for part in _IMU_PARTS) for s in config.sensors
        }
        self._plausibility = Plausibility(config.layout, config.plausibility_limits)
        self._limited = self._plausibility.active
        self._limits = self._plausibility.limits
        gate = DefaultGate(config.default_gate, config.layout.size)
        sizes = range(config.layout.size + 1)
        #: (threshold, default gate?) of each sensor's gate part, by measurement size
        self._gates: dict[tuple[str, str], list[tuple[float, bool]]] = {}
        for s in config.sensors:
            for part, field in _THRESHOLD_FIELD.items():
                if field in s.explicit_thresholds:
                    given = (float(getattr(s, field)), False)
                    self._gates[(s.name, part)] = [given for _ in sizes]
                else:
                    table = [gate.threshold(part, m) for m in sizes]
                    self._gates[(s.name, part)] = [(t, t < math.inf) for t in table]
        # the IMU driving an IMU-driven process model: its rates and accelerations are the
        # prediction's input (sensing.imu_input), only its orientation is a measurement
        driving = config.process_model_imu if config.process_model == "imu" else None
        self._imu_uses = {
            name: (
                bool(uv[PEER_ORIENTATION].any()),
                name != driving and bool(uv[PEER_ANGULAR_VELOCITY].any()),
                name != driving and bool(uv[PEER_ACCELERATION].any()),
            )
            for name, uv in self._update_vectors.items()
        }
        self._last_stamp: dict[str, int] = {}
        self._initial_pose: dict[str, Transform] = {}
        self._previous_pose: dict[str, tuple[Transform, FloatArray, float]] = {}
        bias_indices = {b.name: config.bias_index(b.name) for b in config.bias_states}
        # odom/twist sensors with a yaw-rate bias state: its state index, by sensor name
        self._yaw_rate_bias = {
            s.name: bias_indices[s.yaw_rate_bias_state.name]
            for s in config.sensors
            if s.yaw_rate_bias_state is not None
        }
        # odom/twist sensors with a speed scale state: its state index, by sensor name
        self._speed_scale = {
            s.name: bias_indices[s.scale_state.name]
            for s in config.sensors
            if s.scale_state is not None and s.kind in ("odom", "twist")
        }
        # IMUs with bias blocks: the state indices of their gyro and accelerometer biases
        self._imu_bias_blocks = {
            s.name: (
                tuple(bias_indices[b.name] for b in s.gyro_bias_states),
                tuple(bias_indices[b.name] for b in s.accel_bias_states),
            )
            for s in config.sensors
            if s.gyro_bias_states or s.accel_bias_states
        }
        # the state index of each axis of the body's angular velocity and acceleration (-1: the
        # layout lacks it or two_d_mode pins it, so no reading of it carries an IMU's bias)
        pinned = set(config.pinned_state_indices)
        self._imu_axes = tuple(
            tuple(-1 if config.layout.find(n) in pinned else config.layout.find(n) for n in names)
            for names in (("vroll", "vpitch", "vyaw"), ("ax", "ay", "az"))
        )
        self._model_sensors = ModelSensors(
            diagnostics,
            state,
            MIN_VARIANCE,
            bias_indices=bias_indices,
            layout=config.layout,
            plausibility=self._plausibility,
        )
        self._vyaw = config.layout.find("vyaw")
        # the rows a speed scale acts on: the linear velocities and the yaw rate
        self._scaled = np.array(
            [config.layout.find(n) for n in ("vx", "vy", "vz", "vyaw")], dtype=np.int64
        )
        # sensors whose reported covariances are scaled (<name>_covariance_scale), and the
        # state indices two_d_mode measures with its own variance, which no scale touches
        self._covariance_scale = {
            s.name: s.covariance_scale for s in config.sensors if s.covariance_scale != 1.0
        }
        self._forced_states = frozenset(int(self._state_at[i]) for i in self._forced)
        self._gravity_model: GravityDirection | None = None
        self._gravity_low_pass: dict[str, GravityLowPass] = {}
        self.zupt = (
            None
            if config.zero_velocity is None
            else StillnessDetector(
                config.zero_velocity,
                config.sensors,
                config.layout,
                pinned=config.pinned_state_indices,
                gravity=config.gravitational_acceleration,
            )
        )

    def _state(self) -> FloatArray:
        """The filter's state as the message's 15 quantities (the variables a layout does not
        hold read as 0): what the frame and gravity corrections read."""
        x = self._filter_state()
        if self._peer_layout:
            return x
        view = self._peer_view
        have = self._state_at >= 0
        view[have] = x[self._state_at[have]]
        return view

    @property
    def topics(self) -> list[str]:
        return list(self.by_topic)

    def reset(self) -> None:
        """Forget per-sensor memory (last stamps, relative/differential references)."""
        self._last_stamp.clear()
        self._initial_pose.clear()
        self._previous_pose.clear()
        self._model_sensors.reset()
        for low_pass in self._gravity_low_pass.values():
            low_pass.reset()
        if self.zupt is not None:
            self.zupt.reset()

    def convert_model(self, topic: str, msg: object) -> list[ModelMeasurement]:
        """Model measurements from a range, landmark or wheel-speed observation.

        Every sensor on ``topic`` gets one measurement (or a counted drop: a sensor of another
        kind on the topic drops the message as "wrong message type").
        """
        out: list[ModelMeasurement] = []
        for sensor in self.by_topic.get(topic, ()):
            if sensor.kind in MODEL_SENSOR_KINDS:
                self._model_sensors.convert(sensor, topic, msg, out)
            else:
                expected = RECORD_OF_KIND[sensor.kind]
                self.diagnostics.drop(
                    topic,
                    "wrong message type",
                    f"{sensor.name}: expected {expected.__name__} for a {sensor.kind} sensor, "
                    f"got {type(msg).__name__}",
                )
        return out

    # -- entry point ----------------------------------------------------------------------------
    def convert(
        self, topic: str, msg: SensorMsg, models: list[ModelMeasurement] | None = None
    ) -> list[Measurement]:
        """Measurements from one message (possibly several parts, possibly none).

        A bad message, or a bad part of one, is dropped and counted with its reason.  With
        ``models``, the model measurements a direct message also gives (an IMU's accelerometer
        as the direction of gravity, ``imuN_gravity``) are appended to it.
        """
        out: list[Measurement] = []
        for sensor in self._stamped_sensors(topic, msg):
            if isinstance(msg, ImuMsg):
                self._imu(sensor, topic, msg, out)
                if models is not None and sensor.gravity is not None:
                    self._gravity(sensor, topic, msg, sensor.gravity, models)
                if self.zupt is not None:
                    self.zupt.imu(
                        sensor.name,
                        msg.stamp_ns * 1e-9,
                        None if _absent(msg.angular_velocity_covariance) else msg.angular_velocity,
                        None
                        if _absent(msg.linear_acceleration_covariance)
                        else msg.linear_acceleration,
                    )
                continue
            for part, build, gate_part in self._parts(sensor, msg):
                try:
                    built = build()
                    measurement = (
                        self._finish(sensor, topic, part, msg.stamp_ns, gate_part)
                        if built
                        else None
                    )
                except DropError as drop:
                    self.diagnostics.drop(
                        topic, drop.reason, f"{sensor.name} {part}: {drop.message}"
                    )
                    continue
                if measurement is not None:
                    out.append(measurement)
            if self.zupt is not None and isinstance(msg, OdometryMsg | TwistMsg):
                zupt = self.zupt.speed(
                    sensor.name, msg.stamp_ns * 1e-9, msg.twist.linear, msg.twist.angular
                )
                if zupt is not None:
                    out.append(zupt)
        return out

    # -- the compiled fast path's share (roboloc.localize._fastpath) ------------------------------
    def fast_tables(self) -> FastTables:
        """The sensors' tables the compiled fast path reads (sensors in configuration order)."""
        sensors = self.config.sensors
        size = self.config.layout.size + 1
        gates = np.full((len(sensors), 3, size), math.inf)
        defaults = np.zeros((len(sensors), 3, size), dtype=np.bool_)
        for i, s in enumerate(sensors):
            for g, part in enumerate(_THRESHOLD_FIELD):
                for m, (threshold, default) in enumerate(self._gates[(s.name, part)]):
                    gates[i, g, m] = threshold
                    defaults[i, g, m] = default
        return FastTables(
            update_vectors=np.array([self._update_vectors[s.name] for s in sensors]),
            gates=gates,
            default_gates=defaults,
            limits=np.ascontiguousarray(self._limits, dtype=np.float64),
            limited=bool(self._limited),
            forced=self._forced,
            forced_variance=_TWO_D_VARIANCE,
            min_variance=MIN_VARIANCE,
            state_at=np.ascontiguousarray(self._state_at, dtype=np.int64),
        )

    def fast_parts(self, topic: str, msg: SensorMsg) -> list[tuple[bool, int, Transform, int]]:
        """What :meth:`convert` checks of a message before its kernels, for a pipeline the
        fast path runs (no pose parts, no relative or differential sensor, no bias terms,
        scales, gravity models or zero-velocity updates): the stamp, the message type and the
        frames, a drop counted here as :meth:`convert` counts it.  For each sensor of
        ``topic`` that prepares a part: (an IMU?, the sensor's index in the configuration,
        ``base_from_sensor``, flags), the flags of an IMU its wanted parts (bits 1, 2, 4:
        orientation, angular velocity, acceleration) and 8 times its gravity mode (0 keep, 1
        remove with the message's orientation, 2 with the state's)."""
        out: list[tuple[bool, int, Transform, int]] = []
        stamp = msg.stamp_ns * 1e-9
        for sensor in self._stamped_sensors(topic, msg):
            index = self._sensor_index[sensor.name]
            if isinstance(msg, ImuMsg):
                uses = self._imu_uses[sensor.name]
                has_orientation = not _absent(msg.orientation_covariance)
                flags = (
                    (1 if uses[0] and has_orientation else 0)
                    | (2 if uses[1] and not _absent(msg.angular_velocity_covariance) else 0)
                    | (4 if uses[2] and not _absent(msg.linear_acceleration_covariance) else 0)
                )
                if not flags:
                    continue
                frame = normalize_frame_id(msg.frame_id) or self.base_link_frame
                what = f"{sensor.name}: "
            else:  # an odometry's or a twist message's twist
                if not self._update_vectors[sensor.name][PEER_TWIST].any():
                    continue
                child = msg.child_frame_id if isinstance(msg, OdometryMsg) else msg.frame_id
                frame = normalize_frame_id(child) or self.base_link_frame
                flags = 0
                what = f"{sensor.name} twist: "
            try:
                base_from_sensor = self._lookup(self.base_link_frame, frame, stamp)
            except DropError as drop:
                self.diagnostics.drop(topic, drop.reason, what + drop.message)
                continue
            if isinstance(msg, ImuMsg) and sensor.remove_gravitational_acceleration:
                # relative IMUs do not take the fast path: gravity_mode as in _imu
                flags |= 8 if not _absent(msg.orientation_covariance) else 16
            out.append((isinstance(msg, ImuMsg), index, base_from_sensor, flags))
        return out

    def fast_drop(self, topic: str, source: int, code: int, packed: FloatArray | None) -> None:
        """Count a part the fast path's kernels dropped, as :meth:`convert` counts it:
        ``source`` is ``4 * sensor index + part`` (:data:`FAST_PARTS`), ``packed`` the part
        when it was beyond a plausibility limit, else ``code`` the kernel's reason."""
        name = self.config.sensors[source // 4].name
        part = FAST_PARTS[source % 4]
        if packed is not None:
            problem = self._plausibility.problem(packed)
            self.diagnostics.drop(topic, "implausible value", f"{name} {part}: {problem}")
            return
        reason, text = _CODES[code]
        self.diagnostics.drop(topic, reason, f"{name} {part}: {part} {text}")

    def _stamped_sensors(self, topic: str, msg: SensorMsg) -> Iterator[SensorConfig]:
        """The sensors of ``topic`` for which ``msg`` has the right type and a new stamp (the
        others drop it, counted with the reason)."""
        for sensor in self.by_topic.get(topic, ()):
            try:
                self._check_stamp(sensor, msg)
            except DropError as drop:
                self.diagnostics.drop(topic, drop.reason, f"{sensor.name}: {drop.message}")
                continue
            yield sensor

    def _check_stamp(self, sensor: SensorConfig, msg: SensorMsg) -> None:
        expected = RECORD_OF_KIND[sensor.kind]
        if not isinstance(msg, expected):
            raise DropError(
                "wrong message type",
                f"expected {expected.__name__} for a {sensor.kind} sensor, "
                f"got {type(msg).__name__}",
            )
        check_stamp(self._last_stamp, sensor.name, msg.stamp_ns)

    def _parts(
        self, sensor: SensorConfig, msg: SensorMsg
    ) -> list[tuple[str, Callable[[], bool | None], str]]:
        """(part name, builder, the gate part: "pose" or "twist") for every part of ``msg``
        the sensor fuses."""
        uv = self._update_vectors[sensor.name]
        stamp = msg.stamp_ns * 1e-9
        parts: list[tuple[str, Callable[[], bool | None], str]] = []
        pose_t, twist_t = "pose", "twist"
        if isinstance(msg, OdometryMsg):
            if uv[PEER_POSE].any():
                parts.append(("pose", lambda: self._pose(
                    sensor, msg.frame_id, msg.child_frame_id, msg.pose, uv, stamp
                ), pose_t))  # fmt: skip
            if uv[PEER_TWIST].any():
                parts.append(("twist", lambda: self._twist(
                    msg.child_frame_id, msg.twist.linear, msg.twist.angular,
                    msg.twist.covariance, uv[PEER_TWIST], stamp, "twist",
                ), twist_t))  # fmt: skip
        elif isinstance(msg, PoseMsg):
            if uv[PEER_POSE].any():
                parts.append(("pose", lambda: self._pose(
                    sensor, msg.frame_id, "", msg.pose, uv, stamp
                ), pose_t))  # fmt: skip
        elif isinstance(msg, TwistMsg) and uv[PEER_TWIST].any():
            parts.append(("twist", lambda: self._twist(
                msg.frame_id, msg.twist.linear, msg.twist.angular,
                msg.twist.covariance, uv[PEER_TWIST], stamp, "twist",
            ), twist_t))  # fmt: skip
        return parts

    # -- message parts: each fills self._buf and returns True, or None for "nothing to fuse" ---
    def _lookup(self, target: str, source: str, stamp: float) -> Transform:
        try:
            return self.tree.lookup(target, source, stamp)
        except FrameError as err:
            raise DropError("unknown frame", str(err)) from err

    def _gravity(
        self,
        sensor: SensorConfig,
        topic: str,
        msg: ImuMsg,
        settings: GravitySettings,
        models: list[ModelMeasurement],
    ) -> None:
        """The accelerometer as the direction of gravity (:mod:`roboloc.sensing._gravity`)."""
        frame = normalize_frame_id(msg.frame_id) or self.base_link_frame
        stamp = msg.stamp_ns * 1e-9
        try:
            base_from_imu = self._lookup(self.base_link_frame, frame, stamp).rotation
            accel = msg.linear_acceleration
            if settings.time_constant > 0.0:
                accel = self._low_passed_force(sensor, msg, base_from_imu, stamp, settings)
                base_from_imu = np.eye(3)
            z, R = gravity_reading(
                accel, msg.linear_acceleration_covariance, base_from_imu,
                gravity=self.config.gravitational_acceleration, settings=settings,
            )  # fmt: skip
        except DropError as drop:
            self.diagnostics.drop(topic, drop.reason, f"{sensor.name} gravity: {drop.message}")
            return
        scale = self._covariance_scale.get(sensor.name)
        if scale is not None:
            R = R * scale
        model = self._gravity_model
        if model is None:
            model = self._gravity_model = GravityDirection(
                self.config.gravitational_acceleration, layout=self.config.layout
            )
        models.append(
            ModelMeasurement(
                source=f"{sensor.name}_gravity", topic=topic, stamp=stamp, model=model, z=z, R=R,
                threshold=sensor.linear_acceleration_rejection_threshold,
            )
        )  # fmt: skip

    def _low_passed_force(
        self,
        sensor: SensorConfig,
        msg: ImuMsg,
        base_from_imu: FloatArray,
        stamp: float,
        settings: GravitySettings,
    ) -> FloatArray:
        """The accelerometer low-passed in the frame the gyro keeps inertial, in base_link
        (:class:`~roboloc.sensing._gravity.GravityLowPass`), the gyro corrected by the IMU's
        bias states when the state holds them."""
        accel = np.asarray(msg.linear_acceleration, dtype=np.float64)
        gyro = np.asarray(msg.angular_velocity, dtype=np.float64)
        if not (np.all(np.isfinite(accel)) and np.all(np.isfinite(gyro))):
            raise DropError("non-finite value", "the linear acceleration or the rate is not finite")
        blocks = self._imu_bias_blocks.get(sensor.name)
        if blocks is not None and blocks[0]:
            gyro = gyro - self._filter_state()[list(blocks[0])]
        low_pass = self._gravity_low_pass.get(sensor.name)
        if low_pass is None:
            low_pass = self._gravity_low_pass[sensor.name] = GravityLowPass(settings.time_constant)
        return low_pass.update(base_from_imu @ accel, base_from_imu @ gyro, stamp)

    def _imu(self, sensor: SensorConfig, topic: str, msg: ImuMsg, out: list[Measurement]) -> None:
        """The orientation, angular velocity and acceleration parts of an Imu, in one kernel."""
        uv = self._update_vectors[sensor.name]
        uses = self._imu_uses[sensor.name]
        has_orientation = not _absent(msg.orientation_covariance)
        wanted = self._wanted
        wanted[0] = uses[0] and has_orientation
        wanted[1] = uses[1] and not _absent(msg.angular_velocity_covariance)
        wanted[2] = uses[2] and not _absent(msg.linear_acceleration_covariance)
        if not (wanted[0] or wanted[1] or wanted[2]):
            return
        frame = normalize_frame_id(msg.frame_id) or self.base_link_frame
        stamp = msg.stamp_ns * 1e-9
        try:
            base_from_imu = self._lookup(self.base_link_frame, frame, stamp)
        except DropError as drop:
            self.diagnostics.drop(topic, drop.reason, f"{sensor.name}: {drop.message}")
            return
        gravity_mode = 0
        if sensor.remove_gravitational_acceleration:
            gravity_mode = 1 if has_orientation and not sensor.relative else 2
        if wanted[0] and (sensor.relative or sensor.differential):
            wanted[0] = False  # the kernel's absolute orientation is not what is fused
            self._imu_orientation_change(sensor, topic, msg, base_from_imu.rotation, uv, out)
        b = self._buf.clear()
        results = _prep.imu_parts(
            base_from_imu.rotation, base_from_imu.translation, self._state(), msg.q_xyzw,
            msg.orientation_covariance, msg.angular_velocity, msg.angular_velocity_covariance,
            msg.linear_acceleration, msg.linear_acceleration_covariance, uv, wanted,
            gravity_mode, self.config.gravitational_acceleration, self._forced,
            _TWO_D_VARIANCE, MIN_VARIANCE, self._state_at, self._codes, b.z, b.R, b.mask,
        )  # fmt: skip
        b.dirty = False
        names = self._imu_labels[sensor.name]
        codes = self._codes.tolist()
        for k in range(3):
            code = codes[k]
            if code < 0:  # not wanted
                continue
            part = _IMU_PARTS[k]
            if code != _prep.OK:
                reason, text = _CODES[code]
                self.diagnostics.drop(topic, reason, f"{sensor.name} {part}: {part} {text}")
                continue
            packed = results[k]
            if packed[0] > 0:
                if self._covariance_scale:
                    self._scale_noise(sensor.name, packed)
                if self._limited and _first_beyond(packed, self._limits) >= 0:
                    problem = self._plausibility.problem(packed)
                    self.diagnostics.drop(
                        topic, "implausible value", f"{sensor.name} {part}: {problem}"
                    )
                    continue
                threshold, default = self._threshold(sensor, _IMU_GATES[k], packed)
                biases: tuple[BiasTerm, ...] = ()
                blocks = self._imu_bias_blocks.get(sensor.name)
                if blocks is not None and k > 0 and blocks[k - 1]:
                    biases = imu_bias_terms(
                        packed, self._imu_axes[k - 1], blocks[k - 1], base_from_imu.rotation
                    )
                out.append(
                    Measurement(
                        names[k], topic, stamp, packed, threshold, biases, default_gate=default
                    )
                )

    def _imu_orientation_change(
        self,
        sensor: SensorConfig,
        topic: str,
        msg: ImuMsg,
        base_from_imu: FloatArray,
        uv: BoolArray,
        out: list[Measurement],
    ) -> None:
        """An IMU orientation with ``_relative`` (first reading is the origin) or
        ``_differential`` (orientation changes become body angular velocity)."""
        stamp = msg.stamp_ns * 1e-9
        try:
            _raise_for(
                _prep.check_block(_ZERO3, msg.orientation_covariance, uv[PEER_ORIENTATION]),
                "orientation",
            )
            world_from_imu = _rotation_of(msg.q_xyzw, "orientation")
            body = Transform(world_from_imu @ base_from_imu.T, _ZERO3)
            cov6 = np.zeros((6, 6))
            mask = np.zeros(PEER_SIZE, dtype=np.bool_)
            _prep.rotate_block(
                base_from_imu, msg.orientation_covariance, uv[PEER_ORIENTATION],
                PEER_ORIENTATION.start, cov6, mask,
            )  # fmt: skip
            if sensor.differential:
                used = np.zeros(PEER_SIZE, dtype=np.bool_)
                used[PEER_POSE] = mask[PEER_POSE]
                built = self._differential(sensor, self.base_link_frame, body, cov6, used, stamp)
                part = "orientation_rate"
            else:
                initial = self._initial_pose.setdefault(sensor.name, body)
                relative = initial.inverse() @ body
                b = self._buf.clear()
                b.z[PEER_ORIENTATION] = rpy_from_matrix(relative.rotation)
                b.R[PEER_ORIENTATION, PEER_ORIENTATION] = cov6[PEER_ORIENTATION, PEER_ORIENTATION]
                b.mask[PEER_ORIENTATION] = mask[PEER_ORIENTATION]
                built = True
                part = "orientation"
        except DropError as drop:
            self.diagnostics.drop(topic, drop.reason, f"{sensor.name} orientation: {drop.message}")
            return
        if not built:
            return
        try:
            measurement = self._finish(sensor, topic, part, msg.stamp_ns, "pose")
        except DropError as drop:
            self.diagnostics.drop(topic, drop.reason, f"{sensor.name} {part}: {drop.message}")
            return
        if measurement is not None:
            out.append(measurement)

    def _twist(
        self,
        frame_id: str,
        linear: FloatArray,
        angular: FloatArray,
        covariance: FloatArray,
        used: BoolArray,
        stamp: float,
        what: str,
    ) -> bool:
        frame = normalize_frame_id(frame_id) or self.base_link_frame
        base_from_sensor = self._lookup(self.base_link_frame, frame, stamp)
        b = self._buf.clear()
        code = _prep.twist_part(
            base_from_sensor.rotation, base_from_sensor.translation, self._state(),
            linear, angular, covariance, used, b.z, b.R, b.mask,
        )  # fmt: skip
        _raise_for(code, what)
        return True

    def _pose(
        self,
        sensor: SensorConfig,
        frame_id: str,
        child_frame_id: str,
        pose: PoseWithCovariance,
        uv: BoolArray,
        stamp: float,
    ) -> bool | None:
        used6 = uv[PEER_POSE]
        values = np.concatenate((pose.position, _ZERO3))
        _raise_for(_prep.check_block(values, pose.covariance, used6), "pose")
        if used6[PEER_ORIENTATION].any() or float(np.linalg.norm(pose.q_xyzw)) > 0.0:
            rotation = _rotation_of(pose.q_xyzw, "pose orientation")
        else:
            rotation = np.eye(3)  # an all-zero quaternion is tolerated when orientation is unused
        position = np.where(used6[PEER_POSITION] | np.isfinite(pose.position), pose.position, 0.0)
        measured = Transform(rotation, position)
        if sensor.differential:
            return self._differential(sensor, child_frame_id, measured, pose.covariance, uv, stamp)
        frame = normalize_frame_id(frame_id) or self.world_frame
        world_from_frame = self._lookup(self.world_frame, frame, stamp)
        if sensor.pose_use_child_frame and child_frame_id:
            child = normalize_frame_id(child_frame_id)
            measured = measured @ self._lookup(child, self.base_link_frame, stamp)
        if sensor.relative:
            initial = self._initial_pose.setdefault(sensor.name, measured)
            measured = initial.inverse() @ measured
        result = world_from_frame @ measured
        b = self._buf.clear()
        b.z[PEER_POSITION] = result.translation
        b.z[PEER_ORIENTATION] = rpy_from_matrix(result.rotation)
        _prep.rotate_block(
            world_from_frame.rotation, pose.covariance, used6, PEER_POSE.start, b.R, b.mask
        )
        return True

    def _differential(
        self,
        sensor: SensorConfig,
        child_frame_id: str,
        measured: Transform,
        covariance: FloatArray,
        uv: BoolArray,
        stamp: float,
    ) -> bool | None:
        """Pose differences as a body-frame twist (the peer's ``_differential``).

        The first message only becomes the reference.  The covariance is the peer's
        ``(C_previous + C_now) * dt``, kept so that users' tuning carries over.
        """
        previous = self._previous_pose.get(sensor.name)
        self._previous_pose[sensor.name] = (measured, covariance.copy(), stamp)
        if previous is None:
            return None
        prev_pose, prev_cov, prev_stamp = previous
        dt = stamp - prev_stamp
        delta = prev_pose.inverse() @ measured
        frame = normalize_frame_id(child_frame_id) or self.base_link_frame
        return self._twist(
            frame,
            delta.translation / dt,
            np.array(rpy_from_matrix(delta.rotation)) / dt,
            (covariance + prev_cov) * dt,
            uv[PEER_POSE],
            stamp,
            "differential pose",
        )

    # -- compaction -------------------------------------------------------------------------------
    def _scale_noise(self, name: str, packed: FloatArray) -> None:
        """Multiply the noise of a packed measurement by the sensor's covariance scale, in
        place; the variables two_d_mode measures keep their variance, and no variance falls
        below :data:`MIN_VARIANCE`."""
        scale = self._covariance_scale.get(name)
        if scale is None:
            return
        m = int(packed[0])
        R = packed[1 + 2 * m :].reshape(m, m)
        R *= scale
        for a in range(m):
            if int(packed[1 + a]) in self._forced_states:
                R[a, a] = _TWO_D_VARIANCE  # its row and column are otherwise 0
            elif R[a, a] < MIN_VARIANCE:
                R[a, a] = MIN_VARIANCE

    def _threshold(
        self, sensor: SensorConfig, gate_part: str, packed: FloatArray
    ) -> tuple[float, bool]:
        """The gate of a part (in sigmas) and whether it is the default gate: the sensor's
        configured ``*_rejection_threshold``, else the default gate for the part's size."""
        return self._gates[(sensor.name, gate_part)][int(packed[0])]

    def _finish(
        self, sensor: SensorConfig, topic: str, part: str, stamp_ns: int, gate_part: str
    ) -> Measurement | None:
        """The compacted measurement of the part in the buffers (None: nothing to fuse).

        Raises:
            DropError: a measured value beyond its plausibility limit ("implausible value").
        """
        b = self._buf
        packed = _prep.compact(
            b.z, b.R, b.mask, self._forced, _TWO_D_VARIANCE, MIN_VARIANCE, self._state_at
        )
        b.dirty = False
        if packed[0] == 0:
            return None
        if self._covariance_scale:
            self._scale_noise(sensor.name, packed)
        if self._limited and _first_beyond(packed, self._limits) >= 0:
            raise DropError("implausible value", str(self._plausibility.problem(packed)))
        threshold, default = self._threshold(sensor, gate_part, packed)
        biases: tuple[BiasTerm, ...] = ()
        if self._yaw_rate_bias and part == "twist" and sensor.name in self._yaw_rate_bias:
            # the measured yaw rate is the state's plus the sensor's yaw-rate bias state
            rows = np.flatnonzero(packed[1 : 1 + int(packed[0])] == self._vyaw)
            if rows.size:
                biases = ((int(rows[0]), self._yaw_rate_bias[sensor.name], 1.0),)
        if self._speed_scale and part == "twist" and sensor.name in self._speed_scale:
            biases = biases + _scale_terms(packed, self._scaled, self._speed_scale[sensor.name])
        return Measurement(
            f"{sensor.name}_{part}", topic, stamp_ns * 1e-9, packed, threshold, biases, default
        )


def _scale_terms(packed: FloatArray, scaled: IntArray, state: int) -> tuple[BiasTerm, ...]:
    """The terms of a speed scale state ``s``: each row of a ``scaled`` variable reads
    ``v + s z`` with ``z`` its own reading, so that the true speed is ``(1 - s) z`` (exactly
    linear in the state; ``s`` is about the fraction the reading is too fast).  A row that
    reads 0 has no term."""
    m = int(packed[0])
    indices = packed[1 : 1 + m]
    terms: list[BiasTerm] = []
    for row in range(m):
        z = float(packed[1 + m + row])
        if z != 0.0 and int(indices[row]) in scaled:
            terms.append((row, state, z))
    return tuple(terms)


_ZERO3 = np.zeros(3)
_ZERO3.setflags(write=False)


#: A mounting rotation's entries smaller than this add no bias term (the rounding of a
#: quaternion that is meant to have a zero there).
_NEGLIGIBLE_COUPLING = 1e-12


def imu_bias_terms(
    packed: FloatArray,
    axis_states: tuple[int, ...],
    bias_states: tuple[int, ...],
    base_from_imu: FloatArray,
) -> tuple[BiasTerm, ...]:
    """The bias terms of an IMU part: the reading of body axis ``k`` (a row measuring the
    state ``axis_states[k]``) includes ``sum_j R[k, j] b_j`` with ``R = base_from_imu`` and
    ``b_j`` the bias state ``bias_states[j]`` along the IMU's axis ``j``."""
    m = int(packed[0])
    terms: list[BiasTerm] = []
    for row in range(m):
        index = int(packed[1 + row])
        if index not in axis_states:
            continue
        k = axis_states.index(index)
        for j in range(3):
            c = float(base_from_imu[k, j])
            if abs(c) > _NEGLIGIBLE_COUPLING:
                terms.append((row, bias_states[j], c))
    return tuple(terms)


def _absent(covariance: FloatArray) -> bool:
    """sensor_msgs/Imu: a covariance whose first element is -1 means "not provided"."""
    return abs(covariance.item(0) + 1.0) < 1e-9


def _rotation_of(q_xyzw: FloatArray, what: str) -> FloatArray:
    try:
        return matrix_from_quaternion(q_xyzw)
    except FrameError as err:
        raise DropError("invalid quaternion", f"{what}: {err}") from err
