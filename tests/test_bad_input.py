"""Bad input never corrupts the state: every bad message is dropped, counted, warned about.

Each case inserts one bad message into a good stream of pose, twist and IMU messages and checks
that (a) it is dropped with the expected reason, (b) a warning names its topic and (c) the final
state equals, exactly, the state from the same stream without it.
"""

from __future__ import annotations

import dataclasses
import logging
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest
import yaml

from roboloc.cli import main
from roboloc.core.state import Gaussian
from roboloc.io import read_tum, write_records
from roboloc.localize.runner import Localizer
from roboloc.sensing.messages import (
    ImuMsg,
    PoseMsg,
    PoseWithCovariance,
    SensorMsg,
    TransformMsg,
    TwistMsg,
    TwistWithCovariance,
)
from tests._records import (
    NS_PER_S,
    Item,
    config,
    drive,
    imu_msg,
    odom_msg,
    pose_msg,
    stamps,
    twist_msg,
    update_vector,
)

MS = 1_000_000
STEPS = 80
BAD_STEP = 60  # the bad message comes right after this step's three messages
HEADING = 0.1
PARAMS: dict[str, object] = {
    "frequency": 50,
    "pose0": "/pose",
    "pose0_config": update_vector("x", "y", "yaw"),
    "twist0": "/twist",
    "twist0_config": update_vector("vx", "vyaw"),
    "imu0": "/imu",
    "imu0_config": update_vector("yaw"),
}
LATE: dict[str, object] = {"pose1": "/late", "pose1_config": update_vector("x", "y")}
"""A second pose sensor that only ever sends the one lagged message."""

STEP_NS = stamps(STEPS)


def _good_pose(k: int) -> PoseMsg:
    rng = np.random.default_rng(k)
    d = 0.02 * k
    position = (d * math.cos(HEADING), d * math.sin(HEADING), 0.0)
    return pose_msg(
        STEP_NS[k],
        np.array(position) + rng.normal(0.0, 0.05, 3) * (1, 1, 0),
        rpy=(0.0, 0.0, HEADING + rng.normal(0.0, 0.01)),
        covariance=0.05,
    )


def _good_twist(k: int) -> TwistMsg:
    rng = np.random.default_rng(1000 + k)
    return twist_msg(
        STEP_NS[k] + 5 * MS,
        (1.0 + rng.normal(0.0, 0.05), 0.0, 0.0),
        (0.0, 0.0, rng.normal(0.0, 0.01)),
        covariance=0.01,
    )


def _good_imu(k: int) -> ImuMsg:
    rng = np.random.default_rng(2000 + k)
    yaw = HEADING + rng.normal(0.0, 0.01)
    q = (0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2))
    return imu_msg(STEP_NS[k] + 10 * MS, q_xyzw=q, orientation_covariance=0.001)


def _good_stream() -> list[Item]:
    stream: list[Item] = []
    for k in range(STEPS):
        stream += [("/pose", _good_pose(k)), ("/twist", _good_twist(k)), ("/imu", _good_imu(k))]
    return stream


GOOD = _good_stream()
T_BAD = STEP_NS[BAD_STEP]
"""Stamp (ns) of the last good pose before the bad message."""


def _with(stream: list[Item], item: Item, *, after_step: int = BAD_STEP) -> list[Item]:
    at = 3 * (after_step + 1)
    return [*stream[:at], item, *stream[at:]]


def _cov6(**entries: float) -> np.ndarray:
    """The good pose covariance (0.05 on the diagonal) with some entries replaced."""
    cov = np.eye(6) * 0.05
    names = {"x": 0, "y": 1, "z": 2, "roll": 3, "pitch": 4, "yaw": 5}
    for key, value in entries.items():
        i, j = (names[n] for n in key.split("_"))
        cov[i, j] = value
    return cov


def _sym(i: int, j: int, value: float, n: int = 6, diagonal: float = 0.05) -> np.ndarray:
    cov = np.eye(n) * diagonal
    cov[i, j] = cov[j, i] = value
    return cov


