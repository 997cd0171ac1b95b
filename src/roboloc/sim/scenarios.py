"""The shipped scenarios and the simulation of one into a ROS log.

A :class:`Scenario` is a truth generator (scripted segments or a random walk) plus the sensors
on the robot.  :func:`simulate` draws everything from one ``np.random.Generator``;
:func:`write_log` writes the result through :func:`roboloc.io.write_records`, the writer of the
runner, so that ``roboloc run`` reads simulated and recorded logs alike.  Each scenario has a
matching roboloc configuration ``examples/sim/<name>.yaml``.
"""

from __future__ import annotations

import dataclasses
import math
import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType

import numpy as np

from roboloc.errors import ConfigError
from roboloc.io import write_records
from roboloc.sim.gps import GpsFix
from roboloc.sim.sensors import (
    GroundTruth,
    Imu,
    ImuBiasTruth,
    Item,
    PositionFix,
    SlipWindow,
    VelocityCommands,
    WheelOdometry,
    stamp_ns,
)
from roboloc.sim.trajectory import (
    Base,
    Kidnap,
    KidnapEvent,
    Segment,
    Truth,
    arc,
    random_walk_truth,
    scripted_truth,
    stop,
    strafe,
    straight,
    turn_in_place,
)

__all__ = [
    "BIASED_IMU",
    "DEFAULT_START_NS",
    "SCENARIOS",
    "SPIN_UP_ANGULAR_ACCEL",
    "RandomWalk",
    "Scenario",
    "SimulatedRun",
    "get_scenario",
    "simulate",
    "spin_up_scenario",
    "write_log",
]

#: Log time of the first message (ROS time 1000 s; a log cannot start at 0).
DEFAULT_START_NS = 1_000_000_000_000


@dataclass(frozen=True, kw_only=True)
class RandomWalk:
    """Truth from :func:`~roboloc.sim.trajectory.random_walk_truth`."""

    duration_s: float
    vx0_mps: float
    q_vx: float
    q_wz: float


@dataclass(frozen=True, kw_only=True)
class Scenario:
    """A robot, its motion and its sensors.  ``imu`` and ``fix`` may be absent.

    ``commands`` (default none) adds the commanded velocities on ``/cmd_vel`` (for
    ``use_control``); it draws nothing from the generator, so the other messages stay the same.

    ``noise_matches_filter`` marks the scenario whose shipped configuration uses the
    simulator's true noise values, so its NEES must be consistent.
    """

    name: str
    description: str
    motion: tuple[Segment, ...] | RandomWalk
    base: Base = "diff_drive"
    truth_dt_s: float = 0.01
    odometry: WheelOdometry = field(default_factory=WheelOdometry)
    imu: Imu | None = field(default_factory=Imu)
    fix: PositionFix | None = field(default_factory=PositionFix)
    ground_truth: GroundTruth = field(default_factory=GroundTruth)
    commands: VelocityCommands | None = None
    #: whether the shipped config's noise parameters are the simulator's true values
    noise_matches_filter: bool = False
    #: how fast a scripted motion's yaw rate may change (rad/s^2)
    max_angular_accel_radps2: float = 2.0

    def truth(self, rng: np.random.Generator) -> Truth:
        if isinstance(self.motion, RandomWalk):
            walk = self.motion
            return random_walk_truth(
                rng,
                duration_s=walk.duration_s,
                dt_s=self.truth_dt_s,
                vx0_mps=walk.vx0_mps,
                q_vx=walk.q_vx,
                q_wz=walk.q_wz,
            )
        return scripted_truth(
            self.motion,
            dt_s=self.truth_dt_s,
            base=self.base,
            max_angular_accel_radps2=self.max_angular_accel_radps2,
        )


@dataclass(frozen=True, eq=False)
class SimulatedRun:
    """A simulated log: its messages sorted by receive time, the truth, and the start time."""

    scenario: Scenario
    truth: Truth
    items: tuple[Item, ...]
    start_ns: int
    #: the biases the IMU drew (None without an IMU)
    imu_bias: ImuBiasTruth | None = None

    @property
    def kidnaps(self) -> tuple[KidnapEvent, ...]:
        return self.truth.kidnaps

    def stamp_s(self, t_s: float) -> float:
        """Absolute time (seconds, as in the log) of ``t_s`` seconds after the start."""
        return stamp_ns(self.start_ns, t_s) * 1e-9


