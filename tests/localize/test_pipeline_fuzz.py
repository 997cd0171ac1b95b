"""Hypothesis-generated message streams: the sensor pipeline and the Localizer only ever count.

Every message kind a Localizer reads -- odometry, pose, twist, IMU, range, range-bearing, wheel
speeds, commanded velocities and ``/tf`` -- with random field values (plausible numbers mixed with
NaN, infinities, +-1e6, +-1e20, +-1e300 and subnormals; see :data:`HUGE`), stamps (in order,
jittered, repeated, zero, negative, the nanosecond field out of range, +-1e6 s), frame ids (empty,
unknown, unicode, slashes, very long) and covariances of every shape (identity, random, non-
symmetric, negative, NaN, the IMU's "not provided" -1, and the wrong size), on the right topic or
another one, through an EKF and a UKF that fuse all of them. Each stream must end without an
exception (a bad message is dropped and counted, never raised), with a finite state and only finite
estimates, every message counted as read on its topic and every queued measurement given one
outcome.

Budgets (the ``ROBOLOC_HYPOTHESIS_PROFILE`` of tests/config/conftest.py): ``make test`` runs 30
streams per filter, derandomized, a few seconds; ``make fuzz`` 2,000, seeded by
``--hypothesis-seed``.  The driver ticks the timer at most :data:`MAX_TICKS` times per message
(then skips it ahead to the clock), so that a far-future stamp tests the filter here; the
timer's own bound belongs to the time-sanity checks.
"""

from __future__ import annotations

import math
import os
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import numpy.typing as npt
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from roboloc.config import FilterConfig
from roboloc.core.fusion import AnyMeasurement
from roboloc.core.measurement import Outcome
from roboloc.core.state import Gaussian
from roboloc.localize.runner import CONTROL_TOPIC, Localizer
from roboloc.sensing.messages import (
    ImuMsg,
    LandmarkObservationMsg,
    OdometryMsg,
    PoseMsg,
    PoseWithCovariance,
    RangeObservationMsg,
    TransformMsg,
    TwistMsg,
    TwistWithCovariance,
    VelocityCommandMsg,
    WheelSpeedsMsg,
)
from tests._records import NS_PER_S, T0_NS, config, update_vector

FloatArray = npt.NDArray[np.float64]

FUZZ = os.environ.get("ROBOLOC_HYPOTHESIS_PROFILE", "bounded") == "fuzz"
BUDGET = settings(
    max_examples=2_000 if FUZZ else 30,
    derandomize=not FUZZ,
    deadline=None,  # no wall-clock limit: a loaded machine must not fail a behaviour test
    database=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)
"""The examples per test: few and fixed in ``make test``, many and seeded in ``make fuzz``."""

MAX_TICKS = 10
"""Timer ticks the driver runs for one message at the most (see the module doc)."""

STEP_NS = NS_PER_S // 50
TOPICS = ("/odom", "/pose", "/twist", "/imu", "/uwb", "/cam", "/wheels", CONTROL_TOPIC, "/tf")
BEACONS = "a: [0.0, 0.0]\nb: [6.0, 0.0]\nc: [6.0, 5.0]\n"


# -- strategies ---------------------------------------------------------------------------------
HUGE: tuple[float, ...] = (1e20, -1e20, 1e300, -1e300)
"""Finite magnitudes beyond :data:`LARGEST` (with the constant-time angle wrap a fused angle or
rate of 1e20 or 1e300 is wrapped, or dropped by the plausibility limits, at once)."""
LARGEST = 1e6
_finite = st.floats(-100.0, 100.0, allow_nan=False, allow_infinity=False)
_wild = st.sampled_from(
    [math.nan, math.inf, -math.inf, LARGEST, -LARGEST, 0.0, 5e-324, -5e-324, *HUGE]
)
_any = st.floats(-LARGEST, LARGEST) if not HUGE else st.floats()
_value = st.one_of(_finite, _finite, _finite, _wild, _any)
_variance = st.one_of(st.floats(1e-6, 10.0), st.floats(1e-6, 10.0), _value)


def _vector(n: int) -> st.SearchStrategy[FloatArray]:
    return st.lists(_value, min_size=n, max_size=n).map(lambda v: np.array(v, dtype=np.float64))


def _quaternion() -> st.SearchStrategy[FloatArray]:
    unit = st.floats(-math.pi, math.pi).map(
        lambda yaw: np.array([0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2)])
    )
    return st.one_of(unit, unit, _vector(4))


