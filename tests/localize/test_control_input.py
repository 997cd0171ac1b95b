"""The control input end to end: cmd_vel in logs, the runner, bad commands, the benefit.

A simulated robot follows scripted velocity steps at its acceleration limits while a
controller's commands go out on ``/cmd_vel`` at 20 Hz; its wheel odometry (the only sensor) is
sparse, 1 Hz.  Between two odometry messages the filter without the control term keeps the last
velocity; with it, the velocity moves towards the command, so its error is smaller.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Mapping
from pathlib import Path

import numpy as np
import pytest
import yaml

from roboloc.cli import main
from roboloc.errors import DataError
from roboloc.io import open_log, write_records
from roboloc.localize.live import LiveLocalizer
from roboloc.localize.runner import Localizer, RunResult, run_log
from roboloc.sensing.messages import (
    OdometryMsg,
    PoseWithCovariance,
    TwistWithCovariance,
    VelocityCommandMsg,
)
from roboloc.sim import (
    Scenario,
    SimulatedRun,
    VelocityCommands,
    WheelOdometry,
    simulate,
    straight,
    turn_in_place,
    write_log,
)
from roboloc.sim.trajectory import arc, stop
from tests._records import NS_PER_S, T0_NS, config, drive, twist_msg, update_vector

ODOM_VX_WZ: dict[str, object] = {
    "frequency": 20.0,
    "two_d_mode": True,
    "odom0": "/wheel/odom",
    "odom0_config": update_vector("vx", "vyaw"),
}
CONTROL: dict[str, object] = {
    "use_control": True,
    "control_config": [True, False, False, False, False, True],
    # the simulated robot's limits (1 m/s^2, 2 rad/s^2), reached quickly (gain 10 /s)
    "acceleration_limits": [1.0, 0.0, 0.0, 0.0, 0.0, 2.0],
    "acceleration_gains": [10.0, 0.0, 0.0, 0.0, 0.0, 10.0],
    "control_timeout": 0.5,
}
#: the peer's template values (params/ekf_template.yaml), which do not match the robot
TEMPLATE_CONTROL: dict[str, object] = {
    "use_control": True,
    "control_config": [True, False, False, False, False, True],
    "acceleration_limits": [1.3, 0.0, 0.0, 0.0, 0.0, 3.4],
    "deceleration_limits": [1.3, 0.0, 0.0, 0.0, 0.0, 4.5],
    "acceleration_gains": [0.8, 0.0, 0.0, 0.0, 0.0, 0.9],
    "deceleration_gains": [1.0, 0.0, 0.0, 0.0, 0.0, 1.0],
    "control_timeout": 0.2,
}
STEPS = Scenario(
    name="velocity_steps",
    description="velocity steps at the acceleration limits, commands on /cmd_vel",
    motion=(
        stop(1.0),
        straight(4.0, 1.5),
        arc(3.0, 0.8, 0.6),
        stop(2.0),
        turn_in_place(math.pi, 1.2),
        straight(3.0, -0.7),
        stop(2.0),
    ),
    odometry=WheelOdometry(rate_hz=1.0, sigma_vx_mps=0.02, sigma_wz_radps=0.01),
    imu=None,
    fix=None,
    commands=VelocityCommands(),
)


def _velocity_rmse(result: RunResult, run: SimulatedRun, truth_v: np.ndarray, index: int, *,
                   until_s: float) -> float:  # fmt: skip
    """RMSE of state variable ``index`` against the truth at the estimates up to ``until_s``."""
    stamps = np.array([e.stamp for e in result.estimates]) - run.start_ns * 1e-9
    estimated = np.array([e.x[index] for e in result.estimates])
    keep = stamps <= until_s
    true = np.interp(stamps[keep], run.truth.t, truth_v)
    return float(np.sqrt(np.mean((estimated[keep] - true) ** 2)))


@pytest.fixture(scope="module")
def steps_log(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, SimulatedRun]:
    run = simulate(STEPS, np.random.default_rng(7))
    path = tmp_path_factory.mktemp("control") / "steps.bag"
    write_log(path, run)
    return path, run


@pytest.mark.parametrize(
    ("filter_type", "control", "factor"),
    [("ekf", CONTROL, 0.1), ("ukf", CONTROL, 0.1), ("ekf", TEMPLATE_CONTROL, 0.7)],
    ids=["ekf-matched", "ukf-matched", "ekf-template"],
)
def test_control_tracks_velocity_steps_with_sparse_odometry(
    filter_type: str,
    control: dict[str, object],
    factor: float,
    steps_log: tuple[Path, SimulatedRun],
) -> None:
    path, run = steps_log
    truth = run.truth
    base = {**ODOM_VX_WZ, "filter_type": filter_type}
    without = run_log(config(base), path)
    with_control = run_log(config({**base, **control}), path)
    assert with_control.topics["/cmd_vel"].fused == with_control.topics["/cmd_vel"].read > 300
    assert "/cmd_vel" not in without.topics
    # compare over the span both cover (without commands the clock stops at the last odometry)
    until = min(r.estimates[-1].stamp for r in (without, with_control)) - run.start_ns * 1e-9
    assert until > truth.duration_s - 1.5
    vx_off = _velocity_rmse(without, run, truth.vx, 6, until_s=until)
    vx_on = _velocity_rmse(with_control, run, truth.vx, 6, until_s=until)
    wz_off = _velocity_rmse(without, run, truth.wz, 11, until_s=until)
    wz_on = _velocity_rmse(with_control, run, truth.wz, 11, until_s=until)
    print(  # the figures of the report (pytest -s)
        f"\n{filter_type}: vx RMSE {vx_off:.3f} -> {vx_on:.3f} m/s, "
        f"vyaw RMSE {wz_off:.3f} -> {wz_on:.3f} rad/s"
    )
    assert vx_on < factor * vx_off
    assert wz_on < factor * wz_off


def test_commands_round_trip_through_logs(tmp_path: Path) -> None:
    plain = VelocityCommandMsg(0, "", np.array([1.0, 0.0, 0.0]), np.array([0, 0, 0.5]), False)
    stamped = VelocityCommandMsg(
        T0_NS + 5, "base_link", np.array([0.2, 0.1, 0.0]), np.array([0, 0, -0.5]), True
    )
    for name in ("c.bag", "c.mcap"):
        path = tmp_path / name
        write_records(path, [("/cmd_vel", T0_NS, plain), ("/cmd_vel_stamped", T0_NS + 9, stamped)])
        with open_log(path) as log:
            assert log.topics["/cmd_vel"].msgtype == "geometry_msgs/msg/Twist"
            assert log.topics["/cmd_vel_stamped"].msgtype == "geometry_msgs/msg/TwistStamped"
            records = {topic: (t, r) for topic, t, r in log.messages(list(log.topics))}
        t, back = records["/cmd_vel"]
        assert t == T0_NS and isinstance(back, VelocityCommandMsg)
        assert (back.stamp_ns, back.frame_id, back.stamped) == (0, "", False)
        np.testing.assert_array_equal(back.linear, plain.linear)
        np.testing.assert_array_equal(back.angular, plain.angular)
        _, back_stamped = records["/cmd_vel_stamped"]
        assert isinstance(back_stamped, VelocityCommandMsg)
        assert (back_stamped.stamp_ns, back_stamped.frame_id) == (T0_NS + 5, "base_link")
        assert back_stamped.stamped
        np.testing.assert_array_equal(back_stamped.angular, stamped.angular)


def test_a_twist_is_timed_by_its_log_time_and_moves_the_clock(tmp_path: Path) -> None:
    """A Twist has no header: its log (receive) time is its time, and it moves the clock."""
    odom = WheelOdometry(rate_hz=1.0)
    log = [
        ("/wheel/odom", T0_NS, _odom(T0_NS, odom)),
        ("/cmd_vel", T0_NS + NS_PER_S // 2, _twist_command(1.0)),
    ]
    path = tmp_path / "one.bag"
    write_records(path, log)
    params = {**ODOM_VX_WZ, **CONTROL, "frequency": 10.0}
    result = run_log(config(params), path)
    # ticks every 0.1 s from 1000.0 to about 1000.5: the command's log time moved the clock
    # (without it, the one odometry message gives one tick and one estimate)
    stamps = [e.stamp - T0_NS / NS_PER_S for e in result.estimates]
    assert len(stamps) >= 3 and 0.35 < stamps[-1] <= 0.5 + 1e-9
    # before the command the control braked nothing (at rest); at 1000.5 it was not yet used
    assert all(e.x[6] == 0.0 for e in result.estimates)
    assert result.topics["/cmd_vel"].fused == 1


def _odom(stamp: int, model: WheelOdometry) -> OdometryMsg:
    return OdometryMsg(
        stamp,
        "odom",
        "base_link",
        PoseWithCovariance(np.zeros(3), np.array([0.0, 0.0, 0.0, 1.0]), np.eye(6) * 0.01),
        TwistWithCovariance(np.zeros(3), np.zeros(3), model.twist_covariance()),
    )


def _twist_command(vx: float, *, stamp_ns: int = 0, stamped: bool = False,
                   frame_id: str = "", wz: float = 0.0) -> VelocityCommandMsg:  # fmt: skip
    return VelocityCommandMsg(
        stamp_ns, frame_id, np.array([vx, 0.0, 0.0]), np.array([0.0, 0.0, wz]), stamped
    )


def test_use_control_needs_a_cmd_vel_topic(tmp_path: Path) -> None:
    path = tmp_path / "no_cmd.bag"
    write_records(path, [("/wheel/odom", T0_NS, _odom(T0_NS, WheelOdometry()))])
    with pytest.raises(DataError, match=r"use_control is true in test but .* has no /cmd_vel"):
        run_log(config({**ODOM_VX_WZ, **CONTROL}), path)


def test_a_log_with_cmd_vel_without_the_slash(tmp_path: Path) -> None:
    path = tmp_path / "relative.mcap"
    write_records(
        path,
        [
            ("/wheel/odom", T0_NS, _odom(T0_NS, WheelOdometry())),
            ("cmd_vel", T0_NS + 10, _twist_command(0.5)),
        ],
    )
    result = run_log(config({**ODOM_VX_WZ, **CONTROL}), path)
    assert result.topics["cmd_vel"].fused == 1


# -- bad commands: dropped, counted, the state untouched ----------------------------------------
MS = 1_000_000


def _stream(extra: tuple[int, VelocityCommandMsg] | None = None) -> list[tuple[str, object]]:
    """Twist measurements at 10 Hz and commands at 10 Hz for 3 s; ``extra`` goes in at its
    index (the stream position)."""
    items: list[tuple[str, object]] = []
    for k in range(30):
        t = T0_NS + k * 100 * MS
        items.append(("/cmd_vel", _twist_command(1.0, stamp_ns=t + 10 * MS)))
        items.append(("/twist", twist_msg(t + 50 * MS, (min(1.0, 0.1 * k), 0, 0), covariance=0.1)))
    if extra is not None:
        at, record = extra
        items.insert(at, ("/cmd_vel", record))
    return items


TWIST_PARAMS: Mapping[str, object] = {
    "frequency": 20.0,
    "twist0": "/twist",
    "twist0_config": update_vector("vx"),
    **CONTROL,
}
BAD_AT = 31  # after the command and twist of step 15
T_BAD = T0_NS + 1520 * MS
BAD_COMMANDS = [
    ("nan", _twist_command(math.nan, stamp_ns=T_BAD), "non-finite value"),
    ("inf-yaw-rate", _twist_command(1.0, stamp_ns=T_BAD, wz=math.inf), "non-finite value"),
    ("stamped-but-expects-twist",
     _twist_command(3.0, stamp_ns=T_BAD, stamped=True, frame_id="base_link"),
     "wrong message type"),
    ("no-time", _twist_command(3.0), "zero timestamp"),
]  # fmt: skip


@pytest.mark.parametrize(
    ("name", "record", "reason"), BAD_COMMANDS, ids=[c[0] for c in BAD_COMMANDS]
)
def test_a_bad_command_is_dropped_and_leaves_the_state_untouched(
    name: str, record: VelocityCommandMsg, reason: str, caplog: pytest.LogCaptureFixture
) -> None:
    reference = Localizer(config(TWIST_PARAMS))
    good = drive(reference, _stream())
    localizer = Localizer(config(TWIST_PARAMS))
    with caplog.at_level(logging.WARNING, logger="roboloc"):
        final = drive(localizer, _stream((BAD_AT, record)))
    assert good is not None and final is not None
    stats = localizer.diagnostics.stats("/cmd_vel")
    assert stats.dropped == {reason: 1}
    assert stats.read == 31 and stats.fused == 30
    warnings = [r.getMessage() for r in caplog.records if r.name == "roboloc"]
    assert len(warnings) == 1 and warnings[0].startswith("/cmd_vel: dropped: ")
    np.testing.assert_array_equal(final.x, good.x)
    np.testing.assert_array_equal(final.P, good.P)


def test_stamped_commands_must_be_in_the_body_frame() -> None:
    params = {**TWIST_PARAMS, "stamped_control": True}
    localizer = Localizer(config(params))
    localizer.handle("/cmd_vel", _twist_command(1.0, stamp_ns=T0_NS, stamped=True, frame_id="odom"))
    localizer.handle("/cmd_vel", _twist_command(1.0, stamp_ns=T0_NS))  # a Twist: wrong type
    assert localizer.diagnostics.stats("/cmd_vel").dropped == {
        "not in the body frame": 1,
        "wrong message type": 1,
    }
    localizer.handle(
        "/cmd_vel", _twist_command(1.0, stamp_ns=T0_NS, stamped=True, frame_id="/base_link")
    )
    control = localizer.filter.control
    assert control is not None and control.command is not None
    assert control.command.stamp == T0_NS * 1e-9 and control.command.velocities[0] == 1.0


def test_the_control_changes_the_estimate_of_the_stream() -> None:
    """The good stream with and without the control term: the commands pull vx up earlier."""
    plain_params = {k: v for k, v in TWIST_PARAMS.items() if k not in CONTROL}
    plain = drive(Localizer(config(plain_params)), _stream())
    controlled = drive(Localizer(config(TWIST_PARAMS)), _stream())
    assert plain is not None and controlled is not None
    assert controlled.x[6] != plain.x[6]


def test_the_live_localizer_takes_commands_while_disabled() -> None:
    """The peer's control callback is not gated by ``enable``/``toggle``; neither is roboloc's."""
    live = LiveLocalizer(config({**TWIST_PARAMS, "disabled_at_startup": True}))
    live.handle("/cmd_vel", _twist_command(0.7, stamp_ns=T0_NS))
    live.handle("/twist", twist_msg(T0_NS + 10 * MS, (0.5, 0, 0)))
    control = live.filter.control
    assert control is not None and control.command is not None
    assert control.command.velocities[0] == 0.7
    assert live.diagnostics.stats("/twist").dropped == {"filter disabled": 1}


def test_cli_run_with_use_control(
    steps_log: tuple[Path, SimulatedRun], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path, run = steps_log
    cfg = tmp_path / "ekf.yaml"
    cfg.write_text(yaml.safe_dump({**ODOM_VX_WZ, **CONTROL}))
    assert main(["run", str(cfg), "--bag", str(path)]) == 0
    rows = {line.split()[0]: line.split() for line in capsys.readouterr().out.splitlines()
            if line.startswith("/")}  # fmt: skip
    commands = sum(1 for topic, _, _ in run.items if topic == "/cmd_vel")
    # read, fused, rejected, dropped
    assert rows["/cmd_vel"][1:5] == [str(commands), str(commands), "0", "0"]
