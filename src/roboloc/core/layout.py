"""The state layout: which variables a filter estimates, in which order, under which names.

A layout is a set of *motion variables* taken from :data:`MOTION_VARIABLES` (always kept in that
canonical order, whatever order they were asked for in) followed by *bias states*
(:class:`BiasState`, in their given order).  Every index the filters,
kernels, sensors and writers use comes from a layout: nothing else hard-codes where ``vyaw`` is
or how many variables there are.

The motion variables (metres, radians, seconds):

===========================  =======================================  ==========
names                        meaning                                  frame
===========================  =======================================  ==========
``x y z``                    position                                 world
``roll pitch yaw``           orientation (intrinsic Z-Y-X Euler)      world
``vx vy vz``                 linear velocity                          body
``vroll vpitch vyaw``        angular velocity                         body
``ax ay az``                 linear acceleration                      body
``aroll apitch ayaw``        angular acceleration                     body
===========================  =======================================  ==========

A variable a layout lacks is a constant zero of the motion model: the planar layout
(:data:`PLANAR`) is the 3D model with ``z``, roll, pitch and their rates held at zero.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from roboloc.errors import ConfigError

__all__ = [
    "ANGLE_VARIABLES",
    "BLOCKS",
    "MOTION_VARIABLES",
    "OMNI_3D",
    "OMNI_3D_ANGULAR_ACCELERATION",
    "PLANAR",
    "PLANAR_ACCELERATION",
    "BiasState",
    "StateLayout",
]

IntArray = npt.NDArray[np.int64]
FloatArray = npt.NDArray[np.float64]

#: Every motion variable a layout may hold, in canonical order.
MOTION_VARIABLES: tuple[str, ...] = (
    "x",
    "y",
    "z",
    "roll",
    "pitch",
    "yaw",
    "vx",
    "vy",
    "vz",
    "vroll",
    "vpitch",
    "vyaw",
    "ax",
    "ay",
    "az",
    "aroll",
    "apitch",
    "ayaw",
)
#: The motion variables that are angles (wrapped into [-pi, pi)).
ANGLE_VARIABLES: frozenset[str] = frozenset({"roll", "pitch", "yaw"})

#: Named blocks of motion variables (a layout holds a block's variables it has, in this order).
BLOCKS: dict[str, tuple[str, ...]] = {
    "position": ("x", "y", "z"),
    "orientation": ("roll", "pitch", "yaw"),
    "linear_velocity": ("vx", "vy", "vz"),
    "angular_velocity": ("vroll", "vpitch", "vyaw"),
    "linear_acceleration": ("ax", "ay", "az"),
    "angular_acceleration": ("aroll", "apitch", "ayaw"),
}
_RANK = {name: rank for rank, name in enumerate(MOTION_VARIABLES)}


@dataclass(frozen=True)
class BiasState:
    """An extra state variable after the motion variables: a bias that drifts as a random walk.

    ``name`` labels it in summaries (``"range0_bias"``); ``initial`` is its value before any
    measurement, ``variance`` its initial variance and ``noise`` the variance it gains per second
    (the random walk's density; 0 for a constant).  Units are those of the reading it offsets
    (metres for a range, rad/s for a yaw rate).
    """

    name: str
    initial: float = 0.0
    variance: float = 1.0
    noise: float = 0.0

    def __post_init__(self) -> None:
        if not math.isfinite(self.initial):
            raise ConfigError(f"The initial value of the bias {self.name!r} must be finite.")
        if not (math.isfinite(self.variance) and self.variance > 0.0):
            raise ConfigError(
                f"The initial variance of the bias {self.name!r} must be a positive number. "
                f"Got {self.variance}."
            )
        if not (math.isfinite(self.noise) and self.noise >= 0.0):
            raise ConfigError(
                f"The random-walk noise of the bias {self.name!r} must be a non-negative "
                f"number. Got {self.noise}."
            )


@dataclass(frozen=True)
class _SelectPlan:
    """How :meth:`StateLayout.select` reads one list of names: the positions (``have``) of the
    names the layout holds, their state indices (``source``), and the same as blocks of a
    covariance."""

    have: IntArray
    source: IntArray
    target_block: tuple[IntArray, IntArray]
    source_block: tuple[IntArray, IntArray]

    @staticmethod
    def of(at: IntArray) -> _SelectPlan:
        have = np.flatnonzero(at >= 0)
        source = at[have]
        target = np.ix_(have, have)
        origin = np.ix_(source, source)
        return _SelectPlan(
            have=have,
            source=source,
            target_block=(target[0], target[1]),
            source_block=(origin[0], origin[1]),
        )


@dataclass(frozen=True)
class StateLayout:
    """Named state variables: motion variables (canonical order) then bias states.

    Build one with :meth:`create` (which checks the names and sorts them); the fields are then
    read-only.

    Attributes:
        motion: the motion variables, in the order of :data:`MOTION_VARIABLES`.
        biases: the bias states after them, in order.
    """

    motion: tuple[str, ...]
    biases: tuple[BiasState, ...] = ()
    _index: dict[str, int] = field(init=False, repr=False, compare=False)
    #: :meth:`select`'s index plans by the names asked for (each estimate written, published or
    #: shown reads its pose through it, so the plan is worked out once per name list)
    _plans: dict[tuple[str, ...], _SelectPlan] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        names = self.motion + tuple(b.name for b in self.biases)
        index = {name: i for i, name in enumerate(names)}
        if len(index) != len(names):
            raise ConfigError(f"The state variables must have distinct names. Got {list(names)}.")
        object.__setattr__(self, "_index", index)
        object.__setattr__(self, "_plans", {})

    @staticmethod
    def create(motion: Iterable[str], biases: Sequence[BiasState] = ()) -> StateLayout:
        """A layout of the motion variables ``motion`` (any order) and ``biases``.

        Raises:
            ConfigError: naming an unknown or repeated variable, or a layout without ``x`` and
                ``y`` (a position in the plane is what every robot estimates).
        """
        wanted = list(motion)
        for name in wanted:
            if name not in _RANK:
                raise ConfigError(
                    f"Unknown state variable {name!r}. The motion variables are: "
                    f"{' '.join(MOTION_VARIABLES)}."
                )
        if len(set(wanted)) != len(wanted):
            repeated = sorted({n for n in wanted if wanted.count(n) > 1}, key=_RANK.__getitem__)
            raise ConfigError(f"State variables are listed twice: {' '.join(repeated)}.")
        for required in ("x", "y"):
            if required not in wanted:
                raise ConfigError(
                    f"A state layout must hold {required!r} (the position in the plane). "
                    f"Got {' '.join(wanted) or 'nothing'}."
                )
        for bias in biases:
            if not isinstance(bias, BiasState):
                raise ConfigError(f"A layout's biases must be BiasState records. Got {bias!r}.")
        ordered = tuple(sorted(wanted, key=_RANK.__getitem__))
        return StateLayout(ordered, tuple(biases))

    # -- sizes and names -------------------------------------------------------------------------
    @property
    def size(self) -> int:
        """The number of state variables, bias states included."""
        return len(self.motion) + len(self.biases)

    @property
    def motion_size(self) -> int:
        return len(self.motion)

    @property
    def names(self) -> tuple[str, ...]:
        """The name of every state variable, in state order."""
        return self.motion + tuple(b.name for b in self.biases)

    def with_biases(self, biases: Sequence[BiasState]) -> StateLayout:
        """The same motion variables with ``biases`` after them (replacing any)."""
        return StateLayout.create(self.motion, biases)

    @property
    def motion_layout(self) -> StateLayout:
        """This layout without its bias states."""
        return self if not self.biases else StateLayout(self.motion)

    # -- indices ---------------------------------------------------------------------------------
    def has(self, name: str) -> bool:
        return name in self._index

    def index(self, name: str) -> int:
        """The state index of the variable ``name``.

        Raises:
            ConfigError: naming the variable and the layout's variables, when it has none such.
        """
        try:
            return self._index[name]
        except KeyError:
            raise ConfigError(
                f"The state has no variable {name!r} (its variables: {' '.join(self.names)})."
            ) from None

    def find(self, name: str) -> int:
        """The state index of ``name``, or -1 when the layout lacks it."""
        return self._index.get(name, -1)

    def indices(self, names: Iterable[str]) -> IntArray:
        """The indices of ``names`` (each must be in the layout)."""
        return np.array([self.index(n) for n in names], dtype=np.int64)

    def block(self, block: str) -> IntArray:
        """The indices of the variables of a named block (:data:`BLOCKS`) the layout holds."""
        try:
            members = BLOCKS[block]
        except KeyError:
            raise ConfigError(
                f"Unknown state block {block!r}. The blocks are: {', '.join(BLOCKS)}."
            ) from None
        return np.array([self._index[n] for n in members if n in self._index], dtype=np.int64)

    @property
    def angles(self) -> IntArray:
        """The indices of the angles (roll, pitch, yaw the layout holds), ascending."""
        return np.array(
            [i for i, n in enumerate(self.motion) if n in ANGLE_VARIABLES], dtype=np.int64
        )

    @property
    def bias_indices(self) -> IntArray:
        """The indices of the bias states (after the motion variables)."""
        return np.arange(len(self.motion), self.size, dtype=np.int64)

    def embedding(self, names: Sequence[str] = MOTION_VARIABLES) -> IntArray:
        """For each of ``names``, its index in this layout or -1: how to read a vector of
        ``names`` (say, all motion variables) out of a state of this layout."""
        return np.array([self.find(n) for n in names], dtype=np.int64)

    def select(
        self, x: npt.ArrayLike, P: npt.ArrayLike | None = None, names: Sequence[str] = ()
    ) -> tuple[FloatArray, FloatArray]:
        """The entries of ``names`` from a state ``x`` (and covariance ``P``) of this layout.

        A variable the layout lacks reads as 0 with zero (co)variance: a planar estimate seen as
        a 3D one.  ``names`` defaults to every motion variable of :data:`MOTION_VARIABLES`.
        """
        wanted = tuple(names) or MOTION_VARIABLES
        plan = self._plans.get(wanted)
        if plan is None:
            plan = self._plans[wanted] = _SelectPlan.of(self.embedding(wanted))
        xs = np.asarray(x, dtype=np.float64)
        out_x = np.zeros(len(wanted))
        out_x[plan.have] = xs[plan.source]
        out_P = np.zeros((len(wanted), len(wanted)))
        if P is not None:
            Ps = np.asarray(P, dtype=np.float64)
            out_P[plan.target_block] = Ps[plan.source_block]
        return out_x, out_P

    def describe(self) -> str:
        """The variables, space separated (for messages and summaries)."""
        return " ".join(self.names)


#: robot_localization's state: the omnidirectional 3D constant-acceleration model.
OMNI_3D = StateLayout.create(MOTION_VARIABLES[:15])
#: The same with angular acceleration states (``aroll apitch ayaw``, body frame).
OMNI_3D_ANGULAR_ACCELERATION = StateLayout.create(MOTION_VARIABLES)
#: A robot in the plane: position, heading and their rates.
PLANAR = StateLayout.create(("x", "y", "yaw", "vx", "vy", "vyaw"))
#: A robot in the plane with linear acceleration.
PLANAR_ACCELERATION = StateLayout.create(("x", "y", "yaw", "vx", "vy", "vyaw", "ax", "ay"))
