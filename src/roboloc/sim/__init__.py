"""The simulator: a planar robot's ground truth and its sensors, written as a real ROS log.

Everything random is drawn from an ``np.random.Generator`` passed in, so a scenario and a seed
give the same log every time.  See docs/simulation.md.

* :mod:`roboloc.sim.trajectory` -- truth: scripted segments (straight, stop, turn in place, arc,
  strafe, kidnap) or a random-acceleration walk;
* :mod:`roboloc.sim.sensors` -- wheel odometry, IMU with AHRS, GPS-like position fix, truth,
  velocity commands (``/cmd_vel``);
* :mod:`roboloc.sim.gps` -- a GPS receiver publishing NavSatFix around a datum;
* :mod:`roboloc.sim.scenarios` -- the shipped scenarios, :func:`simulate`, :func:`write_log`.
"""

from __future__ import annotations

from roboloc.sim.gps import GpsFix
from roboloc.sim.scenarios import (
    DEFAULT_START_NS,
    SCENARIOS,
    RandomWalk,
    Scenario,
    SimulatedRun,
    get_scenario,
    simulate,
    write_log,
)
from roboloc.sim.sensors import (
    GroundTruth,
    Imu,
    PositionFix,
    SlipWindow,
    VelocityCommands,
    WheelOdometry,
)
from roboloc.sim.trajectory import (
    Kidnap,
    KidnapEvent,
    Motion,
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
    "DEFAULT_START_NS",
    "SCENARIOS",
    "GpsFix",
    "GroundTruth",
    "Imu",
    "Kidnap",
    "KidnapEvent",
    "Motion",
    "PositionFix",
    "RandomWalk",
    "Scenario",
    "SimulatedRun",
    "SlipWindow",
    "Truth",
    "VelocityCommands",
    "WheelOdometry",
    "arc",
    "get_scenario",
    "random_walk_truth",
    "scripted_truth",
    "simulate",
    "stop",
    "strafe",
    "straight",
    "turn_in_place",
    "write_log",
]
