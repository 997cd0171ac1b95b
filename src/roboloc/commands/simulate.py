"""``roboloc simulate SCENARIO --output LOG``: write a simulated robot's sensors as a ROS log."""

from __future__ import annotations

import argparse

__all__ = ["add_arguments", "run"]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.description = (
        "Simulate a robot driving a scenario and write its wheel odometry, IMU, position fixes "
        "and ground truth as a ROS log that `roboloc run` reads."
    )
    parser.add_argument("scenario", help="scenario name (`roboloc simulate --list` lists them)")
    parser.add_argument(
        "--output", "-o", help="the log: .bag (ROS 1), .mcap or .db3 (ROS 2), or a folder name"
    )
    parser.add_argument("--seed", type=int, default=1, help="random seed (default 1)")
    parser.add_argument("--list", action="store_true", help="list the scenarios and exit")


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from roboloc.errors import ConfigError
    from roboloc.sim import SCENARIOS, get_scenario, simulate, write_log

    if args.list:
        for name, scenario in SCENARIOS.items():
            print(f"{name:22s} {scenario.description}")
        return 0
    scenario = get_scenario(args.scenario)
    if not args.output:
        raise ConfigError("--output is required: the log to write (.bag, .mcap, .db3).")
    result = simulate(scenario, np.random.default_rng(args.seed))
    write_log(args.output, result)
    topics = sorted({topic for topic, _, _ in result.items})
    print(
        f"wrote {len(result.items)} messages, {result.truth.duration_s:.1f} s of scenario "
        f"{scenario.name!r} (seed {args.seed}) to {args.output}; topics: {', '.join(topics)}"
    )
    return 0