def simulate(
    scenario: Scenario, rng: np.random.Generator, *, start_ns: int = DEFAULT_START_NS
) -> SimulatedRun:
    """Simulate the truth and every sensor of ``scenario``, drawing from ``rng`` only.

    The same scenario, generator seed and start time give the same messages, bit for bit.
    """
    if start_ns <= 0:
        raise ConfigError(f"The start time must be > 0 ns (a ROS log). Got {start_ns}.")
    truth = scenario.truth(rng)
    items: list[Item] = []
    mounts = [] if scenario.imu is None else [scenario.imu.static_transform(start_ns)]
    if isinstance(scenario.fix, GpsFix):
        mounts.append(scenario.fix.static_transform(start_ns))
    if mounts:
        items.append(("/tf_static", start_ns, mounts))
    items.extend(scenario.ground_truth.simulate(truth, rng, start_ns))
    items.extend(scenario.odometry.simulate(truth, rng, start_ns))
    imu_bias = None
    if scenario.imu is not None:
        imu_items, imu_bias = scenario.imu.simulate_with_biases(truth, rng, start_ns)
        items.extend(imu_items)
    if scenario.fix is not None:
        items.extend(scenario.fix.simulate(truth, rng, start_ns))
    if scenario.commands is not None:
        items.extend(scenario.commands.simulate(truth, rng, start_ns))
    # stable sort: receive order, ties in the order above (/tf_static first)
    items.sort(key=lambda item: item[1])
    return SimulatedRun(scenario, truth, tuple(items), start_ns, imu_bias)


def write_log(path: str | os.PathLike[str], run: SimulatedRun) -> None:
    """Write a simulated run as a ROS log (``.bag``, ``.mcap``, ``.db3`` or a bag directory).

    Raises:
        DataError: as :func:`roboloc.io.write_records` does (bad path or extension).
    """
    write_records(path, list(run.items))


# -- the shipped scenarios ------------------------------------------------------------------------
_ODOMETRY = WheelOdometry(scale_vx=1.02, scale_wz=0.97)
_FIX = PositionFix(sigma_xy_m=0.5, multipath_rate_hz=1.0 / 60.0, multipath_offset_m=8.0)


#: The IMU of imu_bias and parked: a turn-on gyro bias of 0.3 deg/s and an accelerometer bias of
#: 0.05 m/s^2 on every axis, with the default random walks (1e-4 rad/s and 1e-3 m/s^2 per sqrt(s)).
BIASED_IMU = Imu(
    gyro_bias_radps=(math.radians(0.3), math.radians(-0.3), math.radians(0.3)),
    accel_bias_mps2=(0.05, -0.05, 0.05),
)


def _biased_imu_scenarios() -> tuple[Scenario, ...]:
    """imu_bias and parked, each also as ``<name>_peer``: the same sensors and motion (so the
    same messages for a seed), fused by the peer's 15 variables instead of the bias blocks;
    and imu_bias as ``imu_bias_imu``, fused by the IMU-driven model with the bias states."""
    imu_bias = Scenario(
        name="imu_bias",
        description=(
            "An IMU with a turn-on gyro bias of 0.3 deg/s and an accelerometer bias of 0.05 "
            "m/s^2 per axis (random walks on top); position fixes drop out for 60 s. Fused "
            "with the IMU's gyro and accelerometer bias blocks."
        ),
        motion=(
            straight(10.0, 1.0),
            arc(20.0, 1.0, 0.15),
            straight(25.0, 1.0),
            arc(15.0, 1.0, -0.2),
            straight(30.0, 1.0),
            arc(20.0, 1.0, 0.1),
            straight(20.0, 1.0),
            stop(2.0),
        ),
        odometry=_ODOMETRY,
        imu=BIASED_IMU,
        fix=PositionFix(sigma_xy_m=0.5, outages=((45.0, 105.0),)),
    )
    parked = Scenario(
        name="parked",
        description=(
            "Drives with stops of 20-60 s between them, the biased IMU of imu_bias, wheels that "
            "read exactly 0 when still. Fused with the bias blocks and zero-velocity updates, "
            "which learn the gyro bias parked."
        ),
        motion=(
            straight(10.0, 1.0),
            stop(30.0),
            arc(15.0, 1.0, 0.2),
            stop(45.0),
            straight(15.0, 1.0),
            stop(20.0),
            arc(15.0, 1.0, -0.25),
            stop(60.0),
            straight(10.0, 1.0),
            stop(2.0),
        ),
        odometry=WheelOdometry(scale_vx=1.02, scale_wz=0.97, exact_when_still=True),
        imu=BIASED_IMU,
        fix=PositionFix(sigma_xy_m=0.5),
    )
    peer = "Fused by the peer's 15 variables (no bias states, no zero-velocity updates)."

    def as_peer(base: Scenario) -> Scenario:
        text = base.description[: base.description.rindex(" Fused")]
        return dataclasses.replace(base, name=f"{base.name}_peer", description=f"{text} {peer}")

    imu_driven = dataclasses.replace(
        imu_bias,
        name="imu_bias_imu",
        description=(
            f"{imu_bias.description[: imu_bias.description.rindex(' Fused')]} Fused by the "
            "IMU-driven model (process_model: imu) with the IMU's bias states."
        ),
    )
    return (imu_bias, as_peer(imu_bias), imu_driven, parked, as_peer(parked))