def _run(stream: list[Item], params: dict[str, object]) -> tuple[Localizer, Gaussian]:
    localizer = Localizer(config(params))
    final = drive(localizer, stream)
    assert final is not None
    return localizer, final


@dataclass(frozen=True)
class Case:
    """One bad message: where it goes, what it is, why it is dropped."""

    id: str
    topic: str
    record: Callable[[], object]
    reason: str
    params: dict[str, object] = field(default_factory=dict)


NAN, INF = math.nan, math.inf
NEAR = (0.5, 0.05, 0.0)  # a position near the good ones at the bad step's time
_LAGGED_NS = T_BAD - NS_PER_S  # 1 s before the latest fused measurement
CASES = [
    Case("nan-value", "/pose", lambda: pose_msg(T_BAD + 2 * MS, (NAN, 0.05, 0.0)),
         "non-finite value"),
    Case("inf-value", "/pose", lambda: pose_msg(T_BAD + 2 * MS, (INF, 0.05, 0.0)),
         "non-finite value"),
    Case("inf-yaw-rate", "/twist", lambda: twist_msg(T_BAD + 7 * MS, (1.0, 0, 0), (0, 0, -INF)),
         "non-finite value"),
    Case("nan-covariance", "/pose",
         lambda: pose_msg(T_BAD + 2 * MS, NEAR, covariance=_sym(0, 1, NAN)),
         "non-finite covariance"),
    Case("nan-variance", "/twist",
         lambda: twist_msg(T_BAD + 7 * MS, (1.0, 0, 0), covariance=_sym(0, 0, NAN)),
         "non-finite covariance"),
    Case("nan-imu-covariance", "/imu",
         lambda: imu_msg(T_BAD + 12 * MS, orientation_covariance=_sym(2, 2, NAN, 3)),
         "non-finite covariance"),
    Case("negative-variance", "/pose",
         lambda: pose_msg(T_BAD + 2 * MS, NEAR, covariance=_cov6(y_y=-0.05)),
         "negative variance"),
    Case("negative-yaw-rate-variance", "/twist",
         lambda: twist_msg(T_BAD + 7 * MS, (1.0, 0, 0), covariance=_sym(5, 5, -0.01)),
         "negative variance"),
    Case("non-symmetric", "/pose",
         lambda: pose_msg(T_BAD + 2 * MS, NEAR, covariance=_cov6(x_y=0.01)),
         "non-symmetric covariance"),
    Case("zero-stamp", "/pose", lambda: pose_msg(0, NEAR), "zero timestamp"),
    Case("repeated-stamp", "/pose", lambda: pose_msg(T_BAD, (50.0, 0.05, 0.0)),
         "repeated timestamp"),
    Case("stamp-backwards", "/pose", lambda: pose_msg(T_BAD - 10 * MS, NEAR),
         "timestamp went back"),
    Case("imu-stamp-backwards", "/imu", lambda: imu_msg(T_BAD - 10 * MS),
         "timestamp went back"),
    Case("zero-quaternion", "/pose", lambda: pose_msg(T_BAD + 2 * MS, NEAR, q_xyzw=(0, 0, 0, 0)),
         "invalid quaternion"),
    Case("nan-quaternion", "/pose", lambda: pose_msg(T_BAD + 2 * MS, NEAR, q_xyzw=(NAN, 0, 0, 1)),
         "invalid quaternion"),
    Case("imu-zero-quaternion", "/imu", lambda: imu_msg(T_BAD + 12 * MS, q_xyzw=(0, 0, 0, 0)),
         "invalid quaternion"),
    Case("imu-nan-quaternion", "/imu",
         lambda: imu_msg(T_BAD + 12 * MS, q_xyzw=(NAN, NAN, NAN, NAN)), "invalid quaternion"),
    Case("unknown-frame", "/pose", lambda: pose_msg(T_BAD + 2 * MS, NEAR, frame_id="gps"),
         "unknown frame"),
    Case("unknown-twist-frame", "/twist",
         lambda: twist_msg(T_BAD + 7 * MS, (1.0, 0, 0), frame_id="wheel"), "unknown frame"),
    Case("unknown-imu-frame", "/imu", lambda: imu_msg(T_BAD + 12 * MS, frame_id="imu_link"),
         "unknown frame"),
    Case("lagged-beyond-history", "/late", lambda: pose_msg(_LAGGED_NS, NEAR),
         "older than the 0.5 s history",
         {**LATE, "smooth_lagged_data": True, "history_length": 0.5}),
    Case("lagged-no-smoothing", "/late", lambda: pose_msg(_LAGGED_NS, NEAR),
         "lagged (smooth_lagged_data off)", {**LATE, "drop_late_measurements": True}),
    Case("wrong-type", "/pose", lambda: twist_msg(T_BAD + 2 * MS), "wrong message type"),
    Case("imu-on-twist-topic", "/twist", lambda: imu_msg(T_BAD + 7 * MS), "wrong message type"),
    Case("not-a-sensor-message", "/pose",
         lambda: [TransformMsg(T_BAD + 2 * MS, "odom", "base_link", np.zeros(3),
                               np.array([0.0, 0.0, 0.0, 1.0]), False)],
         "unsupported type"),
]  # fmt: skip


