"""Rauch-Tung-Striebel smoothing over a filter's own forward pass.

A :class:`StepRecorder` is attached to a filter (:attr:`KalmanFilter.observer`).  Every prediction
of the forward pass, from the filtered state at ``t0`` to the predicted state at ``t1 = t0 + dt``,
is one recorded step; corrections at ``t1`` then change the filtered state there, which the next
step records as its start.  A lagged-data replay puts the filter back to an earlier snapshot: the
recorder forgets the steps after it.  A reset or ``set_pose`` starts a new segment.

:func:`rts_smooth` runs the backward pass over one segment:

* ``G_k = P_k F_k' (P_{k+1}^-)^-1`` with ``F_k`` the transition Jacobian at the filtered state,
* ``x^s_k = x_k + G_k (x^s_{k+1} - x^-_{k+1})`` (angle differences wrapped),
* ``P^s_k = P_k + G_k (P^s_{k+1} - P^-_{k+1}) G_k'``.

The Jacobian is recomputed in the backward pass from the filtered state and the step (the
process model's analytic Jacobian), so a step stores two means and two covariances:
``2 n^2 + 2 n + 2`` floats, about 3.8 kB for the peer's 15 variables (1.4 GB for an hour of
100 Hz predictions).  Two approximations, documented in docs/smoothing.md: the UKF's forward pass
is smoothed with the same Jacobian (not its sigma-point cross-covariance), and a prediction
whose angle variance was capped at pi^2 is smoothed as if it had not been.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

from roboloc.core import _smoother_kernels
from roboloc.core.process import ProcessModel
from roboloc.core.state import wrap_angle
from roboloc.errors import NumericalError

if TYPE_CHECKING:
    from roboloc.core.measurement import Observation

__all__ = ["Segment", "SmoothedState", "Step", "StepRecorder", "rts_smooth"]

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class Step:
    """One prediction of the forward pass: filtered ``x0, P0`` at ``t0`` to ``x1, P1`` at
    ``t0 + dt``."""

    t0: float
    dt: float
    x0: FloatArray
    P0: FloatArray
    x1: FloatArray
    P1: FloatArray


@dataclass
class Segment:
    """Steps between two resets of the filter, and its filtered state at the end.

    Its nodes are the filter's states at the start of the segment (node 0) and at the end of
    every step (node ``k + 1`` ends step ``k``).  ``start_*`` is the filter's state right after
    it was initialised or set (the prior of node 0); ``fused`` lists every measurement the
    filter fused, with the node it was fused at (what :mod:`roboloc.core.batch` optimises).
    """

    steps: list[Step] = field(default_factory=list)
    final_stamp: float = float("nan")
    final_mean: FloatArray | None = None
    final_covariance: FloatArray | None = None
    start_stamp: float = float("nan")
    start_mean: FloatArray | None = None
    start_covariance: FloatArray | None = None
    fused: list[tuple[int, Observation]] = field(default_factory=list)


@dataclass(frozen=True)
class SmoothedState:
    """A smoothed state at ``stamp``."""

    stamp: float
    x: FloatArray
    P: FloatArray


class StepRecorder:
    """Records a filter's forward pass for :func:`rts_smooth` (see the module docstring).

    The filter calls :meth:`predicted` after every applied prediction, :meth:`restored` when a
    snapshot puts it back to an earlier time, and :meth:`restarted` when it is reset or set to a
    new state.  :meth:`finish` closes the last segment with the filter's final state.
    """

    def __init__(self) -> None:
        self.segments: list[Segment] = [Segment()]

    @property
    def steps(self) -> int:
        return sum(len(s.steps) for s in self.segments)

    def predicted(
        self, t0: float, dt: float, x0: FloatArray, P0: FloatArray, x1: FloatArray, P1: FloatArray
    ) -> None:
        self.segments[-1].steps.append(Step(t0, dt, x0, P0, x1.copy(), P1.copy()))

    def started(self, stamp: float, x: FloatArray, P: FloatArray) -> None:
        """The filter was initialised (or set) at ``stamp`` to ``x, P``: the segment's prior."""
        segment = Segment(
            start_stamp=stamp,
            start_mean=np.array(x, dtype=np.float64),
            start_covariance=np.array(P, dtype=np.float64),
        )
        if self.segments[-1].steps:
            self.segments.append(segment)
        else:
            self.segments[-1] = segment

    def fused(self, measurement: Observation) -> None:
        """The filter fused ``measurement`` into its current state (the segment's last node)."""
        segment = self.segments[-1]
        segment.fused.append((len(segment.steps), measurement))

    def restored(self, stamp: float) -> None:
        """The filter is back at ``stamp``: forget the steps that start at or after it, and
        the measurements fused at the nodes after it."""
        segment = self.segments[-1]
        steps = segment.steps
        while steps and steps[-1].t0 >= stamp:
            steps.pop()
        fused = segment.fused
        while fused and fused[-1][0] > len(steps):
            fused.pop()

    def restarted(self) -> None:
        """The filter was reset or set to a new state: a new segment."""
        if self.segments[-1].steps:
            self.segments.append(Segment())

    def finish(self, stamp: float, x: FloatArray, P: FloatArray) -> None:
        """The filter's state at the end of the pass (the last segment's last filtered state)."""
        last = self.segments[-1]
        last.final_stamp = stamp
        last.final_mean = np.array(x, dtype=np.float64)
        last.final_covariance = np.array(P, dtype=np.float64)


