"""Measurement records as the filters consume them, and the protocol between the two.

A filter fuses anything that is an :class:`Observation`: a record with a source, a topic, a
stamp and a gate that names, through :meth:`Observation.fuse`, the kind of update it needs from
a :class:`Fuser` (a filter, or a step of one).  Two kinds exist:

* :class:`Measurement`: a direct measurement of state variables (packed indices, values and
  noise, plus bias terms): ``Fuser.fuse_direct``, the linear update;
* :class:`~roboloc.core.models.ModelMeasurement`: a reading of a measurement model (``h``, its
  Jacobian, its residual, which outputs are angles): ``Fuser.fuse_model``.

So a filter never asks which class a measurement is: the measurement picks the method, the
filter does the work.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Protocol

import numpy as np
import numpy.typing as npt

from roboloc.core.layout import OMNI_3D, StateLayout
from roboloc.errors import DataError

if TYPE_CHECKING:
    from roboloc.core.models import ModelMeasurement

__all__ = ["BiasTerm", "Fuser", "Measurement", "Observation", "Outcome", "pack_measurement"]

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

#: ``(row, state index, coefficient)``: the reading of row ``row`` includes ``coefficient``
#: times the bias state at ``state index``.
BiasTerm = tuple[int, int, float]


def pack_measurement(indices: npt.ArrayLike, z: npt.ArrayLike, R: npt.ArrayLike) -> FloatArray:
    """One float64 array ``[m, indices (m), z (m), R (m*m, row-major)]``.

    The packed form is what the compiled kernels read: one array per measurement, made once.

    The indices must be ascending; whether they lie inside a filter's state is checked by the
    filter (its layout knows its size).

    Raises:
        DataError: if the shapes disagree or the indices are not distinct, ascending and
            non-negative.
    """
    idx = np.asarray(indices, dtype=np.int64).ravel()
    zz = np.asarray(z, dtype=np.float64).ravel()
    RR = np.asarray(R, dtype=np.float64)
    m = idx.shape[0]
    if m == 0:
        raise DataError("A measurement must measure at least one variable. Got none.")
    if zz.shape != (m,) or RR.shape != (m, m):
        raise DataError(
            f"A measurement of {m} variables needs z of shape ({m},) and R of shape ({m}, {m}). "
            f"Got {zz.shape} and {RR.shape}."
        )
    if idx.min() < 0 or np.any(np.diff(idx) <= 0):
        raise DataError(f"Measurement indices must be ascending state indices. Got {idx.tolist()}.")
    packed = np.empty(1 + 2 * m + m * m)
    packed[0] = m
    packed[1 : 1 + m] = idx
    packed[1 + m : 1 + 2 * m] = zz
    packed[1 + 2 * m :] = RR.ravel()
    return packed


@dataclass(frozen=True, slots=True)
class Measurement:
    """A direct measurement of some state variables, already in the filter's frames.

    Attributes:
        source: what produced it, e.g. ``"odom0_twist"`` (a sensor and a part of its message).
        topic: the log or ROS topic it came from.
        stamp: measurement time, seconds.
        packed: indices, values and noise in one array (see :func:`pack_measurement`); read them
            through :attr:`indices`, :attr:`z` and :attr:`R`.
        threshold: Mahalanobis rejection threshold in sigmas (``inf``: never reject).
        biases: bias terms ``(row, state index, coefficient)`` (:data:`BiasTerm`): the
            reading of row ``a`` is its state variable plus the sum of ``coefficient *
            x[state index]`` over the terms of that row, each index a bias state (after the
            motion variables; see :class:`~roboloc.core.layout.BiasState`).  A wheel
            odometry's yaw-rate bias is one term with coefficient 1; the gyro bias of an IMU
            mounted with rotation ``R = base_from_imu`` gives its angular-velocity row ``k``
            the terms ``R[k, j]`` on the bias of the IMU's axis ``j``.  Empty for a plain
            measurement; only a filter with those bias states can fuse a measurement that has
            them.
        default_gate: ``threshold`` is the default gate (no threshold was configured), which a
            source rejected many times in a row is re-admitted past
            (:class:`~roboloc.core.fusion.FusionLoop`); a configured threshold is never waived.
    """

    source: str
    topic: str
    stamp: float
    packed: FloatArray
    threshold: float = math.inf
    biases: tuple[BiasTerm, ...] = ()
    default_gate: bool = False

    @staticmethod
    def create(
        source: str,
        topic: str,
        stamp: float,
        indices: npt.ArrayLike,
        z: npt.ArrayLike,
        R: npt.ArrayLike,
        threshold: float = math.inf,
    ) -> Measurement:
        """A measurement of the state variables ``indices`` (ascending) with values and noise."""
        return Measurement(source, topic, stamp, pack_measurement(indices, z, R), threshold)

    @property
    def size(self) -> int:
        return int(self.packed[0])

    @property
    def indices(self) -> IntArray:
        m = self.size
        return self.packed[1 : 1 + m].astype(np.int64)

    @property
    def z(self) -> FloatArray:
        m = self.size
        return self.packed[1 + m : 1 + 2 * m]

    @property
    def R(self) -> FloatArray:  # noqa: N802 - the conventional name of the noise covariance
        m = self.size
        return self.packed[1 + 2 * m :].reshape(m, m)

    def fuse(self, fuser: Fuser) -> Outcome:
        """A direct measurement takes the fuser's linear update of state variables."""
        return fuser.fuse_direct(self)

    def bias_terms(self, out: FloatArray) -> None:
        """Write the bias terms packed for the kernels into ``out``: ``[k, row_0, index_0,
        coefficient_0, ..., row_k-1, index_k-1, coefficient_k-1]`` (``out`` has at least
        ``1 + 3 k`` entries; the rest is left as it is)."""
        out[0] = len(self.biases)
        at = 1
        for row, index, coefficient in self.biases:
            out[at] = row
            out[at + 1] = index
            out[at + 2] = coefficient
            at += 3

    def jacobian(self, n: int) -> FloatArray:
        """The dense ``H`` (m, n) of this measurement over a state of ``n`` variables: a one at
        each row's variable plus each bias term's coefficient (the kernels never form it; for
        tests and inspection)."""
        H = np.zeros((self.size, n))
        H[np.arange(self.size), self.indices] = 1.0
        for row, index, coefficient in self.biases:
            H[row, index] += coefficient
        return H

    def is_angle(self, layout: StateLayout = OMNI_3D) -> npt.NDArray[np.bool_]:
        """Which rows measure an angle of ``layout`` (default: the peer's 15 variables)."""
        return np.isin(self.indices, layout.angles)

    def variables(self, layout: StateLayout = OMNI_3D) -> tuple[str, ...]:
        """The names of the measured variables of ``layout``."""
        names = layout.names
        return tuple(names[i] for i in self.indices)