@pytest.mark.parametrize("case", CASES, ids=[c.id for c in CASES])
def test_bad_message_is_dropped_and_leaves_the_state_untouched(
    case: Case, caplog: pytest.LogCaptureFixture
) -> None:
    params = {**PARAMS, **case.params}
    _, reference = _run(GOOD, params)
    with caplog.at_level(logging.WARNING, logger="roboloc"):
        localizer, final = _run(_with(GOOD, (case.topic, case.record())), params)
    # (a) dropped, for the expected reason, and nothing else dropped anywhere
    assert localizer.diagnostics.stats(case.topic).dropped == {case.reason: 1}
    others = {t: s.dropped for t, s in localizer.diagnostics.topics.items() if t != case.topic}
    assert all(not d for d in others.values()), others
    # (b) one warning, from the roboloc logger, naming the topic
    warnings = [r for r in caplog.records if r.name == "roboloc" and r.levelno == logging.WARNING]
    assert len(warnings) == 1, [r.getMessage() for r in warnings]
    assert warnings[0].getMessage().startswith(f"{case.topic}: ")
    # (c) the state is exactly that of the stream without the bad message
    np.testing.assert_array_equal(final.x, reference.x)
    np.testing.assert_array_equal(final.P, reference.P)
    assert final.stamp == reference.stamp


def test_the_good_stream_is_fused_entirely() -> None:
    localizer, final = _run(GOOD, {**PARAMS, **LATE})
    for topic in ("/pose", "/twist", "/imu"):
        stats = localizer.diagnostics.stats(topic)
        assert (stats.read, stats.fused, stats.rejected, stats.failed) == (STEPS, STEPS, 0, 0)
        assert stats.dropped_total == 0
    # the robot drove 1.58 m along its heading at 1 m/s
    assert final.x[0] == pytest.approx(1.58 * math.cos(HEADING), abs=0.1)
    assert final.x[5] == pytest.approx(HEADING, abs=0.02)


def test_a_bad_part_drops_only_that_part() -> None:
    """A message with a bad twist part still fuses its good pose part (odometry)."""
    params: dict[str, object] = {
        "frequency": 50,
        "odom0": "/odom",
        "odom0_config": update_vector("x", "y", "vx"),
    }
    localizer = Localizer(config(params))
    bad = odom_msg(STEP_NS[0], (1.0, 2.0, 0.0), linear=(NAN, 0.0, 0.0))
    measurements = localizer.pipeline.convert("/odom", bad)
    assert [m.source for m in measurements] == ["odom0_pose"]
    assert localizer.diagnostics.stats("/odom").dropped == {"non-finite value": 1}