@st.composite
def _covariance(draw: st.DrawFn, n: int) -> FloatArray:
    """An (n, n) covariance of some kind, or now and then one of the wrong shape."""
    kind = draw(st.sampled_from(["scaled", "scaled", "diagonal", "random", "absent", "shape"]))
    if kind == "scaled":
        with np.errstate(invalid="ignore"):  # inf times the zeros: NaN off the diagonal
            return np.eye(n) * draw(_variance)
    if kind == "diagonal":
        return np.diag(draw(st.lists(_variance, min_size=n, max_size=n)))
    if kind == "random":  # anything: non-symmetric, indefinite, NaN
        return np.array(draw(st.lists(_value, min_size=n * n, max_size=n * n))).reshape(n, n)
    if kind == "absent":  # the IMU's "not provided"; for other messages just a bad matrix
        out = np.eye(n)
        out[0, 0] = -1.0
        return out
    shape = draw(st.sampled_from([(n - 1, n - 1), (n * n,), (n + 1, n + 1), (0,), (n, n, 1)]))
    return np.full(shape, draw(_variance))


_frame = st.one_of(
    st.sampled_from(
        ["", "odom", "odom", "base_link", "base_link", "/base_link", "map", "imu", "tag", "cam"]
    ),
    st.sampled_from(["unknown", "ünïcødé", " ", "base_link/", "//", "\x00", "x" * 500]),
    st.text(max_size=12),
)