@dataclass(frozen=True, slots=True)
class Outcome:
    """What a filter did with a measurement.

    ``status`` is "fused", "rejected" (Mahalanobis gate), "initialized" (first measurement set the
    state), "failed" (innovation covariance not positive definite, or an innovation that is not
    finite; state untouched), "rolled back" (the updated state failed the integrity check: not
    finite, a negative variance or an impossible correlation; state untouched) or "lagged"
    (older than the filter's history; dropped by the fusion loop).
    ``nis`` is the squared Mahalanobis distance of the innovation (NaN when not computed);
    ``innovation`` the innovation itself, ``z - h(x)`` of the predicted state (the one-step
    prediction error, one entry per measured row, angles wrapped), where the update computed
    one (None otherwise: not reached, or a filter that does not report it).
    """

    status: str
    nis: float = math.nan
    innovation: FloatArray | None = field(default=None, compare=False)


class Fuser(Protocol):
    """What a filter offers a measurement: one update per kind of measurement."""

    def fuse_direct(self, measurement: Measurement) -> Outcome:
        """Fuse a direct measurement of state variables (and its bias terms)."""
        ...

    def fuse_model(self, measurement: ModelMeasurement) -> Outcome:
        """Fuse a reading of a measurement model."""
        ...


class Observation(Protocol):
    """What a filter needs of every measurement: who sent it, when, its gate, and its kind."""

    @property
    def source(self) -> str: ...

    @property
    def topic(self) -> str: ...

    @property
    def stamp(self) -> float: ...

    @property
    def threshold(self) -> float: ...

    def fuse(self, fuser: Fuser) -> Outcome:
        """Call the ``fuser``'s update for this kind of measurement and return its outcome."""
        ...
