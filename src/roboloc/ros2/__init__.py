"""The live ROS 2 nodes (rclpy): ``roboloc ros2 [navsat] [CONFIG] [--ros-args ...]``, drop-ins
for robot_localization's ekf_node, ukf_node and navsat_transform_node.

Glue only, as the ROS 1 node (:mod:`roboloc.ros1`): rclpy messages become roboloc records
(:func:`roboloc.io.to_record`), a :class:`roboloc.localize.live.LiveLocalizer` fuses them, and the
estimates go out as nav_msgs/Odometry filled by :mod:`roboloc.io.outgoing`.  Importing this
package needs nothing; :func:`run_node` and :func:`run_navsat_node` import rclpy and the
message packages (the ``roboloc[ros2]`` extra: Jazzy's wheels, or a ROS 2 distribution's own
rclpy, see docs/ros2.md).
"""

from __future__ import annotations

import importlib
from typing import Any

from roboloc.errors import ConfigError

__all__ = ["MISSING_ROS2", "run_navsat_node", "run_node"]

MISSING_ROS2 = (
    "The ROS 2 node needs rclpy and the ROS 2 message packages ({err}). Install the extra "
    "(pip install 'roboloc[ros2]', Jazzy's wheels, in a virtualenv without Debian's ROS 1 "
    "packages) or source a ROS 2 distribution (docs/ros2.md)."
)


def _run(module: str, options: dict[str, Any]) -> int:
    try:
        run = getattr(importlib.import_module(module), "run_" + module.rsplit(".", 1)[-1])
    except ImportError as err:
        raise ConfigError(MISSING_ROS2.format(err=err)) from err
    return int(run(**options))


def run_node(**options: Any) -> int:
    """Run the live filter node until it is shut down; ``options`` are those of
    :func:`roboloc.ros2.node.run_node` (``config_path``, ``node``, ``static_transforms``,
    ``ros_args``, ``reorder_window``, ``lifecycle``, ``open_view``).

    Raises:
        ConfigError: rclpy or a message package is not installed, or a parameter is invalid.
    """
    return _run("roboloc.ros2.node", options)


def run_navsat_node(**options: Any) -> int:
    """Run the live navsat node until it is shut down; ``options`` are those of
    :func:`roboloc.ros2.navsat_node.run_navsat_node`.

    Raises:
        ConfigError: rclpy or a message package is not installed, or a parameter is invalid.
    """
    return _run("roboloc.ros2.navsat_node", options)
