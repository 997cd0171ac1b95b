"""Subcommands of the ``roboloc`` tool, one module each.

Every module defines ``add_arguments(parser)`` (its arguments) and ``run(args) -> int`` (parse
-> library call -> exit code).  :data:`COMMANDS` lists them.  A module imports only what its
arguments need at import time; optional dependencies (plotting, rospy) are imported inside
``run``.
"""

from __future__ import annotations

__all__ = ["COMMANDS"]

#: (command name, module under roboloc.commands, one-line help)
COMMANDS: tuple[tuple[str, str, str], ...] = (
    ("run", "run", "fuse the sensors of a recorded log (ROS 1 .bag, ROS 2 .db3 or .mcap)"),
    ("smooth", "smooth", "fuse a recorded log, then smooth it over the whole log (RTS)"),
    ("simulate", "simulate", "simulate a robot's sensors into a ROS log"),
    ("eval", "eval", "evaluate an estimated trajectory against ground truth"),
    ("view", "view", "serve a log (and estimates) to Foxglove; see also run --foxglove"),
    ("demo", "demo", "simulate, fuse, evaluate and report the shipped scenarios"),
    ("ros1", "ros1", "run the filter live as a ROS 1 node (drop-in for ekf_localization_node)"),
    ("ros2", "ros2", "run the filter live as a ROS 2 node (drop-in for ekf_node / ukf_node)"),
    ("batch", "batch", "run one configuration over many logs on Dask, with a summary"),
    ("tune", "tune", "search noise parameters over logs with optuna on Dask"),
    ("dataset", "dataset", "convert a public dataset (MRCLAM, Labyrinth, CMU Plaza) into a log"),
    ("warmup", "warmup", "compile the filters' kernels into numba's cache (once, after install)"),
)
