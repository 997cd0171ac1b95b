"""Measurement models beyond direct state measurements: a small public protocol.

A model says what a sensor would read in state ``x``: ``h(x)`` (m,), its Jacobian (analytic, or
numerical by central differences when not given), and how to subtract two readings (angles
wrapped).  Both filters use models through :class:`ModelMeasurement`: the EKF linearises with the
Jacobian, the UKF propagates sigma points through ``h``.

Built in: range to a known beacon (UWB), range and bearing to a known landmark, position only
(2D or 3D), heading only, and the wheel speeds of a differential drive.  Positions are metres in
the world frame, angles radians, speeds metres per second.

A state ``x`` has 15 variables, or more when the filter estimates biases (see
:class:`~roboloc.core.layout.BiasState`): every model takes its size from ``x``, and its Jacobian
is (m, n) for a state of n variables.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

from roboloc.core.layout import OMNI_3D, StateLayout
from roboloc.core.state import wrap_angle
from roboloc.errors import DataError

if TYPE_CHECKING:
    from roboloc.core.measurement import Fuser, Outcome

__all__ = [
    "DiffDriveWheelSpeeds",
    "Heading",
    "MeasurementModel",
    "ModelMeasurement",
    "Position",
    "RangeBearingToLandmark",
    "RangeToBeacon",
    "VerticalHeading",
    "huber_noise_scale",
    "numerical_jacobian",
]

FloatArray = npt.NDArray[np.float64]


def huber_noise_scale(nis: float, robust_threshold: float) -> float:
    """The factor on ``R`` of a robust (Huber) update for a squared Mahalanobis distance ``nis``.

    1 while ``d = sqrt(nis) <= k`` (``k = robust_threshold``), else ``d / k``: one reweighting
    step of a Huber M-estimator, whose weight on the normalised innovation is ``k / d``.  An
    outlier then moves the state by a bounded amount instead of in proportion to its error, and
    no reading is thrown away.
    """
    if not (nis > robust_threshold * robust_threshold):
        return 1.0
    return math.sqrt(nis) / robust_threshold


def numerical_jacobian(model: MeasurementModel, x: FloatArray, *, step: float = 1e-6) -> FloatArray:
    """Central-difference Jacobian (m, n) of ``model.h`` at ``x`` (n,) (residuals wrapped)."""
    n = np.shape(x)[0]
    J = np.empty((model.size, n))
    for i in range(n):
        xp = np.array(x, dtype=np.float64)
        xm = np.array(x, dtype=np.float64)
        xp[i] += step
        xm[i] -= step
        J[:, i] = model.residual(model.h(xp), model.h(xm)) / (2.0 * step)
    return J


class MeasurementModel(ABC):
    """What a sensor reads in a state: ``h(x)``, its Jacobian, and a residual.

    Subclasses set :attr:`size` and :attr:`angular` (which outputs are angles) and implement
    :meth:`h`; they override :meth:`jacobian` when an analytic one is known.
    """

    size: int = 1
    angular: tuple[bool, ...] = (False,)

    @abstractmethod
    def h(self, x: FloatArray) -> FloatArray:
        """The predicted reading (m,) in state ``x`` (n,), n >= 15."""

    def jacobian(self, x: FloatArray) -> FloatArray:
        """d h / d x (m, n); numerical unless overridden."""
        return numerical_jacobian(self, x)

    def rotation_jacobian(self, world_from_body: FloatArray) -> FloatArray | None:
        """``dh / d(dtheta)`` (m, 3) with respect to a body-frame rotation error
        (``R Exp(dtheta)``) at the attitude ``world_from_body``, when the model defines the
        reading on SO(3) itself; None (the default): an error-state filter takes it from
        :meth:`jacobian` by the chain rule through the Euler angles."""
        return None

    def residual(self, a: FloatArray, b: FloatArray) -> FloatArray:
        """``a - b`` with angular outputs wrapped into [-pi, pi)."""
        d = np.asarray(a, dtype=np.float64) - np.asarray(b, dtype=np.float64)
        for k, is_angle in enumerate(self.angular):
            if is_angle:
                d[k] = wrap_angle(float(d[k]))
        return d


class _Pose:
    """Where a layout keeps x, y, z and yaw (-1: not estimated, read as 0)."""

    def __init__(self, layout: StateLayout) -> None:
        self.xyz = tuple(layout.find(n) for n in ("x", "y", "z"))
        self.yaw = layout.find("yaw")
        self.vx = layout.find("vx")
        self.vyaw = layout.find("vyaw")


_POSES: dict[StateLayout, _Pose] = {}


def _pose(layout: StateLayout) -> _Pose:
    found = _POSES.get(layout)
    if found is None:
        found = _POSES.setdefault(layout, _Pose(layout))
    return found


def _read(x: FloatArray, index: int) -> float:
    return float(x[index]) if index >= 0 else 0.0


def _lever_world(
    x: FloatArray, lever: FloatArray, layout: StateLayout
) -> tuple[FloatArray, FloatArray]:
    """World position of a point ``lever`` (body frame) and d(position)/d(yaw).

    Only yaw is used to rotate the lever arm (planar robots; roll and pitch are small).
    """
    at = _pose(layout)
    yaw = _read(x, at.yaw)
    c, s = math.cos(yaw), math.sin(yaw)
    base = np.array([_read(x, i) for i in at.xyz])
    p = base + np.array([c * lever[0] - s * lever[1], s * lever[0] + c * lever[1], lever[2]])
    dp_dyaw = np.array([-s * lever[0] - c * lever[1], c * lever[0] - s * lever[1], 0.0])
    return p, dp_dyaw


@dataclass(frozen=True)
class RangeToBeacon(MeasurementModel):
    """Distance from a tag on the robot (``lever``, body frame) to a beacon at ``beacon``.

    ``h = (1 + s) d + bias + b`` for the distance ``d``: ``bias`` is a constant (configured,
    e.g. a UWB antenna delay); ``bias_index`` (>= 15), when given, names a bias state ``b`` of
    the filter (else ``b = 0``), so that the filter estimates an offset; ``scale_index`` names a
    state ``s`` of a scale error (a reading proportional to the distance, e.g. a clock-rate
    error; else ``s = 0``).  ``planar`` ignores the height difference.
    """

    beacon: FloatArray
    lever: FloatArray = field(default_factory=lambda: np.zeros(3))
    bias: float = 0.0
    planar: bool = False
    bias_index: int | None = None
    scale_index: int | None = None
    size: int = 1
    angular: tuple[bool, ...] = (False,)
    layout: StateLayout = field(default=OMNI_3D, kw_only=True)

    def __post_init__(self) -> None:
        first = self.layout.motion_size
        for what, index in (("bias_index", self.bias_index), ("scale_index", self.scale_index)):
            if index is not None and index < first:
                raise DataError(
                    f"The {what} of a RangeToBeacon must be a bias state (>= {first}). Got {index}."
                )
        if self.bias_index is not None and self.bias_index == self.scale_index:
            raise DataError("The bias_index and scale_index of a RangeToBeacon must differ.")

    def _state(self, x: FloatArray, index: int | None) -> float:
        if index is None:
            return 0.0
        if index >= np.shape(x)[0]:
            raise DataError(
                f"A RangeToBeacon using state {index} needs a state of more than {index} "
                f"variables. Got {np.shape(x)[0]}."
            )
        return float(x[index])

    def _delta(self, x: FloatArray) -> tuple[FloatArray, FloatArray]:
        p, dp_dyaw = _lever_world(x, self.lever, self.layout)
        d = p - self.beacon
        if self.planar:
            d[2] = 0.0
            dp_dyaw = dp_dyaw.copy()
            dp_dyaw[2] = 0.0
        return d, dp_dyaw

    def h(self, x: FloatArray) -> FloatArray:
        d, _ = self._delta(x)
        r = float(np.linalg.norm(d))
        if self.scale_index is not None:
            r *= 1.0 + self._state(x, self.scale_index)
        if self.bias_index is None:
            return np.array([r + self.bias])
        return np.array([r + (self.bias + self._state(x, self.bias_index))])

    def jacobian(self, x: FloatArray) -> FloatArray:
        d, dp_dyaw = self._delta(x)
        norm = float(np.linalg.norm(d))
        r = max(norm, 1e-9)
        J = np.zeros((1, np.shape(x)[0]))
        at = _pose(self.layout)
        for k, i in enumerate(at.xyz):
            if i >= 0 and not (self.planar and k == 2):
                J[0, i] = d[k] / r
        if at.yaw >= 0:
            J[0, at.yaw] = float(d @ dp_dyaw) / r
        if self.scale_index is not None:
            J[0, :] *= 1.0 + self._state(x, self.scale_index)
            J[0, self.scale_index] = norm
        if self.bias_index is not None:
            self._state(x, self.bias_index)  # checks the state's size
            J[0, self.bias_index] = 1.0
        return J


@dataclass(frozen=True)
class RangeBearingToLandmark(MeasurementModel):
    """Planar range and bearing (relative to the sensor's heading) to a landmark.

    The sensor sits at ``lever`` (body frame) and looks along the body x axis.  The range is
    ``d + bias + b``, as :class:`RangeToBeacon`'s without a scale: ``bias`` a constant,
    ``bias_index`` (a bias state of the filter, when given) an estimated offset ``b``.
    """

    landmark: FloatArray
    lever: FloatArray = field(default_factory=lambda: np.zeros(3))
    bias: float = 0.0
    bias_index: int | None = None
    size: int = 2
    angular: tuple[bool, ...] = (False, True)
    layout: StateLayout = field(default=OMNI_3D, kw_only=True)

    def __post_init__(self) -> None:
        first = self.layout.motion_size
        if self.bias_index is not None and self.bias_index < first:
            raise DataError(
                "The bias_index of a RangeBearingToLandmark must be a bias state "
                f"(>= {first}). Got {self.bias_index}."
            )

    def _offset(self, x: FloatArray) -> float:
        if self.bias_index is None:
            return self.bias
        if self.bias_index >= np.shape(x)[0]:
            raise DataError(
                f"A RangeBearingToLandmark using state {self.bias_index} needs a state of more "
                f"than {self.bias_index} variables. Got {np.shape(x)[0]}."
            )
        return self.bias + float(x[self.bias_index])

    def h(self, x: FloatArray) -> FloatArray:
        p, _ = _lever_world(x, self.lever, self.layout)
        dx, dy = float(self.landmark[0] - p[0]), float(self.landmark[1] - p[1])
        bearing = wrap_angle(math.atan2(dy, dx) - _read(x, _pose(self.layout).yaw))
        return np.array([math.hypot(dx, dy) + self._offset(x), bearing])

    def jacobian(self, x: FloatArray) -> FloatArray:
        p, dp_dyaw = _lever_world(x, self.lever, self.layout)
        dx, dy = float(self.landmark[0] - p[0]), float(self.landmark[1] - p[1])
        q = max(dx * dx + dy * dy, 1e-18)
        r = math.sqrt(q)
        J = np.zeros((2, np.shape(x)[0]))
        at = _pose(self.layout)
        ix, iy = at.xyz[0], at.xyz[1]
        # d/dp of range and of atan2(dy, dx); p moves with x, y and (through the lever) yaw
        J[0, ix], J[0, iy] = -dx / r, -dy / r
        J[1, ix], J[1, iy] = dy / q, -dx / q
        if at.yaw >= 0:
            J[0, at.yaw] = (-dx * dp_dyaw[0] - dy * dp_dyaw[1]) / r
            J[1, at.yaw] = (dy * dp_dyaw[0] - dx * dp_dyaw[1]) / q - 1.0
        if self.bias_index is not None:
            self._offset(x)  # checks the state's size
            J[0, self.bias_index] = 1.0
        return J


@dataclass(frozen=True)
class Position(MeasurementModel):
    """Position of a point ``lever`` on the robot: x, y (``dims=2``) or x, y, z (``dims=3``)."""

    dims: int = 2
    lever: FloatArray = field(default_factory=lambda: np.zeros(3))
    layout: StateLayout = field(default=OMNI_3D, kw_only=True)

    def __post_init__(self) -> None:
        if self.dims not in (2, 3):
            raise DataError(f"A Position model has 2 or 3 dimensions. Got {self.dims}.")
        if self.dims == 3 and not self.layout.has("z"):
            raise DataError(
                f"A 3D Position model needs a state with z. Got {self.layout.describe()}."
            )
        object.__setattr__(self, "size", self.dims)
        object.__setattr__(self, "angular", (False,) * self.dims)

    def h(self, x: FloatArray) -> FloatArray:
        p, _ = _lever_world(x, self.lever, self.layout)
        return p[: self.dims].copy()

    def jacobian(self, x: FloatArray) -> FloatArray:
        _, dp_dyaw = _lever_world(x, self.lever, self.layout)
        J = np.zeros((self.dims, np.shape(x)[0]))
        at = _pose(self.layout)
        for k in range(self.dims):
            J[k, at.xyz[k]] = 1.0
            if at.yaw >= 0:
                J[k, at.yaw] = dp_dyaw[k]
        return J


@dataclass(frozen=True)
class Heading(MeasurementModel):
    """The yaw angle, plus a constant ``offset`` (e.g. a compass's mounting)."""

    offset: float = 0.0
    size: int = 1
    angular: tuple[bool, ...] = (True,)
    layout: StateLayout = field(default=OMNI_3D, kw_only=True)

    def __post_init__(self) -> None:
        self.layout.index("yaw")  # a ConfigError naming the layout when it has no yaw

    def h(self, x: FloatArray) -> FloatArray:
        return np.array([wrap_angle(float(x[self.layout.index("yaw")]) + self.offset)])

    def jacobian(self, x: FloatArray) -> FloatArray:
        J = np.zeros((1, np.shape(x)[0]))
        J[0, self.layout.index("yaw")] = 1.0
        return J


@dataclass(frozen=True)
class VerticalHeading(Heading):
    """The yaw read as a rotation about the world's vertical: what a magnetometer levelled
    with the filter's own roll and pitch measures (docs/imu.md, "Magnetometer heading").

    Levelled by the estimate's tilt, the field's heading differs from the estimate's yaw only
    by the turn about the vertical that brings the field to north, whatever the Euler angles
    are, so on SO(3) its row is ``(R' e_z)'`` (:meth:`rotation_jacobian`): a heading
    correction turns the attitude about the vertical and leaves the tilt to the accelerometer
    (VQF's decoupling), with no Euler singularity.  Through the Euler angles (the peer's
    model) it is :class:`Heading`.
    """

    def rotation_jacobian(self, world_from_body: FloatArray) -> FloatArray | None:
        return np.array(world_from_body, dtype=np.float64)[2:3, :]


@dataclass(frozen=True)
class DiffDriveWheelSpeeds(MeasurementModel):
    """Left and right wheel ground speeds of a differential drive with track ``track_m``.

    ``v_left = vx - vyaw * track / 2``, ``v_right = vx + vyaw * track / 2``.
    """

    track_m: float = 0.5
    size: int = 2
    angular: tuple[bool, ...] = (False, False)
    layout: StateLayout = field(default=OMNI_3D, kw_only=True)

    def __post_init__(self) -> None:
        if not (self.track_m > 0.0 and math.isfinite(self.track_m)):
            raise DataError(f"The wheel track must be a positive length. Got {self.track_m}.")
        self.layout.index("vx")  # ConfigErrors naming the layout when it lacks them
        self.layout.index("vyaw")

    def h(self, x: FloatArray) -> FloatArray:
        at = _pose(self.layout)
        half = 0.5 * self.track_m * float(x[at.vyaw])
        v = float(x[at.vx])
        return np.array([v - half, v + half])

    def jacobian(self, x: FloatArray) -> FloatArray:
        at = _pose(self.layout)
        J = np.zeros((2, np.shape(x)[0]))
        J[:, at.vx] = 1.0
        J[0, at.vyaw] = -0.5 * self.track_m
        J[1, at.vyaw] = 0.5 * self.track_m
        return J


@dataclass(frozen=True)
class ModelMeasurement:
    """A reading ``z`` (m,) of a :class:`MeasurementModel` with noise ``R`` (m, m).

    Attributes mirror :class:`~roboloc.core.measurement.Measurement`: ``source`` (sensor and
    part), ``topic``, ``stamp`` (seconds), ``threshold`` (Mahalanobis gate in sigmas).
    ``robust_threshold`` (sigmas, ``inf``: off) makes the update robust: a reading whose
    Mahalanobis distance ``d`` exceeds it is fused with ``R`` scaled by
    :func:`huber_noise_scale` instead of at full weight (the gate still applies first).
    """

    source: str
    topic: str
    stamp: float
    model: MeasurementModel
    z: FloatArray
    R: FloatArray
    threshold: float = math.inf
    robust_threshold: float = math.inf

    def __post_init__(self) -> None:
        m = self.model.size
        z = np.asarray(self.z, dtype=np.float64).reshape(-1)
        R = np.asarray(self.R, dtype=np.float64)
        if z.shape != (m,) or R.shape != (m, m):
            raise DataError(
                f"{self.source}: a {type(self.model).__name__} reading needs z of shape ({m},) "
                f"and R of shape ({m}, {m}). Got {z.shape} and {R.shape}."
            )
        if not (np.all(np.isfinite(z)) and np.all(np.isfinite(R))):
            raise DataError(f"{self.source}: the reading or its noise is not finite.")
        if np.any(np.diag(R) <= 0.0) or not np.allclose(R, R.T):
            raise DataError(f"{self.source}: the noise must be symmetric with positive variances.")
        object.__setattr__(self, "z", z)
        object.__setattr__(self, "R", R)

    def fuse(self, fuser: Fuser) -> Outcome:
        """A model reading takes the fuser's update through the model (see
        :class:`~roboloc.core.measurement.Observation`)."""
        return fuser.fuse_model(self)
