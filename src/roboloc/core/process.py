"""Process models: how a state of a given layout moves over a time step, and its noise.

A :class:`ProcessModel` gives, for its :class:`~roboloc.core.layout.StateLayout`:

* :meth:`~ProcessModel.transition` ``f(x, dt)`` and its analytic :meth:`~ProcessModel.jacobian`
  (readable numpy; tests check the Jacobian against finite differences);
* :meth:`~ProcessModel.noise_density`: the process noise per second over the whole state, from
  the motion noise ``Q`` of its motion variables and the bias states' random walks;
* :meth:`~ProcessModel.predict`: the fast in-place EKF prediction ``x = f(x)``,
  ``P = J P J' + dt Q`` (compiled), which a test checks against the first two.

Bias states are never moved by a motion model: they only gain their random-walk variance.

:class:`Omnidirectional` is robot_localization's omnidirectional kinematics over any layout of
its variables: the peer's 15, the 18 with angular acceleration, or the planar layouts.
"""

from __future__ import annotations

from abc import ABC, abstractmethod

import numpy as np
import numpy.typing as npt

from roboloc.core import _kernels, _motion_kernels
from roboloc.core.layout import MOTION_VARIABLES, OMNI_3D, StateLayout
from roboloc.core.motion import dynamic_process_noise, transition, transition_jacobian

__all__ = ["Omnidirectional", "ProcessModel"]

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]


class ProcessModel(ABC):
    """A motion model over a state layout (see the module docstring)."""

    def __init__(self, layout: StateLayout) -> None:
        self.layout = layout

    @abstractmethod
    def transition(self, x: FloatArray, dt: float) -> FloatArray:
        """The state after ``dt`` seconds (a new array; angles wrapped)."""

    @abstractmethod
    def jacobian(self, x: FloatArray, dt: float) -> FloatArray:
        """The Jacobian (n, n) of :meth:`transition` with respect to the state."""

    @abstractmethod
    def predict(
        self, x: FloatArray, P: FloatArray, dt: float, Q: FloatArray, *, dynamic: bool
    ) -> int:
        """Advance ``x`` and ``P`` in place by ``dt`` with noise density ``Q`` (n, n, from
        :meth:`noise_density`); angle variances capped.  Returns how many were capped."""

    def jacobian_into(self, x: FloatArray, dt: float, out: FloatArray) -> None:
        """:meth:`jacobian` written into ``out`` (n, n); a model may do it without allocating."""
        out[:, :] = self.jacobian(x, dt)

    def noise_density(self, Q: FloatArray, bias_noise: FloatArray) -> FloatArray:
        """The noise per second (n, n): ``Q`` on the motion block, each bias state's random-walk
        variance on its diagonal entry."""
        m = self.layout.motion_size
        out = np.zeros((self.layout.size, self.layout.size))
        out[:m, :m] = Q
        k = self.layout.bias_indices
        out[k, k] = bias_noise
        return out

    def discrete_noise(
        self, Q: FloatArray, x: FloatArray, dt: float, *, dynamic: bool
    ) -> FloatArray:
        """The noise one step of ``dt`` adds: ``dt Q``, its pose block scaled by ``|twist|^2``
        when ``dynamic`` (the peer's ``dynamic_process_noise_covariance``)."""
        scaled = dynamic_process_noise(Q, x, self.layout) if dynamic else np.asarray(Q)
        return np.asarray(dt * scaled, dtype=np.float64)


class Omnidirectional(ProcessModel):
    """robot_localization's omnidirectional kinematics (:mod:`roboloc.core.motion`) over
    ``layout``: the variables it lacks are held at zero.

    The peer's own 15 variables run its hand-unrolled kernel (:mod:`roboloc.core._kernels`);
    every other layout the layout-driven kernel (:mod:`roboloc.core._motion_kernels`).
    """

    def __init__(self, layout: StateLayout = OMNI_3D) -> None:
        super().__init__(layout)
        self.peer = layout.motion == OMNI_3D.motion and not layout.biases
        n = layout.size
        m = layout.motion_size
        self.at: IntArray = np.array(
            [MOTION_VARIABLES.index(v) for v in layout.motion], dtype=np.int64
        )
        where = {int(a): i for i, a in enumerate(self.at)}
        width = _motion_kernels.FULL_PATTERN.shape[1]
        pattern = np.full((n, width), -1, dtype=np.int64)
        for i, a in enumerate(self.at):
            cols = [where[int(c)] for c in _motion_kernels.FULL_PATTERN[a] if int(c) in where]
            pattern[i, : len(cols)] = cols
        for i in range(m, n):
            pattern[i, 0] = i
        self.pattern = pattern
        self.angles = layout.angles
        pose = np.concatenate((layout.block("position"), layout.block("orientation")))
        twist = np.concatenate((layout.block("linear_velocity"), layout.block("angular_velocity")))
        self.spans = np.array(
            [pose.shape[0], twist.min() if twist.size else 0, twist.max() + 1 if twist.size else 0],
            dtype=np.int64,
        )
        size = max(n, len(MOTION_VARIABLES))
        self._ws = np.zeros((5, size, size))
        self._jacobian_ws = np.zeros((5, size, size))
        self._J15 = np.zeros((m, m)) if self.peer else np.zeros((0, 0))
        self._work15 = np.zeros((m, m)) if self.peer else np.zeros((0, 0))

    def transition(self, x: FloatArray, dt: float) -> FloatArray:
        return transition(x, dt, self.layout)

    def jacobian(self, x: FloatArray, dt: float) -> FloatArray:
        return transition_jacobian(x, dt, self.layout)

    def jacobian_into(self, x: FloatArray, dt: float, out: FloatArray) -> None:
        """The compiled Jacobian (:func:`roboloc.core._motion_kernels.layout_jacobian`)."""
        ws = self._jacobian_ws
        _motion_kernels.layout_jacobian(x, dt, self.at, self.pattern, ws)
        n = self.layout.size
        out[:, :] = ws[1, :n, :n]

    def predict(
        self, x: FloatArray, P: FloatArray, dt: float, Q: FloatArray, *, dynamic: bool
    ) -> int:
        if self.peer:
            _kernels.predict_inplace(x, P, dt, Q, dynamic, self._J15, self._work15)
            return 0
        return int(
            _motion_kernels.predict_layout_inplace(
                x, P, dt, Q, dynamic, self.at, self.pattern, self.angles, self.spans, self._ws
            )
        )
