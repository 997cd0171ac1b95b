"""Full-log optimisation: the maximum-a-posteriori trajectory of a recorded forward pass.

The nodes are the filter's states of one :class:`~roboloc.core.smoother.Segment` (its start and
the end of every recorded step).  The cost is the negative log posterior

* the prior of node 0 (the filter's state right after it was initialised or set),
* a motion factor per step, ``x_{k+1} - f(x_k, dt)`` against the discrete process noise of
  that step (:meth:`~roboloc.core.process.ProcessModel.discrete_noise`, from the filter's
  noise density), with ``f`` and its Jacobian the process model's (compiled,
  :func:`roboloc.core._motion_kernels.layout_jacobian`),
* every measurement the filter fused, at the node it was fused at: a direct one as the filter's
  linear update reads it (its variables, plus its bias states), a model reading through the
  model's ``h``, Jacobian and residual, with a Huber loss when it has a ``robust_threshold``,

with every angle difference wrapped.  Gauss-Newton (iteratively reweighted for the Huber loss,
with a backtracking line search on the true cost) from the RTS result.  Every factor reads one
node or two consecutive ones, so the normal equations are block tridiagonal: each iteration is
one block Cholesky pass (:mod:`roboloc.core._batch_kernels`, ``O(N n^3)``), and the marginal
covariances at the solution (the diagonal blocks of the inverse of the information matrix) come
from the same factor.  On a linear-Gaussian problem the result is the RTS smoother's.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from roboloc.core import _batch_kernels
from roboloc.core.measurement import Measurement
from roboloc.core.models import ModelMeasurement
from roboloc.core.process import Omnidirectional
from roboloc.core.smoother import Segment, SmoothedState
from roboloc.core.state import wrap_angle
from roboloc.errors import DataError, NumericalError

__all__ = ["BatchProblem", "BatchResult", "batch_smooth"]

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

#: The smallest variance (per step) a motion factor assumes for a variable: a variable without
#: process noise (a constant bias, a pose at rest under dynamic noise) is held to its neighbour
#: this tightly instead of exactly.
MIN_STEP_VARIANCE = 1e-12


@dataclass(frozen=True)
class BatchResult:
    """The optimised states of a segment (node order) and how the solver got there."""

    states: list[SmoothedState]
    initial_cost: float
    final_cost: float
    iterations: int


def _information(covariance: FloatArray, what: str) -> FloatArray:
    """The inverse of a covariance whose variances are floored at :data:`MIN_STEP_VARIANCE`."""
    S = 0.5 * (covariance + covariance.T)
    d = np.diag(S)
    S = S + np.diag(np.maximum(MIN_STEP_VARIANCE - d, 0.0))
    try:
        L = np.linalg.cholesky(S)
    except np.linalg.LinAlgError:
        S = S + np.eye(S.shape[0]) * MIN_STEP_VARIANCE * max(1.0, float(np.max(np.abs(d))))
        try:
            L = np.linalg.cholesky(S)
        except np.linalg.LinAlgError as err:
            raise NumericalError(f"The {what} is not positive semi-definite.") from err
    Li = np.linalg.inv(L)
    return np.asarray(Li.T @ Li, dtype=np.float64)


class BatchProblem:
    """The factors of one segment (see the module docstring), ready for :meth:`cost` and
    :meth:`solve`.

    Args:
        segment: a recorded forward pass (steps, prior, fused measurements).
        model: the filter's process model (its layout, transition and Jacobian).
        noise_density: the (n, n) process noise per second
            (:meth:`~roboloc.core.process.ProcessModel.noise_density`).
        dynamic: the peer's ``dynamic_process_noise_covariance`` (the noise of each step is
            then scaled at the step's recorded filtered state).

    Raises:
        DataError: for a segment without a state to start from.
    """

    def __init__(
        self,
        segment: Segment,
        model: Omnidirectional,
        noise_density: FloatArray,
        *,
        dynamic: bool = False,
    ) -> None:
        self.model = model
        layout = model.layout
        n = layout.size
        self.n = n
        steps = segment.steps
        self.stamps = [float(t) for t in steps.column(0)]
        if steps:
            last = steps[-1]
            end = last.t0 + last.dt
            self.stamps.append(end if math.isnan(segment.final_stamp) else segment.final_stamp)
        skip_first_node = False
        if segment.start_mean is not None and segment.start_covariance is not None:
            prior_mean, prior_cov = segment.start_mean, segment.start_covariance
        elif steps:  # not seen starting: node 0's filtered state holds its readings already
            prior_mean, prior_cov = steps[0].x0, steps[0].P0
            skip_first_node = True
        else:
            raise DataError("A segment without steps or a start state has nothing to optimise.")
        if not steps:
            self.stamps = [segment.start_stamp]
        self.prior_mean = np.array(prior_mean, dtype=np.float64)
        self.prior_info = _information(np.asarray(prior_cov, dtype=np.float64), "prior covariance")
        self.is_angle = np.zeros(n, dtype=np.bool_)
        self.is_angle[layout.angles] = True
        self.dts = steps.column(1)
        K = len(steps)
        self.info = np.empty((K, n, n))
        if dynamic:
            for k, step in enumerate(steps):
                Qd = model.discrete_noise(noise_density, step.x0, step.dt, dynamic=True)
                self.info[k] = _information(Qd, "process noise of a step")
        elif K:
            density_info = _information(np.asarray(noise_density, dtype=np.float64), "noise")
            self.info[:] = density_info[None, :, :] / self.dts[:, None, None]
        self.N = K + 1
        direct: list[tuple[int, Measurement]] = []
        self.models: list[tuple[int, ModelMeasurement, FloatArray]] = []
        for node, m in segment.fused:
            if skip_first_node and node == 0:
                continue
            if isinstance(m, Measurement):
                direct.append((node, m))
            elif isinstance(m, ModelMeasurement):
                self.models.append((node, m, np.asarray(np.linalg.inv(m.R), dtype=np.float64)))
        self.direct_count = len(direct)
        sizes = [m.packed.shape[0] for _, m in direct]
        self.offsets = np.zeros(len(direct), dtype=np.int64)
        if direct:
            self.offsets[1:] = np.cumsum(sizes)[:-1]
        self.packed = np.concatenate([m.packed for _, m in direct]) if direct else np.zeros(0)
        self.nodes = np.array([node for node, _ in direct], dtype=np.int64)
        # each reading's bias terms (row, bias state, coefficient), reading j's at
        # term_offsets[j]:term_offsets[j + 1]
        counts = [len(m.biases) for _, m in direct]
        self.term_offsets = np.zeros(len(direct) + 1, dtype=np.int64)
        if direct:
            self.term_offsets[1:] = np.cumsum(counts)
        self.terms = np.array(
            [term for _, m in direct for term in m.biases], dtype=np.float64
        ).reshape(-1, 3)
        size = max(n, 18)
        self._ws = np.zeros((5, size, size))

    # -- the cost and its normal equations ----------------------------------------------------
    def _assemble(
        self, X: FloatArray, D: FloatArray, B: FloatArray, g: FloatArray, *, assemble: bool
    ) -> float:
        r0 = X[0] - self.prior_mean
        for i in np.flatnonzero(self.is_angle):
            r0[i] = wrap_angle(float(r0[i]))
        v0 = self.prior_info @ r0
        cost = 0.5 * float(r0 @ v0)
        if assemble:
            D[0] += self.prior_info
            g[0] += v0
        cost += _batch_kernels.motion_terms(
            X, self.dts, self.info, self.model.at, self.model.pattern, self.is_angle, self._ws,
            D, B, g, assemble,
        )  # fmt: skip
        if self.direct_count:
            cost += _batch_kernels.direct_terms(
                X,
                self.packed,
                self.offsets,
                self.nodes,
                self.term_offsets,
                self.terms,
                self.is_angle,
                D,
                g,
                assemble,
            )
        for node, m, W in self.models:
            x = X[node]
            r = m.model.residual(m.model.h(x), m.z)
            v = W @ r
            d2 = float(r @ v)
            k = m.robust_threshold
            if d2 > k * k:  # Huber: quadratic within k sigmas, linear beyond
                d = math.sqrt(d2)
                cost += k * d - 0.5 * k * k
                weight = k / d
            else:
                cost += 0.5 * d2
                weight = 1.0
            if assemble:
                H = np.asarray(m.model.jacobian(x), dtype=np.float64)
                HW = H.T @ W
                D[node] += weight * (HW @ H)
                g[node] += weight * (HW @ r)
        return cost

    def cost(self, X: FloatArray) -> float:
        """The negative log posterior (up to a constant) of the node states ``X`` (N, n)."""
        empty = np.zeros((0, 0, 0))
        return self._assemble(
            np.ascontiguousarray(X, dtype=np.float64), empty, empty, np.zeros((0, 0)),
            assemble=False,
        )  # fmt: skip

    def _normal_equations(self, X: FloatArray) -> tuple[float, FloatArray, FloatArray, FloatArray]:
        D = np.zeros((self.N, self.n, self.n))
        B = np.zeros((max(self.N - 1, 0), self.n, self.n))
        g = np.zeros((self.N, self.n))
        cost = self._assemble(X, D, B, g, assemble=True)
        return cost, D, B, g

    def solve(
        self, initial: FloatArray, *, max_iterations: int = 30, tolerance: float = 1e-10
    ) -> BatchResult:
        """Gauss-Newton from the node states ``initial`` (N, n) until the cost falls by less
        than ``tolerance`` times itself; the states with their marginal covariances.

        Raises:
            DataError: if ``initial`` is not (N, n).
            NumericalError: if the information matrix cannot be factored.
        """
        X = np.array(initial, dtype=np.float64)
        if X.shape != (self.N, self.n):
            raise DataError(
                f"The initial states must be of shape ({self.N}, {self.n}). Got {X.shape}."
            )
        step = np.zeros_like(X)
        cost, D, B, g = self._normal_equations(X)
        initial_cost = cost
        iterations = 0
        for _ in range(max_iterations):
            if not _batch_kernels.block_solve(D, B, g, step):
                raise NumericalError("The information matrix of the batch problem is singular.")
            iterations += 1
            scale = 1.0
            accepted = False
            while scale >= 1.0 / 64.0:
                trial = X + scale * step
                trial_cost = self.cost(trial)
                if trial_cost <= cost:
                    accepted = True
                    break
                scale *= 0.5
            if not accepted:  # the factor overwrote D and B: assemble them again at X
                cost, D, B, g = self._normal_equations(X)
                break
            gain = cost - trial_cost
            X = trial
            cost, D, B, g = self._normal_equations(X)
            if gain <= tolerance * max(cost, 1.0):
                break
        if not _batch_kernels.block_solve(D, B, g, step):
            raise NumericalError("The information matrix of the batch problem is singular.")
        covariances = np.empty((self.N, self.n, self.n))
        _batch_kernels.block_marginals(D, B, covariances)
        for i in np.flatnonzero(self.is_angle):
            X[:, i] = np.remainder(X[:, i] + math.pi, 2.0 * math.pi) - math.pi
        states = [SmoothedState(t, X[k].copy(), covariances[k]) for k, t in enumerate(self.stamps)]
        return BatchResult(states, initial_cost, cost, iterations)


def batch_smooth(
    segment: Segment,
    model: Omnidirectional,
    noise_density: FloatArray,
    initial: list[SmoothedState],
    *,
    dynamic: bool = False,
    max_iterations: int = 30,
) -> BatchResult:
    """The MAP states of ``segment``'s nodes from ``initial`` (e.g. the RTS result of the
    segment, one state per node); see :class:`BatchProblem`.

    Raises:
        DataError: if ``initial`` does not have one state per node.
        NumericalError: if the problem cannot be solved.
    """
    problem = BatchProblem(segment, model, noise_density, dynamic=dynamic)
    if len(initial) != problem.N:
        raise DataError(
            f"The batch problem has {problem.N} nodes; the initial trajectory has "
            f"{len(initial)} states."
        )
    X0 = np.array([s.x for s in initial], dtype=np.float64)
    return problem.solve(X0, max_iterations=max_iterations)
