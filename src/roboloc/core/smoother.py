"""Rauch-Tung-Striebel smoothing over a filter's own forward pass.

A :class:`StepRecorder` is attached to a filter (:attr:`KalmanFilter.observer`).  Every prediction
of the forward pass, from the filtered state at ``t0`` to the predicted state at ``t1 = t0 + dt``,
is one recorded step; corrections at ``t1`` then change the filtered state there, which the next
step records as its start.  A lagged-data replay puts the filter back to an earlier snapshot: the
recorder forgets the steps after it.  A reset or ``set_pose`` starts a new segment.

:func:`rts_smooth` runs the backward pass over one segment:

* ``G_k = P_k F_k' (P_{k+1}^-)^-1`` with ``F_k`` the transition Jacobian at the filtered state,
* ``x^s_k = x_k + G_k (x^s_{k+1} - f(x_k))`` (angle differences wrapped; ``f(x_k)`` is the
  predicted mean of the same linearisation: the EKF's recorded one, not a UKF's sigma-point
  mean, whose second-order term would bias the smoothed track over long gaps of readings),
* ``P^s_k = P_k + G_k (P^s_{k+1} - P^-_{k+1}) G_k'``.

The Jacobian is recomputed in the backward pass from the filtered state and the step (the
process model's analytic Jacobian), so a step stores two means and two covariances (their
upper triangles, :class:`StepStore`): ``n (n + 1) + 2 n + 2`` floats, about 2.2 kB for the
peer's 15 variables (0.78 GB for an hour of 100 Hz predictions).  Two approximations,
documented in docs/smoothing.md: the UKF's forward pass is smoothed with the same Jacobian and
its transition (not its sigma-point cross-covariance and mean), and a prediction whose angle
variance was capped at pi^2 is smoothed as if it had not been.  For the omnidirectional model
the pass over each chunk of steps is compiled (:func:`~roboloc.core._smoother_kernels.rts_rows`).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

from roboloc.core import _motion_kernels, _smoother_kernels
from roboloc.core.process import Omnidirectional, ProcessModel
from roboloc.core.state import wrap_angle
from roboloc.errors import DataError, NumericalError

if TYPE_CHECKING:
    from roboloc.core.measurement import Observation

__all__ = ["Segment", "SmoothedState", "Step", "StepRecorder", "StepStore", "rts_smooth"]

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


class StepStore:
    """The steps of a segment, packed in chunks of :data:`CHUNK` rows: ``t0, dt, x0, x1`` and
    the upper triangles of ``P0`` and ``P1`` (``2 + 2 n + n (n + 1)`` floats a step; no object
    per step).  :meth:`append` and :meth:`pop` at the end; indexing and iterating give
    :class:`Step` records (the covariances unpacked, symmetric)."""

    CHUNK = 4096

    def __init__(self, steps: Iterable[Step] = ()) -> None:
        self._chunks: list[FloatArray] = []
        self._count = 0
        self._n = -1
        self._full = np.zeros((0, 0), dtype=np.int64)
        self._upper = np.zeros(0, dtype=np.int64)  # flat indices of the upper triangle
        for step in steps:
            self.append(step.t0, step.dt, step.x0, step.P0, step.x1, step.P1)

    def _shape(self, n: int) -> None:
        self._n = n
        upper = np.triu_indices(n)
        self._upper = (upper[0] * n + upper[1]).astype(np.int64)
        full = np.zeros((n, n), dtype=np.int64)
        full[upper] = np.arange(upper[0].shape[0])
        full[upper[1], upper[0]] = np.arange(upper[0].shape[0])
        self._full = full

    @property
    def bytes_per_step(self) -> int:
        n = max(self._n, 0)
        return 8 * (2 + 2 * n + n * (n + 1))

    @property
    def nbytes(self) -> int:
        """The memory the chunks hold (bytes)."""
        return sum(int(c.nbytes) for c in self._chunks)

    def append(
        self, t0: float, dt: float, x0: FloatArray, P0: FloatArray, x1: FloatArray, P1: FloatArray
    ) -> None:
        n = x0.shape[0]
        if self._n < 0:
            self._shape(n)
        elif n != self._n:
            raise DataError(
                f"A step of a segment must have {self._n} variables (the segment's). Got {n}."
            )
        chunk, row = divmod(self._count, self.CHUNK)
        if chunk == len(self._chunks):
            t = n * (n + 1) // 2
            self._chunks.append(np.empty((self.CHUNK, 2 + 2 * n + 2 * t)))
        out = self._chunks[chunk][row]
        t = self._upper.shape[0]
        out[0] = t0
        out[1] = dt
        out[2 : 2 + n] = x0
        out[2 + n : 2 + 2 * n] = x1
        np.take(P0, self._upper, out=out[2 + 2 * n : 2 + 2 * n + t])
        np.take(P1, self._upper, out=out[2 + 2 * n + t :])
        self._count += 1

    def pop(self) -> None:
        """Forget the last step."""
        if self._count == 0:
            raise IndexError("pop from an empty StepStore")
        self._count -= 1
        if self._count <= (len(self._chunks) - 1) * self.CHUNK:
            self._chunks.pop()

    def __len__(self) -> int:
        return self._count

    def __bool__(self) -> bool:
        return self._count > 0

    def _row(self, i: int) -> FloatArray:
        if i < 0:
            i += self._count
        if not 0 <= i < self._count:
            raise IndexError(f"step {i} of {self._count}")
        chunk, row = divmod(i, self.CHUNK)
        out: FloatArray = self._chunks[chunk][row]
        return out

    def t0(self, i: int) -> float:
        """The start of step ``i`` (without unpacking it)."""
        return float(self._row(i)[0])

    def __getitem__(self, i: int) -> Step:
        r = self._row(i)
        n = self._n
        t = self._upper.shape[0]
        a = 2 + 2 * n
        return Step(
            float(r[0]),
            float(r[1]),
            r[2 : 2 + n].copy(),
            np.take(r[a : a + t], self._full),
            r[2 + n : a].copy(),
            np.take(r[a + t :], self._full),
        )

    def __iter__(self) -> Iterator[Step]:
        for i in range(self._count):
            yield self[i]

    def __reversed__(self) -> Iterator[Step]:
        for i in range(self._count - 1, -1, -1):
            yield self[i]

    def blocks(self) -> Iterator[tuple[int, FloatArray]]:
        """The packed rows chunk by chunk, each as ``(index of its first step, rows)``; rows
        as :meth:`append` writes them (``t0, dt, x0, x1``, the upper triangles of ``P0`` and
        ``P1``, :attr:`triangle_index` giving the place of an entry).  Views, not copies."""
        for c, chunk in enumerate(self._chunks):
            lo = c * self.CHUNK
            hi = min(lo + self.CHUNK, self._count)
            if hi > lo:
                yield lo, chunk[: hi - lo]

    @property
    def triangle_index(self) -> npt.NDArray[np.int64]:
        """``(n, n)``: where entry ``(i, j)`` of a covariance is in its packed upper triangle."""
        return self._full

    def column(self, k: int) -> FloatArray:
        """Column ``k`` of every step (0: ``t0``, 1: ``dt``)."""
        out = np.empty(self._count)
        for c, chunk in enumerate(self._chunks):
            lo = c * self.CHUNK
            hi = min(lo + self.CHUNK, self._count)
            out[lo:hi] = chunk[: hi - lo, k]
        return out


@dataclass
class Segment:
    """Steps between two resets of the filter, and its filtered state at the end.

    Its nodes are the filter's states at the start of the segment (node 0) and at the end of
    every step (node ``k + 1`` ends step ``k``).  ``start_*`` is the filter's state right after
    it was initialised or set (the prior of node 0); ``fused`` lists every measurement the
    filter fused, with the node it was fused at (what :mod:`roboloc.core.batch` optimises).
    """

    steps: StepStore = field(default_factory=StepStore)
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

    def __init__(self, *, measurements: bool = True) -> None:
        self.segments: list[Segment] = [Segment()]
        #: whether :meth:`fused` keeps the fused measurements (the batch problem needs them,
        #: the RTS pass does not)
        self.measurements = measurements

    @property
    def nbytes(self) -> int:
        """The memory the recorded steps hold (bytes; the measurements kept not counted)."""
        return sum(s.steps.nbytes for s in self.segments)

    @property
    def steps(self) -> int:
        return sum(len(s.steps) for s in self.segments)

    def predicted(
        self, t0: float, dt: float, x0: FloatArray, P0: FloatArray, x1: FloatArray, P1: FloatArray
    ) -> None:
        self.segments[-1].steps.append(t0, dt, x0, P0, x1, P1)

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
        if self.measurements:
            segment = self.segments[-1]
            segment.fused.append((len(segment.steps), measurement))

    def restored(self, stamp: float) -> None:
        """The filter is back at ``stamp``: forget the steps that start at or after it, and
        the measurements fused at the nodes after it."""
        segment = self.segments[-1]
        steps = segment.steps
        while steps and steps.t0(-1) >= stamp:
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


def _lineariser(model: ProcessModel) -> Callable[[FloatArray, float, FloatArray, FloatArray], None]:
    """``linearise(x, dt, F, mean)``: the transition Jacobian at ``x`` into ``F`` and the
    transition ``f(x, dt)`` itself into ``mean`` (the omnidirectional model's compiled kernel
    gives both in one call)."""
    if isinstance(model, Omnidirectional):
        n = model.layout.size
        m = model.at.shape[0]
        at, pattern = model.at, model.pattern
        ws = np.zeros((5, max(n, 18), max(n, 18)))

        def omni(x: FloatArray, dt: float, F: FloatArray, mean: FloatArray) -> None:
            _motion_kernels.layout_jacobian(x, dt, at, pattern, ws)
            F[:, :] = ws[1, :n, :n]
            mean[:] = x
            mean[:m] += ws[4, 0, at]

        return omni

    def generic(x: FloatArray, dt: float, F: FloatArray, mean: FloatArray) -> None:
        model.jacobian_into(x, dt, F)
        mean[:] = model.transition(x, dt)

    return generic


def _step_by_least_squares(
    step: Step,
    F: FloatArray,
    predicted: FloatArray,
    x_next: FloatArray,
    P_next: FloatArray,
    angles: npt.NDArray[np.int64],
) -> tuple[FloatArray, FloatArray]:
    """The backward step in numpy, for a predicted covariance that cannot be factored
    (``predicted``: the linearisation's predicted mean ``f(x0, dt)``)."""
    G = _gain(step.P0, F, step.P1)
    x = step.x0 + G @ _difference(x_next, predicted, angles)
    for i in angles:
        x[i] = wrap_angle(float(x[i]))
    P = step.P0 + G @ (P_next - step.P1) @ G.T
    P = 0.5 * (P + P.T)
    if not (np.all(np.isfinite(x)) and np.all(np.isfinite(P))):
        raise NumericalError(f"The RTS backward pass became non-finite at t = {step.t0:.6f} s.")
    return x, P


def rts_smooth(
    segment: Segment, model: ProcessModel, *, keep: Callable[[float], bool] | None = None
) -> list[SmoothedState]:
    """The smoothed state at the start of every step of ``segment`` and at its end, in time order.

    ``model`` gives the transition Jacobian (:meth:`ProcessModel.jacobian`) and the angles of the
    layout (wrapped).  With ``keep``, only the states whose stamp it accepts are returned (the
    pass still runs over every step; what is not kept is not held).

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
    out = [SmoothedState(t_next, x_next, P_next)] if keep is None or keep(t_next) else []
    F = np.zeros((n, n))
    mean = np.zeros(n)
    work = np.zeros((4, n, n))
    linearise = _lineariser(model)
    steps = segment.steps
    if not isinstance(model, Omnidirectional):
        for step in reversed(steps):
            linearise(step.x0, step.dt, F, mean)
            x, P = np.empty(n), np.empty((n, n))
            args = (step.x0, step.P0, mean, step.P1, F, x_next, P_next, angles, x, P, work)
            if not _smoother_kernels.rts_step(*args):
                x, P = _step_by_least_squares(step, F, mean, x_next, P_next, angles)
            if keep is None or keep(step.t0):
                out.append(SmoothedState(step.t0, x, P))
            x_next, P_next = x, P
        out.reverse()
        return out
    # the omnidirectional model: a compiled pass over each chunk of packed steps
    x_next, P_next = np.array(x_next, dtype=np.float64), np.array(P_next, dtype=np.float64)
    size = max(n, 18)
    ws = np.zeros((5, size, size))
    full = steps.triangle_index
    for first, rows in reversed(list(steps.blocks())):
        count = rows.shape[0]
        xs, Ps = np.empty((count, n)), np.empty((count, n, n))
        end = count
        while end > 0:
            failed = _smoother_kernels.rts_rows(
                rows, end, full, model.at, model.pattern, angles, x_next, P_next, xs, Ps, ws,
                work,
            )  # fmt: skip
            if failed < 0:
                break
            step = steps[first + failed]
            linearise(step.x0, step.dt, F, mean)
            xs[failed], Ps[failed] = _step_by_least_squares(step, F, mean, x_next, P_next, angles)
            x_next[:], P_next[:, :] = xs[failed], Ps[failed]
            end = failed
        for k in range(count - 1, -1, -1):
            t0 = float(rows[k, 0])
            if keep is None:  # every state kept: views of the block
                out.append(SmoothedState(t0, xs[k], Ps[k]))
            elif keep(t0):  # a few kept: copies, so that the block is not held
                out.append(SmoothedState(t0, xs[k].copy(), Ps[k].copy()))
    out.reverse()
    return out
