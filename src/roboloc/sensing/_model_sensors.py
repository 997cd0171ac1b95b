"""Observations of range, landmark, wheels and mag sensors -> model measurements.

The sensor kinds fused through :mod:`roboloc.core.models` (roboloc's extensions; the peer has
none of them).  :class:`~roboloc.sensing.sensors.SensorPipeline` owns one :class:`ModelSensors` and
calls it for :data:`~roboloc.sensing.kinds.MODEL_RECORD_TYPES` records.

Checks, each a drop counted with its reason: the message type must fit the sensor kind; the stamp
must be positive and newer than the previous one of the same sensor *and id* (one camera frame
may see several landmarks at one stamp); values and variances must be finite, variances not
negative (0 is raised to :data:`~roboloc.sensing.sensors.MIN_VARIANCE`), a range not negative;
the id must be in the sensor's map ("unknown landmark id"); a wheel speed must be within the
plausible linear speed ("implausible value", :class:`~roboloc.sensing._guard.Plausibility`).

The map's position uncertainty is added to the observation noise, propagated through the
model's Jacobian with respect to the landmark at the current state estimate.

A range sensor with ``rangeN_estimate_bias`` (``rangeN_estimate_scale``) gets
:class:`RangeToBeacon` models whose ``bias_index`` (``scale_index``) is the filter's state of
that bias (``bias_indices``, by bias name); a configured ``rangeN_bias`` is then the bias
state's initial value, not a constant of the model.  A landmark sensor's range offset
(``landmarkN_bias``, ``landmarkN_estimate_bias``) works the same way through
:class:`RangeBearingToLandmark`.

A mag sensor's field becomes a :class:`~roboloc.core.models.VerticalHeading` reading, levelled
with the current roll and pitch and checked against its running reference
(:mod:`roboloc.sensing._magnetometer`).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping

import numpy as np
import numpy.typing as npt

from roboloc.config import SensorConfig
from roboloc.config.maps import Landmark
from roboloc.config.sensor_kinds import SENSOR_TABLE
from roboloc.core.layout import OMNI_3D, BiasState, StateLayout
from roboloc.core.models import (
    DiffDriveWheelSpeeds,
    MeasurementModel,
    ModelMeasurement,
    RangeBearingToLandmark,
    RangeToBeacon,
    VerticalHeading,
)
from roboloc.core.state import wrap_angle
from roboloc.diagnostics import Diagnostics
from roboloc.sensing._checks import DropError, check_stamp
from roboloc.sensing._guard import Plausibility
from roboloc.sensing._magnetometer import MagnetometerReference, read_field
from roboloc.sensing.kinds import RECORD_OF_KIND
from roboloc.sensing.messages import (
    LandmarkObservationMsg,
    MagneticFieldMsg,
    RangeObservationMsg,
    WheelSpeedsMsg,
)

__all__ = ["ModelSensors"]

FloatArray = npt.NDArray[np.float64]


def _check_values(values: tuple[float, ...], variances: tuple[float, ...]) -> None:
    if not all(math.isfinite(x) for x in values):
        raise DropError("non-finite value", "the reading has a NaN or infinite value")
    if not all(math.isfinite(x) for x in variances):
        raise DropError("non-finite covariance", "a variance is NaN or infinite")
    if any(x < 0.0 for x in variances):
        raise DropError("negative variance", f"a variance is negative ({min(variances):g})")


class ModelSensors:
    """Builds :class:`ModelMeasurement` records for the model sensors of one configuration.

    Args:
        diagnostics: where drops are counted.
        state: the filter's current state (for the map-uncertainty term).
        min_variance: the smallest variance a reading may have.
        bias_indices: the state index of each estimated bias state, by its name
            (:meth:`~roboloc.config.FilterConfig.bias_index`).
        layout: the filter's state layout.
        plausibility: the plausibility limits (a wheel speed is bounded by the linear speed's);
            None checks none.
    """

    def __init__(
        self,
        diagnostics: Diagnostics,
        state: Callable[[], FloatArray],
        min_variance: float,
        bias_indices: Mapping[str, int] | None = None,
        layout: StateLayout = OMNI_3D,
        plausibility: Plausibility | None = None,
    ) -> None:
        self.diagnostics = diagnostics
        self._plausibility = plausibility
        self._layout = layout
        self._position = [layout.find(n) for n in ("x", "y", "z")]
        self._bias_indices = dict(bias_indices or {})
        self._state = state
        self._min_variance = min_variance
        self._last_stamp: dict[tuple[str, str], int] = {}
        self._models: dict[tuple[str, str], MeasurementModel] = {}
        self._tilt = (layout.find("roll"), layout.find("pitch"))
        self._references: dict[str, MagnetometerReference] = {}

    def reset(self) -> None:
        self._last_stamp.clear()
        for reference in self._references.values():
            reference.reset()

    def magnetometer_reference(self, sensor: str) -> MagnetometerReference | None:
        """The running field reference of the mag sensor ``sensor`` (``None`` before its first
        field)."""
        return self._references.get(sensor)

    def convert(
        self, sensor: SensorConfig, topic: str, msg: object, out: list[ModelMeasurement]
    ) -> None:
        """Append the measurement of ``msg`` for ``sensor`` to ``out``, or count a drop."""
        try:
            out.append(self._build(sensor, topic, msg))
        except DropError as drop:
            self.diagnostics.drop(topic, drop.reason, f"{sensor.name}: {drop.message}")

    # -- internals --------------------------------------------------------------------------------
    def _check_stamp(self, sensor: SensorConfig, key: str, stamp_ns: int) -> None:
        what = f" for id {key!r}" if key else ""
        check_stamp(self._last_stamp, (sensor.name, key), stamp_ns, what=what)

    def _landmark(self, sensor: SensorConfig, lid: str) -> Landmark:
        landmarks = sensor.landmark_map
        if landmarks is None or lid not in landmarks:
            source = landmarks.source if landmarks is not None else "no map"
            raise DropError("unknown landmark id", f"id {lid!r} is not in the map {source}")
        return landmarks[lid]

    def _build(self, sensor: SensorConfig, topic: str, msg: object) -> ModelMeasurement:
        expected = RECORD_OF_KIND[sensor.kind]
        floor = self._min_variance
        if not isinstance(msg, expected):
            raise DropError(
                "wrong message type",
                f"expected {expected.__name__} for a {sensor.kind} sensor, "
                f"got {type(msg).__name__}",
            )
        model: MeasurementModel
        if isinstance(msg, WheelSpeedsMsg):
            _check_values((msg.left, msg.right), (msg.left_variance, msg.right_variance))
            if self._plausibility is not None:
                problem = self._plausibility.problem_in("linear_speed", (msg.left, msg.right))
                if problem is not None:
                    raise DropError("implausible value", f"a wheel speed of {problem}")
            self._check_stamp(sensor, "", msg.stamp_ns)
            model = self._models.get((sensor.name, "")) or DiffDriveWheelSpeeds(
                sensor.track, layout=self._layout
            )
            self._models[(sensor.name, "")] = model
            z = np.array([msg.left, msg.right])
            R = np.diag([max(msg.left_variance, floor), max(msg.right_variance, floor)])
        elif isinstance(msg, RangeObservationMsg):
            _check_values((msg.range,), (msg.variance,))
            _check_range(msg.range)
            landmark = self._landmark(sensor, msg.id)
            self._check_stamp(sensor, msg.id, msg.stamp_ns)
            model = self._model(sensor, landmark, bearing=False)
            z = np.array([msg.range])
            R = np.array([[max(msg.variance, floor)]]) + self._map_noise(model, landmark)
        elif isinstance(msg, LandmarkObservationMsg):
            _check_values((msg.range, msg.bearing), (msg.range_variance, msg.bearing_variance))
            _check_range(msg.range)
            landmark = self._landmark(sensor, msg.id)
            self._check_stamp(sensor, msg.id, msg.stamp_ns)
            model = self._model(sensor, landmark, bearing=True)
            z = np.array([msg.range, wrap_angle(msg.bearing)])
            R = np.diag([max(msg.range_variance, floor), max(msg.bearing_variance, floor)])
            R = R + self._map_noise(model, landmark)
        elif isinstance(msg, MagneticFieldMsg):
            model, z, R = self._heading(sensor, msg)
        else:  # pragma: no cover - the table's model kinds read only these four records
            raise DropError("unsupported type", f"{type(msg).__name__} messages")
        return ModelMeasurement(
            source=sensor.name,
            topic=topic,
            stamp=msg.stamp_ns * 1e-9,
            model=model,
            z=z,
            R=R,
            threshold=_gate(sensor),
            robust_threshold=sensor.robust_threshold,
        )

    def _heading(
        self, sensor: SensorConfig, msg: MagneticFieldMsg
    ) -> tuple[MeasurementModel, FloatArray, FloatArray]:
        """The levelled heading of a field, after the stamp and disturbance checks."""
        settings = sensor.magnetometer
        if settings is None:  # pragma: no cover - the parser gives every mag sensor settings
            raise DropError("unsupported type", f"{sensor.name} has no magnetometer settings")
        x = self._state()
        roll, pitch = (float(x[i]) if i >= 0 else 0.0 for i in self._tilt)
        reading = read_field(msg, roll=roll, pitch=pitch, settings=settings)
        self._check_stamp(sensor, "", msg.stamp_ns)
        reference = self._references.get(sensor.name)
        if reference is None:
            reference = self._references.setdefault(sensor.name, MagnetometerReference(settings))
        reference.check(reading, msg.stamp_ns * 1e-9)
        model = self._models.get((sensor.name, "")) or VerticalHeading(layout=self._layout)
        self._models[(sensor.name, "")] = model
        variance = max(reading.yaw_variance, self._min_variance)
        return model, np.array([reading.yaw]), np.array([[variance]])

    def _model(
        self, sensor: SensorConfig, landmark: Landmark, *, bearing: bool
    ) -> MeasurementModel:
        """The model of ``sensor`` seeing ``landmark``: range and bearing with ``bearing``,
        else a range to a beacon (with the sensor's bias and scale states)."""
        key = (sensor.name, landmark.id)
        model = self._models.get(key)
        if model is None:
            position = np.array(landmark.position, dtype=np.float64)
            lever = np.array(sensor.lever_arm, dtype=np.float64)
            if not bearing and sensor.beacon_bias_states:
                offset: BiasState | None = sensor.beacon_bias_states[
                    tuple(sensor.landmark_map or ()).index(landmark.id)
                ]
            else:
                offset = sensor.bias_state
            scale = sensor.scale_state
            if not bearing and (offset is not None or scale is not None):
                model = RangeToBeacon(
                    position,
                    lever=lever,
                    bias=0.0 if offset is not None else sensor.bias,
                    planar=sensor.planar,
                    bias_index=None if offset is None else self._bias_indices[offset.name],
                    scale_index=None if scale is None else self._bias_indices[scale.name],
                    layout=self._layout,
                )
            elif not bearing:
                model = RangeToBeacon(
                    position,
                    lever=lever,
                    bias=sensor.bias,
                    planar=sensor.planar,
                    layout=self._layout,
                )
            else:
                model = RangeBearingToLandmark(
                    position,
                    lever=lever,
                    bias=0.0 if offset is not None else sensor.bias,
                    bias_index=None if offset is None else self._bias_indices[offset.name],
                    layout=self._layout,
                )
            self._models[key] = model
        return model

    def _map_noise(self, model: MeasurementModel, landmark: Landmark) -> FloatArray:
        """``J_l Sigma_l J_l^T``: the map's uncertainty seen in the reading."""
        std = np.array(landmark.std, dtype=np.float64)
        if not np.any(std > 0.0):
            return np.zeros((model.size, model.size))
        # h depends on the landmark only through (landmark - robot position); a position
        # variable the layout does not hold (z of a planar state) contributes nothing
        J = np.asarray(model.jacobian(self._state()), dtype=np.float64)
        J_l = np.zeros((model.size, 3))
        for k, i in enumerate(self._position):
            if i >= 0:
                J_l[:, k] = -J[:, i]
        return (J_l * std**2) @ J_l.T


def _gate(sensor: SensorConfig) -> float:
    """The rejection threshold of a model sensor: the one its kind's table entry names."""
    if SENSOR_TABLE[sensor.kind].pose_threshold is not None:
        return sensor.pose_rejection_threshold
    return sensor.twist_rejection_threshold


def _check_range(value: float) -> None:
    if value < 0.0:
        raise DropError("negative range", f"the range {value:g} m is negative")