def _square(sides: int, side_s: float, speed: float) -> tuple[Segment, ...]:
    one = (straight(side_s, speed), stop(1.5), turn_in_place(math.pi / 2.0, 0.8), stop(0.5))
    return tuple(segment for _ in range(sides) for segment in one)


def _figure_eight(laps: int) -> tuple[Segment, ...]:
    rate = 0.2
    circle_s = 2.0 * math.pi / rate
    lap = (strafe(circle_s, 1.0, 0.3, rate), strafe(circle_s, 1.0, 0.3, -rate))
    return (straight(3.0, 1.0), *(segment for _ in range(laps) for segment in lap), stop(2.0))


#: Truth process of the consistency scenario; examples/sim/consistency.yaml uses these values.
CONSISTENCY_Q_VX = 0.004
CONSISTENCY_Q_WZ = 0.0004
#: Horizontal noise of the GPS of gps_navsat: its map-frame ATE must not exceed it.
GPS_NAVSAT_SIGMA_M = 1.0

#: How fast the spin_up scenario's yaw rate ramps (rad/s^2).
SPIN_UP_ANGULAR_ACCEL = 0.25


def spin_up_scenario(angular_accel_radps2: float = SPIN_UP_ANGULAR_ACCEL) -> Scenario:
    """Driving slowly while the yaw rate ramps up to 1.5 rad/s, over to -1.5, to 1 and to 0 at
    ``angular_accel_radps2``; the yaw rate is measured by the wheel odometry at 10 Hz only."""
    return Scenario(
        name="spin_up",
        description=(
            "The yaw rate ramps (a spin-up to 1.5 rad/s, over to -1.5, to 1 and down, at "
            f"{angular_accel_radps2:g} rad/s^2) while the robot drives at 0.5 m/s; 10 Hz wheel "
            "odometry (5 % speed scale error), no IMU: the state with angular acceleration "
            "follows the ramps."
        ),
        motion=(
            stop(1.0),
            arc(14.0, 0.5, 1.5),
            arc(14.0, 0.5, -1.5),
            arc(14.0, 0.5, 1.0),
            stop(8.0),
        ),
        max_angular_accel_radps2=angular_accel_radps2,
        odometry=WheelOdometry(rate_hz=10.0, sigma_wz_radps=0.05, scale_vx=1.05),
        imu=None,
        fix=PositionFix(sigma_xy_m=0.5),
    )


