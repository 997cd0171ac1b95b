"""``roboloc ros1 [navsat] [CONFIG] [name:=value ...]``: the live ROS 1 nodes (docs/ros1.md).

``roboloc ros1 ...`` runs a filter (ekf_localization_node); ``roboloc ros1 navsat ...`` the navsat
transform (navsat_transform_node).  A CONFIG file called ``navsat`` is given as ``./navsat``.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable
from typing import TYPE_CHECKING

from roboloc.commands._view import add_view_arguments, open_session, view_options
from roboloc.errors import ConfigError, FrameError

if TYPE_CHECKING:
    from roboloc.config import FilterConfig
    from roboloc.localize.live import LiveView
    from roboloc.localize.runner import StaticTf

__all__ = [
    "NAVSAT_MODE",
    "add_arguments",
    "add_live_options",
    "live_view",
    "run",
    "split_mode",
    "split_ros_args",
    "static_transforms",
    "take_extra_arguments",
]

NAVSAT_MODE = "navsat"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.description = (
        "Run the filter live as a ROS 1 node, a drop-in for robot_localization's "
        "ekf_localization_node. Without CONFIG the parameters are the node's private ones on "
        "the parameter server; ROS remappings (__name:=ekf, odometry/filtered:=odom) may follow. "
        "'roboloc ros1 navsat [CONFIG]' runs the navsat transform instead, a drop-in for "
        "navsat_transform_node."
    )
    parser.add_argument(
        "args",
        nargs="*",
        metavar="[navsat] [CONFIG] [name:=value ...]",
        help="'navsat' for the navsat transform node; a parameter file (ROS 2 YAML, ROS 1 YAML "
        "or launch XML); then ROS remappings",
    )
    parser.add_argument("--node", help="which node of a multi-node parameter file to run")
    add_live_options(parser)
    add_view_arguments(parser, replay=False)


def add_live_options(parser: argparse.ArgumentParser) -> None:
    """The options the ROS 1 and ROS 2 filter nodes share: ``--reorder-window``, ``--static-tf``."""
    parser.add_argument(
        "--reorder-window",
        type=float,
        default=None,
        metavar="SECONDS",
        help="a message up to this late is fused in stamp order by rewinding (default 0.25); "
        "0 fuses late messages as the peer does, without prediction",
    )
    parser.add_argument(
        "--static-tf",
        action="append",
        default=[],
        metavar='"x y z yaw pitch roll parent child"',
        help="a static transform, in static_transform_publisher's argument order (repeatable)",
    )


def live_view(
    args: argparse.Namespace, static: list[StaticTf]
) -> Callable[[FilterConfig], LiveView] | None:
    """What opens the filter node's view (``--foxglove``, as for ``roboloc run``), or None.

    The view opens once the node's parameters are known: the same session ``roboloc run``
    serves, fed with the live filter's estimates and measurement outcomes.

    Raises:
        ConfigError: a bad address, or ``--foxglove-linger`` (a live view stops with its node).
    """
    options = view_options(args)
    if options is None:
        return None
    if args.foxglove_linger is not None:
        raise ConfigError(
            "The '--foxglove-linger' parameter is for runs over a log; a live node's view stops "
            f"with the node. Got --foxglove-linger {args.foxglove_linger}."
        )

    def open_view(config: FilterConfig) -> LiveView:
        topics = [s.topic for s in config.sensors]
        return open_session(options, config, log=None, topics=topics, static_transforms=static)

    return open_view


def static_transforms(args: argparse.Namespace) -> list[StaticTf]:
    """The ``--static-tf`` transforms of the command line.

    Raises:
        ConfigError: one of them is not "x y z yaw pitch roll parent child".
    """
    from roboloc.frames import parse_static_transform_args

    try:
        return [parse_static_transform_args(text) for text in args.static_tf]
    except FrameError as err:
        raise ConfigError(f"--static-tf: {err}") from err


def take_extra_arguments(args: argparse.Namespace, extra: list[str]) -> bool:
    """Accept ROS remappings (``name:=value``) that came after an option; False for others."""
    if not all(":=" in a for a in extra):
        return False
    args.args = [*args.args, *extra]
    return True


def split_ros_args(args: list[str]) -> tuple[str | None, list[str]]:
    """``(CONFIG or None, ROS remapping arguments)`` of the positional arguments.

    Raises:
        ConfigError: more than one argument is not a remapping (``name:=value``).
    """
    remaps = [a for a in args if ":=" in a]
    others = [a for a in args if ":=" not in a]
    if len(others) > 1:
        raise ConfigError(
            f"roboloc ros1 takes at most one CONFIG file, then ROS remappings (name:=value). "
            f"Got {len(others)} other arguments: {' '.join(others)}."
        )
    return (others[0] if others else None), remaps


def split_mode(args: list[str]) -> tuple[bool, list[str]]:
    """``(navsat?, the remaining arguments)``: ``navsat`` first selects the navsat node."""
    if args and args[0] == NAVSAT_MODE:
        return True, args[1:]
    return False, args


def run(args: argparse.Namespace) -> int:
    navsat, rest = split_mode(list(args.args))
    config_path, remaps = split_ros_args(rest)
    if args.node and config_path is None:
        raise ConfigError("--node picks a node of a CONFIG file; no CONFIG was given.")
    static = static_transforms(args)
    open_view = live_view(args, static)
    if navsat:
        if args.reorder_window is not None:
            raise ConfigError(
                "--reorder-window is an option of the filter node; the navsat node "
                "(roboloc ros1 navsat) has no measurement queue to reorder."
            )
        if open_view is not None:
            raise ConfigError(
                "--foxglove is an option of the filter node; the navsat node (roboloc ros1 "
                "navsat) has no estimate to show."
            )
        if config_path is not None:
            # check the file before ROS is touched, so that a bad one fails at once
            from roboloc.config import load_navsat_file

            load_navsat_file(config_path, node=args.node)
        from roboloc.ros1 import run_navsat_node

        return run_navsat_node(
            config_path=config_path, node=args.node, static_transforms=static, ros_args=remaps
        )
    from roboloc.localize.live import DEFAULT_REORDER_WINDOW
    from roboloc.ros1 import run_node

    window = DEFAULT_REORDER_WINDOW if args.reorder_window is None else args.reorder_window
    return run_node(
        config_path=config_path,
        node=args.node,
        static_transforms=static,
        ros_args=remaps,
        reorder_window=window,
        open_view=open_view,
    )