@st.composite
def _stamp(draw: st.DrawFn, k: int) -> int:
    """The k-th message's stamp: mostly in order, sometimes jittered, repeated or absurd."""
    regular = T0_NS + k * STEP_NS
    kind = draw(st.sampled_from(["regular"] * 6 + ["jitter", "absurd"]))
    if kind == "regular":
        return regular
    if kind == "jitter":
        return regular + draw(st.integers(-NS_PER_S // 2, NS_PER_S // 2))
    absurd = [0, -1, 1, -regular, regular + 4_294_967_295, 10**6 * NS_PER_S + regular, 2**63 - 1]
    return draw(st.sampled_from(absurd))


def _pose(draw: st.DrawFn) -> PoseWithCovariance:
    return PoseWithCovariance(draw(_vector(3)), draw(_quaternion()), draw(_covariance(6)))


def _twist(draw: st.DrawFn) -> TwistWithCovariance:
    return TwistWithCovariance(draw(_vector(3)), draw(_vector(3)), draw(_covariance(6)))


@st.composite
def _message(draw: st.DrawFn, k: int) -> tuple[str, object]:
    """One message of any kind, on its own topic or (now and then) on another one."""
    stamp = draw(_stamp(k))
    frame = draw(_frame)
    kind = draw(st.sampled_from(TOPICS))
    record: object
    if kind == "/odom":
        record = OdometryMsg(stamp, frame, draw(_frame), _pose(draw), _twist(draw))
    elif kind == "/pose":
        record = PoseMsg(stamp, frame, _pose(draw))
    elif kind == "/twist":
        record = TwistMsg(stamp, frame, _twist(draw))
    elif kind == "/imu":
        record = ImuMsg(
            stamp,
            frame,
            draw(_quaternion()),
            draw(_covariance(3)),
            draw(_vector(3)),
            draw(_covariance(3)),
            draw(_vector(3)),
            draw(_covariance(3)),
        )
    elif kind == "/uwb":
        beacon = draw(st.sampled_from(["a", "b", "c", "z", ""]))
        record = RangeObservationMsg(stamp, frame, beacon, draw(_value), draw(_variance))
    elif kind == "/cam":
        landmark = draw(st.sampled_from(["a", "b", "c", "z", ""]))
        record = LandmarkObservationMsg(
            stamp, frame, landmark, draw(_value), draw(_value), draw(_variance), draw(_variance)
        )
    elif kind == "/wheels":
        record = WheelSpeedsMsg(
            stamp, frame, draw(_value), draw(_value), draw(_variance), draw(_variance)
        )
    elif kind == CONTROL_TOPIC:
        stamped = draw(st.booleans())
        record = VelocityCommandMsg(
            stamp if stamped else 0, frame if stamped else "", draw(_vector(3)), draw(_vector(3)),
            stamped,
        )  # fmt: skip
    else:
        record = [
            TransformMsg(
                stamp,
                draw(st.sampled_from(["base_link", "odom", "map", ""])),
                draw(st.sampled_from(["imu", "tag", "cam", "base_link", "x" * 300])),
                draw(_vector(3)),
                draw(_quaternion()),
                static=draw(st.booleans()),
            )
            for _ in range(draw(st.integers(1, 3)))
        ]
    topic = draw(st.one_of(st.just(kind), st.just(kind), st.just(kind), st.sampled_from(TOPICS)))
    return topic, record


@st.composite
def _streams(draw: st.DrawFn) -> list[tuple[str, object]]:
    n = draw(st.integers(1, 25))
    return [draw(_message(k)) for k in range(n)]


# -- the filter that reads every kind -------------------------------------------------------------
@pytest.fixture(scope="module")
def beacon_map(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("fuzz") / "beacons.yaml"
    path.write_text(BEACONS, encoding="utf-8")
    return path


def _config(filter_type: str, beacon_map: Path) -> FilterConfig:
    everything = update_vector(
        "x", "y", "z", "roll", "pitch", "yaw", "vx", "vy", "vz", "vroll", "vpitch", "vyaw"
    )
    return config(
        {
            "filter_type": filter_type,
            "frequency": 50,
            "odom0": "/odom",
            "odom0_config": everything,
            "pose0": "/pose",
            "pose0_config": update_vector("x", "y", "yaw"),
            "pose0_differential": True,
            "twist0": "/twist",
            "twist0_config": update_vector("vx", "vy", "vyaw"),
            "imu0": "/imu",
            "imu0_config": update_vector(
                "roll", "pitch", "yaw", "vroll", "vpitch", "vyaw", "ax", "ay", "az"
            ),
            "imu0_remove_gravitational_acceleration": True,
            "range0": "/uwb",
            "range0_map": str(beacon_map),
            "landmark0": "/cam",
            "landmark0_map": str(beacon_map),
            "wheels0": "/wheels",
            "wheels0_track": 0.4,
            "use_control": True,
            "control_config": [True, False, False, False, False, True],
            "acceleration_limits": [1.0, 0.0, 0.0, 0.0, 0.0, 2.0],
            "acceleration_gains": [10.0, 0.0, 0.0, 0.0, 0.0, 10.0],
        }
    )


@dataclass
class _Tally:
    """What the Localizer handed out: estimates and outcomes."""

    estimates: int = 0
    outcomes: int = 0

    def estimate(self, estimate: Gaussian) -> None:
        assert np.isfinite(estimate.stamp)
        assert np.all(np.isfinite(estimate.x)) and np.all(np.isfinite(estimate.P))
        self.estimates += 1

    def outcome(self, measurement: AnyMeasurement, outcome: Outcome) -> None:
        self.outcomes += 1


def _run(localizer: Localizer, stream: list[tuple[str, object]]) -> Iterator[int]:
    """The runner's clock over ``stream`` (ticks capped at MAX_TICKS a message); yields, per
    message, how many measurements it queued."""
    period = 1.0 / localizer.config.frequency
    clock = -math.inf
    next_tick: float | None = None
    for topic, record in stream:
        if isinstance(record, list):
            localizer.add_transforms(record)
            yield 0
            continue
        stamp_ns = getattr(record, "stamp_ns", 0)
        if stamp_ns > 0 and stamp_ns * 1e-9 > clock:
            clock = stamp_ns * 1e-9
            next_tick = clock if next_tick is None else next_tick
            for _ in range(MAX_TICKS):
                if next_tick > clock:
                    break
                localizer.tick(next_tick)
                next_tick += period
            next_tick = max(next_tick, clock)
        yield localizer.handle(topic, record)


def _check_stream(localizer: Localizer, tally: _Tally, stream: list[tuple[str, object]]) -> None:
    queued = sum(_run(localizer, stream))
    final = localizer.finish()
    if localizer.initialized:
        assert localizer.filter.is_finite()
    if final is not None:
        assert np.all(np.isfinite(final.x)) and np.all(np.isfinite(final.P))
    stats = localizer.topic_stats
    for topic in {t for t, r in stream if not isinstance(r, list)}:
        sent = sum(1 for t, r in stream if t == topic and not isinstance(r, list))
        assert stats[topic].read == sent, topic
    measurements = sum(s.measurements for t, s in stats.items() if t != CONTROL_TOPIC)
    assert measurements == queued
    assert tally.outcomes == queued  # every queued measurement fused, rejected or dropped


@pytest.mark.parametrize("filter_type", ["ekf", "ukf"])
def test_random_message_streams_are_counted_never_raised(
    filter_type: str, beacon_map: Path
) -> None:
    cfg = _config(filter_type, beacon_map)

    @BUDGET
    @given(stream=_streams())
    def check(stream: list[tuple[str, object]]) -> None:
        tally = _Tally()
        localizer = Localizer(cfg, on_estimate=tally.estimate, on_outcome=tally.outcome)
        _check_stream(localizer, tally, stream)

    check()
