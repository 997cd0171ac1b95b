"""``roboloc ros2 [navsat] [CONFIG] [--ros-args ...]``: the live ROS 2 nodes (docs/ros2.md).

A drop-in for robot_localization's ekf_node and ukf_node on rclpy: parameters as the peer's
nodes take them (``--ros-args --params-file FILE``, ``-p name:=value``, ``-r __node:=NAME``),
or a CONFIG file, which is handed to rclpy as a parameter file of the node named after it.
"""

from __future__ import annotations

import argparse

from roboloc.commands._view import add_view_arguments
from roboloc.commands.ros1 import add_live_options, live_view, split_mode, static_transforms
from roboloc.errors import ConfigError

__all__ = ["add_arguments", "run"]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.description = (
        "Run the filter live as a ROS 2 node (rclpy), a drop-in for robot_localization's "
        "ekf_node / ukf_node. Parameters come from CONFIG or, as for the peer's nodes, from "
        "--ros-args --params-file FILE; every ROS argument after --ros-args goes to rclpy. "
        "'roboloc ros2 navsat [CONFIG]' runs the navsat transform instead, a drop-in for "
        "navsat_transform_node."
    )
    parser.add_argument(
        "config",
        nargs="*",
        metavar="[navsat] [CONFIG]",
        help="'navsat' for the navsat transform node; a ROS 2 parameter file (its filter or "
        "navsat node names the node)",
    )
    parser.add_argument("--node", help="which filter node of a multi-node parameter file to run")
    add_live_options(parser)
    parser.add_argument(
        "--lifecycle",
        action="store_true",
        help="run as a managed (lifecycle) node: configure, activate, deactivate, cleanup",
    )
    add_view_arguments(parser, replay=False)
    parser.add_argument(
        "--ros-args",
        dest="ros_args",
        nargs=argparse.REMAINDER,
        default=[],
        metavar="ARG",
        help="ROS 2 arguments, to the end of the line (--params-file FILE, -r from:=to, "
        "-p name:=value)",
    )


def run(args: argparse.Namespace) -> int:
    navsat, rest = split_mode(list(args.config))
    if len(rest) > 1:
        raise ConfigError(
            f"roboloc ros2 takes at most one CONFIG file before --ros-args. Got {len(rest)}: "
            f"{' '.join(rest)}."
        )
    config_path = rest[0] if rest else None
    static = static_transforms(args)
    open_view = live_view(args, static)
    if navsat:
        if args.reorder_window is not None or args.lifecycle or open_view is not None:
            raise ConfigError(
                "--reorder-window, --lifecycle and --foxglove are options of the filter node, "
                "not of the navsat node (roboloc ros2 navsat)."
            )
        if config_path is not None:
            from roboloc.config import load_navsat_file

            load_navsat_file(config_path, node=args.node)
        from roboloc.ros2 import run_navsat_node

        return run_navsat_node(
            config_path=config_path,
            node=args.node,
            static_transforms=static,
            ros_args=list(args.ros_args),
        )
    args.config = config_path
    if args.config is not None:
        # check the file before ROS is touched, so that a bad one fails at once
        from roboloc.config import load_filter_config

        load_filter_config(args.config, node=args.node)
    from roboloc.localize.live import DEFAULT_REORDER_WINDOW
    from roboloc.ros2 import run_node

    window = DEFAULT_REORDER_WINDOW if args.reorder_window is None else args.reorder_window
    return run_node(
        config_path=args.config,
        node=args.node,
        static_transforms=static,
        ros_args=list(args.ros_args),
        reorder_window=window,
        lifecycle=args.lifecycle,
        open_view=open_view,
    )