def _difference(a: FloatArray, b: FloatArray, angles: npt.NDArray[np.int64]) -> FloatArray:
    d = a - b
    for i in angles:
        d[i] = wrap_angle(float(d[i]))
    return d


def _gain(P0: FloatArray, F: FloatArray, P1: FloatArray) -> FloatArray:
    """``G = P0 F' P1^-1`` by a symmetric solve (least squares if ``P1`` is singular)."""
    C = P0 @ F.T  # cross-covariance of x_k and x^-_{k+1}
    S = 0.5 * (P1 + P1.T)
    try:
        L = np.linalg.cholesky(S)
        Y = np.linalg.solve(L, C.T)
        return np.asarray(np.linalg.solve(L.T, Y).T, dtype=np.float64)
    except np.linalg.LinAlgError:
        return np.asarray(np.linalg.lstsq(S, C.T, rcond=1e-12)[0].T, dtype=np.float64)


def _step_by_least_squares(
    step: Step,
    F: FloatArray,
    x_next: FloatArray,
    P_next: FloatArray,
    angles: npt.NDArray[np.int64],
) -> tuple[FloatArray, FloatArray]:
    """The backward step in numpy, for a predicted covariance that cannot be factored."""
    G = _gain(step.P0, F, step.P1)
    x = step.x0 + G @ _difference(x_next, step.x1, angles)
    for i in angles:
        x[i] = wrap_angle(float(x[i]))
    P = step.P0 + G @ (P_next - step.P1) @ G.T
    P = 0.5 * (P + P.T)
    if not (np.all(np.isfinite(x)) and np.all(np.isfinite(P))):
        raise NumericalError(f"The RTS backward pass became non-finite at t = {step.t0:.6f} s.")
    return x, P


def rts_smooth(segment: Segment, model: ProcessModel) -> list[SmoothedState]:
    """The smoothed state at the start of every step of ``segment`` and at its end, in time order.

    ``model`` gives the transition Jacobian (:meth:`ProcessModel.jacobian`) and the angles of the
    layout (wrapped).

    Raises:
        NumericalError: if the backward pass produces a non-finite state.
    """
    if segment.final_mean is None or segment.final_covariance is None:
        if not segment.steps:
            return []
        last = segment.steps[-1]
        x_next, P_next = last.x1, last.P1
        t_next = last.t0 + last.dt
    else:
        x_next, P_next, t_next = segment.final_mean, segment.final_covariance, segment.final_stamp
    angles = model.layout.angles
    n = x_next.shape[0]
    out = [SmoothedState(t_next, x_next, P_next)]
    F = np.zeros((n, n))
    work = np.zeros((4, n, n))
    for step in reversed(segment.steps):
        model.jacobian_into(step.x0, step.dt, F)
        x, P = np.empty(n), np.empty((n, n))
        args = (step.x0, step.P0, step.x1, step.P1, F, x_next, P_next, angles, x, P, work)
        if not _smoother_kernels.rts_step(*args):
            x, P = _step_by_least_squares(step, F, x_next, P_next, angles)
        out.append(SmoothedState(step.t0, x, P))
        x_next, P_next = x, P
    out.reverse()
    return out