# ---------------------------------------------------------------------------------------------
# NaN where nothing is fused must not matter


@dataclass(frozen=True)
class UnfusedCase:
    """A good message at BAD_STEP replaced by the same one with a NaN in an unfused field."""

    id: str
    topic: str
    index: int  # position in the step's three messages: pose, twist, imu
    record: Callable[[], object]


def _pose_with(
    *, z: bool = False, cov: tuple[int, int] | None = None, step: int = BAD_STEP
) -> object:
    good = _good_pose(step)
    position = good.pose.position.copy()
    covariance = good.pose.covariance.copy()
    if z:
        position[2] = NAN
    if cov is not None:
        covariance[cov] = covariance[cov[::-1]] = NAN
    pose = PoseWithCovariance(position, good.pose.q_xyzw.copy(), covariance)
    return PoseMsg(good.stamp_ns, good.frame_id, pose)


def _twist_with(*, linear_z: bool = False, cov: tuple[int, int] | None = None) -> object:
    good = _good_twist(BAD_STEP)
    linear = good.twist.linear.copy()
    covariance = good.twist.covariance.copy()
    if linear_z:
        linear[2] = NAN
    if cov is not None:
        covariance[cov] = covariance[cov[::-1]] = NAN
    twist = TwistWithCovariance(linear, good.twist.angular.copy(), covariance)
    return TwistMsg(good.stamp_ns, good.frame_id, twist)


def _imu_with(
    *,
    orientation_covariance: np.ndarray | None = None,
    angular_velocity: np.ndarray | None = None,
    linear_acceleration: np.ndarray | None = None,
) -> object:
    good = _good_imu(BAD_STEP)
    return dataclasses.replace(
        good,
        orientation_covariance=_or(orientation_covariance, good.orientation_covariance),
        angular_velocity=_or(angular_velocity, good.angular_velocity),
        linear_acceleration=_or(linear_acceleration, good.linear_acceleration),
    )


def _or(value: np.ndarray | None, default: np.ndarray) -> np.ndarray:
    return default if value is None else value


UNFUSED = [
    UnfusedCase("pose-z", "/pose", 0, lambda: _pose_with(z=True)),
    UnfusedCase("pose-z-variance", "/pose", 0, lambda: _pose_with(cov=(2, 2))),
    UnfusedCase("pose-roll-pitch-covariance", "/pose", 0, lambda: _pose_with(cov=(3, 4))),
    UnfusedCase("twist-vz", "/twist", 1, lambda: _twist_with(linear_z=True)),
    UnfusedCase("twist-vy-variance", "/twist", 1, lambda: _twist_with(cov=(1, 1))),
    UnfusedCase("imu-roll-variance", "/imu", 2,
                lambda: _imu_with(orientation_covariance=_sym(0, 0, NAN, 3, 0.001))),
    UnfusedCase("imu-angular-velocity", "/imu", 2,
                lambda: _imu_with(angular_velocity=np.array([NAN, NAN, NAN]))),
    UnfusedCase("imu-acceleration", "/imu", 2,
                lambda: _imu_with(linear_acceleration=np.array([NAN, 0.0, INF]))),
]  # fmt: skip


@pytest.mark.parametrize("case", UNFUSED, ids=[c.id for c in UNFUSED])
def test_nan_in_an_unfused_field_is_ignored(case: UnfusedCase) -> None:
    _, reference = _run(GOOD, PARAMS)
    stream = list(GOOD)
    at = 3 * BAD_STEP + case.index
    assert stream[at][0] == case.topic
    stream[at] = (case.topic, case.record())
    localizer, final = _run(stream, PARAMS)
    stats = localizer.diagnostics.stats(case.topic)
    assert stats.dropped_total == 0
    assert (stats.fused, stats.failed) == (STEPS, 0)
    np.testing.assert_array_equal(final.x, reference.x)
    np.testing.assert_array_equal(final.P, reference.P)