_SCENARIO_LIST = (
    Scenario(
        name="straight_sharp_turns",
        description="Straight driving with sharp 90-degree turns in place (a square, 5 sides).",
        motion=_square(5, 12.0, 1.0),
        odometry=_ODOMETRY,
        fix=_FIX,
    ),
    Scenario(
        name="gradual_turns",
        description="Gradual left and right turns while driving forward.",
        motion=(
            straight(3.0, 1.0),
            arc(20.0, 1.0, 0.15),
            arc(20.0, 1.0, -0.25),
            arc(25.0, 1.2, 0.1),
            arc(20.0, 1.0, -0.15),
            straight(5.0, 1.0),
            stop(2.0),
        ),
        odometry=_ODOMETRY,
        fix=_FIX,
    ),
    Scenario(
        name="kidnap",
        description=(
            "Driving, then carried 10.8 m away and turned by 115 degrees while the wheel "
            "odometry keeps reporting motion; the position fixes pull the estimate back."
        ),
        motion=(
            straight(10.0, 1.0),
            arc(15.0, 1.0, 0.2),
            straight(10.0, 1.0),
            Kidnap(dx_m=6.0, dy_m=-9.0, dyaw_rad=2.0),
            straight(10.0, 1.0),
            arc(15.0, 1.0, -0.2),
            straight(10.0, 1.0),
            stop(2.0),
        ),
        odometry=_ODOMETRY,
        fix=PositionFix(sigma_xy_m=0.5),
    ),
    Scenario(
        name="figure_eight",
        description="An omnidirectional base drives two figure eights with a sideways velocity.",
        motion=_figure_eight(2),
        base="omni",
        odometry=WheelOdometry(scale_vx=1.02, scale_vy=0.96, scale_wz=0.97, sigma_vy_mps=0.02),
        fix=_FIX,
    ),
    Scenario(
        name="gps_outage",
        description="The position fixes drop out for 40 s; odometry and IMU carry the estimate.",
        motion=(
            straight(10.0, 1.0),
            arc(15.0, 1.0, 0.15),
            straight(20.0, 1.0),
            arc(15.0, 1.0, -0.2),
            straight(25.0, 1.0),
            arc(10.0, 1.0, 0.1),
            stop(2.0),
        ),
        odometry=_ODOMETRY,
        fix=PositionFix(sigma_xy_m=0.5, outages=((30.0, 70.0),)),
    ),
    Scenario(
        name="wheel_slip",
        description="Three slippery patches where the wheels report twice the ground speed.",
        motion=(
            straight(15.0, 1.0),
            arc(15.0, 1.0, 0.2),
            straight(20.0, 1.0),
            arc(15.0, 1.0, -0.2),
            straight(15.0, 1.0),
            stop(2.0),
        ),
        odometry=WheelOdometry(
            scale_vx=1.02,
            scale_wz=0.97,
            slip=(
                SlipWindow(start_s=10.0, end_s=14.0, ratio=0.5),
                SlipWindow(start_s=35.0, end_s=40.0, ratio=0.5),
                SlipWindow(start_s=60.0, end_s=64.0, ratio=0.6),
            ),
        ),
        fix=_FIX,
    ),
    Scenario(
        name="consistency",
        description=(
            "A random-acceleration walk with white-noise sensors whose covariances, and the "
            "filter's process noise, are the simulator's true values: the NEES check."
        ),
        motion=RandomWalk(
            duration_s=300.0, vx0_mps=1.0, q_vx=CONSISTENCY_Q_VX, q_wz=CONSISTENCY_Q_WZ
        ),
        odometry=WheelOdometry(sigma_vx_mps=0.1, sigma_vy_mps=0.02, sigma_wz_radps=0.05),
        imu=None,
        fix=PositionFix(rate_hz=5.0, sigma_xy_m=0.5),
        noise_matches_filter=True,
    ),
    Scenario(
        name="gps_navsat",
        description=(
            "A GPS receiver (NavSatFix, 1 m noise) fused by the dual-filter setup: an odom-frame "
            "filter, a map-frame filter and the navsat transform; a 15 s outage with NO_FIX "
            "messages and two 30 m multipath jumps."
        ),
        motion=(
            straight(10.0, 1.0),
            arc(20.0, 1.0, 0.15),
            straight(15.0, 1.2),
            arc(20.0, 1.0, -0.2),
            straight(20.0, 1.0),
            arc(15.0, 1.0, 0.25),
            straight(10.0, 1.0),
            stop(2.0),
        ),
        odometry=_ODOMETRY,
        fix=GpsFix(
            sigma_xy_m=GPS_NAVSAT_SIGMA_M,
            sigma_z_m=2.0,
            antenna_xyz_m=(-0.2, 0.0, 0.6),
            outages=((60.0, 75.0),),
            multipath=((35.0, 37.0), (90.0, 92.0)),
            multipath_offset_m=30.0,
        ),
    ),
    spin_up_scenario(),
    *_biased_imu_scenarios(),
)


#: Every shipped scenario by name.
SCENARIOS: Mapping[str, Scenario] = MappingProxyType({s.name: s for s in _SCENARIO_LIST})


def get_scenario(name: str) -> Scenario:
    """The shipped scenario ``name``.

    Raises:
        ConfigError: naming the known scenarios when ``name`` is not one.
    """
    scenario = SCENARIOS.get(name)
    if scenario is None:
        raise ConfigError(f"Unknown scenario {name!r}; the scenarios are: {', '.join(SCENARIOS)}.")
    return scenario