@pytest.mark.parametrize(
    "q_xyzw", [(0.0, 0.0, 0.0, 0.0), (NAN, 0.0, 0.0, 1.0)], ids=["zero", "nan"]
)
def test_unusable_quaternion_is_tolerated_when_orientation_is_unfused(
    q_xyzw: tuple[float, float, float, float],
) -> None:
    localizer = Localizer(config({"pose0": "/pose", "pose0_config": update_vector("x", "y")}))
    measurement = localizer.pipeline.convert("/pose", pose_msg(STEP_NS[0], NEAR, q_xyzw=q_xyzw))
    assert len(measurement) == 1
    np.testing.assert_array_equal(measurement[0].z, NEAR[:2])
    assert localizer.diagnostics.stats("/pose").dropped_total == 0


# ---------------------------------------------------------------------------------------------
# End to end through the command line


def _stamp(record: object) -> int:
    assert isinstance(record, SensorMsg)
    return record.stamp_ns


def test_cli_run_with_bad_messages(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    good = GOOD[: 3 * 40]
    bad: list[Item] = [
        ("/pose", pose_msg(STEP_NS[10] + 2 * MS, (NAN, 0.0, 0.0))),
        ("/twist", twist_msg(STEP_NS[20] + 7 * MS, (1.0, 0, 0), covariance=_sym(5, 5, -0.01))),
        ("/pose", pose_msg(STEP_NS[25] + 2 * MS, NEAR, frame_id="gps")),
        ("/imu", imu_msg(STEP_NS[30] + 12 * MS, q_xyzw=(0, 0, 0, 0))),
        ("/imu", imu_msg(STEP_NS[35] + 10 * MS)),  # repeats the stamp of step 35's IMU
    ]
    items = list(good)
    for topic, record in bad:
        stamp = _stamp(record)
        at = next(i for i, (_, r) in enumerate(items) if _stamp(r) > stamp)
        items.insert(at, (topic, record))
    log = tmp_path / "bad.bag"
    write_records(log, [(topic, _stamp(r), r) for topic, r in items])
    cfg = tmp_path / "ekf.yaml"
    cfg.write_text(yaml.safe_dump(PARAMS))
    out = tmp_path / "out.tum"
    code = main(["run", str(cfg), "--bag", str(log), "--output", str(out)])
    assert code == 0
    summary = capsys.readouterr().out
    rows = {line.split()[0]: line for line in summary.splitlines() if line.startswith("/")}
    assert "non-finite value: 1" in rows["/pose"] and "unknown frame: 1" in rows["/pose"]
    assert "negative variance: 1" in rows["/twist"]
    assert "invalid quaternion: 1" in rows["/imu"] and "repeated timestamp: 1" in rows["/imu"]
    # read, fused, rejected, dropped
    assert rows["/pose"].split()[1:5] == ["42", "40", "0", "2"]
    assert rows["/twist"].split()[1:5] == ["41", "40", "0", "1"]
    assert rows["/imu"].split()[1:5] == ["42", "40", "0", "2"]
    times, poses = read_tum(out)
    assert len(times) > 0 and np.all(np.isfinite(times)) and np.all(np.isfinite(poses))
    assert np.all(np.diff(times) > 0)


def test_cli_run_with_nan_in_an_unfused_field(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    items = list(GOOD[: 3 * 40])
    items[3 * 20] = ("/pose", _pose_with(z=True, step=20))
    log = tmp_path / "unfused-nan.mcap"
    write_records(log, [(topic, _stamp(r), r) for topic, r in items])
    cfg = tmp_path / "ekf.yaml"
    cfg.write_text(yaml.safe_dump(PARAMS))
    out = tmp_path / "out.tum"
    code = main(["run", str(cfg), "--bag", str(log), "--output", str(out), "--quiet"])
    assert code == 0, capsys.readouterr().err
    _, poses = read_tum(out)
    assert np.all(np.isfinite(poses))
